"""Mesh topology helpers shared by every module of the core.

A mesh is a pair of arrays: ``vertices`` (n, 3) float and ``faces``, either
(f, 3) triangles or (f, 4) quads where triangles pad the fourth corner with -1.
Lengths are in the mesh's own units.
"""

import numpy as np


class MeshError(ValueError):
    """Raised when a mesh cannot be used; the message says what is wrong."""


def check_faces(faces, n_vertices, name="mesh"):
    """Return ``faces`` as an int64 (f, 3) or (f, 4) array after validating it.

    Parameters
    ----------
    faces : array_like, shape (f, 3) or (f, 4)
        Vertex indices; -1 pads the fourth corner of a triangle in a quad array.
    n_vertices : int
        Number of vertices the indices refer to.
    name : str
        Name of the mesh, used in error messages.

    Raises
    ------
    MeshError
        If there are no faces, the shape is wrong or an index is out of range.
    """
    faces = np.asarray(faces)
    if faces.ndim != 2 or faces.shape[1] not in (3, 4):
        raise MeshError(f"{name}: faces must have shape (f, 3) or (f, 4), got {faces.shape}")
    if len(faces) == 0:
        raise MeshError(f"{name}: has no faces")
    faces = faces.astype(np.int64)
    corners = faces[:, :3]
    if corners.min() < 0 or faces.max() >= n_vertices:
        raise MeshError(f"{name}: face indices out of range for {n_vertices} vertices")
    if faces.shape[1] == 4 and np.any(faces[:, 3] < -1):
        raise MeshError(f"{name}: the fourth face corner must be a vertex index or -1")
    return faces


def check_vertices(vertices, name="mesh"):
    """Return ``vertices`` as a float64 (n, 3) array; reject NaN or infinite values."""
    vertices = np.asarray(vertices, dtype=np.float64)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise MeshError(f"{name}: vertices must have shape (n, 3), got {vertices.shape}")
    if len(vertices) == 0:
        raise MeshError(f"{name}: has no vertices")
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise MeshError(f"{name}: {int(bad.sum())} vertices have NaN or infinite coordinates "
                        f"(first at index {int(np.flatnonzero(bad)[0])})")
    return vertices


def triangulate(faces):
    """Split quads into two triangles each; return an int64 (t, 3) array.

    Quad ``(a, b, c, d)`` becomes ``(a, b, c)`` and ``(a, c, d)``.
    """
    faces = np.asarray(faces, dtype=np.int64)
    if faces.shape[1] == 3:
        return faces
    first = faces[:, :3]
    quads = faces[faces[:, 3] >= 0]
    second = quads[:, [0, 2, 3]]
    return np.concatenate([first, second])


def polygon_edges(faces):
    """Directed edges around each polygon, shape (e, 2): one row per face side."""
    faces = np.asarray(faces, dtype=np.int64)
    if faces.shape[1] == 3:
        return np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    is_quad = faces[:, 3] >= 0
    closing = np.where(is_quad, faces[:, 3], faces[:, 2])
    sides = [faces[:, [0, 1]], faces[:, [1, 2]],
             np.stack([faces[is_quad, 2], faces[is_quad, 3]], axis=1),
             np.stack([closing, faces[:, 0]], axis=1)]
    return np.concatenate(sides)


def unique_edges(faces):
    """Undirected edges of the polygons (not of a triangulation), shape (e, 2), i < j."""
    return edge_face_counts(faces)[0]


def edge_face_counts(faces):
    """Return ``(edges, counts)``: each undirected polygon edge (rows sorted, i < j) and how
    many faces share it."""
    edges = np.sort(polygon_edges(faces), axis=1)
    width = int(edges.max()) + 1 if len(edges) else 1
    keys, counts = np.unique(edges[:, 0] * width + edges[:, 1], return_counts=True)
    return np.stack([keys // width, keys % width], axis=1), counts


def boundary_edges(faces):
    """Undirected edges used by exactly one face, shape (b, 2)."""
    edges, counts = edge_face_counts(faces)
    return edges[counts == 1]


def face_normals(vertices, triangles):
    """Unnormalised triangle normals (twice the area along the normal), shape (t, 3)."""
    a, b, c = (vertices[triangles[:, i]] for i in range(3))
    return np.cross(b - a, c - a)


def triangle_areas(vertices, triangles):
    """Triangle areas, shape (t,), in squared mesh units."""
    return 0.5 * np.linalg.norm(face_normals(vertices, triangles), axis=1)


def vertex_normals(vertices, faces):
    """Area-weighted unit vertex normals, shape (n, 3); isolated vertices get zero."""
    triangles = triangulate(faces)
    normals = face_normals(vertices, triangles)
    summed = np.zeros_like(vertices, dtype=np.float64)
    for corner in range(3):
        np.add.at(summed, triangles[:, corner], normals)
    length = np.linalg.norm(summed, axis=1, keepdims=True)
    return np.divide(summed, length, out=np.zeros_like(summed), where=length > 0)


def bounding_box_diagonal(vertices):
    """Length of the bounding box diagonal, in mesh units."""
    return float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))


def median_edge_length(vertices, faces):
    """Median length of the polygon edges, in mesh units (a mesh's typical spacing)."""
    edges = unique_edges(faces)
    return float(np.median(np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)))
