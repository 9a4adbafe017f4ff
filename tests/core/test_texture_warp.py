"""Tests of texture warping onto the reference texture map (thesis 4.6)."""

import numpy as np
import pytest
from skimage.metrics import peak_signal_noise_ratio

from facemorph_addon.texture import warp as texture_warp
from facemorph_addon.texture.push_pull import push_pull
from facemorph_addon.geometry.closest_points import locate_on_surface
from facemorph_addon.synthetic.reference_head import reference_head
from facemorph_addon.texture.registration import register_texture, texture_points
from facemorph_addon.texture.warp import (pixel_to_uv, sample_texture, scan_texture_coordinates,
                                          texel_uv_grid, uv_layout, uv_to_pixel,
                                          vertex_color_texture, vertex_colors_on_surface,
                                          warp_texture)


def grid_mesh(size=21, extent=100.0):
    """A flat square grid (mm) with per-vertex texture coordinates ``uv = (x, y) / extent``."""
    t = np.linspace(0.0, 1.0, size)
    x, y = np.meshgrid(t, t)
    vertices = np.stack([x.ravel() * extent, y.ravel() * extent, np.zeros(x.size)], axis=1)
    index = np.arange(size * size).reshape(size, size)
    a, b, c, d = index[:-1, :-1], index[:-1, 1:], index[1:, 1:], index[1:, :-1]
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                            np.stack([a, c, d], -1).reshape(-1, 3)])
    return vertices, faces, vertices[:, :2] / extent


def pattern(points):
    """A smooth colour field (H, W, 3) in [0.1, 0.9] of 3D points (..., 3) in mm."""
    phase = points @ np.array([[0.11, 0.07, 0.05], [0.05, 0.13, 0.02], [0.09, -0.04, 0.12]])
    return 0.5 + 0.4 * np.sin(phase) * np.cos(0.05 * points[..., 1:2])


def rendered_texture(layout, vertices):
    """The pattern painted in a layout, with a push-pull margin around the islands."""
    colour = pattern(np.nan_to_num(texture_points(layout, vertices)))
    return push_pull(colour, layout.inside)


def split_uv(vertices, faces, uv):
    """The grid's UV layout cut in two islands, the right one moved up and rotated.

    Returns ``(scan_uv, scan_uv_faces)``: triangles right of x = 50 use a
    second copy of the coordinates, ``(u, v) -> (1.5 - u, 1 - v) / 2 +
    (0, 0.5)`` squeezed into the top half, the left half into the bottom.
    """
    right = vertices[faces].mean(axis=1)[:, 0] > 50.0
    left_uv = uv * [1.0, 0.5]
    right_uv = np.stack([1.5 - uv[:, 0], 1.0 - uv[:, 1]], axis=1) * [1.0, 0.5] + [0.0, 0.5]
    scan_uv = np.concatenate([left_uv, right_uv])
    scan_uv_faces = np.where(right[:, None], faces + len(uv), faces)
    return scan_uv, scan_uv_faces


def test_uv_convention_round_trip_and_orientation():
    shape = (4, 8)
    grid = texel_uv_grid(shape)
    assert np.allclose(grid[0, 0], [0.5 / 8, 1 - 0.5 / 4])
    assert np.allclose(grid[-1, -1], [1 - 0.5 / 8, 0.5 / 4])
    assert np.allclose(pixel_to_uv(uv_to_pixel(grid, shape), shape), grid)
    image = np.arange(32, dtype=float).reshape(4, 8)[..., None]
    assert np.allclose(sample_texture(image, grid)[..., 0], image[..., 0])


def test_warp_of_the_reference_onto_itself_gives_back_its_texture():
    head = reference_head()
    layout = uv_layout(head.uv, head.uv_faces, head.faces, 512)
    image = rendered_texture(layout, head.vertices)
    located = locate_on_surface(head.vertices, head.vertices, head.faces)
    texel_uv, covered = scan_texture_coordinates(layout, head.vertices, located, head.uv,
                                                 head.uv_faces)
    warped = warp_texture(texel_uv, covered, image)
    assert covered.sum() == layout.inside.sum()
    assert np.isnan(warped[~covered]).all()
    assert peak_signal_noise_ratio(image[covered], warped[covered], data_range=1.0) > 55.0


def test_warp_across_a_scan_seam_recovers_the_texture():
    vertices, faces, uv = grid_mesh()
    layout = uv_layout(uv, faces, faces, 256)
    truth = rendered_texture(layout, vertices)
    scan_uv, scan_uv_faces = split_uv(vertices, faces, uv)
    scan_layout = uv_layout(scan_uv, scan_uv_faces, faces, 512)
    scan_image = rendered_texture(scan_layout, vertices)
    shifted = vertices + [1.3, -0.7, 0.0]  # registered vertices between the scan vertices
    located = locate_on_surface(shifted, vertices, faces)
    texel_uv, covered = scan_texture_coordinates(layout, shifted, located, scan_uv,
                                                 scan_uv_faces)
    warped = warp_texture(texel_uv, covered, scan_image)
    expected = pattern(np.nan_to_num(texture_points(layout, shifted)))
    assert covered.sum() > 0.9 * layout.inside.sum()
    assert peak_signal_noise_ratio(expected[covered], warped[covered], data_range=1.0) > 40.0
    seam = np.abs(texture_points(layout, shifted)[..., 0] - 50.0) < 3.0
    assert (covered & seam).sum() > 0.9 * (layout.inside & seam).sum()


def test_corners_on_a_scan_seam_vertex_take_their_triangles_side(monkeypatch):
    vertices, faces, uv = grid_mesh()
    layout = uv_layout(uv, faces, faces, 256)
    scan_uv, scan_uv_faces = split_uv(vertices, faces, uv)
    scan_image = rendered_texture(uv_layout(scan_uv, scan_uv_faces, faces, 512), vertices)

    def no_texel_search(*args):
        raise AssertionError("triangles on a plain seam need no per-texel search")

    monkeypatch.setattr(texture_warp, "_locate_texels", no_texel_search)
    located = locate_on_surface(vertices, vertices, faces)  # every corner on a scan vertex
    texel_uv, covered = scan_texture_coordinates(layout, vertices, located, scan_uv,
                                                 scan_uv_faces)
    warped = warp_texture(texel_uv, covered, scan_image)
    expected = pattern(np.nan_to_num(texture_points(layout, vertices)))
    assert covered.sum() == layout.inside.sum()
    assert peak_signal_noise_ratio(expected[covered], warped[covered], data_range=1.0) > 40.0


def test_triangles_without_correspondence_are_not_covered():
    vertices, faces, uv = grid_mesh()
    layout = uv_layout(uv, faces, faces, 128)
    valid = vertices[:, 0] < 50.0
    located = locate_on_surface(vertices, vertices, faces, valid=valid)
    _, covered = scan_texture_coordinates(layout, vertices, located, uv, faces)
    position = texture_points(layout, vertices)[..., 0]
    assert not covered[position > 50.0 + 1e-9].any()
    assert covered[position < 45.0].all()


def test_vertex_colour_scan_reproduces_linear_colours():
    vertices, faces, uv = grid_mesh()
    layout = uv_layout(uv, faces, faces, 128)
    scan_vertices, scan_faces, _ = grid_mesh(size=41)
    linear = lambda p: 0.2 + p @ np.array([[0.004, 0.001, 0.0], [0.0, 0.003, 0.005], [0, 0, 0]])
    located = locate_on_surface(vertices, scan_vertices, scan_faces)
    colors = vertex_colors_on_surface(located, linear(scan_vertices), scan_faces)
    assert np.allclose(colors, linear(vertices))
    texture, covered = vertex_color_texture(layout, colors)
    assert covered.sum() == layout.inside.sum()
    assert np.allclose(texture[covered], linear(texture_points(layout, vertices)[covered]))


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_integer_images_are_scaled_to_unit_range(dtype):
    vertices, faces, uv = grid_mesh(size=5)
    layout = uv_layout(uv, faces, faces, 16)
    located = locate_on_surface(vertices, vertices, faces)
    texel_uv, covered = scan_texture_coordinates(layout, vertices, located, uv, faces)
    image = np.full((16, 16, 4), np.iinfo(dtype).max, dtype=dtype)
    assert np.allclose(warp_texture(texel_uv, covered, image)[covered], 1.0)


def test_normal_matching_tells_the_walls_of_a_thin_part_apart():
    vertices, faces, uv = grid_mesh(size=11)
    layout = uv_layout(uv, faces, faces, 64)
    lower = vertices - [0.0, 0.0, 0.3]
    scan_vertices = np.concatenate([vertices, lower])
    scan_faces = np.concatenate([faces, faces[:, ::-1] + len(vertices)])
    scan_uv = np.concatenate([uv * [0.5, 1.0], uv * [0.5, 1.0] + [0.5, 0.0]])
    image = np.zeros((64, 64, 3))
    image[:, 32:] = 1.0
    registered = vertices - [0.0, 0.0, 0.2]  # nearer the lower, opposite-facing wall
    for normal_cos, expected in ((None, 1.0), (0.0, 0.0)):
        result = register_texture(layout, registered, scan_vertices, scan_faces, scan_uv,
                                  scan_faces, image, normal_cos=normal_cos)
        x = texture_points(layout, vertices)[..., 0]
        inner = result.warped & (x > 10.0) & (x < 90.0)  # away from the image's colour edge
        assert np.allclose(result.texture[inner], expected, atol=0.05)
