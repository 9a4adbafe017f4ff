"""A virtual range scanner: scans any triangle or quad mesh like a structured-light device.

Each view renders a depth image of the mesh with the z-buffer rasterizer
(:mod:`facemorph_addon.geometry.raster`), samples the exact surface point seen by
every pixel centre and triangulates the pixel grid: every 2x2 cell whose
three corners of a half-cell have depth and no depth jump above
``max_depth_jump`` gives a triangle. The result has its own topology,
occlusion holes, separate components per view (views overlap), Gaussian
noise along the view rays, cropping at the neck and the top of the head,
and a few hair-like outlier blobs floating near the head. Finally the scan is
rigidly moved to a random pose and expressed in random (or chosen) units.

Ground truth: every source vertex transformed like the scan
(``truth = scale * source @ rotation.T + translation``) and a visibility
flag. The noise-free samples lie exactly on the source surface, so visible
ground-truth points are at noise level from the scanned surface.

Internally all lengths are millimetres; settings are in millimetres.
"""

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry.mesh import check_faces, check_vertices, triangulate, vertex_normals
from ..geometry.raster import perspective_barycentric, rasterize

MILLIMETRES_PER_UNIT = {"mm": 1.0, "cm": 10.0, "m": 1000.0}

PROJECTIONS = ("orthographic", "pinhole")


@dataclass(frozen=True)
class ScannerOptions:
    """How the virtual scanner works; lengths in millimetres, angles in degrees.

    Attributes
    ----------
    views : tuple of (float, float)
        Camera (azimuth, elevation) around the mesh centre; azimuth 0 looks at
        the face from +Z, positive azimuth from the subject's left (+X).
    projection : {"orthographic", "pinhole"}
    pixel_pitch : float
        Pixel size on the surface (pinhole: at the mesh centre distance).
    camera_distance : float
        Distance of pinhole cameras from the mesh centre.
    noise_sigma : float
        Standard deviation of the noise along the view rays.
    max_depth_jump : float
        Largest depth difference within one grid triangle.
    crop : tuple of float
        Kept height range as fractions of the source's vertical (Y) extent.
    n_outliers : int
        Hair-like blobs added near the upper part of the head.
    outlier_radius : tuple of float
        Range of blob radii.
    outlier_gap : tuple of float
        Range of distances of the blobs from the surface.
    landmark_sigma : float
        Standard deviation of the landmark placement noise (each axis).
    max_rotation : float
        Largest angle of the random rotation (about a random axis).
    max_translation : float
        Largest offset of the random translation along each axis.
    units : str or None
        Units of the scan, ``"mm"``, ``"cm"`` or ``"m"``; None picks one at random.
    visibility_tolerance : float
        Largest depth difference between a source vertex and the scanned
        surface under it for the vertex to count as seen.
    """

    views: tuple = ((-50.0, 5.0), (0.0, 0.0), (50.0, 5.0))
    projection: str = "orthographic"
    pixel_pitch: float = 1.25
    camera_distance: float = 600.0
    noise_sigma: float = 0.15
    max_depth_jump: float = 3.0
    crop: tuple = (0.15, 0.85)
    n_outliers: int = 4
    outlier_radius: tuple = (4.0, 9.0)
    outlier_gap: tuple = (1.0, 5.0)
    landmark_sigma: float = 1.0
    max_rotation: float = 30.0
    max_translation: float = 100.0
    units: str = None
    visibility_tolerance: float = 0.5


@dataclass(frozen=True)
class VirtualScan:
    """A virtual range scan of a source mesh, in ``units``.

    Attributes
    ----------
    vertices : ndarray, shape (m, 3)
    faces : ndarray, shape (t, 3)
        Triangles, oriented towards the camera that saw them.
    truth : ndarray, shape (n_src, 3)
        Every source vertex in scan coordinates.
    visible : ndarray, shape (n_src,) bool
        The source vertex is seen by at least one view and not cropped.
    landmarks : dict of str to ndarray (3,)
        Landmark positions with placement noise, in scan coordinates.
    units : str
    rotation : ndarray, shape (3, 3)
    translation : ndarray, shape (3,)
        In scan units.
    scale : float
        Source units to scan units: ``truth = scale * source @ rotation.T + translation``.
    view : ndarray, shape (m,) int
        Index of the view that measured each scan vertex.
    outlier : ndarray, shape (m,) bool
        Scan vertices measured on an outlier blob rather than on the source.
    """

    vertices: np.ndarray
    faces: np.ndarray
    truth: np.ndarray
    visible: np.ndarray
    landmarks: dict
    units: str
    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    view: np.ndarray
    outlier: np.ndarray


@dataclass(frozen=True)
class Camera:
    """A view: orthonormal frame, projection and image size.

    ``forward`` points from the mesh towards the camera; image x runs along
    ``right`` and image y down along ``-up``.
    """

    right: np.ndarray
    up: np.ndarray
    forward: np.ndarray
    centre: np.ndarray
    origin: np.ndarray
    pitch: float
    focal: float
    shape: tuple
    pinhole: bool

    def project(self, points):
        """Pixel coordinates (n, 2) and depth (n,) (distance along ``-forward``)."""
        relative = points - self.centre
        depth = -relative @ self.forward
        x, y = relative @ self.right, relative @ self.up
        if self.pinhole:
            x, y = self.focal * x / depth, self.focal * y / depth
        else:
            x, y = x / self.pitch, y / self.pitch
        return np.stack([x - self.origin[0], self.origin[1] - y], axis=1), depth

    def rays(self, points):
        """Unit viewing directions (n, 3) from the camera to ``points``."""
        if not self.pinhole:
            return np.broadcast_to(-self.forward, points.shape)
        direction = points - self.centre
        return direction / np.linalg.norm(direction, axis=1, keepdims=True)


@dataclass(frozen=True)
class DepthView:
    """One rendered view: surface points per pixel and the grid triangles."""

    camera: Camera
    points: np.ndarray
    depth: np.ndarray
    outlier: np.ndarray
    cells: np.ndarray


def virtual_scan(vertices, faces, landmarks=None, settings=ScannerOptions(), seed=0,
                 source_units="mm"):
    """Scan a mesh with a virtual range scanner.

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
        Source mesh, Y up, face towards +Z, in ``source_units``.
    faces : array_like, shape (f, 3) or (f, 4)
        Triangles or quads (-1 padded).
    landmarks : dict of str to int, optional
        Source vertex index of each landmark to place on the scan.
    settings : ScannerOptions
    seed : int
        Seed of every random choice; equal seeds give identical scans.
    source_units : {"mm", "cm", "m"}

    Returns
    -------
    VirtualScan
    """
    if settings.projection not in PROJECTIONS:
        raise ValueError(f"projection must be one of {PROJECTIONS}, got {settings.projection!r}")
    rng = np.random.default_rng(seed)
    to_mm = MILLIMETRES_PER_UNIT[source_units]
    source = check_vertices(vertices, "source") * to_mm
    triangles = triangulate(check_faces(faces, len(source), "source"))
    blob_vertices, blob_triangles = outlier_blobs(rng, source, triangles, settings)
    scene = np.concatenate([source, blob_vertices])
    scene_triangles = np.concatenate([triangles, blob_triangles + len(source)])
    is_blob = np.arange(len(scene_triangles)) >= len(triangles)
    keep_y = _crop_range(source, settings.crop)
    target = 0.5 * (source.min(axis=0) + source.max(axis=0))
    views = [_scan_view(_camera(view, target, scene, settings), scene, scene_triangles, is_blob,
                        keep_y, settings.max_depth_jump) for view in settings.views]
    visible = np.zeros(len(source), dtype=bool)
    for view in views:
        visible |= _seen(view, source, settings.visibility_tolerance)
    visible &= (source[:, 1] >= keep_y[0]) & (source[:, 1] <= keep_y[1])
    scan_mm, scan_faces, view_index, outlier = _merge_views(rng, views, settings.noise_sigma)
    return _posed_scan(rng, scan_mm, scan_faces, source, visible, landmarks, view_index,
                       outlier, to_mm, settings)


def outlier_blobs(rng, vertices, triangles, settings, rings=4, spokes=12):
    """Small bumpy discs floating near the upper front of a mesh (hair-like outliers).

    Parameters
    ----------
    rng : numpy.random.Generator
    vertices : ndarray, shape (n, 3)
        Mesh in mm.
    triangles : ndarray, shape (t, 3)
    settings : ScannerOptions
    rings, spokes : int
        Resolution of each disc.

    Returns
    -------
    blob_vertices : ndarray, shape (b, 3)
    blob_triangles : ndarray, shape (c, 3)
        Indices into ``blob_vertices``.
    """
    normals = vertex_normals(vertices, triangles)
    low, high = _crop_range(vertices, settings.crop)
    upper = vertices[:, 1] > low + 0.7 * (high - low)
    candidates = np.flatnonzero(upper & (vertices[:, 1] < high) & (normals[:, 2] > 0.3))
    if settings.n_outliers == 0 or len(candidates) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    disc, disc_triangles = _disc(rings, spokes)
    parts = []
    for anchor in rng.choice(candidates, size=settings.n_outliers):
        radius = rng.uniform(*settings.outlier_radius)
        gap = rng.uniform(*settings.outlier_gap)
        bumps = rng.uniform(0.5, 2.0, size=len(disc)) * np.hypot(disc[:, 0], disc[:, 1])
        normal = normals[anchor]
        u, v = _perpendicular_frame(normal)
        centre = vertices[anchor] + gap * normal
        parts.append(centre + radius * (disc[:, :1] * u + disc[:, 1:] * v)
                     + (bumps * radius * 0.25)[:, None] * normal)
    count = len(disc)
    blob_triangles = np.concatenate([disc_triangles + i * count for i in range(len(parts))])
    return np.concatenate(parts), blob_triangles


def _disc(rings, spokes):
    """Unit disc grid: centre plus ``rings`` rings of ``spokes`` points; (p, 2) and triangles."""
    radius = np.repeat(np.arange(1, rings + 1) / rings, spokes)
    angle = np.tile(2 * np.pi * np.arange(spokes) / spokes, rings)
    points = np.concatenate([[[0.0, 0.0]], np.stack([radius * np.cos(angle),
                                                     radius * np.sin(angle)], axis=1)])
    index = lambda ring, spoke: 1 + ring * spokes + spoke % spokes
    s = np.arange(spokes)
    fan = np.stack([np.zeros(spokes, dtype=np.int64), index(0, s), index(0, s + 1)], axis=1)
    ring, spoke = np.divmod(np.arange((rings - 1) * spokes), spokes)
    a, b = index(ring, spoke), index(ring, spoke + 1)
    c, d = index(ring + 1, spoke + 1), index(ring + 1, spoke)
    quads = np.concatenate([np.stack([a, d, c], axis=1), np.stack([a, c, b], axis=1)])
    return points, np.concatenate([fan, quads])


def _perpendicular_frame(normal):
    """Two unit vectors spanning the plane orthogonal to ``normal``."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(normal, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(normal, u)


def _crop_range(vertices, crop):
    """Kept (low, high) heights in mm from fractions of the vertical extent."""
    bottom, top = vertices[:, 1].min(), vertices[:, 1].max()
    return bottom + crop[0] * (top - bottom), bottom + crop[1] * (top - bottom)


def _camera(view, target, scene, settings):
    """Camera looking at ``target`` from (azimuth, elevation), framing the whole scene."""
    azimuth, elevation = np.radians(view)
    forward = np.array([np.sin(azimuth) * np.cos(elevation), np.sin(elevation),
                        np.cos(azimuth) * np.cos(elevation)])
    right = np.cross([0.0, 1.0, 0.0], forward)
    right /= np.linalg.norm(right)
    up = np.cross(forward, right)
    pinhole = settings.projection == "pinhole"
    centre = target + settings.camera_distance * forward
    focal = settings.camera_distance / settings.pixel_pitch
    draft = Camera(right, up, forward, centre, np.zeros(2), settings.pixel_pitch, focal, (0, 0),
                   pinhole)
    xy, _ = draft.project(scene)
    low = np.floor(xy.min(axis=0)) - 2
    high = np.ceil(xy.max(axis=0)) + 2
    shape = (int(high[1] - low[1]), int(high[0] - low[0]))
    origin = np.array([low[0], -low[1]])
    return Camera(right, up, forward, centre, origin, settings.pixel_pitch, focal, shape, pinhole)


def _scan_view(camera, scene, triangles, is_blob, keep_y, max_depth_jump):
    """Render one view and triangulate its pixel grid."""
    xy, depth = camera.project(scene)
    corners = xy[triangles]
    if camera.pinhole:
        raster = rasterize(corners, 1.0 / depth[triangles], camera.shape, keep="outermost")
        weights = perspective_barycentric(raster, depth[triangles])
    else:
        raster = rasterize(corners, depth[triangles], camera.shape, keep="nearest")
        weights = raster.barycentric
    covered = raster.covered
    seen = raster.triangle[covered]
    points = np.full(camera.shape + (3,), np.nan)
    points[covered] = np.einsum("pc,pcd->pd", weights[covered], scene[triangles[seen]])
    covered &= (points[..., 1] >= keep_y[0]) & (points[..., 1] <= keep_y[1])
    pixel_depth = np.where(covered, -(points - camera.centre) @ camera.forward, np.nan)
    outlier = np.zeros(camera.shape, dtype=bool)
    outlier[raster.covered] = is_blob[seen]
    return DepthView(camera, points, pixel_depth, outlier, _grid_cells(pixel_depth, max_depth_jump))


def _grid_cells(depth, max_depth_jump):
    """Usable half-cells (H-1, W-1, 2) of the pixel grid.

    Half-cell 0 joins pixels (r, c), (r+1, c), (r, c+1); half-cell 1 joins
    (r, c+1), (r+1, c), (r+1, c+1). A half-cell is usable when its three
    pixels have depth within ``max_depth_jump`` of each other.
    """
    d00, d01 = depth[:-1, :-1], depth[:-1, 1:]
    d10, d11 = depth[1:, :-1], depth[1:, 1:]
    halves = [np.stack([d00, d10, d01]), np.stack([d01, d10, d11])]
    with np.errstate(invalid="ignore"):
        usable = [np.isfinite(h).all(axis=0) & (np.ptp(h, axis=0) <= max_depth_jump)
                  for h in halves]
    return np.stack(usable, axis=-1)


def _seen(view, source, tolerance):
    """Source vertices (n,) lying on this view's triangulated surface within ``tolerance``."""
    xy, depth = view.camera.project(source)
    column = np.floor(xy[:, 0] - 0.5).astype(np.int64)
    row = np.floor(xy[:, 1] - 0.5).astype(np.int64)
    height, width = view.depth.shape
    inside = (column >= 0) & (column < width - 1) & (row >= 0) & (row < height - 1)
    column, row = np.where(inside, column, 0), np.where(inside, row, 0)
    fx, fy = xy[:, 0] - 0.5 - column, xy[:, 1] - 0.5 - row
    second = fx + fy > 1.0
    usable = inside & view.cells[row, column, second.astype(np.int64)]
    d00, d01 = view.depth[row, column], view.depth[row, column + 1]
    d10, d11 = view.depth[row + 1, column], view.depth[row + 1, column + 1]
    first_depth = d00 + fx * (d01 - d00) + fy * (d10 - d00)
    second_depth = d11 + (1 - fx) * (d10 - d11) + (1 - fy) * (d01 - d11)
    surface = np.where(second, second_depth, first_depth)
    with np.errstate(invalid="ignore"):
        return usable & (np.abs(surface - depth) <= tolerance)


def _merge_views(rng, views, noise_sigma):
    """Noisy vertices (mm), triangles, view index and outlier flag of all views."""
    vertices, faces, view_index, outlier = [], [], [], []
    offset = 0
    for index, view in enumerate(views):
        pixels, triangles = _view_triangles(view.cells, view.depth.shape)
        points = view.points.reshape(-1, 3)[pixels]
        noise = rng.normal(0.0, noise_sigma, size=len(points))
        vertices.append(points + noise[:, None] * view.camera.rays(points))
        faces.append(triangles + offset)
        view_index.append(np.full(len(points), index))
        outlier.append(view.outlier.reshape(-1)[pixels])
        offset += len(points)
    return (np.concatenate(vertices), np.concatenate(faces), np.concatenate(view_index),
            np.concatenate(outlier))


def _view_triangles(cells, shape):
    """Pixels used by usable half-cells and the triangles over them.

    Returns
    -------
    pixels : ndarray, shape (p,)
        Flat pixel indices of the scan vertices of this view.
    triangles : ndarray, shape (t, 3)
        Indices into ``pixels``, oriented towards the camera.
    """
    width = shape[1]
    row, column = np.meshgrid(np.arange(shape[0] - 1), np.arange(width - 1), indexing="ij")
    p00 = row * width + column
    p01, p10, p11 = p00 + 1, p00 + width, p00 + width + 1
    first = np.stack([p00, p10, p01], axis=-1)[cells[..., 0]]
    second = np.stack([p01, p10, p11], axis=-1)[cells[..., 1]]
    flat = np.concatenate([first, second])
    pixels, triangles = np.unique(flat, return_inverse=True)
    return pixels, triangles.reshape(-1, 3)


def _posed_scan(rng, scan_mm, scan_faces, source, visible, landmarks, view_index, outlier,
                to_mm, settings):
    """Apply a random rigid pose and units; place noisy landmarks."""
    units = settings.units or str(rng.choice(sorted(MILLIMETRES_PER_UNIT)))
    if units not in MILLIMETRES_PER_UNIT:
        raise ValueError(f"units must be one of {sorted(MILLIMETRES_PER_UNIT)}, got {units!r}")
    axis = rng.normal(size=3)
    angle = np.radians(rng.uniform(0.0, settings.max_rotation))
    rotation = Rotation.from_rotvec(angle * axis / np.linalg.norm(axis)).as_matrix()
    translation_mm = rng.uniform(-settings.max_translation, settings.max_translation, size=3)
    per_mm = 1.0 / MILLIMETRES_PER_UNIT[units]
    pose = lambda points_mm: per_mm * (points_mm @ rotation.T + translation_mm)
    truth = pose(source)
    placed = {}
    for name, index in (landmarks or {}).items():
        noise = rng.normal(0.0, settings.landmark_sigma, size=3)
        placed[name] = pose(source[index] + noise)
    return VirtualScan(vertices=pose(scan_mm), faces=scan_faces, truth=truth, visible=visible,
                       landmarks=placed, units=units, rotation=rotation,
                       translation=per_mm * translation_mm, scale=per_mm * to_mm,
                       view=view_index, outlier=outlier)
