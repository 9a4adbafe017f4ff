"""Z-buffered triangle rasterizer giving barycentric coordinates per pixel.

Image conventions: pixel ``(row, column)`` is the unit square
``[column, column + 1) x [row, row + 1)`` of the image plane, so its centre is
at ``x = column + 0.5``, ``y = row + 0.5``; ``x`` runs along columns and ``y``
along rows. A pixel is covered by a triangle when its centre lies inside the
closed triangle (every barycentric coordinate >= ``-tolerance``), so pixels
are never filled across gaps between triangles, and a centre lying exactly on
an edge shared by two triangles is covered by both (the depth test picks one).

Depth is interpolated linearly in image space, which is exact for orthographic
and cylindrical projections. For a perspective projection rasterize the
inverse depth ``1 / z`` (linear in image space) with ``keep="outermost"`` and
correct attribute weights with :func:`perspective_barycentric`.

The work is vectorised over triangles: triangles are grouped by the size of
their pixel bounding box (rounded up to powers of two) and every group is
processed as one array operation, in chunks of bounded memory.
"""

from dataclasses import dataclass

import numpy as np

KEEP_RULES = ("nearest", "outermost")
"""``nearest`` keeps the smallest depth per pixel, ``outermost`` the largest."""


@dataclass(frozen=True)
class Raster:
    """Result of :func:`rasterize` for an image of shape (H, W).

    Attributes
    ----------
    triangle : ndarray, shape (H, W), int64
        Index of the triangle seen in each pixel, -1 for void pixels.
    barycentric : ndarray, shape (H, W, 3)
        Image-space barycentric coordinates of the pixel centre in that
        triangle (they sum to 1); zero in void pixels.
    depth : ndarray, shape (H, W)
        Depth interpolated at the pixel centre, NaN in void pixels.
    """

    triangle: np.ndarray
    barycentric: np.ndarray
    depth: np.ndarray

    @property
    def covered(self):
        """Boolean mask (H, W) of the non-void pixels."""
        return self.triangle >= 0

    @property
    def shape(self):
        """Image shape (H, W)."""
        return self.triangle.shape


def rasterize(points, depth, shape, keep="nearest", tolerance=1e-9, chunk_size=1 << 21):
    """Rasterize triangles with a depth test.

    Parameters
    ----------
    points : array_like, shape (t, 3, 2)
        Corner positions in pixel units, ``(x, y) = (column, row)`` with pixel
        centres at integer + 0.5.
    depth : array_like, shape (t, 3)
        Depth of each corner, in any unit; interpolated linearly.
    shape : tuple of int
        Image shape ``(H, W)``.
    keep : {"nearest", "outermost"}
        Keep the smallest (``nearest``) or the largest (``outermost``)
        interpolated depth where triangles overlap.
    tolerance : float
        Barycentric slack for pixel centres on triangle edges.
    chunk_size : int
        Maximum number of candidate pixels processed in one array operation.

    Returns
    -------
    Raster
        Degenerate (zero-area) and non-finite triangles cover nothing. Ties
        in depth go to the lowest triangle index.
    """
    if keep not in KEEP_RULES:
        raise ValueError(f"keep must be one of {KEEP_RULES}, got {keep!r}")
    points = np.asarray(points, dtype=np.float64)
    depth = np.asarray(depth, dtype=np.float64)
    if points.ndim != 3 or points.shape[1:] != (3, 2):
        raise ValueError(f"points must have shape (t, 3, 2), got {points.shape}")
    if depth.shape != points.shape[:2]:
        raise ValueError(f"depth must have shape {points.shape[:2]}, got {depth.shape}")
    height, width = (int(n) for n in shape)
    fragments = _fragments(points, depth, (height, width), tolerance, chunk_size)
    return _resolve(fragments, (height, width), keep)


def interpolate(raster, values, triangles=None, fill=np.nan):
    """Attribute image from per-vertex or per-corner values.

    Parameters
    ----------
    raster : Raster
    values : array_like, shape (n, ...) or (t, 3, ...)
        Per-vertex values indexed by ``triangles``, or per-corner values of the
        rasterized triangles when ``triangles`` is None.
    triangles : array_like, shape (t, 3), optional
        Vertex indices of the rasterized triangles, for per-vertex values.
    fill : float
        Value of void pixels.

    Returns
    -------
    ndarray, shape (H, W, ...)
        Barycentric interpolation of the values in covered pixels, ``fill``
        elsewhere.
    """
    values = np.asarray(values, dtype=np.float64)
    corners = values if triangles is None else values[np.asarray(triangles)]
    covered = np.flatnonzero(raster.covered)  # flat indices: much faster than the mask here
    weights = np.take(raster.barycentric.reshape(-1, 3), covered, axis=0)
    seen = corners[np.take(raster.triangle, covered)]
    image = np.full((raster.triangle.size,) + corners.shape[2:], fill, dtype=np.float64)
    image[covered] = np.einsum("pc,pc...->p...", weights, seen)
    return image.reshape(raster.shape + corners.shape[2:])


def perspective_barycentric(raster, corner_depth):
    """Perspective-correct barycentric coordinates, shape (H, W, 3).

    Parameters
    ----------
    raster : Raster
        Raster of a perspective projection (image-space barycentrics).
    corner_depth : array_like, shape (t, 3)
        Positive camera-space depth of each corner of the rasterized triangles.

    Returns
    -------
    ndarray, shape (H, W, 3)
        Barycentric coordinates of the surface point in the 3D triangle;
        zero in void pixels.
    """
    corner_depth = np.asarray(corner_depth, dtype=np.float64)
    covered = raster.covered
    weighted = raster.barycentric[covered] / corner_depth[raster.triangle[covered]]
    result = np.zeros_like(raster.barycentric)
    result[covered] = weighted / weighted.sum(axis=1, keepdims=True)
    return result


def _pixel_bounds(points, shape):
    """Inclusive pixel bounding boxes (t, 2) of min and max column and row, clipped."""
    height, width = shape
    low = np.ceil(points.min(axis=1) - 0.5)
    high = np.floor(points.max(axis=1) - 0.5)
    low = np.maximum(low, 0)
    high = np.minimum(high, [width - 1, height - 1])
    return low.astype(np.int64), high.astype(np.int64)


def _next_power_of_two(n):
    """Smallest power of two >= n, elementwise, for n >= 1."""
    return np.left_shift(1, np.ceil(np.log2(n)).astype(np.int64))


def _fragments(points, depth, shape, tolerance, chunk_size):
    """Covered (pixel, triangle, barycentric, depth) candidates of all triangles."""
    a, b, c = points[:, 0], points[:, 1], points[:, 2]
    area = _cross(b - a, c - a)
    usable = np.isfinite(points).all(axis=(1, 2)) & np.isfinite(depth).all(axis=1)
    usable &= area != 0
    low, high = _pixel_bounds(np.where(usable[:, None, None], points, 0.0), shape)
    usable &= (high >= low).all(axis=1)
    size = np.where(usable[:, None], high - low + 1, 1)
    box = _next_power_of_two(size)
    key = box[:, 0] * (1 << 32) + box[:, 1]
    parts = []
    for group_key in np.unique(key[usable]):
        members = np.flatnonzero(usable & (key == group_key))
        box_width, box_height = int(group_key >> 32), int(group_key & 0xFFFFFFFF)
        step = max(1, chunk_size // (box_width * box_height))
        for start in range(0, len(members), step):
            chunk = members[start:start + step]
            parts.append(_box_fragments(points, depth, area, low, high, chunk,
                                        (box_width, box_height), shape, tolerance))
    if not parts:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, np.zeros((0, 3)), np.zeros(0)
    return tuple(np.concatenate(column) for column in zip(*parts))


def _box_fragments(points, depth, area, low, high, chunk, box, shape, tolerance):
    """Fragments of the triangles ``chunk``, all scanned over a ``box`` of pixels."""
    offset_x, offset_y = np.meshgrid(np.arange(box[0]), np.arange(box[1]))
    column = low[chunk, 0, None] + offset_x.ravel()
    row = low[chunk, 1, None] + offset_y.ravel()
    inside_box = (column <= high[chunk, 0, None]) & (row <= high[chunk, 1, None])
    centre = np.stack([column + 0.5, row + 0.5], axis=-1)
    corner = points[chunk]
    weights = np.stack([
        _cross(corner[:, None, 1] - centre, corner[:, None, 2] - centre),
        _cross(corner[:, None, 2] - centre, corner[:, None, 0] - centre),
    ], axis=-1) / area[chunk, None, None]
    weights = np.concatenate([weights, 1.0 - weights.sum(axis=-1, keepdims=True)], axis=-1)
    inside = inside_box & (weights >= -tolerance).all(axis=-1)
    tri_index, candidate = np.nonzero(inside)
    bary = weights[tri_index, candidate]
    triangle = chunk[tri_index]
    pixel = row[tri_index, candidate] * shape[1] + column[tri_index, candidate]
    value = np.einsum("pc,pc->p", bary, depth[triangle])
    return pixel, triangle, bary, value


def _resolve(fragments, shape, keep):
    """Depth test: one fragment per pixel, the nearest or the outermost."""
    pixel, triangle, bary, value = fragments
    ordering_depth = value if keep == "nearest" else -value
    order = np.lexsort((triangle, ordering_depth, pixel))
    sorted_pixel = pixel[order]
    first = np.ones(len(order), dtype=bool)
    first[1:] = sorted_pixel[1:] != sorted_pixel[:-1]
    winner = order[first]
    height, width = shape
    triangle_image = np.full(height * width, -1, dtype=np.int64)
    bary_image = np.zeros((height * width, 3))
    depth_image = np.full(height * width, np.nan)
    triangle_image[pixel[winner]] = triangle[winner]
    bary_image[pixel[winner]] = bary[winner]
    depth_image[pixel[winner]] = value[winner]
    return Raster(triangle_image.reshape(height, width),
                  bary_image.reshape(height, width, 3),
                  depth_image.reshape(height, width))


def _cross(u, v):
    """z component of the cross product of 2D vectors, over the last axis."""
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
