"""Scan vertices that are not on the scanned surface: non-finite ones and importer-made origin points.

A vertex with a NaN or infinite coordinate has no place on the surface; Blender's
importers read such a vertex as the origin ``(0, 0, 0)``, where its triangles become long
slivers reaching from the face to the origin (0.2 % of them give 2-4 times the error and
5-10 times the time and memory of the registration). Such a vertex is recognised by its
position, exactly the origin, and its edges: every one to a vertex elsewhere is longer
than :data:`STRAY_EDGE_FACTOR` times the mesh's median edge (edges between two origin
points do not count; an origin point with no other edge is stray too). A vertex that
truly lies at the origin has ordinary edges and is kept.
"""

import numpy as np

STRAY_EDGE_FACTOR = 10.0
"""An origin vertex whose shortest edge exceeds this many median edges is stray."""

MAX_STRAY_FRACTION = 0.01
"""A scan with more stray vertices than this fraction is refused as damaged."""


def stray_vertex_mask(vertices, triangles):
    """Vertices that are non-finite, or stray points at the origin (module docstring).

    Parameters
    ----------
    vertices : (n, 3) float array
        Any units; an array of another shape gives an all-False mask (the caller's
        shape check reports it).
    triangles : (t, 3) int array
        Indices into ``vertices``.

    Returns
    -------
    (n,) bool array
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        return np.zeros(len(vertices), dtype=bool)
    stray = ~np.isfinite(vertices).all(axis=1)
    at_origin = (vertices == 0.0).all(axis=1)
    if not at_origin.any() or len(triangles) == 0:
        return stray
    starts = np.asarray(triangles, dtype=np.int64).reshape(-1)
    ends = np.roll(np.asarray(triangles, dtype=np.int64), -1, axis=1).reshape(-1)
    with np.errstate(invalid="ignore", over="ignore"):
        lengths = np.linalg.norm(vertices[starts] - vertices[ends], axis=1)
    usable = np.isfinite(lengths) & ~(at_origin[starts] & at_origin[ends])
    if not usable.any():
        return stray | at_origin
    shortest = np.full(len(vertices), np.inf)
    np.minimum.at(shortest, starts[usable], lengths[usable])
    np.minimum.at(shortest, ends[usable], lengths[usable])
    return stray | (at_origin & (shortest > STRAY_EDGE_FACTOR * np.median(lengths[usable])))


def without_vertices(vertices, triangles, drop, colors=None):
    """The mesh with the vertices ``drop`` and every triangle touching them removed.

    Parameters
    ----------
    vertices : (n, 3) float array
    triangles : (t, 3) int array
    drop : (n,) bool array
    colors : (n, C) array or None
        Per-vertex values dropped alike (left as given if not one row per vertex).

    Returns
    -------
    vertices : (n - k, 3) float array
    triangles : (t', 3) int64 array
        Renumbered into the kept vertices.
    colors : (n - k, C) array or None
    """
    keep = ~np.asarray(drop, dtype=bool)
    triangles = np.asarray(triangles, dtype=np.int64)
    triangles = triangles[keep[triangles].all(axis=1)]
    renumber = np.cumsum(keep) - 1
    if colors is not None and len(colors) == len(keep):
        colors = np.asarray(colors)[keep]
    return np.asarray(vertices)[keep], renumber[triangles], colors
