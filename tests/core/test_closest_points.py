"""Closest points on a mesh: exact point-to-triangle and point-to-surface distances, nearest
vertices with normals, points located near their nearest vertices with barycentrics."""

import numpy as np

from facemorph_addon.geometry.closest_points import (NearestVertex, closest_point_on_triangles,
                                                     closest_points, point_surface_distance,
                                                     triangle_barycentric)
from facemorph_addon.geometry.mesh import triangulate, vertex_normals
from test_texture_warp import grid_mesh


def _dense_min_distance(points, a, b, c, samples=3000, seed=0):
    """Distance to a dense barycentric sampling of each triangle (an upper bound)."""
    weights = np.random.default_rng(seed).dirichlet([1, 1, 1], size=samples)
    weights = np.concatenate([weights, np.eye(3)])
    best = np.full(len(points), np.inf)
    for w in weights:
        sample = w[0] * a + w[1] * b + w[2] * c
        best = np.minimum(best, np.linalg.norm(sample - points, axis=1))
    return best


def test_closest_point_is_on_the_triangle_and_not_farther_than_any_sample():
    rng = np.random.default_rng(0)
    a, b, c = (rng.normal(size=(500, 3)) for _ in range(3))
    points = 2.0 * rng.normal(size=(500, 3))
    closest = closest_point_on_triangles(points, a, b, c)
    distance = np.linalg.norm(closest - points, axis=1)
    assert np.all(distance <= _dense_min_distance(points, a, b, c) + 1e-12)
    normal = np.cross(b - a, c - a)
    assert np.allclose(np.einsum("ij,ij->i", closest - a, normal), 0.0, atol=1e-9)


def test_closest_point_regions():
    a, b, c = np.array([[0.0, 0, 0]]), np.array([[2.0, 0, 0]]), np.array([[0.0, 2, 0]])
    cases = {(0.5, 0.5, 3.0): (0.5, 0.5, 0.0), (-1.0, -1.0, 0.0): (0.0, 0.0, 0.0),
             (1.0, -2.0, 1.0): (1.0, 0.0, 0.0), (2.0, 2.0, 0.0): (1.0, 1.0, 0.0),
             (5.0, -1.0, 0.0): (2.0, 0.0, 0.0)}
    for point, expected in cases.items():
        assert np.allclose(closest_point_on_triangles(np.array([point]), a, b, c), [expected])


def test_degenerate_triangles():
    p = np.array([[0.0, 1.0, 0.0], [3.0, 1.0, 0.0]])
    a = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    b = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    c = np.array([[2.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert np.allclose(closest_point_on_triangles(p, a, b, c), [[0, 0, 0], [0, 0, 0]])


def _grid_mesh(n=20, size=10.0):
    """A bumpy height field z = f(x, y) as quads, and its height function."""
    height = lambda x, y: np.sin(x / 2.0) * np.cos(y / 3.0)
    x, y = np.meshgrid(np.linspace(0, size, n), np.linspace(0, size, n))
    vertices = np.stack([x.ravel(), y.ravel(), height(x, y).ravel()], axis=1)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    v00 = (i * n + j).ravel()
    faces = np.stack([v00, v00 + 1, v00 + n + 1, v00 + n], axis=1)
    return vertices, faces


def test_point_surface_distance_matches_brute_force():
    vertices, faces = _grid_mesh()
    rng = np.random.default_rng(3)
    points = np.concatenate([rng.uniform([0, 0, -2], [10, 10, 2], size=(300, 3)),
                             rng.uniform([-5, -5, -5], [15, 15, 5], size=(100, 3))])
    result = point_surface_distance(points, vertices, faces)
    triangles = np.concatenate([faces[:, :3], faces[:, [0, 2, 3]]])
    corners = vertices[triangles]
    brute = np.array([np.linalg.norm(closest_point_on_triangles(
        np.broadcast_to(p, (len(triangles), 3)), corners[:, 0], corners[:, 1], corners[:, 2]) - p,
        axis=1).min() for p in points])
    assert np.allclose(result.distance, brute, atol=1e-12)
    assert np.allclose(np.linalg.norm(result.closest - points, axis=1), result.distance)
    assert np.all(result.triangle >= 0)


def test_points_on_the_surface_have_zero_distance_and_max_distance_cuts_off():
    vertices, faces = _grid_mesh()
    result = point_surface_distance(vertices, vertices, faces)
    assert np.allclose(result.distance, 0.0)
    far = point_surface_distance([[5.0, 5.0, 50.0]], vertices, faces, max_distance=10.0)
    assert np.isinf(far.distance[0]) and far.triangle[0] == -1 and np.isnan(far.closest).all()


def test_long_triangles_searched_apart_give_the_same_exact_distance():
    vertices, faces = _grid_mesh()
    far_corner = len(vertices)
    vertices = np.concatenate([vertices, [[30.0, 30.0, 1.0]]])
    slivers = np.array([[0, 19, far_corner], [19, 399, far_corner], [399, 380, far_corner]])
    faces = np.concatenate([triangulate(faces), slivers])
    points = np.random.default_rng(4).uniform([-5, -5, -3], [35, 35, 3], size=(300, 3))
    split = point_surface_distance(points, vertices, faces)
    whole = point_surface_distance(points, vertices, faces, split_quantile=1.0)
    assert np.allclose(split.distance, whole.distance, atol=1e-12)
    assert np.allclose(split.closest, whole.closest, atol=1e-9)
    assert np.isin(split.triangle, np.arange(len(faces) - 3, len(faces))).any()


def test_nearest_vertex_skips_unused_vertices_and_carries_their_normals():
    vertices, faces = _grid_mesh()
    triangles = triangulate(faces)
    isolated = np.concatenate([vertices, [[5.0, 5.0, 3.0]]])
    nearest = NearestVertex.of_mesh(isolated, triangles)
    assert np.array_equal(nearest.index, np.arange(len(vertices)))
    assert np.allclose(nearest.normals, vertex_normals(vertices, triangles))
    distance, which = nearest.query(vertices + [0.0, 0.0, 0.1])
    assert np.array_equal(nearest.index[which], np.arange(len(vertices)))
    assert np.allclose(distance, 0.1)
    distance, which = nearest.query([[5.0, 5.0, 3.0], [5.0, 5.0, 40.0]], max_distance=10.0)
    assert distance[0] > 2.0 and np.isinf(distance[1]) and which[1] == len(nearest.points)


def test_barycentric_coordinates_rebuild_the_point_projected_on_the_plane():
    rng = np.random.default_rng(5)
    corners = rng.normal(size=(200, 3, 3))
    weights = rng.dirichlet([1, 1, 1], size=200)
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    points = np.einsum("mc,mcd->md", weights, corners) + 0.3 * normal
    assert np.allclose(triangle_barycentric(points, corners), weights, atol=1e-9)


def test_closest_points_near_a_regular_mesh_are_the_exact_ones():
    vertices, faces, _ = grid_mesh()
    vertices[:, 2] = 5.0 * np.sin(vertices[:, 0] / 15.0) * np.cos(vertices[:, 1] / 20.0)
    rng = np.random.default_rng(1)
    points = rng.uniform([0, 0, -6], [100, 100, 6], size=(400, 3))
    exact = point_surface_distance(points, vertices, faces)
    triangle, barycentric, distance = closest_points(points, vertices, faces)
    assert np.allclose(distance, exact.distance, atol=1e-9)
    on_surface = np.einsum("mc,mcd->md", barycentric, vertices[faces[triangle]])
    assert np.allclose(on_surface, exact.closest, atol=1e-9)
    far, _, far_distance = closest_points(points, vertices, faces, max_distance=1.0)
    assert np.array_equal(far >= 0, exact.distance <= 1.0)
    assert np.isinf(far_distance[far < 0]).all()
