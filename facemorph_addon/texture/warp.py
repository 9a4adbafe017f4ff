"""Texture warping onto the reference texture map (thesis section 4.6).

UV convention (Blender's): texture coordinates ``(u, v)`` are in [0, 1] with
the origin at the *bottom-left* corner of the image and ``v`` pointing up,
while image arrays are stored row by row from the *top* (row 0 is the top
edge, as PIL, imageio and scikit-image load them). Texel ``(row, column)`` of
an (H, W) image is the square ``[column, column + 1) x [row, row + 1)`` in
pixel units (as in :mod:`facemorph_addon.geometry.raster`) and its centre has

    u = (column + 0.5) / W,    v = 1 - (row + 0.5) / H.

Sampling is bilinear between texel centres and clamps at the image border.

The warp follows the thesis. The reference's UV layout is rasterized once
(:func:`uv_layout`): every texel knows the reference triangle it lies in and
its barycentric coordinates there. Each registered vertex is located on the
scan surface (closest point,
:func:`~facemorph_addon.geometry.closest_points.locate_on_surface`), which gives it a
texture coordinate of the scan's own image. A texel of a reference triangle
whose three corners all have such a coordinate samples the scan image at the
same barycentric combination of the three corner coordinates (eq. of 4.6,
``T(p) = T'(p'_0 + b_1 p'_1 + b_2 p'_2)``). Because the reference triangles
are rasterized in their own UV space, the reference's seams need no care.

The scan's seams do: a point on a scan seam has one texture coordinate per
side, and a reference triangle straddling the seam has corners on both. Such
triangles are recognised because their scan uv edges are much longer than
the affine uv map of the scan triangle under a corner predicts, or because a
corner sits exactly on a scan vertex with several coordinates and the one it
got disagrees with its neighbours' prediction. Such a corner first takes,
among its scan vertex's coordinates, the one nearest to the prediction from
a corner that is not on a seam vertex, and the triangle is checked again;
each texel of the triangles that still fail is then located on the scan on
its own (closest point of the texel's 3D point on the registered surface),
which puts it on the right side of the seam.

Lengths are in the scan's units; colours in the image's, as floats (uint8
and uint16 images are scaled to [0, 1]).
"""

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from skimage.util import img_as_float

from ..geometry.mesh import check_faces, triangulate
from ..geometry.raster import interpolate, rasterize
from ..geometry.closest_points import gather, pseudo_inverse

DEFAULT_TEXTURE_SIZE = 1024
"""Side of the registered texture, texels (the thesis tool's ``--tsize``)."""

SEAM_STRETCH = 4.0
"""uv edge length, in predicted lengths, above which a triangle is taken to straddle a scan seam."""

SEAM_AGREEMENT = 0.25
"""Largest uv mismatch, in predicted lengths, of a corner on a multi-coordinate scan vertex."""


@dataclass(frozen=True)
class UVLayout:
    """The reference's UV layout rasterized at a texture size.

    Attributes
    ----------
    raster : Raster
        Texel -> index into ``triangles`` (-1 outside the layout) and
        barycentric coordinates, in UV space.
    triangles : ndarray, shape (t, 3), int64
        Vertex indices of the triangulated reference faces.
    uv_triangles : ndarray, shape (t, 3), int64
        Indices into ``uv`` of the same triangles.
    uv : ndarray, shape (u, 2)
        The reference texture coordinates.
    """

    raster: object
    triangles: np.ndarray
    uv_triangles: np.ndarray
    uv: np.ndarray

    @property
    def shape(self):
        """Texture shape ``(H, W)``."""
        return self.raster.shape

    @property
    def inside(self):
        """Texels (H, W) inside some reference triangle."""
        return self.raster.covered


def uv_to_pixel(uv, shape):
    """Pixel positions ``(x, y) = (column, row)`` (..., 2) of texture coordinates (..., 2).

    Pixel centres are at integer + 0.5 (see the module docstring).
    """
    uv = np.asarray(uv, dtype=np.float64)
    height, width = shape[:2]
    return np.stack([uv[..., 0] * width, (1.0 - uv[..., 1]) * height], axis=-1)


def pixel_to_uv(xy, shape):
    """Texture coordinates (..., 2) of pixel positions ``(column, row)`` (..., 2).

    The inverse of :func:`uv_to_pixel`.
    """
    xy = np.asarray(xy, dtype=np.float64)
    height, width = shape[:2]
    return np.stack([xy[..., 0] / width, 1.0 - xy[..., 1] / height], axis=-1)


def texel_uv_grid(shape):
    """Texture coordinates (H, W, 2) of the texel centres of an (H, W) image."""
    rows, columns = np.mgrid[0:shape[0], 0:shape[1]] + 0.5
    return pixel_to_uv(np.stack([columns, rows], axis=-1), shape)


def as_float_image(image):
    """An image as float64 (H, W, 3): integers scaled to [0, 1], grey repeated, alpha dropped.

    A float64 RGB image is returned as is, not copied.
    """
    image = img_as_float(np.asarray(image)).astype(np.float64, copy=False)
    if image.ndim == 2:
        image = image[..., None]
    if image.ndim != 3 or image.shape[2] not in (1, 2, 3, 4):
        raise ValueError(f"expected an (H, W[, C]) image, got shape {image.shape}")
    return np.repeat(image, 3, axis=2) if image.shape[2] < 3 else image[..., :3]


def sample_texture(image, uv):
    """Bilinear samples of ``image`` (H, W, C) at texture coordinates ``uv`` (..., 2).

    The image is read in single precision (colours need no more: its
    rounding is about 1e-7 of their range, and it halves the memory read).

    Returns
    -------
    ndarray, shape uv.shape[:-1] + (C,), float64
        NaN where ``uv`` is not finite; positions past the border are clamped.
    """
    image = np.asarray(image, dtype=np.float32)
    uv = np.asarray(uv, dtype=np.float64)
    xy = uv_to_pixel(uv.reshape(-1, 2), image.shape)
    finite = np.isfinite(xy).all(axis=1)
    coordinates = (xy if finite.all() else xy[finite])[:, ::-1].T - 0.5
    samples = np.empty((image.shape[2], coordinates.shape[1]))
    for channel, output in enumerate(samples):
        ndimage.map_coordinates(image[..., channel], coordinates, output=output, order=1,
                                mode="nearest")
    values = np.full((len(xy), image.shape[2]), np.nan)
    values[finite] = samples.T
    return values.reshape(uv.shape[:-1] + (image.shape[2],))


def uv_layout(uv, uv_faces, faces, size=DEFAULT_TEXTURE_SIZE):
    """Rasterize the reference's UV layout.

    Parameters
    ----------
    uv : array_like, shape (u, 2)
        Reference texture coordinates (Blender convention).
    uv_faces : array_like, shape like ``faces``
        Indices into ``uv`` per face corner, -1 padded like ``faces``.
    faces : array_like, shape (f, 3) or (f, 4)
        Reference faces.
    size : int or tuple of int
        Texture side, or ``(H, W)``.

    Returns
    -------
    UVLayout
        Where UV triangles overlap the lowest triangle index wins.
    """
    uv = np.asarray(uv, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    uv_faces = check_faces(uv_faces, len(uv), "reference uv_faces")
    if uv_faces.shape != faces.shape or np.any((uv_faces < 0) != (faces < 0)):
        raise ValueError("uv_faces must have the shape and -1 padding of faces")
    shape = (size, size) if np.isscalar(size) else tuple(int(s) for s in size)
    uv_triangles = triangulate(uv_faces)
    corners = uv_to_pixel(uv[uv_triangles], shape)
    raster = rasterize(corners, np.zeros(uv_triangles.shape), shape)
    return UVLayout(raster, triangulate(faces), uv_triangles, uv)


def scan_texture_coordinates(layout, points, located, scan_uv, scan_uv_faces,
                             stretch=SEAM_STRETCH, agreement=SEAM_AGREEMENT, max_distance=np.inf,
                             normals=None, normal_cos=0.0):
    """Scan texture coordinate of every reference texel whose triangle lies on the scan.

    Parameters
    ----------
    layout : UVLayout
        The reference layout (its ``triangles`` index ``points``).
    points : array_like, shape (n, 3)
        Registered reference vertices, in scan units.
    located : SurfacePoints
        ``points`` located on the scan
        (:func:`~facemorph_addon.geometry.closest_points.locate_on_surface`); the
        triangles whose three corners are located are covered.
    scan_uv : array_like, shape (q, 2)
    scan_uv_faces : array_like, shape like the scan faces
        Indices into ``scan_uv`` per corner.
    stretch : float
        A triangle is interpolated from its corners unless one of its scan uv
        edges is longer than ``stretch`` times the length predicted by the
        affine uv map of the scan triangle under one of its corners; such a
        triangle straddles a scan seam, and each of its texels is located on
        its own.
    agreement : float
        A corner lying exactly on a scan vertex with several texture
        coordinates keeps the one it was given only when it matches the
        prediction from another corner within this fraction of the predicted
        length; otherwise, on a plain seam, it takes the vertex's coordinate
        nearest to that prediction, and the triangle's texels are located on
        their own if it still does not match.
    max_distance : float
        Texels located on their own farther than this from the scan (scan
        units) stay uncovered.
    normals : array_like, shape (n, 3), optional
        Unit vertex normals of the registered surface; seam texels then match
        only scan triangles facing within ``normal_cos`` of the interpolated
        normal (see :func:`~facemorph_addon.geometry.closest_points.locate_on_surface`).
    normal_cos : float

    Returns
    -------
    texel_uv : ndarray, shape (H, W, 2)
        Coordinates in the scan image, NaN outside ``covered``.
    covered : ndarray, shape (H, W), bool
    """
    surface = located.surface
    scan_vertices, scan_triangles = surface.vertices, surface.triangles
    scan_uv = np.asarray(scan_uv, dtype=np.float64)
    scan_uv_triangles = triangulate(check_faces(scan_uv_faces, len(scan_uv), "scan uv_faces"))
    points = np.asarray(points, dtype=np.float64)
    vertex_uv = _surface_uv(located.triangle, located.barycentric, scan_uv, scan_uv_triangles)
    triangles = layout.triangles
    whole = located.located[triangles].all(axis=1)
    options = _vertex_options(located, scan_uv, scan_uv_triangles)
    seam_corner = _on_seam_vertex(options, len(points))[triangles]
    jacobian = _uv_jacobians(np.maximum(located.triangle, 0), scan_vertices, scan_triangles,
                             scan_uv, scan_uv_triangles)[triangles]
    corner_points, corner_uv = points[triangles], vertex_uv[triangles]
    smooth = whole & _consistent(corner_points, corner_uv, jacobian, seam_corner, stretch,
                                 agreement)
    retry = np.flatnonzero(whole & ~smooth & seam_corner.any(axis=1) & ~seam_corner.all(axis=1))
    corner_uv[retry] = _seam_sides(corner_points[retry], corner_uv[retry], jacobian[retry],
                                   seam_corner[retry], triangles[retry], options)
    smooth[retry] = _consistent(corner_points[retry], corner_uv[retry], jacobian[retry],
                                seam_corner[retry], stretch, agreement)
    raster = layout.raster
    texel_triangle = np.maximum(raster.triangle, 0)
    texel_uv = interpolate(raster, np.where(smooth[:, None, None], corner_uv, np.nan))
    covered = raster.covered & smooth[texel_triangle]
    seam = raster.covered & whole[texel_triangle] & ~smooth[texel_triangle]
    if seam.any():
        seam_uv = _locate_texels(raster, seam, points, triangles, surface, scan_uv,
                                 scan_uv_triangles, max_distance, normals, normal_cos)
        texel_uv[seam] = seam_uv
        covered[seam] = np.isfinite(seam_uv).all(axis=1)
    texel_uv[~covered] = np.nan
    return texel_uv, covered


def _surface_uv(triangle, barycentric, scan_uv, scan_uv_triangles):
    """Texture coordinates (m, 2) of located points; NaN where not located."""
    uv = np.full((len(triangle), 2), np.nan)
    hit = triangle >= 0
    uv[hit] = np.einsum("mc,mcd->md", barycentric[hit], scan_uv[scan_uv_triangles[triangle[hit]]])
    return uv


def _vertex_options(located, scan_uv, scan_uv_triangles, tolerance=1e-9):
    """The scan coordinates of the scan vertex under each located point that lies on one.

    Returns
    -------
    start : ndarray, shape (m + 1,)
    options : ndarray, shape (k, 2)
        Point ``i``'s options are ``options[start[i]:start[i + 1]]``, one per
        corner of its scan vertex (none for points not on a vertex).
    """
    surface = located.surface
    hit = np.flatnonzero(located.located)
    corner = np.argmax(located.barycentric[hit], axis=1)
    at_vertex = located.barycentric[hit, corner] >= 1.0 - tolerance
    point, own = hit[at_vertex], located.triangle[hit[at_vertex]] * 3 + corner[at_vertex]
    row, other = gather(surface.start, surface.corners, surface.triangles.ravel()[own])
    start = np.searchsorted(point[row], np.arange(len(located.triangle) + 1))
    return start, scan_uv[scan_uv_triangles.ravel()[other]]


def _on_seam_vertex(options, n_points):
    """Points (m,) lying on a scan vertex that has several texture coordinates.

    Such a point (a reference vertex on a seam vertex or a pole of the scan)
    has one texture coordinate per side, and the one its closest triangle
    gave it may belong to another side than its reference triangles.
    ``options`` are those of :func:`_vertex_options`.
    """
    start, uv = options
    count = np.diff(start)
    first = np.repeat(start[:-1], count)
    point = np.repeat(np.arange(n_points), count)
    result = np.zeros(n_points, dtype=bool)
    result[point[(uv != uv[first]).any(axis=1)]] = True
    return result


def _seam_sides(corner_points, corner_uv, corner_jacobian, seam_corner, corner_vertex, options):
    """Corner coordinates (r, 3, 2) with the seam corners' put on the triangles' side.

    Each seam corner on a plain seam (a scan vertex with two coordinates,
    not a pole or a junction, whose map is degenerate) takes the option of
    its scan vertex (:func:`_vertex_options`) nearest to the prediction from
    the triangle's first corner not on a seam; the arrays are those of
    :func:`_consistent` for triangles with such a corner, ``corner_vertex``
    (r, 3) the points at their corners.
    """
    start, uv = options
    triangle, corner = np.nonzero(seam_corner)
    base = np.argmax(~seam_corner, axis=1)[triangle]
    predicted = corner_uv[triangle, base] + np.einsum(
        "kij,kj->ki", corner_jacobian[triangle, base],
        corner_points[triangle, corner] - corner_points[triangle, base])
    row, option = gather(start, np.arange(len(uv)), corner_vertex[triangle, corner])
    distinct = np.unique(np.column_stack([row, uv[option]]), axis=0)[:, 0].astype(np.int64)
    plain = np.bincount(distinct, minlength=len(triangle)) == 2
    miss = np.where(plain[row], np.linalg.norm(uv[option] - predicted[row], axis=1), np.inf)
    order = np.lexsort((miss, row))
    nearest = order[np.flatnonzero(np.diff(row[order], prepend=-1))]
    nearest = nearest[plain[row[nearest]]]
    result = corner_uv.copy()
    result[triangle[row[nearest]], corner[row[nearest]]] = uv[option[nearest]]
    return result


def _consistent(corner_points, corner_uv, corner_jacobian, seam_corner, stretch, agreement):
    """Triangles (t,) whose corner coordinates can be interpolated.

    ``corner_points`` (t, 3, 3) and ``corner_uv`` (t, 3, 2) are the corners'
    registered positions and scan coordinates, ``corner_jacobian`` (t, 3, 2, 3)
    the affine uv maps of the scan triangles under them, ``seam_corner``
    (t, 3) the corners on a scan vertex with several coordinates.

    For each corner in turn, the triangle's 3D edges from that corner are
    mapped through the affine uv map of the scan triangle under it. The uv
    edges must be at most ``stretch`` times the predicted lengths for every
    corner: lengths, not vectors, because on irregular scans neighbouring
    triangles' maps differ in direction far more than in scale, while a seam
    jump is many triangles long; every corner, so that a corner on a
    degenerate part of the map (a pole) cannot vouch for a jump. A triangle
    with a corner on a scan vertex with several coordinates (``seam_corner``)
    must moreover match, as vectors within ``agreement`` of the predicted
    length, the prediction from one of its other corners: the coordinate its
    closest triangle gave that corner may be another side's.
    """
    lengths_agree = np.ones(len(corner_points), dtype=bool)
    vouched = np.zeros(len(corner_points), dtype=bool)
    for corner in range(3):
        offsets = np.delete(corner_points, corner, axis=1) - corner_points[:, corner:corner + 1]
        predicted = np.einsum("tij,tcj->tci", corner_jacobian[:, corner], offsets)
        actual = np.delete(corner_uv, corner, axis=1) - corner_uv[:, corner:corner + 1]
        scale = np.linalg.norm(predicted, axis=2).max(axis=1)
        with np.errstate(invalid="ignore"):
            lengths_agree &= np.linalg.norm(actual, axis=2).max(axis=1) <= stretch * scale + 1e-12
            vectors_agree = np.linalg.norm(actual - predicted, axis=2).max(axis=1) \
                <= agreement * scale + 1e-12
        vouched |= ~seam_corner[:, corner] & vectors_agree
    return lengths_agree & (~seam_corner.any(axis=1) | vouched)


def _uv_jacobians(which, scan_vertices, scan_triangles, scan_uv, scan_uv_triangles):
    """Affine uv maps (k, 2, 3) of scan triangles ``which``: uv change per 3D step in the plane."""
    corners = scan_vertices[scan_triangles[which]]
    corner_uv = scan_uv[scan_uv_triangles[which]]
    edges = np.stack([corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]], axis=2)
    uv_edges = np.stack([corner_uv[:, 1] - corner_uv[:, 0], corner_uv[:, 2] - corner_uv[:, 0]],
                        axis=2)
    return np.einsum("tij,tjk->tik", uv_edges, pseudo_inverse(edges))


def _locate_texels(raster, texels, points, triangles, surface, scan_uv, scan_uv_triangles,
                   max_distance, normals, normal_cos):
    """Scan coordinates (m, 2) of the ``texels`` mask, each located on the scan on its own.

    The 3D point (and, with ``normals``, the normalised interpolated normal)
    of each texel on the registered surface is located with
    :meth:`~facemorph_addon.geometry.closest_points.SurfaceIndex.closest_points`.
    """
    index = np.flatnonzero(texels)
    owner = triangles[np.take(raster.triangle, index)]
    weights = np.take(raster.barycentric.reshape(-1, 3), index, axis=0)
    texel_points = np.einsum("mc,mcd->md", weights, points[owner])
    texel_normals = None
    if normals is not None:
        texel_normals = np.einsum("mc,mcd->md", weights, np.asarray(normals)[owner])
        texel_normals /= np.maximum(np.linalg.norm(texel_normals, axis=1, keepdims=True), 1e-300)
    triangle, barycentric, _ = surface.closest_points(texel_points, max_distance=max_distance,
                                                      normals=texel_normals,
                                                      normal_cos=normal_cos)
    return _surface_uv(triangle, barycentric, scan_uv, scan_uv_triangles)


def warp_texture(texel_uv, covered, image):
    """Warp the scan image onto the reference texture map (thesis 4.6).

    Parameters
    ----------
    texel_uv : array_like, shape (H, W, 2)
        Scan texture coordinate of each reference texel
        (:func:`scan_texture_coordinates`).
    covered : array_like of bool, shape (H, W)
        Texels to sample.
    image : array_like, shape (h, w[, C])
        The scan's texture image (Blender UV convention, row 0 at the top).

    Returns
    -------
    ndarray, shape (H, W, 3)
        Bilinear samples of the image; NaN outside ``covered``.
    """
    covered = np.asarray(covered, dtype=bool)
    index = np.flatnonzero(covered)  # flat indices: much faster than the mask here
    warped = np.full((covered.size, 3), np.nan)
    warped[index] = sample_texture(as_float_image(image),
                                   np.take(np.reshape(texel_uv, (-1, 2)), index, axis=0))
    return warped.reshape(covered.shape + (3,))


def vertex_colors_on_surface(located, scan_colors, scan_faces):
    """Scan vertex colours interpolated at located points (per-vertex colour scans).

    Parameters
    ----------
    located : SurfacePoints
    scan_colors : array_like, shape (s, C)
        Colours of the scan vertices.
    scan_faces : array_like, shape (g, 3) or (g, 4)

    Returns
    -------
    ndarray, shape (m, C)
        NaN for points not located.
    """
    scan_colors = np.asarray(scan_colors, dtype=np.float64)
    scan_triangles = triangulate(np.asarray(scan_faces, dtype=np.int64))
    colors = np.full((len(located.triangle), scan_colors.shape[1]), np.nan)
    hit = located.located
    colors[hit] = np.einsum("mc,mcd->md", located.barycentric[hit],
                            scan_colors[scan_triangles[located.triangle[hit]]])
    return colors


def vertex_color_texture(layout, colors):
    """Texture map from per-reference-vertex colours, interpolated in each triangle.

    Parameters
    ----------
    layout : UVLayout
    colors : array_like, shape (n, C)
        Colours of the reference vertices; NaN rows have no colour.

    Returns
    -------
    texture : ndarray, shape (H, W, C)
        NaN outside ``covered``.
    covered : ndarray, shape (H, W), bool
        Texels of triangles whose three corners have a colour.
    """
    colors = np.asarray(colors, dtype=np.float64)
    known = np.isfinite(colors).all(axis=1)
    raster = layout.raster
    covered = raster.covered & known[layout.triangles].all(axis=1)[np.maximum(raster.triangle, 0)]
    texture = interpolate(raster, np.nan_to_num(colors), layout.triangles)
    texture[~covered] = np.nan
    return texture, covered
