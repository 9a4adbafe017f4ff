"""Discrete Laplace operator of a mesh (thesis sections 3.3 and 3.4.1).

The operator is stored as the sparse, row-normalised neighbour-weight matrix
``K`` of the thesis: ``K[i, j] = w_ij`` for every mesh edge ``{i, j}`` and 0
elsewhere, where

    w_ij = phi_ij / sum_{k in N_i} phi_ik

for positive, symmetric edge weights ``phi_ij = phi_ji``. Every row of a vertex
with at least one neighbour sums to one, and the discrete Laplacian of a shape
``S`` (n, 3) is ``(K - I) @ S`` (the umbrella operator when ``phi = 1``).

Neighbours are the vertices joined by a polygon side: quads contribute their
four sides, not a diagonal. Boundary and non-manifold edges are ordinary
edges; each undirected edge counts once however many faces share it. Vertices
used by no face get an all-zero row.
"""

import numpy as np
import scipy.sparse as sp

from .mesh import MeshError, check_faces, check_vertices, unique_edges

WEIGHT_SCHEMES = ("umbrella", "inverse_length", "inverse_variance")
"""Names accepted by :func:`edge_weights` and :func:`mesh_laplacian`."""


def edge_lengths(vertices, edges):
    """Length of each edge, shape (e,), in the units of ``vertices``.

    ``vertices`` may also be a stack (m, n, 3); the result is then (m, e).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    return np.linalg.norm(vertices[..., edges[:, 0], :] - vertices[..., edges[:, 1], :], axis=-1)


def check_examples(examples, n_vertices):
    """Return ``examples`` as a float64 (m, n, 3) array of m >= 2 shapes in correspondence.

    Parameters
    ----------
    examples : array_like, shape (m, n, 3) or (m, 3n)
        Vertex positions or shape vectors of the examples.
    n_vertices : int
        Number of vertices n of each example.

    Raises
    ------
    MeshError
        If the shape does not match or there are fewer than two examples.
    """
    examples = np.asarray(examples, dtype=np.float64)
    if examples.ndim == 2 and examples.shape[1] == 3 * n_vertices:
        examples = examples.reshape(len(examples), n_vertices, 3)
    if examples.ndim != 3 or examples.shape[1:] != (n_vertices, 3):
        raise MeshError(f"examples must have shape (m, {n_vertices}, 3) or (m, {3 * n_vertices}), "
                        f"got {examples.shape}")
    if len(examples) < 2:
        raise MeshError(f"edge-length variances need at least 2 examples, got {len(examples)}")
    if not np.isfinite(examples).all():
        raise MeshError("examples contain NaN or infinite coordinates")
    return examples


def inverse_length_weights(vertices, edges):
    """``phi_ij = 1 / |p_i - p_j|`` for each edge; raises on zero-length edges."""
    lengths = edge_lengths(check_vertices(vertices), edges)
    degenerate = lengths <= 0.0
    if degenerate.any():
        first = edges[np.flatnonzero(degenerate)[0]]
        raise MeshError(f"{int(degenerate.sum())} edges have zero length (first between vertices "
                        f"{first[0]} and {first[1]}); inverse-length weights are undefined")
    return 1.0 / lengths


def inverse_variance_weights(examples, edges, variance_floor=1e-3):
    """``phi_ij = 1 / var(|p_i - p_j|)`` over examples in correspondence (thesis 3.4.1, 4.5.2).

    Parameters
    ----------
    examples : ndarray, shape (m, n, 3)
        Examples in correspondence, m >= 2 (see :func:`check_examples`).
    edges : ndarray, shape (e, 2)
        Undirected edges.
    variance_floor : float
        Variances below ``variance_floor`` times the median edge variance are
        raised to that value, so that edges which never deform (rigid parts,
        identical examples) get a large but finite weight.

    Returns
    -------
    ndarray, shape (e,)
        Weights in inverse squared units of the examples.

    Raises
    ------
    MeshError
        If no edge changes length over the examples.
    """
    variances = edge_lengths(examples, edges).var(axis=0)
    reference = np.median(variances)
    if reference <= 0.0:
        reference = variances.max()
    if reference <= 0.0:
        raise MeshError("no edge length varies over the examples; "
                        "inverse-variance weights are undefined")
    return 1.0 / np.maximum(variances, variance_floor * reference)


def edge_weights(faces, n_vertices, weights="umbrella", vertices=None, examples=None,
                 variance_floor=1e-3):
    """Undirected edges of a mesh and their symmetric weights ``phi_ij``.

    Parameters
    ----------
    faces : array_like, shape (f, 3) or (f, 4)
        Triangles, or quads with triangles padded by -1.
    n_vertices : int
        Number of vertices n.
    weights : {"umbrella", "inverse_length", "inverse_variance"}
        ``"umbrella"``: ``phi = 1``. ``"inverse_length"``: ``phi = 1 / length``
        on ``vertices``. ``"inverse_variance"``: ``phi = 1 / variance`` of the
        edge length over ``examples``.
    vertices : array_like, shape (n, 3), optional
        Required by ``"inverse_length"``.
    examples : array_like, shape (m, n, 3) or (m, 3n), optional
        Shapes in correspondence, required by ``"inverse_variance"``.
    variance_floor : float
        Relative floor of the variances, see :func:`inverse_variance_weights`.

    Returns
    -------
    edges : ndarray, shape (e, 2)
        Undirected polygon edges, ``i < j``, as :func:`mesh.unique_edges`.
    phi : ndarray, shape (e,)
        Positive weight of each edge.
    """
    faces = check_faces(faces, n_vertices)
    edges = unique_edges(faces)
    if weights == "umbrella":
        return edges, np.ones(len(edges))
    if weights == "inverse_length":
        if vertices is None:
            raise MeshError('weights="inverse_length" needs the vertices')
        return edges, inverse_length_weights(vertices, edges)
    if weights == "inverse_variance":
        if examples is None:
            raise MeshError('weights="inverse_variance" needs the examples')
        return edges, inverse_variance_weights(check_examples(examples, n_vertices), edges,
                                               variance_floor)
    raise MeshError(f"unknown weights {weights!r}; expected one of {WEIGHT_SCHEMES}")


def weight_matrix(edges, phi, n_vertices):
    """Row-normalised sparse matrix ``K`` (n, n) from undirected edges and their weights.

    Parameters
    ----------
    edges : array_like, shape (e, 2)
        Undirected edges, each listed once.
    phi : array_like, shape (e,)
        Positive weight of each edge.
    n_vertices : int
        Number of vertices n.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n, n)
        ``K[i, j] = phi_ij / sum_k phi_ik``; rows of vertices without edges are zero.
    """
    edges = np.asarray(edges, dtype=np.int64)
    phi = np.asarray(phi, dtype=np.float64)
    if phi.shape != (len(edges),):
        raise MeshError(f"phi must have shape ({len(edges)},), got {phi.shape}")
    if not (np.isfinite(phi).all() and (phi > 0).all()):
        raise MeshError("edge weights must be positive and finite")
    rows = np.concatenate([edges[:, 0], edges[:, 1]])
    cols = np.concatenate([edges[:, 1], edges[:, 0]])
    values = np.concatenate([phi, phi])
    totals = np.bincount(rows, weights=values, minlength=n_vertices)
    matrix = sp.coo_matrix((values / totals[rows], (rows, cols)), shape=(n_vertices, n_vertices))
    return matrix.tocsr()


def mesh_laplacian(faces, n_vertices, weights="umbrella", vertices=None, examples=None,
                   variance_floor=1e-3):
    """The thesis's neighbour-weight matrix ``K``; the Laplace operator is ``K - I``.

    Parameters are those of :func:`edge_weights`.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n, n)
        Row-normalised weights of each vertex's neighbours (rows sum to one,
        except all-zero rows of vertices used by no face).

    Examples
    --------
    >>> K = mesh_laplacian([[0, 1, 2]], 3)
    >>> K.toarray()
    array([[0. , 0.5, 0.5],
           [0.5, 0. , 0.5],
           [0.5, 0.5, 0. ]])
    """
    edges, phi = edge_weights(faces, n_vertices, weights, vertices, examples, variance_floor)
    return weight_matrix(edges, phi, n_vertices)
