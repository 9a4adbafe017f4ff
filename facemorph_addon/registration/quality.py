"""Quality measures of a registration result (thesis 4.7.1, figs. 4.9, 4.11, 4.12).

- :func:`displacement_smoothness`: per-vertex smoothness ``s_i`` of a
  displacement field (the quantity of fig. 4.9, and the correspondence-quality
  measure of section 4.5.2);
- :func:`caricature_bounds`: per triangle, how far the result can be
  extrapolated away from (caricature) or towards and past (anti-face) a base
  shape before the triangle flips (fig. 4.11);
- :func:`surface_distances`: true point-to-triangle distance of each vertex
  to the scan surface (fig. 4.12 measures it radially; this is exact).

Lengths are in the units of the vertices given.
"""

import numpy as np

from ..geometry.mesh import face_normals, triangulate, unique_edges
from ..geometry.closest_points import point_surface_distance


def displacement_smoothness(displacement, base, faces, defined=None):
    """Per-vertex smoothness of a displacement field over a base shape (thesis 4.5.2).

    ``s_i = mean_{j in N_i} |d_j - d_i|^2 / |b_j - b_i|^2`` over the mesh
    neighbours ``j`` with a defined displacement. The thesis sums over the
    neighbours; the mean keeps the value independent of the valence.

    Parameters
    ----------
    displacement : array_like, shape (n, 3)
        The field ``d`` (e.g. ``w - a``, corresponding points minus approximation).
    base : array_like, shape (n, 3)
        Base shape ``b`` whose edge lengths normalise the differences.
    faces : array_like, shape (f, 3) or (f, 4)
    defined : array_like, shape (n,), bool, optional
        Vertices where ``d`` is defined; all by default.

    Returns
    -------
    ndarray, shape (n,)
        Dimensionless ``s_i``; NaN for undefined vertices and for vertices
        with no defined neighbour.
    """
    displacement = np.asarray(displacement, dtype=np.float64)
    base = np.asarray(base, dtype=np.float64)
    n = len(base)
    defined = np.ones(n, dtype=bool) if defined is None else np.asarray(defined, dtype=bool)
    edges = unique_edges(faces)
    edges = edges[defined[edges[:, 0]] & defined[edges[:, 1]]]
    change = np.sum((displacement[edges[:, 0]] - displacement[edges[:, 1]]) ** 2, axis=1)
    length2 = np.sum((base[edges[:, 0]] - base[edges[:, 1]]) ** 2, axis=1)
    ratio = np.divide(change, length2, out=np.zeros_like(change), where=length2 > 0)
    total = np.bincount(edges.ravel(), weights=np.repeat(ratio, 2), minlength=n)
    count = np.bincount(edges.ravel(), minlength=n)
    result = np.full(n, np.nan)
    has = defined & (count > 0)
    result[has] = total[has] / count[has]
    return result


def caricature_bounds(vertices, base, faces):
    """Interpolation range of each triangle between a base shape and a result (fig. 4.11).

    The shape ``S(t) = B + t (S - B)`` is the result at ``t = 1`` and the base
    at ``t = 0``; a triangle flips where the angle between its normal at ``t``
    and at ``t = 1`` reaches 90 degrees. Its normal is quadratic in ``t`` so the
    dot product with the normal at ``t = 1`` is a quadratic whose roots are
    the bounds.

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
        The result ``S``.
    base : array_like, shape (n, 3)
        The base ``B`` (e.g. the reference or the model mean in the same pose).
    faces : array_like, shape (f, 3) or (f, 4)

    Returns
    -------
    lower, upper : ndarray, shape (t,)
        For each triangle of ``triangulate(faces)``, the largest flip parameter
        below 1 (``-inf`` if none) and the smallest above 1 (``inf`` if none).
        A wider range means a more regular result.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    base = np.asarray(base, dtype=np.float64)
    triangles = triangulate(faces)
    delta = vertices - base
    e1_b, e2_b = (base[triangles[:, i]] - base[triangles[:, 0]] for i in (1, 2))
    e1_d, e2_d = (delta[triangles[:, i]] - delta[triangles[:, 0]] for i in (1, 2))
    n0 = np.cross(e1_b, e2_b)
    n1 = np.cross(e1_b, e2_d) + np.cross(e1_d, e2_b)
    n2 = np.cross(e1_d, e2_d)
    final = face_normals(vertices, triangles)
    a, b, c = (np.einsum("ij,ij->i", term, final) for term in (n2, n1, n0))
    return _bounds_around_one(a, b, c)


def _bounds_around_one(a, b, c):
    """Nearest real roots below and above 1 of ``a t^2 + b t + c`` per row."""
    quadratic = np.abs(a) > 1e-12 * (np.abs(b) + np.abs(c) + 1e-300)
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(b * b - 4 * a * c)
        roots = np.stack([np.where(quadratic, (-b - root) / (2 * a), -c / b),
                          np.where(quadratic, (-b + root) / (2 * a), np.nan)])
    lower = np.where(roots < 1.0, roots, -np.inf).max(axis=0)
    upper = np.where(roots > 1.0, roots, np.inf).min(axis=0)
    return lower, upper


def surface_distances(vertices, scan_vertices, scan_faces, measured=None, max_distance=np.inf):
    """Exact distance of each vertex to the scan surface (fig. 4.12).

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
    scan_vertices : array_like, shape (m, 3)
    scan_faces : array_like, shape (f, 3) or (f, 4)
    measured : array_like, shape (n,), bool, optional
        Vertices to measure (those with data); NaN elsewhere. All by default.
    max_distance : float
        Farther vertices get ``inf`` (keeps the search cheap).

    Returns
    -------
    ndarray, shape (n,)
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    measured = np.ones(len(vertices), dtype=bool) if measured is None else np.asarray(measured)
    result = np.full(len(vertices), np.nan)
    if measured.any():
        result[measured] = point_surface_distance(vertices[measured], scan_vertices, scan_faces,
                                                  max_distance).distance
    return result
