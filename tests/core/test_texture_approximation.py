"""Tests of the texture half of the approximation step (thesis 4.3): registration and fill (4.6)."""

import numpy as np
import pytest
from skimage.metrics import peak_signal_noise_ratio

from facemorph_addon.texture.color_transform import apply_color_transform
from facemorph_addon.registration.pipeline import Reference, RegistrationOptions, register
from facemorph_addon.synthetic.reference_head import reference_head
from facemorph_addon.texture.registration import (complete_texture, sample_scan_texture,
                                     vertex_colors_from_texture)
from facemorph_addon.texture.approximation import complete_with_model, vertex_texture_model
from facemorph_addon.texture.model import TextureModelError, fit_texture_model
from facemorph_addon.texture.warp import texel_uv_grid, uv_layout

from test_registration import FAST, landmarks_of
from test_texture_model import KNOWN, assert_same_transform
from test_texture_warp import grid_mesh

BETA = np.array([1.2, -0.8, 0.5])


def smooth_family(shape, weights):
    """Textures (m, H, W, 3) ``mean + weights @ modes`` of smooth colour patterns over uv."""
    uv = texel_uv_grid(shape)
    u, v = uv[..., :1], uv[..., 1:]
    channel = np.arange(3)
    mean = 0.5 + 0.15 * np.sin(2.0 * u + 3.0 * v + channel)
    modes = np.stack([0.08 * np.sin(5.0 * u + channel) * np.ones_like(v),
                      0.08 * np.cos(4.0 * v - channel) * np.ones_like(u),
                      0.06 * np.sin(3.0 * (u + v) + 2 * channel)])
    return mean + np.tensordot(np.atleast_2d(weights), modes, axes=1)


def training_weights(count=12, seed=0):
    return np.random.default_rng(seed).standard_normal((count, 3))


@pytest.fixture(scope="module")
def head():
    return reference_head()


@pytest.fixture(scope="module")
def uv_model():
    return fit_texture_model(smooth_family((64, 64), training_weights()), n_components=3)


def test_vertex_model_of_a_uv_model_reads_its_textures_at_the_vertices(head, uv_model):
    n = len(head.vertices)
    per_vertex = vertex_texture_model(uv_model, head.faces, n, head.uv, head.uv_faces)
    assert per_vertex.kind == "vertex" and per_vertex.texture_shape == (n,)
    expected = vertex_colors_from_texture(uv_model.texture(BETA), head.uv, head.uv_faces,
                                          head.faces, n)
    assert np.allclose(per_vertex.texture(BETA), expected, atol=1e-12)
    assert vertex_texture_model(per_vertex, head.faces, n) is per_vertex
    with pytest.raises(TextureModelError, match="vertices"):
        vertex_texture_model(per_vertex, head.faces, n + 1)
    with pytest.raises(TextureModelError, match="no layout"):
        vertex_texture_model(uv_model, head.faces, n)


def test_registration_recovers_texture_coefficients_and_colour_transform(head, uv_model):
    reference = Reference.from_mesh(head.vertices, head.faces, head.landmarks,
                                    head.regions["face"], uv=head.uv, uv_faces=head.uv_faces)
    truth = vertex_colors_from_texture(uv_model.texture(BETA), head.uv, head.uv_faces, head.faces,
                                       len(head.vertices))
    scan = 0.01 * head.vertices + np.array([1.0, -2.0, 0.5])
    scan_colors = apply_color_transform(truth, KNOWN)
    options = RegistrationOptions(fit=FAST.fit, debug=True)
    result = register(scan, head.faces, landmarks_of(scan, reference), reference,
                      scan_colors=scan_colors, options=options, texture_model=uv_model)
    fit = result.texture_fit
    assert np.allclose(fit.coefficients, BETA, atol=0.05)
    assert_same_transform(fit.transform, KNOWN, 0.02)
    face = reference.face_mask
    assert np.abs(fit.texture - scan_colors)[face].max() < 0.01
    flow_features = result.debug["correspondence"].approximation.colors
    assert flow_features is not None and flow_features.shape[-1] == 3
    plain = register(scan, head.faces, landmarks_of(scan, reference), reference,
                     scan_colors=scan_colors, options=FAST)
    assert plain.texture_fit is None


def holed_grid_scan():
    """The grid mesh and its faces with a round hole of radius 25 mm in the middle."""
    vertices, faces, uv = grid_mesh(size=31)
    centre = vertices[faces].mean(axis=1)[:, :2]
    return vertices, faces, uv, faces[np.linalg.norm(centre - [50.0, 50.0], axis=1) > 25.0]


@pytest.mark.parametrize("kind", ["uv", "vertex"])
def test_model_approximation_fills_a_hole_better_than_plain_push_pull(kind):
    vertices, faces, uv, scan_faces = holed_grid_scan()
    layout = uv_layout(uv, faces, faces, 128)
    textures = smooth_family((128, 128), training_weights())
    if kind == "uv":
        model = fit_texture_model(textures, n_components=3, size=32)
    else:
        model = fit_texture_model(np.stack([vertex_colors_from_texture(t, uv, faces, faces,
                                                                       len(vertices))
                                            for t in textures]), n_components=3)
    truth = apply_color_transform(smooth_family((128, 128), BETA)[0], KNOWN)
    image = apply_color_transform(smooth_family((256, 256), BETA)[0], KNOWN)
    sampled = sample_scan_texture(layout, vertices, vertices, scan_faces, uv, scan_faces, image,
                                  max_distance=0.1)
    filled = sampled.filled
    assert filled.sum() > 2000
    completed, fit = complete_with_model(sampled, layout, model)
    assert_same_transform(fit.transform, KNOWN, 0.05)
    plain = complete_texture(sampled)
    with_model = peak_signal_noise_ratio(truth[filled], completed.texture[filled], data_range=1.0)
    without = peak_signal_noise_ratio(truth[filled], plain.texture[filled], data_range=1.0)
    print(f"{kind} model: filled PSNR {with_model:.1f} dB, plain push-pull {without:.1f} dB")
    assert with_model > without + 10.0
    known = sampled.warped
    assert np.array_equal(completed.texture[known], sampled.texture[known])


def sampled_holed_scan():
    """The holed grid scan's smooth image sampled in a 64-texel layout: (layout, sampled)."""
    vertices, faces, uv, scan_faces = holed_grid_scan()
    layout = uv_layout(uv, faces, faces, 64)
    image = smooth_family((128, 128), BETA)[0]
    return layout, sample_scan_texture(layout, vertices, vertices, scan_faces, uv, scan_faces,
                                       image, max_distance=0.1)


def test_without_a_model_the_fill_is_plain_push_pull():
    layout, sampled = sampled_holed_scan()
    completed, fit = complete_with_model(sampled, layout)
    assert fit is None
    assert np.array_equal(completed.texture, complete_texture(sampled).texture)


def test_a_vertex_model_of_another_mesh_is_refused():
    layout, sampled = sampled_holed_scan()
    small = fit_texture_model(np.random.default_rng(3).random((4, 10, 3)))
    with pytest.raises(TextureModelError, match="10 vertices"):
        complete_with_model(sampled, layout, small)
