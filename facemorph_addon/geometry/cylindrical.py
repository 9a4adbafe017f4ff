"""Cylindrical projection of a mesh to a 2D image (thesis section 4.2.1, fig. 4.2).

A :class:`CylinderFrame` is built once from the *reference* head: a local
frame whose ``y`` axis is the cylinder axis (the head's up direction) and
whose ``z`` axis points out of the face, an angle range, a height range and an
image size chosen from the reference's vertex spacing. A point with local
coordinates ``(x, y, z)`` has the cylindrical coordinates

    phi = arctan2(x, z)       (0 straight ahead, the thesis's phi - pi)
    h   = y
    rho = sqrt(x^2 + z^2)

and lies at the image position ``column = W (phi - phi_min) / (phi_max - phi_min)``,
``row = H (h_max - h) / (h_max - h_min)`` (the thesis's ``(u, v)`` with
``k = H / (h_max - h_min)``), with pixel centres at integer + 0.5 as in
:mod:`facemorph_addon.geometry.raster`. ``(column, row, rho)`` maps back to 3D exactly
(:meth:`CylinderFrame.from_image`).

:func:`project` rasterizes a mesh with the real z-buffer rasterizer keeping
the *outermost* surface (largest ``rho``) per pixel, and stores per pixel the
interpolated surface point, ``rho``, the normal of eq. 4.9, and optionally
per-vertex colours and texture coordinates. Pixels whose centre is not inside
a triangle are void: holes are never bridged.

Lengths are in the units of the vertices given (the frame's units).
"""

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from .mesh import face_normals, triangulate, unique_edges, vertex_normals
from .raster import interpolate, rasterize

DEFAULT_PIXELS_PER_EDGE = 2.5
"""Image pixels per median reference edge length."""

DEFAULT_NORMAL_SMOOTHING = 1.0
"""Gaussian smoothing (pixels) of the point image before the normals are computed."""

MAX_REGION_ANGLE = 0.75 * np.pi
"""Largest angle from straight ahead at which the axis sees a point of the reference region."""

MAX_IMAGE_SIDE = 640
"""Largest image side chosen by :func:`cylinder_frame`, bounding time and memory."""


class ProjectionError(ValueError):
    """Raised when a frame or a projection cannot be built; the message says why."""


@dataclass(frozen=True)
class CylinderFrame:
    """A cylinder and the image grid on it.

    Attributes
    ----------
    origin : ndarray, shape (3,)
        A point on the cylinder axis, in mesh units.
    rotation : ndarray, shape (3, 3)
        Rows are the local ``x`` (side), ``y`` (axis, up) and ``z`` (forward)
        unit vectors: ``local = rotation @ (p - origin)``.
    phi_range : tuple of float
        ``(phi_min, phi_max)`` in radians, within ``(-pi, pi)``.
    height_range : tuple of float
        ``(h_min, h_max)`` along the axis, in mesh units.
    shape : tuple of int
        Image shape ``(H, W)``.
    """

    origin: np.ndarray
    rotation: np.ndarray
    phi_range: tuple
    height_range: tuple
    shape: tuple

    def to_local(self, points):
        """Local coordinates (m, 3) of points (m, 3) given in mesh coordinates."""
        return (np.asarray(points, dtype=np.float64) - self.origin) @ self.rotation.T

    def from_local(self, local):
        """Mesh coordinates (m, 3) of local coordinates (m, 3)."""
        return np.asarray(local, dtype=np.float64) @ self.rotation + self.origin

    def to_image(self, points):
        """Image positions and radii of points (m, 3).

        Returns
        -------
        xy : ndarray, shape (m, 2)
            ``(column, row)`` in pixel units (pixel centres at integer + 0.5).
        rho : ndarray, shape (m,)
            Distance from the axis, mesh units.
        """
        local = self.to_local(points)
        phi = np.arctan2(local[:, 0], local[:, 2])
        rho = np.hypot(local[:, 0], local[:, 2])
        (phi_min, phi_max), (h_min, h_max) = self.phi_range, self.height_range
        height, width = self.shape
        column = width * (phi - phi_min) / (phi_max - phi_min)
        row = height * (h_max - local[:, 1]) / (h_max - h_min)
        return np.stack([column, row], axis=1), rho

    def from_image(self, xy, rho):
        """Points (m, 3) in mesh coordinates at image positions ``xy`` (m, 2) and radii ``rho`` (m,)."""
        xy = np.asarray(xy, dtype=np.float64)
        rho = np.asarray(rho, dtype=np.float64)
        (phi_min, phi_max), (h_min, h_max) = self.phi_range, self.height_range
        height, width = self.shape
        phi = phi_min + xy[:, 0] / width * (phi_max - phi_min)
        h = h_max - xy[:, 1] / height * (h_max - h_min)
        local = np.stack([rho * np.sin(phi), h, rho * np.cos(phi)], axis=1)
        return self.from_local(local)

    def radial_directions(self, points):
        """Unit vectors (m, 3) from the axis towards each point, perpendicular to it."""
        local = self.to_local(points)
        local[:, 1] = 0.0
        length = np.linalg.norm(local, axis=1, keepdims=True)
        radial = np.divide(local, length, out=np.zeros_like(local), where=length > 0)
        return radial @ self.rotation

    @property
    def pixel_size(self):
        """Height of one pixel along the axis, in mesh units."""
        return (self.height_range[1] - self.height_range[0]) / self.shape[0]


def cylinder_frame(vertices, faces, mask=None, *, up=None, pixels_per_edge=DEFAULT_PIXELS_PER_EDGE,
                   margin=0.15, max_side=MAX_IMAGE_SIDE):
    """The cylinder frame of a reference head (thesis 4.2.1).

    The forward direction is the area-weighted mean normal of the face
    region, the axis is ``up`` made perpendicular to it, and the axis passes
    through the centre of the least-squares circle through the region's
    vertices seen along the axis (the head's centre of curvature); a face too
    flat for a circle gets an axis one face width behind its centroid.

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
        Reference vertices, in its units.
    faces : array_like, shape (f, 3) or (f, 4)
        Reference faces, oriented outwards.
    mask : array_like, shape (n,), bool, optional
        The face region the image must cover; all vertices by default.
    up : array_like, shape (3,), optional
        The head's up direction; the reference's ``+y`` by default.
    pixels_per_edge : float
        Image resolution: pixels per median edge length of the region.
    margin : float
        Extra angle and height around the region, as a fraction of its extent.
    max_side : int
        Cap on each image side, in pixels.

    Returns
    -------
    CylinderFrame

    Raises
    ------
    ProjectionError
        If the region is empty or has no area, or ``up`` is parallel to its normal.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    mask = np.ones(len(vertices), dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    triangles = triangulate(faces)
    inside = mask[triangles].all(axis=1)
    if not inside.any():
        raise ProjectionError("the face region of the reference has no triangles")
    rotation = _axes(vertices, triangles[inside], up)
    points = vertices[mask]
    origin = _axis_point(points, rotation)
    provisional = CylinderFrame(origin, rotation, (-np.pi, np.pi), (-1.0, 1.0), (1, 1))
    local = provisional.to_local(points)
    phi = np.arctan2(local[:, 0], local[:, 2])
    rho = np.hypot(local[:, 0], local[:, 2])
    phi_range = _padded_range(phi, margin, (-np.pi + 1e-6, np.pi - 1e-6))
    height_range = _padded_range(local[:, 1], margin, (-np.inf, np.inf))
    edges = unique_edges(_region_faces(faces, mask))
    spacing = float(np.median(np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)))
    pixel = spacing / pixels_per_edge
    width = (phi_range[1] - phi_range[0]) * float(np.median(rho)) / pixel
    height = (height_range[1] - height_range[0]) / pixel
    scale = min(1.0, max_side / max(width, height))
    shape = (max(8, int(np.ceil(height * scale))), max(8, int(np.ceil(width * scale))))
    return CylinderFrame(origin, rotation, phi_range, height_range, shape)


def _region_faces(faces, mask):
    """Polygons (quads or padded triangles) whose corners are all in ``mask``."""
    faces = np.asarray(faces, dtype=np.int64)
    corners = np.where(faces >= 0, faces, faces[:, :1])
    return faces[mask[corners].all(axis=1)]


def _axes(vertices, triangles, up):
    """Rows side, up, forward of the frame from the mean normal and the up direction."""
    forward = face_normals(vertices, triangles).sum(axis=0)
    if not np.linalg.norm(forward) > 0:
        raise ProjectionError("the face region of the reference has no area")
    forward /= np.linalg.norm(forward)
    up = np.array([0.0, 1.0, 0.0]) if up is None else np.asarray(up, dtype=np.float64)
    up = up - forward * (up @ forward)
    if np.linalg.norm(up) < 1e-6:
        raise ProjectionError("the up direction is parallel to the face's mean normal")
    up /= np.linalg.norm(up)
    return np.stack([np.cross(up, forward), up, forward])


def _axis_point(points, rotation, max_angle=MAX_REGION_ANGLE):
    """A point on the cylinder axis, behind the region seen along the axis.

    Starts from the centre of the least-squares circle through the points
    (the head's centre of curvature) and moves it backwards, by bisection,
    until every point is within ``max_angle`` radians of straight ahead.
    """
    centroid = points.mean(axis=0)
    local = (points - centroid) @ rotation.T
    x, z = local[:, 0], local[:, 2]
    system = np.stack([x, z, np.ones_like(x)], axis=1)
    solution, *_ = np.linalg.lstsq(system, x ** 2 + z ** 2, rcond=None)
    centre_x = float(np.clip(solution[0] / 2.0, x.min(), x.max()))
    depth = max(np.ptp(x), np.ptp(z))
    front, back = min(solution[1] / 2.0, z.max()), z.min() - depth

    def within(centre_z):
        return np.abs(np.arctan2(x - centre_x, z - centre_z)).max() <= max_angle

    if not within(front):
        for _ in range(40):
            middle = 0.5 * (front + back)
            front, back = (front, middle) if within(middle) else (middle, back)
        front = back
    return centroid + np.array([centre_x, 0.0, front]) @ rotation


def _padded_range(values, margin, limits):
    """``(low, high)`` of ``values`` widened by ``margin`` of their extent, clipped to ``limits``."""
    low, high = float(values.min()), float(values.max())
    pad = margin * max(high - low, 1e-12)
    return max(low - pad, limits[0]), min(high + pad, limits[1])


@dataclass(frozen=True)
class Projection:
    """A mesh rasterized on a :class:`CylinderFrame` (the thesis's structure ``I``).

    Attributes
    ----------
    frame : CylinderFrame
    void : ndarray, shape (H, W), bool
        True where no triangle covers the pixel centre, and on the image's
        two outermost pixel rows and columns.
    points : ndarray, shape (H, W, 3)
        Surface point seen in each pixel (outermost surface), NaN in voids.
    rho : ndarray, shape (H, W)
        Distance of that point from the axis, NaN in voids.
    normals : ndarray, shape (H, W, 3)
        Unit outward normals (eq. 4.9 from finite differences of ``points``;
        interpolated vertex normals where a neighbour is void), NaN in voids.
    facing : ndarray, shape (H, W)
        Cosine between the normal and the outward radial direction, NaN in voids.
    triangle : ndarray, shape (H, W), int64
        Index into ``triangulate(faces)`` of the triangle seen, -1 in voids.
    colors : ndarray, shape (H, W, C) or None
        Interpolated per-vertex colours.
    uv : ndarray, shape (H, W, 2) or None
        Interpolated texture coordinates.
    """

    frame: CylinderFrame
    void: np.ndarray
    points: np.ndarray
    rho: np.ndarray
    normals: np.ndarray
    facing: np.ndarray
    triangle: np.ndarray
    colors: np.ndarray = None
    uv: np.ndarray = None

    def sample(self, image, xy):
        """Bilinear samples of an (H, W[, C]) image at image positions ``xy`` (m, 2).

        Returns
        -------
        values : ndarray, shape (m[, C])
            NaN where ``valid`` is False.
        valid : ndarray, shape (m,), bool
            The position is inside the image and its four neighbouring pixel
            centres are all non-void, so no value is blended across a hole.
        """
        return sample_image(image, self.void, xy)

    def outermost(self, vertices, tolerance=None):
        """Which vertices (m, 3) of the rasterized mesh its own image shows, not hidden behind it.

        A vertex is shown when its image position has data and its distance
        from the axis is at least the outermost surface's there minus
        ``tolerance`` (one pixel size by default). Only such a vertex can see
        the scan point along its projection ray; the others (inner eyelids,
        inner lips, under the chin) lie behind the surface the image shows.

        Returns
        -------
        shown : ndarray, shape (m,), bool
        seen : ndarray, shape (m,), bool
            The image has data at the vertex's position.
        """
        tolerance = self.frame.pixel_size if tolerance is None else tolerance
        xy, rho = self.frame.to_image(np.asarray(vertices, dtype=np.float64))
        outermost, seen = self.sample(self.rho, xy)
        return seen & (rho >= outermost - tolerance), seen


def sample_image(image, void, xy):
    """Bilinear samples of ``image`` (H, W[, C]) at ``xy`` (m, 2) not blended across ``void``.

    See :meth:`Projection.sample`.
    """
    image = np.asarray(image, dtype=np.float64)
    xy = np.asarray(xy, dtype=np.float64)
    coordinates = np.stack([xy[:, 1] - 0.5, xy[:, 0] - 0.5])
    data = (~void).astype(np.float64)
    inside = ndimage.map_coordinates(data, coordinates, order=1, mode="constant", cval=0.0)
    valid = np.isfinite(xy).all(axis=1) & (inside > 1.0 - 1e-9)
    filled = np.where(void[..., None] if image.ndim == 3 else void, 0.0, image)
    channels = filled[..., None] if image.ndim == 2 else filled
    values = np.stack([ndimage.map_coordinates(channels[..., k], coordinates, order=1,
                                               mode="nearest") for k in range(channels.shape[-1])],
                      axis=-1)
    values[~valid] = np.nan
    return (values[:, 0] if image.ndim == 2 else values), valid


def project(frame, vertices, faces, colors=None, uv=None, uv_faces=None,
            normal_smoothing=DEFAULT_NORMAL_SMOOTHING):
    """Rasterize a mesh onto the cylinder image, keeping the outermost surface.

    Parameters
    ----------
    frame : CylinderFrame
    vertices : array_like, shape (n, 3)
        In the frame's units and coordinates.
    faces : array_like, shape (f, 3) or (f, 4)
    colors : array_like, shape (n, C), optional
        Per-vertex colours (any channels, e.g. RGB in [0, 1]).
    uv : array_like, shape (n, 2) or (u, 2), optional
        Per-vertex texture coordinates, or indexed by ``uv_faces``.
    uv_faces : array_like, shape like ``faces``, optional
        Per-corner indices into ``uv``.
    normal_smoothing : float
        Standard deviation, in pixels, of the void-aware Gaussian smoothing
        of the point image before its derivatives are taken for the normals
        (scanner noise would otherwise dominate them); 0 disables it.

    Returns
    -------
    Projection
        Triangles crossing the seam behind the axis (``phi = +-pi``) are not
        drawn. The normals face away from the axis on most of the image: a
        mesh wound the other way (inward normals) gets its normals flipped.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = triangulate(faces)
    xy, rho = frame.to_image(vertices)
    corners = xy[triangles]
    seam = np.ptp(corners[:, :, 0], axis=1) > frame.shape[1] * np.pi / (
        frame.phi_range[1] - frame.phi_range[0])
    corners = np.where(seam[:, None, None], np.nan, corners)
    raster = rasterize(corners, rho[triangles], frame.shape, keep="outermost")
    void = ~raster.covered | _image_border(frame.shape)
    points = np.where(void[..., None], np.nan, interpolate(raster, vertices, triangles))
    smoothed = _smoothed(points, void, normal_smoothing)
    normals = _image_normals(smoothed, interpolate(raster, vertex_normals(vertices, faces), triangles))
    facing = np.full(frame.shape, np.nan)
    normals[~void], facing[~void] = orient_outward(frame, points[~void], normals[~void])
    triangle_image = np.where(void, -1, raster.triangle)
    rho_image = np.where(void, np.nan, np.linalg.norm(frame.to_local(points.reshape(-1, 3))[:, [0, 2]],
                                                      axis=1).reshape(void.shape))
    color_image = None if colors is None else _voided(interpolate(raster, colors, triangles), void)
    uv_image = None if uv is None else _voided(_uv_image(raster, uv, triangles, uv_faces), void)
    return Projection(frame, void, points, rho_image, normals, facing, triangle_image,
                      color_image, uv_image)


def orient_outward(frame, points, normals):
    """Unit normals (m, 3) at ``points`` (m, 3), all flipped when most of them face the axis.

    Returns the normals and their cosines (m,) with the outward radial
    direction: a mesh wound the other way (inward normals) is oriented
    like any other.
    """
    facing = np.einsum("mc,mc->m", normals, frame.radial_directions(points))
    if len(facing) and np.nanmedian(facing) < 0:
        return -normals, -facing
    return normals, facing


def _image_border(shape, width=2):
    """Mask (H, W) of the outermost ``width`` pixels: surfaces cut by the image edge end there.

    Marking them void gives the image edge the same treatment as a hole border.
    """
    border = np.ones(shape, dtype=bool)
    border[width:-width, width:-width] = False
    return border


def _smoothed(points, void, sigma):
    """Void-aware (normalised) Gaussian smoothing of an (H, W, 3) point image; voids stay NaN."""
    if sigma <= 0:
        return points
    weight = ndimage.gaussian_filter((~void).astype(np.float64), sigma, mode="constant")
    filled = np.where(void[..., None], 0.0, points)
    total = np.stack([ndimage.gaussian_filter(filled[..., k], sigma, mode="constant")
                      for k in range(3)], axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(void[..., None], np.nan, total / weight[..., None])


def _voided(image, void):
    """``image`` (H, W, C) with NaN in the void pixels."""
    return np.where(void[..., None], np.nan, image)


def _uv_image(raster, uv, triangles, uv_faces):
    """Texture-coordinate image from per-vertex or per-corner texture coordinates."""
    uv = np.asarray(uv, dtype=np.float64)
    if uv_faces is None:
        return interpolate(raster, uv, triangles)
    return interpolate(raster, uv[triangulate(uv_faces)])


def _image_normals(points, fallback):
    """Unit normals of eq. 4.9 from the point image, oriented like ``fallback`` where defined.

    ``a = ds/du`` (columns) and ``b = ds/dv`` (rows) by central differences;
    the normal is ``(a x b) / |a x b|`` up to orientation. Pixels with a void
    neighbour take the normalised ``fallback`` (interpolated vertex normals).
    """
    along_rows, along_columns = np.gradient(points, axis=(0, 1))
    normal = np.cross(along_columns, along_rows)
    length = np.linalg.norm(normal, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        fallback = fallback / np.linalg.norm(fallback, axis=-1, keepdims=True)
    good = np.isfinite(length[..., 0]) & (length[..., 0] > 0)
    normal = np.divide(normal, length, out=np.full_like(normal, np.nan), where=good[..., None])
    flip = np.einsum("hwc,hwc->hw", np.nan_to_num(normal), np.nan_to_num(fallback)) < 0
    normal[flip] *= -1.0
    return np.where(good[..., None], normal, fallback)
