"""Rasterizer: exact coverage, depth test, barycentric interpolation, no fill across gaps."""

import numpy as np
import pytest

from facemorph_addon.geometry.raster import interpolate, perspective_barycentric, rasterize


def _square(x0, y0, size):
    """Two triangles covering the axis-aligned square [x0, x0+size] x [y0, y0+size]."""
    a, b, c, d = (x0, y0), (x0 + size, y0), (x0 + size, y0 + size), (x0, y0 + size)
    return np.array([[a, b, c], [a, c, d]], dtype=float)


def _brute_force_coverage(triangle, shape, tolerance=1e-9):
    """Pixels whose centre is inside the closed triangle, one pixel at a time."""
    covered = np.zeros(shape, dtype=bool)
    (ax, ay), (bx, by), (cx, cy) = triangle
    area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    for row in range(shape[0]):
        for column in range(shape[1]):
            px, py = column + 0.5, row + 0.5
            w0 = ((bx - px) * (cy - py) - (by - py) * (cx - px)) / area
            w1 = ((cx - px) * (ay - py) - (cy - py) * (ax - px)) / area
            covered[row, column] = min(w0, w1, 1 - w0 - w1) >= -tolerance
    return covered


def test_square_covers_exactly_its_pixels():
    raster = rasterize(_square(2, 1, 4), np.ones((2, 3)), (8, 9))
    expected = np.zeros((8, 9), dtype=bool)
    expected[1:5, 2:6] = True
    assert np.array_equal(raster.covered, expected)
    assert np.all(np.isnan(raster.depth[~expected]))
    assert np.all(raster.barycentric[~expected] == 0)


def test_random_triangles_match_brute_force_coverage():
    rng = np.random.default_rng(0)
    shape = (23, 31)
    for _ in range(20):
        triangle = rng.uniform(-3, 33, size=(3, 2))
        raster = rasterize(triangle[None], np.zeros((1, 3)), shape)
        assert np.array_equal(raster.covered, _brute_force_coverage(triangle, shape))


def test_many_sizes_match_per_triangle_rasterization():
    """Grouping by bounding-box size gives the same result as one triangle at a time."""
    rng = np.random.default_rng(1)
    shape = (60, 80)
    centres = rng.uniform(0, 80, size=(300, 1, 2))
    sizes = rng.choice([0.7, 2.0, 6.0, 25.0], size=(300, 1, 1))
    points = centres + sizes * rng.uniform(-1, 1, size=(300, 3, 2))
    depth = rng.uniform(0, 10, size=(300, 3))
    raster = rasterize(points, depth, shape, chunk_size=500)
    best = np.full(shape, np.inf)
    for triangle, corner_depth in zip(points, depth):
        single = rasterize(triangle[None], corner_depth[None], shape)
        best = np.where(single.covered, np.minimum(best, single.depth), best)
    assert np.array_equal(raster.covered, np.isfinite(best))
    assert np.allclose(raster.depth[raster.covered], best[raster.covered], atol=1e-12)


@pytest.mark.parametrize("keep, expected", [("nearest", 0), ("outermost", 1)])
def test_depth_test_keeps_nearest_or_outermost(keep, expected):
    points = np.concatenate([_square(0, 0, 6)[:1], _square(0, 0, 6)[:1]])
    depth = np.array([[1.0, 1.0, 1.0], [5.0, 5.0, 5.0]])
    raster = rasterize(points, depth, (6, 6), keep=keep)
    assert raster.covered.any()
    assert np.all(raster.triangle[raster.covered] == expected)
    assert np.allclose(raster.depth[raster.covered], depth[expected, 0])


def test_depth_test_per_pixel_with_crossing_triangles():
    """Two sloped triangles cross: each pixel shows whichever is nearer there."""
    points = np.concatenate([_square(0, 0, 10)[:1], _square(0, 0, 10)[:1]])
    depth = np.array([[0.0, 10.0, 10.0], [10.0, 0.0, 0.0]])
    raster = rasterize(points, depth, (10, 10))
    first = interpolate(raster, depth[[0, 0]][:, :, None])[..., 0]
    second = interpolate(raster, depth[[1, 1]][:, :, None])[..., 0]
    covered = raster.covered
    assert np.allclose(raster.depth[covered], np.minimum(first, second)[covered])


def test_barycentrics_interpolate_linear_functions_exactly():
    rng = np.random.default_rng(2)
    points = rng.uniform(0, 50, size=(40, 3, 2))
    coefficients = np.array([0.7, -1.3, 4.0])
    values = points @ coefficients[:2] + coefficients[2]
    raster = rasterize(points, values, (50, 50))
    rows, columns = np.nonzero(raster.covered)
    expected = (columns + 0.5) * coefficients[0] + (rows + 0.5) * coefficients[1] + coefficients[2]
    assert np.allclose(raster.depth[rows, columns], expected, atol=1e-9)
    image = interpolate(raster, values[:, :, None])
    assert np.allclose(image[rows, columns, 0], expected, atol=1e-9)
    assert np.allclose(raster.barycentric[raster.covered].sum(axis=1), 1.0)


def test_interpolate_per_vertex_equals_per_corner():
    vertices_2d = np.array([[0, 0], [8, 0], [8, 8], [0, 8]], dtype=float)
    triangles = np.array([[0, 1, 2], [0, 2, 3]])
    colour = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 1.0]])
    raster = rasterize(vertices_2d[triangles], np.zeros((2, 3)), (8, 8))
    per_vertex = interpolate(raster, colour, triangles)
    per_corner = interpolate(raster, colour[triangles])
    assert per_vertex.shape == (8, 8, 3)
    assert np.array_equal(per_vertex, per_corner)


def test_no_fill_across_gaps():
    """Two squares separated by a gap of two pixel columns leave the gap void."""
    points = np.concatenate([_square(0, 0, 4), _square(6, 0, 4)])
    raster = rasterize(points, np.ones((4, 3)), (4, 10))
    assert raster.covered[:, :4].all() and raster.covered[:, 6:].all()
    assert not raster.covered[:, 4:6].any()


def test_shared_edges_leave_no_cracks():
    """A fan of triangles around a centre covers its whole square."""
    corners = np.array([[0, 0], [5, 0], [10, 0], [10, 5], [10, 10], [5, 10], [0, 10], [0, 5]],
                       dtype=float)
    centre = np.array([5.3, 4.7])
    points = np.stack([np.broadcast_to(centre, corners.shape), corners,
                       np.roll(corners, -1, axis=0)], axis=1)
    raster = rasterize(points, np.zeros((8, 3)), (10, 10))
    assert raster.covered.all()


def test_degenerate_offscreen_and_nonfinite_triangles_cover_nothing():
    points = np.array([[[1, 1], [5, 5], [9, 9]],          # collinear
                       [[-20, -20], [-10, -20], [-10, -10]],  # outside
                       [[np.nan, 0], [5, 0], [5, 5]]], dtype=float)
    raster = rasterize(points, np.zeros((3, 3)), (10, 10))
    assert not raster.covered.any()


def test_clipping_at_the_image_border():
    raster = rasterize(_square(-5, -5, 10), np.zeros((2, 3)), (4, 4))
    assert raster.covered[:4, :4].sum() == 16


def test_perspective_barycentric_recovers_the_3d_point():
    """Pinhole projection of a 3D triangle: corrected weights give points on the ray and plane."""
    corners = np.array([[-40.0, -30.0, 300.0], [50.0, -20.0, 500.0], [0.0, 40.0, 400.0]])
    focal, centre = 100.0, np.array([32.0, 32.0])
    pixels = focal * corners[:, :2] / corners[:, 2:] + centre
    raster = rasterize(pixels[None], (1.0 / corners[:, 2])[None], (64, 64), keep="outermost")
    weights = perspective_barycentric(raster, corners[None, :, 2])
    covered = raster.covered
    points = weights[covered] @ corners
    rows, columns = np.nonzero(covered)
    ray = np.stack([(columns + 0.5 - centre[0]) / focal, (rows + 0.5 - centre[1]) / focal,
                    np.ones(len(rows))], axis=1)
    assert np.allclose(points[:, :2] / points[:, 2:], ray[:, :2], atol=1e-9)
    assert np.allclose(1.0 / points[:, 2], raster.depth[covered], rtol=1e-9)


def test_invalid_arguments():
    with pytest.raises(ValueError):
        rasterize(np.zeros((1, 3, 2)), np.zeros((1, 3)), (4, 4), keep="farthest")
    with pytest.raises(ValueError):
        rasterize(np.zeros((1, 3, 3)), np.zeros((1, 3)), (4, 4))
