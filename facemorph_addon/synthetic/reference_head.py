"""The procedural reference head, closed- and open-mouth, with landmarks and regions.

Like the two hand-designed reference heads of the thesis (section 4.7), the
two variants share one topology: the open-mouth head is the closed one with
the jaw turned down (:mod:`facemorph_addon.synthetic.jaw`), which opens the
lip slit onto the mouth pocket.

Units are millimetres; Y is up, the face looks along +Z and X points to the
subject's left (as in ICT-FaceKit). The head is about 149 mm wide above the
ears (173 mm with the ears), 198 mm long and 228 mm from chin to crown; the
neck is open at the bottom.
"""

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from .head_grid import elevation_tangents, head_grid, ray_directions
from .head_shape import HeadShape, base_radii, feature_offsets
from .jaw import JAW_OPEN_ANGLE, jaw_weights, open_jaw

POCKET_DEPTH = 32.0
"""Depth (mm) of the mouth pocket behind the lips."""

POCKET_HALF_HEIGHT = 11.0
"""Half height (mm) of the mouth pocket at its back wall."""

MOUTHS = ("closed", "open")


@dataclass(frozen=True)
class ReferenceHead:
    """A reference head mesh with its annotations.

    Attributes
    ----------
    vertices : ndarray, shape (n, 3)
        Positions in ``units``.
    faces : ndarray, shape (f, 4)
        Quads and triangles (-1 padded), oriented outwards.
    uv : ndarray, shape (u, 2)
        Texture coordinates in [0, 1].
    uv_faces : ndarray, shape (f, 4)
        Indices into ``uv`` per face corner, -1 padded like ``faces``.
    landmarks : dict of str to int
        Vertex index of each named landmark.
    regions : dict of str to ndarray, shape (n,) bool
        ``face``, ``eyes``, ``mouth_interior``, ``scalp`` and ``neck``
        partition the vertices; ``nose`` and ``lips`` are parts of ``face``.
    units : str
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    uv_faces: np.ndarray
    landmarks: dict
    regions: dict
    units: str = field(default="mm")


@dataclass(frozen=True)
class HeadChart:
    """Per-vertex coordinates of the outer surface used to place features.

    Attributes
    ----------
    directions : ndarray, shape (m, 3)
        Unit rays of the pole, ring and lower-lip vertices.
    radius : ndarray, shape (m,)
        Distance of each vertex from the ray centre, mm.
    base : ndarray, shape (m, 3)
        The vertex without facial features, mm.
    mouth_t, mouth_s : ndarray, shape (m,)
        Azimuth relative to the mouth corners and height (mm) above the
        mouth line.
    neck_margin : ndarray, shape (m,)
        Positive where the neck solid forms the surface.
    """

    directions: np.ndarray
    radius: np.ndarray
    base: np.ndarray
    mouth_t: np.ndarray
    mouth_s: np.ndarray
    neck_margin: np.ndarray


def reference_head(mouth="closed"):
    """The procedural reference head.

    Parameters
    ----------
    mouth : {"closed", "open"}
        Closed lips, or the jaw opened by :data:`JAW_OPEN_ANGLE`.

    Returns
    -------
    ReferenceHead
        Millimetres, Y up, face along +Z. Both variants have the same faces,
        UVs, landmark indices and regions.
    """
    if mouth not in MOUTHS:
        raise ValueError(f"mouth must be one of {MOUTHS}, got {mouth!r}")
    faces, uv, uv_faces, landmarks, regions = _annotations()
    vertices = closed_vertices()
    if mouth == "open":
        vertices = open_jaw(vertices, reference_jaw_weights(), JAW_OPEN_ANGLE)
    return ReferenceHead(vertices, faces.copy(), uv.copy(), uv_faces.copy(), dict(landmarks),
                         {name: mask.copy() for name, mask in regions.items()})


@lru_cache(maxsize=1)
def reference_grid():
    """The :class:`~facemorph_addon.synthetic.head_grid.HeadGrid` of the reference head."""
    return head_grid(HeadShape())


def head_vertices(shape, grid=None):
    """Closed-mouth vertices (n, 3), mm, of a head shape on the reference topology.

    Parameters
    ----------
    shape : HeadShape
    grid : HeadGrid, optional
        Defaults to :func:`reference_grid`.
    """
    grid = reference_grid() if grid is None else grid
    chart = head_chart(shape, grid)
    outer = np.asarray(shape.ray_centre) + chart.radius[:, None] * chart.directions
    return np.concatenate([outer, _pocket(outer, grid)])


def closed_vertices():
    """Vertices (n, 3) of the closed-mouth reference head, mm (a fresh copy)."""
    return _closed_vertices().copy()


@lru_cache(maxsize=1)
def _closed_vertices():
    return head_vertices(HeadShape())


def head_chart(shape, grid):
    """Chart of the outer surface (pole, rings, lower lip) of ``shape``."""
    elevation, azimuth = grid.vertex_rays()
    directions = ray_directions(elevation, azimuth)
    radius, neck_margin = base_radii(directions, shape)
    base = np.asarray(shape.ray_centre) + radius[:, None] * directions
    mouth_t = azimuth / grid.azimuth[grid.mouth_corners[1]]
    mouth_s = radius * (elevation - grid.elevation[grid.mouth_ring])
    radius = radius + feature_offsets(base, mouth_t, mouth_s, shape)
    return HeadChart(directions, radius, base, mouth_t, mouth_s, neck_margin)


def _pocket(outer, grid):
    """Pocket vertices (pocket_rings * loop_size, 3) going inward from the slit.

    Each loop is the slit pushed ``depth`` along the rays towards the ray
    centre and opened up and down into a lens of growing height.
    """
    column, side = grid.pocket_layout()
    slit = outer[grid.ring_vertex(grid.mouth_ring, column)]
    elevation = grid.elevation[grid.mouth_ring]
    azimuth = grid.azimuth[column]
    inward = ray_directions(elevation, azimuth)
    up = elevation_tangents(elevation, azimuth)
    t = azimuth / grid.azimuth[grid.mouth_corners[1]]
    lens = side * np.sqrt(np.clip(1.0 - t ** 2, 0.0, None))
    level = np.arange(1, grid.pocket_rings + 1)[:, None, None] / grid.pocket_rings
    depth = POCKET_DEPTH * level
    height = POCKET_HALF_HEIGHT * (1.0 - (1.0 - level) ** 2)
    pocket = slit - depth * inward + height * lens[:, None] * up
    return pocket.reshape(-1, 3)


@lru_cache(maxsize=1)
def reference_jaw_weights():
    """Jaw weights (n,) of the reference topology (see :func:`jaw.jaw_weights`)."""
    grid = reference_grid()
    chart = head_chart(HeadShape(), grid)
    mouth_t, mouth_s, side = _mouth_coordinates(grid, chart)
    corner_x = float(_closed_vertices()[grid.ring_vertex(grid.mouth_ring,
                                                         grid.mouth_corners[1]), 0])
    weights = jaw_weights(_closed_vertices(), mouth_t, mouth_s, side, corner_x)
    weights.setflags(write=False)
    return weights


def _mouth_coordinates(grid, chart):
    """Mouth azimuth, height and slit side (+1 upper, -1 lower) of every vertex."""
    column, pocket_side = grid.pocket_layout()
    t_pocket = np.tile(grid.azimuth[column] / grid.azimuth[grid.mouth_corners[1]],
                       grid.pocket_rings)
    mouth_t = np.concatenate([chart.mouth_t, t_pocket])
    mouth_s = np.concatenate([chart.mouth_s, np.zeros(len(t_pocket))])
    side = np.zeros(grid.n_vertices)
    slit = grid.slit_columns[1:-1]
    side[grid.ring_vertex(grid.mouth_ring, slit)] = 1.0
    side[grid.lower_lip_vertex(slit)] = -1.0
    side[len(chart.radius):] = np.tile(pocket_side, grid.pocket_rings)
    return mouth_t, mouth_s, side


@lru_cache(maxsize=1)
def _annotations():
    """Faces, UVs, landmarks and regions of the reference topology."""
    grid = reference_grid()
    chart = head_chart(HeadShape(), grid)
    vertices = _closed_vertices()
    uv, uv_faces = grid.uv()
    return (grid.faces(), uv, uv_faces, _landmarks(grid, chart, vertices),
            _regions(grid, chart, vertices, HeadShape()))


def _landmarks(grid, chart, vertices):
    """Named landmark vertex indices found on the closed reference head."""
    shape = HeadShape()
    midline = grid.ring_vertex(np.arange(grid.n_rings), grid.n_columns // 2)
    y, z = vertices[midline, 1], vertices[midline, 2]
    mouth = grid.ring_vertex(grid.mouth_ring, grid.n_columns // 2)
    tip = midline[np.argmax(np.where(np.abs(y - shape.nose_tip_y) < 15.0, z, -np.inf))]
    pick = lambda low, high, score: int(midline[np.argmax(np.where((y > low) & (y < high),
                                                                   score, -np.inf))])
    y_tip, y_mouth = vertices[tip, 1], vertices[mouth, 1]
    landmarks = {
        "nose_tip": int(tip),
        "nasion": pick(shape.nasion_y - 12.0, shape.brow_y, -z),
        "subnasale": pick(y_mouth + 6.0, y_tip, -z),
        "upper_lip_centre": pick(y_mouth, y_tip - 8.0, z),
        "lower_lip_centre": pick(y_mouth - 15.0, y_mouth, z),
        "chin": pick(shape.chin_y - 15.0, shape.chin_y + 10.0, z),
        "mouth_corner_right": int(grid.ring_vertex(grid.mouth_ring, grid.mouth_corners[0])),
        "mouth_corner_left": int(grid.ring_vertex(grid.mouth_ring, grid.mouth_corners[1])),
    }
    ex, ey = shape.eye_centre
    ala_x, ala_y = shape.ala_offset
    ox, oy = shape.eye_opening
    sided = {"eye_outer": (ex + ox, ey), "eye_inner": (ex - ox, ey),
             "nose_ala": (ala_x + 3.0, shape.nose_tip_y + ala_y)}
    for name, point in sided.items():
        left = _nearest_front_vertex(grid, chart, point)
        landmarks[f"{name}_left"] = left
        landmarks[f"{name}_right"] = _mirror(grid, left)
    return landmarks


def _nearest_front_vertex(grid, chart, point):
    """Ring vertex on the front whose base (x, y) is nearest to ``point``."""
    x, y, z = chart.base.T
    distance = np.hypot(x - point[0], y - point[1])
    distance[z < 0] = np.inf
    distance[grid.n_grid_vertices:] = np.inf
    return int(np.argmin(distance))


def _mirror(grid, vertex):
    """The ring vertex mirrored across the midline plane x = 0."""
    ring, column = divmod(vertex - 1, grid.n_columns)
    return int(grid.ring_vertex(ring, grid.n_columns - column))


def _regions(grid, chart, vertices, shape):
    """Region masks: a partition of all vertices plus ``nose`` and ``lips``."""
    n_outer = len(chart.radius)
    outer = np.zeros(grid.n_vertices, dtype=bool)
    outer[:n_outer] = True
    x, y, z = np.concatenate([chart.base, vertices[n_outer:]]).T
    ex, ey = shape.eye_centre
    ox, oy = shape.eye_opening
    eyes = outer & (z > 0) & (((np.abs(x) - ex) / ox) ** 2 + ((y - ey) / oy) ** 2 < 1.0)
    neck = outer & (np.concatenate([chart.neck_margin, np.zeros(len(x) - n_outer)]) > 0)
    outline = (x / 66.0) ** 2 + ((y + 30.0) / 98.0) ** 2 < 1.0
    face = outer & (z > 0) & outline & ~eyes & ~neck
    mouth_t = np.concatenate([chart.mouth_t, np.zeros(len(x) - n_outer)])
    mouth_s = np.concatenate([chart.mouth_s, np.zeros(len(x) - n_outer)])
    nose_middle = 0.5 * (shape.nasion_y + shape.nose_tip_y) - 6.0
    nose = face & ((x / 24.0) ** 2 + ((y - nose_middle) / 26.0) ** 2 < 1.0)
    lips = face & (np.abs(mouth_t) <= 1.0) & (mouth_s > -13.0) & (mouth_s < 12.0)
    return {"face": face, "eyes": eyes, "mouth_interior": ~outer, "neck": neck,
            "scalp": outer & ~face & ~eyes & ~neck, "nose": nose, "lips": lips}
