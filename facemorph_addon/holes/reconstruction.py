"""Filling missing vertices of a registered mesh (thesis chapter 3).

Three reconstructions of the vertices flagged ``missing``; the known vertices
are always returned exactly as given:

- statistical (3.2): the missing vertices come from the model reconstruction
  inferred from the known vertices only (eq. 3.1); the result generally jumps
  at the hole border because the model does not fit the known data exactly;
- Laplace (3.3, eq. 3.4): the membrane ``(K - I) S = 0`` in the hole with the
  known vertices as Dirichlet data, ``K`` from :mod:`facemorph_addon.geometry.laplacian`;
- Poisson (3.4, eq. 3.6): the residual ``D = S* - S~`` between the known
  vertices and a guide surface ``S~`` (the statistical reconstruction, the
  model mean, any (n, 3) array) is diffused into the hole with the same
  membrane equation and added to the guide, so the result follows the guide's
  shape and is continuous at the border.

The thesis enforces the known vertices with a large penalty ``Lambda >> 1``;
here they are eliminated instead, which is the limit ``Lambda -> inf``: only
the missing vertices are unknowns, ``(I - K)_mm X_m = K_mk X_k``. This is the
symmetric system ``(D - W)_mm X_m = W_mk X_k`` scaled by ``D^-1`` (``W`` the edge
weights ``phi``, ``D`` their row sums), so the fill minimises the weighted
membrane energy ``sum phi_ij |x_i - x_j|^2`` over the hole. One sparse LU
factorization of ``(I - K)_mm`` serves x, y and z and every later call with the
same mask (:class:`HoleFiller`).

A connected group of missing vertices with no edge to a known vertex (an
isolated part of the mesh that lost all its data) has no Dirichlet data and
makes the system singular. ``HoleFiller(..., unreachable="raise")`` refuses
such masks; ``unreachable="guide"`` leaves those vertices out of the system,
so :meth:`HoleFiller.poisson` puts them on the guide (zero residual) and
:meth:`HoleFiller.laplace`, which has no guide, refuses.

Lengths are in the units of the vertices passed in.
"""

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import splu

from ..geometry.mesh import unique_edges
from ..models.ppca import infer, reconstruct

UNREACHABLE_POLICIES = ("raise", "guide")
"""What :class:`HoleFiller` does with missing vertices that no known vertex reaches."""


class HoleFillingError(ValueError):
    """Raised when a hole cannot be filled; the message says why."""


def check_missing(missing, n_vertices):
    """Return ``missing`` as a (n,) bool array that leaves at least one vertex known.

    Raises
    ------
    HoleFillingError
        If the mask is not boolean, has the wrong shape, or flags every vertex.
    """
    missing = np.asarray(missing)
    if missing.dtype != bool:
        raise HoleFillingError(f"missing must be a boolean vertex mask, got dtype {missing.dtype}")
    if missing.shape != (n_vertices,):
        raise HoleFillingError(f"missing must have shape ({n_vertices},), got {missing.shape}")
    if missing.all():
        raise HoleFillingError("every vertex is missing: there is no known surface to fill from")
    return missing


def check_surface(vertices, n_vertices, rows, name):
    """Return ``vertices`` as float64 (n, 3), requiring finite values on ``rows`` only.

    Missing vertices may hold anything, NaN included: they are never read.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    if vertices.shape != (n_vertices, 3):
        raise HoleFillingError(f"{name} must have shape ({n_vertices}, 3), got {vertices.shape}")
    if not np.isfinite(vertices[rows]).all():
        raise HoleFillingError(f"{name} has NaN or infinite coordinates where they are needed")
    return vertices


def check_laplacian(laplacian):
    """Return the neighbour-weight matrix ``K`` as a square CSR matrix."""
    laplacian = sp.csr_matrix(laplacian, dtype=np.float64)
    if laplacian.shape[0] != laplacian.shape[1]:
        raise HoleFillingError(f"the Laplacian matrix must be square, got {laplacian.shape}")
    return laplacian


def unreachable_vertices(laplacian, missing):
    """Missing vertices whose connected group of missing vertices has no known neighbour.

    Parameters
    ----------
    laplacian : scipy.sparse matrix, shape (n, n)
        Neighbour-weight matrix ``K``; its non-zeros define the mesh graph.
    missing : ndarray, shape (n,), bool

    Returns
    -------
    ndarray, shape (n,), bool
    """
    laplacian = check_laplacian(laplacian)
    unreachable = np.zeros(len(missing), dtype=bool)
    missing_index = np.flatnonzero(missing)
    if len(missing_index) == 0:
        return unreachable
    rows = laplacian[missing_index]
    n_groups, labels = connected_components(rows[:, missing_index], directed=False)
    touches_known = np.asarray(abs(rows[:, np.flatnonzero(~missing)]).sum(axis=1)).ravel() > 0
    reached = np.zeros(n_groups, dtype=bool)
    reached[labels[touches_known]] = True
    unreachable[missing_index[~reached[labels]]] = True
    return unreachable


def hole_border_edges(faces, missing):
    """Polygon edges joining a known vertex to a missing one, shape (b, 2), known vertex first."""
    edges = unique_edges(faces)
    crossing = missing[edges[:, 0]] != missing[edges[:, 1]]
    edges = edges[crossing]
    flip = missing[edges[:, 0]]
    edges[flip] = edges[flip][:, ::-1]
    return edges


class HoleFiller:
    """Laplace and Poisson hole filling for one mesh and one mask, factorized once.

    Parameters
    ----------
    laplacian : scipy.sparse matrix, shape (n, n)
        Row-normalised neighbour weights ``K`` (:func:`laplacian.mesh_laplacian`).
    missing : array_like, shape (n,), bool
        True for the vertices to reconstruct.
    unreachable : {"raise", "guide"}
        What to do with missing vertices that no known vertex reaches through
        the mesh: raise :class:`HoleFillingError`, or put them on the guide of
        :meth:`poisson` (then :meth:`laplace` raises).

    Attributes
    ----------
    missing : ndarray, shape (n,), bool
    unreachable : ndarray, shape (n,), bool
        Missing vertices that are not solved for.
    """

    def __init__(self, laplacian, missing, unreachable="raise"):
        if unreachable not in UNREACHABLE_POLICIES:
            raise HoleFillingError(f"unknown unreachable policy {unreachable!r}; "
                                   f"expected one of {UNREACHABLE_POLICIES}")
        laplacian = check_laplacian(laplacian)
        self.missing = check_missing(missing, laplacian.shape[0])
        self.unreachable = unreachable_vertices(laplacian, self.missing)
        if unreachable == "raise" and self.unreachable.any():
            first = np.flatnonzero(self.unreachable)[0]
            raise HoleFillingError(
                f"{int(self.unreachable.sum())} missing vertices (first {first}) belong to parts "
                "of the mesh with no known vertex; there is no data to fill them from "
                '(use unreachable="guide" to put them on a guide surface)')
        self._known = np.flatnonzero(~self.missing)
        self._solved = np.flatnonzero(self.missing & ~self.unreachable)
        rows = laplacian[self._solved]
        system = sp.identity(len(self._solved), format="csc") - rows[:, self._solved].tocsc()
        self._coupling = rows[:, self._known]
        self._solve = splu(system.tocsc()).solve if len(self._solved) else None

    @property
    def n_vertices(self):
        """Number of vertices n of the mesh."""
        return len(self.missing)

    def _diffuse(self, known_values):
        """Harmonic extension of ``known_values`` (p, 3) into the solved vertices, shape (s, 3)."""
        if self._solve is None:
            return np.zeros((0, 3))
        return self._solve(np.asarray(self._coupling @ known_values))

    def laplace(self, vertices):
        """Laplace reconstruction (eq. 3.4): the hole is a membrane spanned by the known vertices.

        Parameters
        ----------
        vertices : array_like, shape (n, 3)
            Known vertices; the values of missing vertices are ignored (NaN allowed).

        Returns
        -------
        ndarray, shape (n, 3)
            Known vertices unchanged, missing ones minimising the membrane energy.
        """
        if self.unreachable.any():
            raise HoleFillingError(f"{int(self.unreachable.sum())} missing vertices have no known "
                                   "neighbour and Laplace reconstruction has no guide for them")
        vertices = check_surface(vertices, self.n_vertices, self._known, "vertices")
        result = vertices.copy()
        result[self._solved] = self._diffuse(vertices[self._known])
        return result

    def poisson(self, vertices, guide):
        """Poisson reconstruction (eq. 3.6): the guide plus its diffused residual.

        Parameters
        ----------
        vertices : array_like, shape (n, 3)
            Known vertices; the values of missing vertices are ignored (NaN allowed).
        guide : array_like, shape (n, 3)
            Guide surface ``S~`` in correspondence with ``vertices``, e.g. the
            statistical reconstruction (:func:`statistical_guide`) or a model mean.

        Returns
        -------
        ndarray, shape (n, 3)
            Known vertices unchanged; missing ones ``S~ + D`` where the residual
            ``D`` is harmonic in the hole and equals ``S* - S~`` on the known
            vertices, so the result meets the known surface without a jump.
        """
        vertices = check_surface(vertices, self.n_vertices, self._known, "vertices")
        guide = check_surface(guide, self.n_vertices, slice(None), "guide")
        residual = self._diffuse(vertices[self._known] - guide[self._known])
        result = vertices.copy()
        result[self.missing] = guide[self.missing]
        result[self._solved] += residual
        return result


def laplace_reconstruction(laplacian, vertices, missing):
    """One-off :meth:`HoleFiller.laplace`; build a :class:`HoleFiller` to fill many shapes."""
    return HoleFiller(laplacian, missing).laplace(vertices)


def poisson_reconstruction(laplacian, vertices, missing, guide, unreachable="raise"):
    """One-off :meth:`HoleFiller.poisson`; build a :class:`HoleFiller` to fill many shapes."""
    return HoleFiller(laplacian, missing, unreachable).poisson(vertices, guide)


def statistical_guide(model, vertices, missing):
    """Whole-shape model reconstruction ``S~ = mean + C alpha`` from the known vertices only.

    ``alpha`` is the posterior mean given the known vertices (thesis eq. 3.1,
    :func:`ppca.infer` with ``observed = ~missing``).

    Parameters
    ----------
    model : ppca.PPCAModel
        Model of dimension 3n.
    vertices : array_like, shape (n, 3) or (b, n, 3)
        Known vertices of one shape or of a batch sharing the mask; the values
        of missing vertices are ignored (NaN allowed).
    missing : array_like, shape (n,), bool

    Returns
    -------
    ndarray, shape (n, 3) or (b, n, 3)
        The model's reconstruction of every vertex, known ones included.
    """
    n_vertices = model.dim // 3
    missing = check_missing(missing, n_vertices)
    vertices = np.asarray(vertices, dtype=np.float64)
    if vertices.shape[-2:] != (n_vertices, 3) or vertices.ndim > 3:
        raise HoleFillingError(f"vertices must have shape ({n_vertices}, 3) or "
                               f"(b, {n_vertices}, 3) for this model, got {vertices.shape}")
    shapes = vertices.reshape(vertices.shape[:-2] + (-1,))
    coefficients = infer(model, shapes, observed=~missing)
    return reconstruct(model, coefficients).reshape(vertices.shape)


def statistical_reconstruction(model, vertices, missing):
    """Statistical reconstruction (thesis 3.2): known vertices kept, missing ones from the model.

    Parameters are those of :func:`statistical_guide` (batches included). The
    result is ``(I - P^T P) S~ + P^T P S*``; it generally jumps at the hole border.
    """
    guide = statistical_guide(model, vertices, missing)
    result = np.asarray(vertices, dtype=np.float64).copy()
    result[..., missing, :] = guide[..., missing, :]
    return result


def statistical_poisson_reconstruction(model, laplacian, vertices, missing, unreachable="raise"):
    """Poisson reconstruction guided by the statistical reconstruction (thesis 3.4, 3.5).

    Parameters are those of :func:`statistical_guide` and :class:`HoleFiller`.
    """
    guide = statistical_guide(model, vertices, missing)
    return poisson_reconstruction(laplacian, vertices, missing, guide, unreachable)
