"""Closest points on a triangle or quad mesh surface: the one home of every such search.

Three operations, each written once and used by the registration, its
quality measures and the texture warp:

- :func:`point_surface_distance`: the *exact* closest surface point of each
  query (thesis fig. 4.12's distance). Candidate triangles come from a
  ``scipy.spatial.cKDTree`` on the mesh vertices: the nearest vertex, at
  distance ``d0``, bounds the distance to the surface, and every point of a
  triangle lies within ``L / sqrt(3)`` of one of its corners (``L`` the
  longest edge), so every triangle closer than ``d0`` has a corner within
  ``d0 + L / sqrt(3)`` of the query. The few triangles with long edges are
  searched on their own, so that they do not widen the search everywhere.
- :class:`NearestVertex`: the nearest mesh vertex of each query, with the
  vertex's unit normal (ICP-style targets).
- :class:`SurfaceIndex` / :func:`closest_points` / :func:`locate_on_surface`:
  points located on the triangles around their few nearest vertices, as
  triangle and barycentric coordinates, optionally only on triangles facing
  like the query's normal.

Distances are in the mesh's units.
"""

from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

from .mesh import check_faces, check_vertices, triangulate, vertex_normals

NEAREST_VERTICES = 4
"""Nearest mesh vertices whose triangles :func:`closest_points` searches."""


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


@dataclass(frozen=True)
class SurfacePoints:
    """Points located on a triangle mesh.

    Attributes
    ----------
    triangle : ndarray, shape (m,), int64
        Index into ``triangulate(faces)`` of the triangle holding the closest
        point; -1 for points not located.
    barycentric : ndarray, shape (m, 3)
        Barycentric coordinates of the closest point in that triangle; NaN
        for points not located.
    distance : ndarray, shape (m,)
        Distance to the surface, mesh units; ``inf`` for points not located.
    surface : SurfaceIndex
        The mesh they were located on, ready for more queries.
    """

    triangle: np.ndarray
    barycentric: np.ndarray
    distance: np.ndarray
    surface: "SurfaceIndex"

    @property
    def located(self):
        """Points (m,) that have a closest point."""
        return self.triangle >= 0


@dataclass(frozen=True)
class NearestVertex:
    """The vertices used by a mesh's triangles, with unit normals, in a KD-tree.

    Attributes
    ----------
    index : ndarray, shape (u,), int64
        The mesh vertices used by a triangle, increasing.
    points : ndarray, shape (u, 3)
        Their positions.
    normals : ndarray, shape (u, 3)
        Their unit normals (area-weighted unless given otherwise).
    tree : scipy.spatial.cKDTree
        Of ``points``.
    """

    index: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    tree: cKDTree

    @classmethod
    def of_mesh(cls, vertices, triangles):
        """From mesh vertices (n, 3) and triangles (t, 3); normals area-weighted."""
        vertices = np.asarray(vertices, dtype=np.float64)
        index = np.unique(triangles)
        return cls(index, vertices[index], vertex_normals(vertices, triangles)[index],
                   cKDTree(vertices[index]))

    def query(self, points, k=1, max_distance=np.inf):
        """The ``k`` nearest of :attr:`points` to each of ``points`` (m, 3).

        Returns
        -------
        distance : ndarray, shape (m,) or (m, k)
            ``inf`` past ``max_distance``.
        nearest : ndarray, shape like ``distance``, int
            Indices into :attr:`points`; ``len(points)`` past ``max_distance``.
            ``k`` is capped at ``len(points)``; shape (m,) when it is 1.
        """
        return self.tree.query(points, k=min(k, len(self.points)),
                               distance_upper_bound=max_distance)


@dataclass(frozen=True)
class SurfaceIndex:
    """A triangle mesh prepared for :func:`closest_points`: built once, queried many times.

    Attributes
    ----------
    vertices : ndarray, shape (n, 3), float64
    triangles : ndarray, shape (t, 3), int64
    frames : Triangles
        Per-triangle quantities of the closest-point computation.
    facing : ndarray, shape (t, 3)
        Unit triangle normals.
    nearest : NearestVertex
        The vertices used by a triangle.
    start : ndarray, shape (n + 1,)
    corners : ndarray, shape (3 t,)
        Vertex -> corner incidence: the corners (flat indices into
        ``triangles``) of vertex ``i`` are ``corners[start[i]:start[i + 1]]``,
        in increasing order.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    frames: "Triangles"
    facing: np.ndarray
    nearest: NearestVertex
    start: np.ndarray
    corners: np.ndarray

    @classmethod
    def of_mesh(cls, vertices, faces):
        """From mesh vertices (n, 3) and faces (f, 3) or (f, 4), checked and triangulated."""
        vertices = check_vertices(vertices, "scan")
        return cls.of_triangles(vertices, triangulate(check_faces(faces, len(vertices), "scan")))

    @classmethod
    def of_triangles(cls, vertices, triangles):
        """From mesh vertices (n, 3) and triangles (t, 3)."""
        vertices = np.asarray(vertices, dtype=np.float64)
        triangles = np.asarray(triangles, dtype=np.int64)
        frames = Triangles.of_mesh(vertices, triangles)
        length = np.linalg.norm(frames.normal, axis=1, keepdims=True)
        start, corners = vertex_corners(triangles, len(vertices))
        return cls(vertices, triangles, frames, frames.normal / np.maximum(length, 1e-300),
                   NearestVertex.of_mesh(vertices, triangles), start, corners)

    def closest_points(self, points, neighbours=NEAREST_VERTICES, max_distance=np.inf,
                       normals=None, normal_cos=0.0, chunk_size=1 << 20):
        """:func:`closest_points` of ``points`` on this mesh."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        pair_point, pair_triangle = self._near_triangles(points, neighbours)
        if normals is not None:
            keep = np.einsum("pd,pd->p", self.facing[pair_triangle],
                             normals[pair_point]) >= normal_cos
            pair_point, pair_triangle = pair_point[keep], pair_triangle[keep]
        found = nearest_of_pairs(points, self.frames, pair_point, pair_triangle, max_distance,
                                 chunk_size)
        hit = found.triangle >= 0
        barycentric = np.full((len(points), 3), np.nan)
        barycentric[hit] = triangle_barycentric(found.closest[hit],
                                                self.vertices[self.triangles[found.triangle[hit]]])
        return found.triangle, barycentric, found.distance

    def _near_triangles(self, points, neighbours):
        """Candidate ``(point, triangle)`` pairs of :func:`closest_points`, sorted by point.

        The triangles of each point's ``neighbours`` nearest vertices (among
        those used by a triangle), each pair once; two int64 arrays (p,).
        """
        _, nearest = self.nearest.query(points, k=neighbours)
        nearest = self.nearest.index[nearest.reshape(len(points), -1)]
        row, corner = gather(self.start, self.corners, nearest.ravel())
        pairs = np.unique(row // nearest.shape[1] * len(self.triangles) + corner // 3)
        return np.divmod(pairs, len(self.triangles))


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


def point_surface_distance(points, vertices, faces, max_distance=np.inf, split_quantile=0.9,
                           chunk_size=1 << 20):
    """Exact distance from each point to the mesh surface, and the closest points.

    The search radius grows with the longest edge searched (module
    docstring), so the triangles are split into the usual ones and the few
    with an edge longer than the ``split_quantile`` of the edge lengths;
    each group is searched on its own and the nearer answer kept. The result
    is the same exact distance, fast also when a few edges are long.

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
    split_quantile : float
        Edge-length quantile above which a triangle is searched apart.
    chunk_size : int
        Maximum number of (point, triangle) pairs evaluated at once.

    Returns
    -------
    SurfaceDistance
        ``triangle`` indexes ``triangulate(faces)``.
    """
    vertices = check_vertices(vertices, "surface")
    triangles = triangulate(check_faces(faces, len(vertices), "surface"))
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    longest = _longest_edges(vertices, triangles)
    long = longest > np.quantile(longest, split_quantile)
    best = None
    for group in (np.flatnonzero(~long), np.flatnonzero(long)):
        if len(group) == 0:
            continue
        used, compact = np.unique(triangles[group], return_inverse=True)
        found = _exact_closest(points, vertices[used], compact.reshape(-1, 3), max_distance,
                               chunk_size)
        found = SurfaceDistance(found.distance, found.closest,
                                np.where(found.triangle >= 0, group[found.triangle], -1))
        best = found if best is None else _nearer(best, found)
    return best


def _exact_closest(points, vertices, triangles, max_distance, chunk_size):
    """:func:`point_surface_distance` on one group of triangles (t, 3), all vertices used."""
    nearest = NearestVertex.of_mesh(vertices, triangles)
    distance, _ = nearest.query(points)
    radius = np.minimum(distance, max_distance) + _longest_edges(vertices, triangles).max() \
        / np.sqrt(3.0)
    pair_point, pair_triangle = _candidate_pairs(nearest, points, radius, triangles,
                                                 len(vertices))
    return nearest_of_pairs(points, Triangles.of_mesh(vertices, triangles), pair_point,
                            pair_triangle, max_distance, chunk_size)


def _candidate_pairs(nearest, points, radius, triangles, n_vertices):
    """(point, triangle) pairs whose triangle has a vertex within ``radius`` of the point."""
    neighbours = nearest.tree.query_ball_point(points, radius, return_sorted=False)
    counts = np.fromiter((len(n) for n in neighbours), dtype=np.int64, count=len(points))
    near_vertex = nearest.index[np.fromiter((i for n in neighbours for i in n), dtype=np.int64,
                                            count=int(counts.sum()))]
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


def locate_on_surface(points, vertices, faces, valid=None, max_distance=np.inf, normals=None,
                      normal_cos=0.0):
    """Closest points of ``points`` on a mesh, as triangle and barycentric coordinates.

    Parameters
    ----------
    points : array_like, shape (m, 3)
        E.g. registered reference vertices, in the mesh's units.
    vertices : array_like, shape (n, 3)
    faces : array_like, shape (f, 3) or (f, 4)
    valid : array_like of bool, shape (m,), optional
        Points to locate (those with a correspondence); all by default.
    max_distance : float
        Points farther than this from the surface are not located.
    normals : array_like, shape (m, 3), optional
        Unit normals at the points (e.g. of the registered surface); with
        them only triangles facing the same way (cosine >= ``normal_cos``)
        are matched, so the two walls of a thin part (closed lips) are told
        apart. Both meshes must be oriented alike.
    normal_cos : float

    Returns
    -------
    SurfacePoints
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    surface = SurfaceIndex.of_mesh(vertices, faces)
    valid = np.ones(len(points), dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    valid = valid & np.isfinite(points).all(axis=1)
    triangle = np.full(len(points), -1, dtype=np.int64)
    barycentric = np.full((len(points), 3), np.nan)
    distance = np.full(len(points), np.inf)
    if valid.any():
        facing = None if normals is None else np.asarray(normals, dtype=np.float64)[valid]
        found = surface.closest_points(points[valid], max_distance=max_distance, normals=facing,
                                       normal_cos=normal_cos)
        index = np.flatnonzero(valid)
        triangle[index], barycentric[index], distance[index] = found
    return SurfacePoints(triangle, barycentric, distance, surface)


def closest_points(points, vertices, triangles, neighbours=NEAREST_VERTICES,
                   max_distance=np.inf, normals=None, normal_cos=0.0, chunk_size=1 << 20):
    """Closest points of ``points`` on the triangles around their nearest vertices.

    Each point is matched against the triangles of its ``neighbours``
    nearest mesh vertices (among those used by a triangle). This is the
    exact closest point unless a triangle none of whose corners is among
    those vertices comes closer, which takes long sliver triangles; it is
    much cheaper than the exact search of :func:`point_surface_distance`.

    Parameters
    ----------
    points : array_like, shape (m, 3)
    vertices : ndarray, shape (n, 3)
    triangles : ndarray, shape (t, 3)
    neighbours : int
    max_distance : float
        Points farther than this are not located.
    normals : ndarray, shape (m, 3), optional
        Unit normals of the points: only triangles whose unit normal has a
        cosine >= ``normal_cos`` with it are matched.
    normal_cos : float
    chunk_size : int
        Maximum (point, triangle) pairs evaluated at once.

    Returns
    -------
    triangle : ndarray, shape (m,), int64
        -1 for points not located.
    barycentric : ndarray, shape (m, 3)
        NaN for points not located.
    distance : ndarray, shape (m,)
        ``inf`` for points not located.
    """
    return SurfaceIndex.of_triangles(vertices, triangles).closest_points(
        points, neighbours, max_distance, normals, normal_cos, chunk_size)


def triangle_barycentric(points, corners):
    """Barycentric coordinates (m, 3) of points (m, 3) in triangles ``corners`` (m, 3, 3).

    Points off the plane are projected onto it; degenerate triangles give the
    least-squares (minimum-norm) solution.
    """
    a = corners[:, 0]
    edges = np.stack([corners[:, 1] - a, corners[:, 2] - a], axis=2)
    offset = np.asarray(points, dtype=np.float64) - a
    weights = np.einsum("mij,mj->mi", pseudo_inverse(edges), offset)
    return np.concatenate([1.0 - weights.sum(axis=1, keepdims=True), weights], axis=1)


def pseudo_inverse(edges):
    """Pseudo-inverses (m, 2, 3) of edge matrices (m, 3, 2): ``(E^T E)^-1 E^T``.

    In closed form through the 2 x 2 normal equations; (near-)degenerate
    triangles fall back to :func:`numpy.linalg.pinv`.
    """
    gram = np.einsum("mki,mkj->mij", edges, edges)
    det = gram[:, 0, 0] * gram[:, 1, 1] - gram[:, 0, 1] * gram[:, 1, 0]
    regular = np.abs(det) > 1e-12 * np.maximum(gram[:, 0, 0] * gram[:, 1, 1], 1e-300)
    adjugate = np.stack([np.stack([gram[:, 1, 1], -gram[:, 0, 1]], -1),
                         np.stack([-gram[:, 1, 0], gram[:, 0, 0]], -1)], axis=1)
    adjugate /= np.where(regular, det, 1.0)[:, None, None]
    pseudo = np.einsum("mij,mkj->mik", adjugate, edges)
    if not regular.all():
        pseudo[~regular] = np.linalg.pinv(edges[~regular])
    return pseudo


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


def _longest_edges(vertices, triangles):
    """Longest edge (t,) of each triangle, in mesh units."""
    corners = vertices[triangles]
    return np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max(axis=1)


def _nearer(first, second):
    """Per point, the nearer of two :class:`SurfaceDistance` answers."""
    pick = second.distance < first.distance
    return SurfaceDistance(np.where(pick, second.distance, first.distance),
                           np.where(pick[:, None], second.closest, first.closest),
                           np.where(pick, second.triangle, first.triangle))


def _dot(u, v):
    """Row-wise dot product of (m, 3) arrays."""
    return np.einsum("ij,ij->i", u, v)
