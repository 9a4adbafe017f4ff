"""A different topology on the same surface, with every new vertex's exact surface coordinates.

:func:`sqrt3_remesh` inserts each triangle's centroid and flips every original
interior edge to join the centroids of its two triangles (Kobbelt's sqrt(3)
split without smoothing). Every vertex of the result lies exactly on the
input's triangles, so a quantity interpolated on the input is known exactly at
every new vertex: what a transfer between topologies must reproduce.
"""

import numpy as np

from ..geometry.mesh import triangulate


def sqrt3_remesh(vertices, faces):
    """The sqrt(3) split with edge flips of a mesh, and where each new vertex lies on it.

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
    faces : array_like, shape (f, 3) or (f, 4)
        Oriented polygons (quads are split by :func:`~facemorph_addon.geometry.mesh.triangulate`).

    Returns
    -------
    new_vertices : ndarray, shape (n + t, 3)
        The original vertices, then the centroids of the ``t`` triangles.
    new_faces : ndarray, shape (g, 3)
        Oriented like the input; edges of one triangle (boundary or
        non-manifold) keep it, split around its centroid.
    triangle : ndarray, shape (n + t,)
        Index into ``triangulate(faces)`` of a triangle containing each new vertex.
    barycentric : ndarray, shape (n + t, 3)
        The new vertex's exact barycentric coordinates in that triangle.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = triangulate(faces)
    n, t = len(vertices), len(triangles)
    centroid = n + np.arange(t)
    directed = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    owner = np.tile(np.arange(t), 3)
    lookup = {(int(a), int(b)): int(k) for k, (a, b) in enumerate(directed)}
    new_faces = []
    for k, (a, b) in enumerate(directed):
        twin = lookup.get((int(b), int(a)))
        if twin is None:
            new_faces.append((a, b, centroid[owner[k]]))
        elif a < b:
            new_faces.append((a, centroid[owner[twin]], centroid[owner[k]]))
            new_faces.append((b, centroid[owner[k]], centroid[owner[twin]]))
    triangle = np.empty(n + t, dtype=np.int64)
    barycentric = np.zeros((n + t, 3))
    corner_of = np.full(n, -1, dtype=np.int64)
    for corner in range(3):
        corner_of[triangles[:, corner]] = np.arange(t)
    used = corner_of >= 0
    triangle[:n] = np.where(used, corner_of, 0)
    for corner in range(3):
        barycentric[:n][used & (triangles[triangle[:n], corner] == np.arange(n)), corner] = 1.0
    triangle[n:] = np.arange(t)
    barycentric[n:] = 1.0 / 3.0
    new_vertices = np.concatenate([vertices, vertices[triangles].mean(axis=1)])
    return new_vertices, np.asarray(new_faces, dtype=np.int64), triangle, barycentric
