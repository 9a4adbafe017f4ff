"""Surface features of point samples: even subsampling, local planes, protrusion, extent.

All functions work on plain point arrays in one length unit (millimetres in
detection); nothing depends on how the surface is oriented or triangulated,
so scans with inconsistent normals, several components and holes work alike.
"""

import numpy as np
from scipy.spatial import cKDTree

FRAME_NEIGHBOURS = 64
"""Neighbours of a point that define its local plane."""

FRAME_RADIUS_MM = 25.0
"""Largest neighbour distance of the local plane: about the size of a nose."""

BORDER_COUNT_SHARE = 0.7
"""Points with fewer neighbours than this share of the usual count lie at a border."""


def voxel_sample(points, spacing):
    """Indices (s,) of points about ``spacing`` apart: the first point of every occupied voxel.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
    spacing : float
        Voxel edge, in the points' units.

    Returns
    -------
    ndarray, shape (s,) int
        Sorted indices into ``points``.
    """
    keys = np.floor(points / spacing).astype(np.int64)
    keys -= keys.min(axis=0)
    cells = np.ravel_multi_index(keys.T, tuple(keys.max(axis=0) + 1))
    _, first = np.unique(cells, return_index=True)
    return np.sort(first)


def local_frames(points, surface, radius=FRAME_RADIUS_MM, neighbours=FRAME_NEIGHBOURS):
    """Local plane of the surface around each point: outward direction and protrusion.

    The plane through the centroid of the (at most ``neighbours``) surface
    samples within ``radius`` has the direction of least spread as normal;
    the protrusion is the point's height above that plane (large at the nose
    tip). The outward direction is the unit vector from the centroid to the
    point: at a bump it is the direction the bump points to, and unlike the
    plane's normal it stays stable where the surface curves strongly all
    around (a nose tip seen at the size of a nose).

    Parameters
    ----------
    points : ndarray, shape (m, 3)
    surface : ndarray, shape (n, 3)
        Evenly spaced samples of the surface (see :func:`voxel_sample`).
    radius : float
    neighbours : int

    Returns
    -------
    directions : ndarray, shape (m, 3)
        Unit vectors from the neighbourhood centroid to the point.
    protrusion : ndarray, shape (m,)
        Height above the plane, in the points' units (>= 0).
    count : ndarray, shape (m,) int
        Neighbours found.
    """
    tree = cKDTree(surface)
    distance, index = tree.query(points, k=min(neighbours, len(surface)),
                                 distance_upper_bound=radius)
    found = np.isfinite(distance)
    count = found.sum(axis=1)
    weight = found[..., None].astype(np.float64)
    near = surface[np.where(found, index, 0)]
    centroid = (near * weight).sum(axis=1) / np.maximum(count, 1)[:, None]
    spread = (near - centroid[:, None]) * weight
    _, vectors = np.linalg.eigh(np.einsum("mki,mkj->mij", spread, spread))
    offset = points - centroid
    height = np.abs(np.einsum("mi,mi->m", offset, vectors[:, :, 0]))
    length = np.linalg.norm(offset, axis=1, keepdims=True)
    directions = np.divide(offset, length, out=np.zeros_like(offset), where=length > 0)
    return directions, height, count


def protruding_points(points, protrusion, count, limit, separation):
    """Indices of the most protruding points, at least ``separation`` apart (nose-tip candidates).

    Parameters
    ----------
    points : ndarray, shape (m, 3)
    protrusion : ndarray, shape (m,)
    count : ndarray, shape (m,) int
        Neighbour counts; points with fewer than :data:`BORDER_COUNT_SHARE` of the 90th
        percentile count (at mesh borders, where the plane is one-sided) are skipped.
    limit : int
        Most candidates returned.
    separation : float

    Returns
    -------
    ndarray, shape (c,) int
        Most protruding first.
    """
    usable = (count >= BORDER_COUNT_SHARE * np.percentile(count, 90)) & (protrusion > 0)
    chosen = []
    for index in np.flatnonzero(usable)[np.argsort(-protrusion[usable])]:
        if all(np.linalg.norm(points[index] - points[other]) >= separation for other in chosen):
            chosen.append(index)
            if len(chosen) == limit:
                break
    return np.array(chosen, dtype=np.int64)


def robust_extent(points, weights=None):
    """Geometric mean of the two largest 5-95 percentile widths along the principal axes.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
    weights : ndarray, shape (n,), optional
        E.g. vertex areas, so that dense parts do not count more.

    Returns
    -------
    float
        In the points' units.
    """
    weights = np.ones(len(points)) if weights is None else np.asarray(weights, dtype=np.float64)
    weights = weights / weights.sum()
    centre = weights @ points
    centred = points - centre
    _, vectors = np.linalg.eigh((centred * weights[:, None]).T @ centred)
    widths = []
    for axis in (vectors[:, 2], vectors[:, 1]):
        coordinate = centred @ axis
        order = np.argsort(coordinate)
        cumulative = np.cumsum(weights[order])
        low, high = np.searchsorted(cumulative, [0.05, 0.95])
        widths.append(coordinate[order][min(high, len(order) - 1)] - coordinate[order][low])
    return float(np.sqrt(widths[0] * widths[1]))
