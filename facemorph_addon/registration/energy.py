"""Adaptive-smoothness registration energy (thesis 4.5).

Given the approximation ``A`` (n, 3) and, for the vertices ``C`` with a
correspondence, the corresponding scan points ``W``, the result ``V = A + D``
minimises eq. 4.10

    E = 1/2 sum_i lambda_i |v_i - w_i|^2 + 1/2 sum_i sum_{j in N_i} w_ij |d_j - d_i|^2

with ``w_ij = K_ij`` the row-normalised edge weights of
:mod:`facemorph_addon.geometry.laplacian` (inverse edge-length variance over examples
of the model, thesis 3.4.1 and 4.5.2, or the umbrella operator without them).
Its minimiser solves the sparse system

    (Lambda + L) D = -Lambda (A - W),  Lambda = diag(lambda) / 2,
    L = diag((K + K^T) 1 / 2) - (K + K^T) / 2,

which is the thesis's ``(Lambda + I - (K + K^T)/2) D = -Lambda (A - W)`` with
the diagonal taken from the symmetrised weights; the two agree when the
columns of ``K`` sum to one, and this form is always positive semi-definite,
so the exact minimiser of eq. 4.10 is found.

``lambda_i`` follows the displacement smoothness ``s_i`` of ``W - A``
(section 4.5.2, :func:`~facemorph_addon.registration.quality.displacement_smoothness`):
``lambda_high`` where ``s_i < fsm_low``, ``wsmooth`` up to ``fsm_high``,
``lambda_min`` above. Vertices without a correspondence get ``lambda_min``
towards the approximation itself (``w_i = a_i``), so a missing region is the
approximation plus the harmonically diffused residual of its border: the
Poisson reconstruction of chapter 3 guided by the model fit.

The residual rigid motion between ``A`` and ``W`` (section 4.5.1) is removed
first by :func:`residual_rigid_motion`. Lengths are in the units of ``A``.
"""

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from ..geometry.alignment import fit_rigid
from ..geometry.laplacian import mesh_laplacian
from ..models.ppca import sample
from .quality import displacement_smoothness

STIFFNESS_SAMPLES = 40
"""Model samples used to estimate edge-length variances when no examples are given."""


@dataclass(frozen=True)
class EnergyOptions:
    """Data weights ``lambda_i`` of the energy (thesis 4.5.2, options of appendix B.4.2).

    Attributes
    ----------
    fsm_low : float
        Smoothness ``s_i`` below which the correspondence is trusted (``lambda_high``).
    fsm_high : float
        Smoothness above which it is not (``lambda_min``); in between ``wsmooth``.
    lambda_high : float
        Data weight of trusted correspondences.
    wsmooth : float
        Intermediate data weight; lower values smooth the affected areas more.
    lambda_min : float
        Data weight of untrusted correspondences and of vertices without one
        (towards the approximation), ``<< 1``.
    """

    fsm_low: float = 0.1
    fsm_high: float = 1.0
    lambda_high: float = 4.0
    wsmooth: float = 0.5
    lambda_min: float = 0.001


def stiffness_matrix(faces, n_vertices, examples=None):
    """The edge-weight matrix ``K``: inverse edge-length variance, or umbrella without examples.

    Parameters
    ----------
    faces : array_like, shape (f, 3) or (f, 4)
    n_vertices : int
    examples : array_like, shape (m, n, 3), optional
        Shapes in correspondence (registered examples or model samples).

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n, n)
    """
    if examples is None:
        return mesh_laplacian(faces, n_vertices)
    return mesh_laplacian(faces, n_vertices, weights="inverse_variance", examples=examples)


def model_examples(identity, expression=None, count=STIFFNESS_SAMPLES, seed=0):
    """Random shapes (count, n, 3) of a model, for edge variances when no examples exist.

    Parameters
    ----------
    identity : PPCAModel
    expression : PPCAModel, optional
        Expression displacements added to the identity samples.
    count : int
    seed : int
    """
    shapes = sample(identity, seed, count)
    if expression is not None:
        shapes = shapes + sample(expression, seed + 1, count)
    return shapes.reshape(count, -1, 3)


def symmetric_laplacian(stiffness):
    """``L = diag((K + K^T) 1 / 2) - (K + K^T) / 2``, sparse (n, n), positive semi-definite."""
    symmetric = (stiffness + stiffness.T) * 0.5
    degree = np.asarray(symmetric.sum(axis=1)).ravel()
    return (sp.diags(degree) - symmetric).tocsc()


def adaptive_weights(approximation, targets, found, faces, options=EnergyOptions()):
    """Per-vertex data weights ``lambda_i`` from the displacement smoothness (thesis 4.5.2).

    Parameters
    ----------
    approximation : array_like, shape (n, 3)
    targets : array_like, shape (n, 3)
        Corresponding points ``w_i`` (ignored where not ``found``).
    found : array_like, shape (n,), bool
    faces : array_like, shape (f, 3) or (f, 4)
    options : EnergyOptions

    Returns
    -------
    lambdas : ndarray, shape (n,)
    smoothness : ndarray, shape (n,)
        ``s_i`` (NaN without correspondence).
    """
    found = np.asarray(found, dtype=bool)
    displacement = np.where(found[:, None], np.asarray(targets) - approximation, 0.0)
    smoothness = displacement_smoothness(displacement, approximation, faces, found)
    s = np.where(np.isnan(smoothness), np.inf, smoothness)
    lambdas = np.select([s < options.fsm_low, s < options.fsm_high],
                        [options.lambda_high, options.wsmooth], options.lambda_min)
    lambdas[~found] = options.lambda_min
    return lambdas, smoothness


def residual_rigid_motion(approximation, targets, found, weights=None):
    """Rigid motion (thesis 4.5.1) best mapping the approximation onto its corresponding points.

    Parameters
    ----------
    approximation, targets : array_like, shape (n, 3)
    found : array_like, shape (n,), bool
    weights : array_like, shape (n,), optional
        Weight of each correspondence (e.g. ``lambda_i``).

    Returns
    -------
    Similarity
        Scale 1; apply it to the approximation, or its inverse to the targets.
    """
    found = np.asarray(found, dtype=bool)
    weight = None if weights is None else np.asarray(weights)[found]
    return fit_rigid(np.asarray(approximation)[found], np.asarray(targets)[found], weight).transform


class RegistrationEnergy:
    """The sparse system of eq. 4.10 for one mesh; solves for any targets and weights.

    Parameters
    ----------
    stiffness : scipy.sparse matrix, shape (n, n)
        Row-normalised edge weights ``K`` (:func:`stiffness_matrix`).
    """

    def __init__(self, stiffness):
        self.laplacian = symmetric_laplacian(sp.csr_matrix(stiffness))
        self._order = fill_reducing_order(self.laplacian)

    @property
    def n_vertices(self):
        """Number of vertices n."""
        return self.laplacian.shape[0]

    def solve(self, approximation, targets, lambdas):
        """Minimiser ``V = A + D`` of the energy.

        Parameters
        ----------
        approximation : array_like, shape (n, 3)
            ``A``.
        targets : array_like, shape (n, 3)
            ``W``; a NaN row means no correspondence: that vertex is pulled
            towards the approximation (``w_i = a_i``) with its weight.
        lambdas : array_like, shape (n,)
            Non-negative data weights; each connected part of the mesh needs
            one positive weight.

        Returns
        -------
        ndarray, shape (n, 3)
        """
        approximation = np.asarray(approximation, dtype=np.float64)
        lambdas = np.asarray(lambdas, dtype=np.float64)
        pull = _pull(approximation, targets)
        half = sp.diags(0.5 * lambdas)
        return approximation + solve_ordered(half + self.laplacian, half @ pull, self._order)

    def solve_point_to_plane(self, approximation, targets, normals, lambdas, tangential=0.05):
        """Minimiser when each data term measures distance along a normal (surface fit).

        The data term of vertex ``i`` becomes
        ``lambda_i ((n_i . (v_i - w_i))^2 + tangential |v_i - w_i|^2) / 2``,
        so vertices slide freely (up to ``tangential``) along the surface.

        Parameters
        ----------
        approximation, targets, normals : array_like, shape (n, 3)
            ``A``, the surface points ``W`` (NaN rows: no data, pulled
            towards ``A``) and their unit normals.
        lambdas : array_like, shape (n,)
        tangential : float
            Relative weight of the full distance, which keeps the system
            definite and the vertices near their targets.

        Returns
        -------
        ndarray, shape (n, 3)
        """
        approximation = np.asarray(approximation, dtype=np.float64)
        lambdas = np.asarray(lambdas, dtype=np.float64)
        n = len(approximation)
        active = lambdas > 0
        normals = np.where(active[:, None], np.nan_to_num(np.asarray(normals, dtype=np.float64)),
                           0.0)
        pull = _pull(approximation, targets)
        blocks = 0.5 * lambdas[:, None, None] * (np.einsum("ia,ib->iab", normals, normals)
                                                + tangential * np.eye(3))
        rows = np.repeat(np.arange(3 * n).reshape(n, 3, 1), 3, axis=2)
        cols = np.repeat(np.arange(3 * n).reshape(n, 1, 3), 3, axis=1)
        data = sp.csc_matrix((blocks.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * n, 3 * n))
        system = data + sp.kron(self.laplacian, sp.identity(3), format="csc")
        rhs = np.einsum("iab,ib->ia", blocks, pull).ravel()
        order = (3 * self._order[:, None] + np.arange(3)).ravel()
        return approximation + solve_ordered(system, rhs, order).reshape(n, 3)


def fill_reducing_order(laplacian):
    """Vertex order (n,) whose factors of ``diag + laplacian`` stay sparse.

    Minimum degree on the laplacian's symmetric pattern; every system of the
    energy has that pattern (per vertex, or per vertex and coordinate), so
    one order serves them all.
    """
    n = laplacian.shape[0]
    factor = splu((laplacian + sp.identity(n)).tocsc(), permc_spec="MMD_AT_PLUS_A",
                  options={"SymmetricMode": True})
    return np.argsort(factor.perm_c)


def solve_ordered(matrix, rhs, order):
    """``matrix^-1 rhs`` for a positive definite sparse matrix, factored in the given order.

    Parameters
    ----------
    matrix : scipy.sparse matrix, shape (m, m)
    rhs : ndarray, shape (m,) or (m, k)
    order : ndarray, shape (m,)
        Row and column order of the factorization (:func:`fill_reducing_order`).
    """
    matrix = sp.csr_matrix(matrix)
    permuted = matrix[order][:, order].tocsc()
    factor = splu(permuted, permc_spec="NATURAL", options={"SymmetricMode": True})
    result = np.empty_like(rhs, dtype=np.float64)
    result[order] = factor.solve(np.asarray(rhs, dtype=np.float64)[order])
    return result


def _pull(approximation, targets):
    """``W - A`` (n, 3), zero in rows where ``W`` is not finite."""
    difference = np.asarray(targets, dtype=np.float64) - approximation
    return np.where(np.isfinite(difference).all(axis=1)[:, None], difference, 0.0)
