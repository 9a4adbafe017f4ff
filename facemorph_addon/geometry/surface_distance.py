"""Exact distances from points to a triangle or quad mesh surface.

Distances are in the mesh's units. Candidate triangles are found with a
``scipy.spatial.cKDTree`` on the mesh vertices: the nearest vertex, at
distance ``d0``, bounds the distance to the surface, and every point of a
triangle lies within ``L / sqrt(3)`` of one of its corners (``L`` the longest
edge of the mesh), so every triangle closer than ``d0`` has a corner within
``d0 + L / sqrt(3)`` of the query and the search is exact.
"""

from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

from .mesh import check_faces, check_vertices, triangulate


@dataclass(frozen=True)
class SurfaceDistance:
    """Closest surface points of :func:`point_surface_distance`.

    Attributes
    ----------
    distance : ndarray, shape (m,)
        Euclidean distance to the surface; ``inf`` past ``max_distance``.
    closest : ndarray, shape (m, 3)
        Closest point on the surface; NaN past ``max_distance``.
    triangle : ndarray, shape (m,), int64
        Index into ``triangulate(faces)`` of the triangle holding the closest
        point; -1 past ``max_distance``.
    """

    distance: np.ndarray
    closest: np.ndarray
    triangle: np.ndarray


def closest_point_on_triangles(points, a, b, c):
    """Closest points of triangles ``(a, b, c)`` to ``points``, pairwise.

    Parameters
    ----------
    points, a, b, c : array_like, shape (m, 3)
        Query points and triangle corners, one triangle per point.

    Returns
    -------
    ndarray, shape (m, 3)
        The closest point of each triangle (exact, also for degenerate
        triangles, which are treated as segments or points).
    """
    points = np.asarray(points, dtype=np.float64)
    return Triangles.from_corners(a, b, c).closest(points, slice(None))


@dataclass(frozen=True)
class Triangles:
    """Per-triangle quantities for closest-point queries on a set of triangles.

    Attributes
    ----------
    a, ab, ac : ndarray, shape (t, 3)
        First corner and the edges from it to the second and third corners.
    gram : ndarray, shape (t, 3)
        ``ab . ab``, ``ab . ac`` and ``ac . ac``.
    normal : ndarray, shape (t, 3)
        ``ab x ac`` (twice the area along the normal).
    flat : ndarray, shape (t,), bool
        Degenerate (collinear or collapsed) triangles.
    """

    a: np.ndarray
    ab: np.ndarray
    ac: np.ndarray
    gram: np.ndarray
    normal: np.ndarray
    flat: np.ndarray

    @classmethod
    def from_corners(cls, a, b, c):
        """From corner positions ``a, b, c`` (t, 3)."""
        a, b, c = (np.asarray(x, dtype=np.float64) for x in (a, b, c))
        ab, ac = b - a, c - a
        gram = np.stack([_dot(ab, ab), _dot(ab, ac), _dot(ac, ac)], axis=1)
        normal = np.cross(ab, ac)
        flat = _dot(normal, normal) <= 1e-24 * gram[:, 0] * gram[:, 2]
        return cls(a, ab, ac, gram, normal, flat)

    @classmethod
    def of_mesh(cls, vertices, triangles):
        """From mesh vertices (n, 3) and triangles (t, 3)."""
        corners = np.asarray(vertices, dtype=np.float64)[triangles]
        return cls.from_corners(corners[:, 0], corners[:, 1], corners[:, 2])

    def closest(self, points, which):
        """Closest points (m, 3) of triangles ``which`` to ``points`` (m, 3), pairwise.

        ``which`` indexes the triangles: int array (m,) or a slice. The
        region test is Ericson's (Real-Time Collision Detection, 5.1.5),
        solved for the closest point's barycentric ``(v, w)``; degenerate
        triangles are treated as segments or points.
        """
        a, ab, ac = self.a[which], self.ab[which], self.ac[which]
        v, w = _closest_parameters(points - a, ab, ac, self.gram[which])
        result = a + ab * v[:, None] + ac * w[:, None]
        degenerate = self.flat[which] | ~(np.isfinite(v) & np.isfinite(w))
        if degenerate.any():
            a, ab, ac = a[degenerate], ab[degenerate], ac[degenerate]
            result[degenerate] = _closest_on_degenerate(points[degenerate], a, a + ab, a + ac)
        return result


def _closest_parameters(offset, ab, ac, gram):
    """Barycentric ``(v, w)`` (m,) of the closest point ``a + v ab + w ac`` to ``a + offset``.

    ``gram`` (m, 3) holds ``ab . ab``, ``ab . ac``, ``ac . ac``; the dot
    products of the edges with the offsets from ``b`` and ``c`` follow from it.
    Degenerate triangles may give non-finite or wrong values.
    """
    d1, d2 = _dot(ab, offset), _dot(ac, offset)
    d3, d4 = d1 - gram[:, 0], d2 - gram[:, 1]
    d5, d6 = d1 - gram[:, 1], d2 - gram[:, 2]
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    regions = [
        (d1 <= 0) & (d2 <= 0), (d3 >= 0) & (d4 <= d3), (d6 >= 0) & (d5 <= d6),
        (vc <= 0) & (d1 >= 0) & (d3 <= 0), (vb <= 0) & (d2 >= 0) & (d6 <= 0),
        (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0),
    ]
    with np.errstate(divide="ignore", invalid="ignore"):
        denominator = va + vb + vc
        along_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        v = np.select(regions, [0.0, 1.0, 0.0, d1 / (d1 - d3), 0.0, 1.0 - along_bc],
                      default=vb / denominator)
        w = np.select(regions, [0.0, 0.0, 1.0, 0.0, d2 / (d2 - d6), along_bc],
                      default=vc / denominator)
    return v, w


def point_surface_distance(points, vertices, faces, max_distance=np.inf, chunk_size=1 << 20):
    """Exact distance from each point to the mesh surface.

    Parameters
    ----------
    points : array_like, shape (m, 3)
        Query points, in mesh units.
    vertices : array_like, shape (n, 3)
    faces : array_like, shape (f, 3) or (f, 4)
        Triangles or quads (-1 padded); quads are split as in
        :func:`facemorph_addon.geometry.mesh.triangulate`.
    max_distance : float
        Points farther than this from the surface get ``inf``; a finite value
        keeps the search cheap for points far from the mesh.
    chunk_size : int
        Maximum number of (point, triangle) pairs evaluated at once.

    Returns
    -------
    SurfaceDistance
    """
    vertices = check_vertices(vertices, "surface")
    triangles = triangulate(check_faces(faces, len(vertices), "surface"))
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    tree = cKDTree(vertices)
    nearest, _ = tree.query(points)
    longest = _longest_edge(vertices, triangles)
    radius = np.minimum(nearest, max_distance) + longest / np.sqrt(3.0)
    pair_point, pair_triangle = _candidate_pairs(tree, points, radius, triangles, len(vertices))
    return nearest_of_pairs(points, Triangles.of_mesh(vertices, triangles), pair_point,
                            pair_triangle, max_distance, chunk_size)


def _candidate_pairs(tree, points, radius, triangles, n_vertices):
    """(point, triangle) pairs whose triangle has a vertex within ``radius`` of the point."""
    neighbours = tree.query_ball_point(points, radius, return_sorted=False)
    counts = np.fromiter((len(n) for n in neighbours), dtype=np.int64, count=len(points))
    near_vertex = np.fromiter((i for n in neighbours for i in n), dtype=np.int64,
                              count=int(counts.sum()))
    near_point = np.repeat(np.arange(len(points)), counts)
    row, corner = gather(*vertex_corners(triangles, n_vertices), near_vertex)
    pair_point, pair_triangle = near_point[row], corner // 3
    pairs = np.unique(pair_point * len(triangles) + pair_triangle)
    return pairs // len(triangles), pairs % len(triangles)


def vertex_corners(triangles, n_vertices):
    """Vertex -> corner incidence as CSR ``(start (n + 1,), flat corner indices (3 t,))``.

    Each vertex's corners are in increasing order; the conversion to scipy's
    compressed rows is a linear-time bucket sort.
    """
    corners = np.asarray(triangles).ravel()
    incidence = sparse.csr_matrix((np.ones(len(corners), dtype=np.int8),
                                   (corners, np.arange(len(corners)))),
                                  shape=(n_vertices, len(corners)))
    return incidence.indptr, incidence.indices


def gather(start, incident, vertices):
    """``(row, item)``: the CSR items of each of ``vertices``, ``row`` indexing ``vertices``."""
    count = start[vertices + 1] - start[vertices]
    row = np.repeat(np.arange(len(vertices)), count)
    offset = np.arange(len(row)) - np.repeat(np.cumsum(count) - count, count)
    return row, incident[start[vertices][row] + offset]


def nearest_of_pairs(points, triangles, pair_point, pair_triangle, max_distance=np.inf,
                     chunk_size=1 << 20):
    """The closest triangle of each point among candidate (point, triangle) pairs.

    Parameters
    ----------
    points : ndarray, shape (m, 3)
    triangles : Triangles
    pair_point, pair_triangle : ndarray, shape (p,), int
        Candidate pairs, sorted by point.
    max_distance : float
        Points farther than this from their closest candidate get none.
    chunk_size : int
        Maximum number of pairs evaluated at once.

    Returns
    -------
    SurfaceDistance
        With ``triangle`` indexing ``triangles``.
    """
    distance = np.empty(len(pair_point))
    for first in range(0, len(pair_point), chunk_size):
        part = slice(first, first + chunk_size)
        offset = triangles.closest(points[pair_point[part]], pair_triangle[part]) \
            - points[pair_point[part]]
        distance[part] = np.sqrt(np.einsum("pd,pd->p", offset, offset))
    best = np.full(len(points), np.inf)
    owner = np.full(len(points), -1, dtype=np.int64)
    if len(pair_point):
        first_pair = np.flatnonzero(np.diff(pair_point, prepend=-1))
        best[pair_point[first_pair]] = np.minimum.reduceat(distance, first_pair)
        winner = distance <= best[pair_point]
        owner[pair_point[winner]] = pair_triangle[winner]
    far = best > max_distance
    owner[far], best[far] = -1, np.inf
    closest = np.full((len(points), 3), np.nan)
    hit = owner >= 0
    closest[hit] = triangles.closest(points[hit], owner[hit])
    return SurfaceDistance(best, closest, owner)


def _closest_on_degenerate(p, a, b, c):
    """Closest points on the three sides of collinear or collapsed triangles."""
    candidates = np.stack([_closest_on_segment(p, a, b), _closest_on_segment(p, b, c),
                           _closest_on_segment(p, c, a)])
    distance = np.linalg.norm(candidates - p, axis=2)
    return candidates[np.argmin(distance, axis=0), np.arange(len(p))]


def _closest_on_segment(p, a, b):
    """Closest points of segments ``a b`` to ``p``, pairwise; a point if a == b."""
    ab = b - a
    length2 = _dot(ab, ab)
    t = np.divide(_dot(p - a, ab), length2, out=np.zeros(len(p)), where=length2 > 0)
    return a + ab * np.clip(t, 0.0, 1.0)[:, None]


def _longest_edge(vertices, triangles):
    """Longest triangle edge, in mesh units."""
    corners = vertices[triangles]
    edges = corners - np.roll(corners, 1, axis=1)
    return float(np.linalg.norm(edges, axis=2).max())


def _dot(u, v):
    """Row-wise dot product of (m, 3) arrays."""
    return np.einsum("ij,ij->i", u, v)
