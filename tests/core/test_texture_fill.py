"""Tests of push-pull filling and texture-coordinate reconstruction (thesis 4.6)."""

import numpy as np
from skimage.metrics import peak_signal_noise_ratio

from facemorph_addon.texture import push_pull as push_pull_module
from facemorph_addon.texture.push_pull import push_pull
from facemorph_addon.texture.registration import (fill_texture_coordinates, register_texture,
                                     register_vertex_colors, texture_points,
                                     vertex_colors_from_texture, vertex_mask_texels)
from facemorph_addon.texture.warp import uv_layout

from test_texture_warp import grid_mesh, pattern, rendered_texture


def ramp(shape=(96, 128)):
    rows, columns = np.mgrid[0:shape[0], 0:shape[1]].astype(float)
    return np.stack([0.2 + 0.004 * columns, 0.8 - 0.003 * rows, 0.1 + 0.002 * (rows + columns)],
                    axis=-1)


def hole(shape=(96, 128)):
    known = np.ones(shape, dtype=bool)
    known[30:70, 40:100] = False
    return known


def test_known_texels_are_unchanged():
    rng = np.random.default_rng(3)
    image = rng.random((50, 70, 3))
    known = rng.random((50, 70)) > 0.7
    filled = push_pull(np.where(known[..., None], image, np.nan), known)
    assert np.array_equal(filled[known], image[known])
    assert np.isfinite(filled).all()


def test_linear_ramp_with_a_hole_is_filled_close_to_the_ramp():
    truth, known = ramp(), hole()
    filled = push_pull(np.where(known[..., None], truth, np.nan), known)
    span = np.ptp(truth[~known], axis=0)
    assert np.all(np.abs(filled - truth).max(axis=(0, 1)) < 0.02 * span)


def test_whole_image_and_per_texel_sweeps_give_the_same_fill(monkeypatch):
    truth = ramp()[..., 0] + 0.05 * np.sin(np.arange(128) / 4.0)
    known = np.random.default_rng(5).random(truth.shape) > 0.6
    image = np.where(known, truth, np.nan)
    fills = []
    for fraction in (0.0, 1.0):  # every level relaxed as whole images, then per texel
        monkeypatch.setattr(push_pull_module, "DENSE_FRACTION", fraction)
        fills.append(push_pull(image, known))
    assert fills[0].shape == truth.shape and np.isfinite(fills[0]).all()
    assert np.allclose(fills[0], fills[1], atol=1e-6)
    assert np.array_equal(fills[0][known], truth[known])


def test_fill_is_smooth():
    truth, known = ramp(), hole()
    filled = push_pull(np.where(known[..., None], truth, np.nan), known)
    second = np.abs(np.diff(filled, n=2, axis=1))[~known[:, 1:-1]]
    assert second.max() < 0.002


def test_residual_fill_keeps_the_structure_of_the_approximation():
    truth, known = ramp(), hole()
    rows, columns = np.mgrid[0:96, 0:128]
    structure = 0.1 * np.sin(columns / 5.0)[..., None] * np.ones(3)
    approximation = truth + structure - 0.05
    image = truth + structure
    filled = push_pull(np.where(known[..., None], image, np.nan), known, approximation)
    assert np.allclose(filled, image, atol=1e-9)


def test_without_known_texels_the_approximation_is_returned():
    approximation = ramp()
    known = np.zeros(approximation.shape[:2], dtype=bool)
    assert np.array_equal(push_pull(approximation * np.nan, known, approximation), approximation)


def eye_scan():
    """A grid scan with a hole in its surface (the 'eye') and colour everywhere in its image."""
    vertices, faces, uv = grid_mesh(size=31)
    centre = vertices[faces].mean(axis=1)[:, :2]
    kept = np.linalg.norm(centre - [50.0, 50.0], axis=1) > 15.0
    return vertices, faces, uv, faces[kept]


def test_texture_coordinate_fill_samples_the_original_colours_in_the_hole():
    vertices, faces, uv, scan_faces = eye_scan()
    layout = uv_layout(uv, faces, faces, 256)
    image = rendered_texture(layout, vertices)
    eye = np.linalg.norm(vertices[:, :2] - [50.0, 50.0], axis=1) < 22.0
    region = vertex_mask_texels(layout, eye)
    result = register_texture(layout, vertices, vertices, scan_faces, uv, scan_faces, image,
                              coordinate_region=region, max_distance=0.1)
    assert result.recovered.sum() > 2000
    assert not (result.recovered & result.warped).any()
    recovered = result.recovered
    assert peak_signal_noise_ratio(image[recovered], result.texture[recovered],
                                   data_range=1.0) > 35.0
    plain = register_texture(layout, vertices, vertices, scan_faces, uv, scan_faces, image,
                             max_distance=0.1)
    assert not plain.recovered.any()
    assert plain.filled.sum() >= recovered.sum()
    assert np.abs(plain.texture - image)[recovered].mean() > \
        2 * np.abs(result.texture - image)[recovered].mean()


def test_fill_texture_coordinates_reconstructs_linear_coordinates():
    vertices, faces, uv, _ = eye_scan()
    layout = uv_layout(uv, faces, faces, 128)
    truth = np.where(layout.inside[..., None],
                     texture_points(layout, vertices)[..., :2] / 100.0, np.nan)
    known = hole((128, 128)) & layout.inside
    region = ~known
    filled, recovered = fill_texture_coordinates(np.where(known[..., None], truth, np.nan), known,
                                                 region)
    assert recovered.sum() == (~known).sum()
    assert np.abs(filled - truth)[recovered].max() < 0.01


def test_registered_vertex_colours_fill_missing_vertices_from_the_approximation():
    vertices, faces, uv = grid_mesh()
    layout = uv_layout(uv, faces, faces, 128)
    colors = pattern(vertices)
    valid = vertices[:, 0] < 60.0
    approximation = rendered_texture(layout, vertices) + 0.02
    result = register_vertex_colors(layout, vertices, vertices, faces, colors, valid=valid,
                                    approximation=approximation)
    assert result.filled.any() and result.warped.any()
    right = texture_points(layout, vertices)[..., 0] > 75.0
    assert np.abs(result.texture - approximation)[right & layout.inside].max() < 0.03
    back = vertex_colors_from_texture(result.texture, uv, faces, faces, len(vertices))
    inner = valid & (vertices[:, :2].min(axis=1) > 0.0)
    assert np.abs(back - colors)[inner].max() < 0.03
