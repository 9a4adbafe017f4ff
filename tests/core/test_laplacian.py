"""Tests of the row-normalised mesh Laplacian K (thesis 3.3, 3.4.1)."""

import numpy as np
import pytest
import scipy.sparse as sp

from facemorph_addon.geometry.laplacian import (edge_lengths, edge_weights, mesh_laplacian,
                                       weight_matrix)
from facemorph_addon.geometry.mesh import MeshError

# A unit quad 0-1-2-3 and a triangle 1-4-2 sharing its side 1-2; vertex 5 is unused.
QUAD_AND_TRIANGLE = np.array([[0, 1, 2, 3], [1, 4, 2, -1]])
QUAD_AND_TRIANGLE_VERTICES = np.array(
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [3, 0.5, 0], [9, 9, 9]], dtype=float)


def test_umbrella_weights_by_hand():
    K = mesh_laplacian(QUAD_AND_TRIANGLE, 6).toarray()
    third = 1.0 / 3.0
    expected = np.array([
        [0, 0.5, 0, 0.5, 0, 0],          # quad corner: no diagonal 0-2
        [third, 0, third, 0, third, 0],  # side 1-2 shared by both faces counts once
        [0, third, 0, third, third, 0],
        [0.5, 0, 0.5, 0, 0, 0],
        [0, 0.5, 0.5, 0, 0, 0],
        [0, 0, 0, 0, 0, 0],              # used by no face: zero row
    ])
    np.testing.assert_allclose(K, expected)


def test_result_is_sparse_csr():
    K = mesh_laplacian(QUAD_AND_TRIANGLE, 6)
    assert sp.isspmatrix_csr(K)
    assert K.shape == (6, 6)
    assert K.nnz == 2 * 6


def test_inverse_length_weights_by_hand():
    K = mesh_laplacian(QUAD_AND_TRIANGLE, 6, "inverse_length", QUAD_AND_TRIANGLE_VERTICES).toarray()
    # vertex 1 has neighbours 0 (length 1), 2 (length 1) and 4 (length sqrt(4.25))
    phi = np.array([1.0, 1.0, 1.0 / np.sqrt(4.25)])
    np.testing.assert_allclose(K[1, [0, 2, 4]], phi / phi.sum())
    np.testing.assert_allclose(K[0, [1, 3]], [0.5, 0.5])


def test_inverse_variance_weights_by_hand():
    base = QUAD_AND_TRIANGLE_VERTICES
    stretched = base.copy()
    stretched[3, 1] = 3.0                      # edges 0-3 and 2-3 change length
    examples = np.stack([base, stretched, base, base])
    edges, phi = edge_weights(QUAD_AND_TRIANGLE, 6, "inverse_variance", examples=examples,
                              variance_floor=1e-2)
    lengths = edge_lengths(examples, edges)
    variances = lengths.var(axis=0)
    moving = variances > 0
    assert {tuple(e) for e in edges[moving]} == {(0, 3), (2, 3)}
    np.testing.assert_allclose(phi[moving], 1.0 / variances[moving])
    # rigid edges get the floor: 1e-2 times the median variance (0 here, so the largest)
    np.testing.assert_allclose(phi[~moving], 1.0 / (1e-2 * variances.max()))


def test_inverse_variance_accepts_shape_vectors():
    rng = np.random.default_rng(0)
    examples = QUAD_AND_TRIANGLE_VERTICES + 0.1 * rng.standard_normal((5, 6, 3))
    _, stacked = edge_weights(QUAD_AND_TRIANGLE, 6, "inverse_variance", examples=examples)
    _, flat = edge_weights(QUAD_AND_TRIANGLE, 6, "inverse_variance",
                           examples=examples.reshape(5, -1))
    np.testing.assert_array_equal(stacked, flat)


@pytest.mark.parametrize("scheme", ["umbrella", "inverse_length", "inverse_variance"])
def test_rows_sum_to_one_and_pattern_is_symmetric(scheme):
    rng = np.random.default_rng(1)
    examples = QUAD_AND_TRIANGLE_VERTICES + 0.1 * rng.standard_normal((4, 6, 3))
    K = mesh_laplacian(QUAD_AND_TRIANGLE, 6, scheme, QUAD_AND_TRIANGLE_VERTICES, examples)
    np.testing.assert_allclose(np.asarray(K.sum(axis=1)).ravel(), [1, 1, 1, 1, 1, 0])
    assert (K.toarray() > 0).tolist() == (K.toarray().T > 0).tolist()


def test_non_manifold_edge_counts_once():
    # three triangles share the edge 0-1 (a fin)
    faces = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    K = mesh_laplacian(faces, 5).toarray()
    np.testing.assert_allclose(K[0], [0, 0.25, 0.25, 0.25, 0.25])
    np.testing.assert_allclose(K[2], [0.5, 0.5, 0, 0, 0])


def test_umbrella_laplacian_vanishes_on_a_regular_plane():
    n = 5
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    vertices = np.stack([i.ravel(), j.ravel(), 0.3 * i.ravel() - 0.2 * j.ravel()], axis=1)
    index = i * n + j
    faces = np.stack([index[:-1, :-1], index[1:, :-1], index[1:, 1:], index[:-1, 1:]], axis=-1)
    faces = faces.reshape(-1, 4)
    K = mesh_laplacian(faces, n * n)
    interior = ((i > 0) & (i < n - 1) & (j > 0) & (j < n - 1)).ravel()
    laplace = K @ vertices - vertices.astype(float)
    np.testing.assert_allclose(laplace[interior], 0.0, atol=1e-12)
    assert np.abs(laplace[~interior]).max() > 0.1      # boundary vertices are not at their centroid


def test_weight_matrix_from_custom_weights():
    K = weight_matrix(np.array([[0, 1], [1, 2]]), np.array([1.0, 3.0]), 3).toarray()
    np.testing.assert_allclose(K, [[0, 1, 0], [0.25, 0, 0.75], [0, 1, 0]])


@pytest.mark.parametrize("kwargs, message", [
    ({"weights": "cotangent"}, "unknown weights"),
    ({"weights": "inverse_length"}, "needs the vertices"),
    ({"weights": "inverse_variance"}, "needs the examples"),
    ({"weights": "inverse_variance", "examples": np.zeros((1, 6, 3))}, "at least 2"),
    ({"weights": "inverse_variance", "examples": np.zeros((3, 5, 3))}, "shape"),
    ({"weights": "inverse_variance", "examples": np.zeros((3, 6, 3))}, "no edge length varies"),
    ({"weights": "inverse_length", "vertices": np.zeros((6, 3))}, "zero length"),
])
def test_errors(kwargs, message):
    with pytest.raises(MeshError, match=message):
        mesh_laplacian(QUAD_AND_TRIANGLE, 6, **kwargs)


def test_weight_matrix_rejects_bad_weights():
    with pytest.raises(MeshError, match="positive"):
        weight_matrix(np.array([[0, 1]]), np.array([0.0]), 2)
    with pytest.raises(MeshError, match="shape"):
        weight_matrix(np.array([[0, 1]]), np.array([1.0, 2.0]), 2)
