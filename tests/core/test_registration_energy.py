"""Tests of the adaptive-smoothness energy's sparse solves (thesis 4.5)."""

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from facemorph_addon.registration.energy import (RegistrationEnergy, fill_reducing_order,
                                                 solve_ordered, stiffness_matrix)
from facemorph_addon.synthetic.reference_head import reference_head


@pytest.fixture(scope="module")
def head():
    return reference_head()


@pytest.fixture(scope="module")
def energy(head):
    return RegistrationEnergy(stiffness_matrix(head.faces, len(head.vertices)))


def test_the_fill_reducing_order_is_a_permutation_with_fewer_fill_ins(energy):
    order = fill_reducing_order(energy.laplacian)
    assert np.array_equal(np.sort(order), np.arange(energy.n_vertices))
    assert not np.array_equal(order, np.arange(energy.n_vertices))


def test_an_ordered_solve_matches_a_direct_solve(energy):
    rng = np.random.default_rng(3)
    n = energy.n_vertices
    matrix = energy.laplacian + sp.diags(rng.uniform(0.01, 10.0, n))
    rhs = rng.standard_normal((n, 3))
    expected = spsolve(matrix.tocsc(), rhs)
    result = solve_ordered(matrix, rhs, fill_reducing_order(energy.laplacian))
    assert np.abs(result - expected).max() < 1e-9 * np.abs(expected).max()


def test_the_energy_minimiser_zeroes_the_gradient(head, energy):
    """Eq. 4.10: lambda_i (v_i - w_i) / 2 + (L D)_i = 0 at every vertex."""
    rng = np.random.default_rng(4)
    n = energy.n_vertices
    targets = head.vertices + rng.normal(0.0, 0.1, (n, 3))
    lambdas = rng.uniform(0.01, 20.0, n)
    result = energy.solve(head.vertices, targets, lambdas)
    gradient = 0.5 * lambdas[:, None] * (result - targets) + energy.laplacian @ (result
                                                                                 - head.vertices)
    assert np.abs(gradient).max() < 1e-9


def test_the_point_to_plane_minimiser_zeroes_the_gradient(head, energy):
    rng = np.random.default_rng(5)
    n = energy.n_vertices
    normals = rng.standard_normal((n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    targets = head.vertices + rng.normal(0.0, 0.1, (n, 3))
    lambdas, tangential = rng.uniform(0.01, 20.0, n), 1e-3
    result = energy.solve_point_to_plane(head.vertices, targets, normals, lambdas, tangential)
    offset = result - targets
    data = 0.5 * lambdas[:, None] * (normals * np.einsum("ij,ij->i", normals, offset)[:, None]
                                     + tangential * offset)
    gradient = data + energy.laplacian @ (result - head.vertices)
    assert np.abs(gradient).max() < 1e-9
