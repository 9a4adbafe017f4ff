"""Procedural head shape as a radial function around a centre point.

The head surface is star-shaped around ``HeadShape.ray_centre``: along each
unit direction ``d`` it lies at ``ray_centre + radius(d) * d``, so any radius
function that stays positive gives a surface without self-intersections. The
radius is a smooth maximum of three solids (cranium ellipsoid, face
superquadric with a tapered jaw, neck cylinder) plus facial features added as
smooth radial offsets (brow ridge, eye sockets and eyeballs, nose, cheeks,
lips, chin, ears), positioned in millimetres on the base surface.

Frame: millimetres, Y up, the face looking along +Z, X towards the subject's
left; the origin is near the centre of the skull, the eyes at y ~ 0.
"""

from dataclasses import dataclass

import numpy as np

RADIUS_SEARCH_LIMIT = 400.0
"""Upper bound (mm) of the radius search along a ray."""


@dataclass(frozen=True)
class HeadShape:
    """Proportions of the procedural head, all lengths in millimetres.

    Positions are (x, y) on the face seen from the front, x > 0 on the
    subject's left; symmetric features give the left side.
    """

    ray_centre: tuple = (0.0, -30.0, -12.0)
    cranium_centre: tuple = (0.0, 14.0, -6.0)
    cranium_radii: tuple = (76.0, 98.0, 97.0)
    face_centre: tuple = (0.0, -38.0, 14.0)
    face_radii: tuple = (64.0, 80.0, 76.0)
    face_exponent: float = 2.6
    jaw_taper: float = 0.22
    neck_centre: tuple = (0.0, -12.0)
    neck_radii: tuple = (55.0, 58.0)
    blend: float = 14.0
    brow_height: float = 4.0
    brow_y: float = 15.0
    eye_centre: tuple = (31.0, -1.0)
    eye_socket_radii: tuple = (19.0, 12.5)
    eye_socket_depth: float = 12.0
    eyeball_height: float = 8.0
    eyeball_radius: float = 11.5
    eyelid_height: float = 2.0
    eye_opening: tuple = (14.0, 5.0)
    eyelid_margin_depth: float = 1.5
    nasion_y: float = 5.0
    nose_tip_y: float = -33.0
    nose_height: float = 22.0
    nose_width: float = 7.0
    nose_tip_size: float = 7.0
    ala_offset: tuple = (13.5, -8.0)
    ala_height: float = 5.0
    cheek_centre: tuple = (43.0, -24.0)
    cheek_height: float = 5.0
    muzzle_height: float = 4.0
    upper_lip_height: float = 6.0
    lower_lip_height: float = 7.0
    chin_y: float = -100.0
    chin_height: float = 8.0
    ear_height: float = 14.0


def base_radii(directions, shape):
    """Radii (n,) of the head without features and of its neck solid alone.

    Parameters
    ----------
    directions : ndarray, shape (n, 3)
        Unit ray directions from ``shape.ray_centre``.
    shape : HeadShape

    Returns
    -------
    radius : ndarray, shape (n,)
        Smooth union of all solids.
    neck_margin : ndarray, shape (n,)
        Neck radius minus the radius of cranium and face: positive where the
        neck is the outer surface.
    """
    centre = np.asarray(shape.ray_centre)
    cranium = _exit_radius(directions, centre, lambda p: _ellipsoid(p, shape))
    face = _exit_radius(directions, centre, lambda p: _face_solid(p, shape))
    neck = _neck_radius(directions, centre, shape)
    head = _smooth_max(cranium, face, shape.blend)
    return _smooth_max(head, neck, shape.blend), neck - head


def feature_offsets(points, mouth_t, mouth_s, shape):
    """Radial offsets (n,) in mm of the facial features at base-surface points.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Points of the base surface (:func:`base_radii`), in mm.
    mouth_t : ndarray, shape (n,)
        Azimuth relative to the mouth corners: -1 and +1 at the right and left
        corner, 0 on the midline.
    mouth_s : ndarray, shape (n,)
        Height above the mouth line along the surface, in mm.
    shape : HeadShape
    """
    x, y, z = points.T
    front = smoothstep((z - 25.0) / 40.0)
    face = (_brow(x, y, shape) + _eyes(x, y, shape) + _nose(x, y, shape)
            + _cheeks(x, y, shape) + _chin(x, y, shape)
            + _lips(mouth_t, mouth_s, x, y, shape))
    return front * face + _ears(x, y, z, shape)


def _brow(x, y, shape):
    """Brow ridge: a horizontal ridge above the eyes."""
    return shape.brow_height * gauss((y - shape.brow_y) / 7.0) * gauss(x / 48.0, power=4)


def _eyes(x, y, shape):
    """Eye sockets (depressions) with the eyeballs bulging inside them, upper eyelids."""
    ex, ey = shape.eye_centre
    ax, ay = shape.eye_socket_radii
    dx = np.abs(x) - ex
    socket = -shape.eye_socket_depth * gauss(np.hypot(dx / ax, (y - ey) / ay))
    eyeball = shape.eyeball_height * gauss(np.hypot(dx, y - ey) / shape.eyeball_radius, power=3)
    eyelid = shape.eyelid_height * gauss(np.hypot(dx / 14.0, (y - ey - 6.0) / 3.5))
    ox, oy = shape.eye_opening
    margin = -shape.eyelid_margin_depth * gauss((np.hypot(dx / ox, (y - ey) / oy) - 1.0) / 0.18)
    return socket + eyeball + eyelid + margin


def _nose(x, y, shape):
    """Nose: dorsum rising from the nasion to the tip, rounded tip, alae."""
    length = shape.nasion_y - shape.nose_tip_y
    t = np.clip((shape.nasion_y - y) / length, 0.0, 1.0)
    below_tip = smoothstep((y - shape.nose_tip_y + 9.0) / 9.0)
    width = shape.nose_width * (1.0 + 0.7 * t)
    dorsum = shape.nose_height * t ** 1.5 * gauss(x / width) * below_tip
    tip = shape.nose_tip_size * gauss(np.hypot(x / 10.0, (y - shape.nose_tip_y) / 8.0))
    ala_x, ala_y = shape.ala_offset
    alae = shape.ala_height * gauss(np.hypot((np.abs(x) - ala_x) / 6.5,
                                              (y - shape.nose_tip_y - ala_y) / 5.5))
    return dorsum + tip + alae


def _cheeks(x, y, shape):
    """Cheekbones."""
    cx, cy = shape.cheek_centre
    return shape.cheek_height * gauss(np.hypot((np.abs(x) - cx) / 16.0, (y - cy) / 14.0))


def _lips(mouth_t, mouth_s, x, y, shape):
    """Upper and lower lip above and below the mouth line, and the mouth bulge.

    Both lips are one smooth function of the height above the mouth line, so
    the duplicated upper and lower vertices of the closed mouth coincide.
    """
    inside = np.clip(1.0 - mouth_t ** 2, 0.0, None) ** 1.5
    lips = (shape.upper_lip_height * gauss((mouth_s - 4.5) / 4.2)
            + shape.lower_lip_height * gauss((mouth_s + 5.5) / 4.8))
    mouth_y = shape.nose_tip_y - 35.0
    muzzle = shape.muzzle_height * gauss(np.hypot(x / 32.0, (y - mouth_y) / 20.0))
    return inside * lips + muzzle


def _chin(x, y, shape):
    """Chin prominence and the groove between lower lip and chin."""
    chin = shape.chin_height * gauss(np.hypot(x / 17.0, (y - shape.chin_y) / 11.0))
    groove = -2.5 * gauss(np.hypot(x / 20.0, (y - shape.chin_y - 14.0) / 4.5))
    return chin + groove


def _ears(x, y, z, shape):
    """Ears as flat bumps on both sides of the head."""
    side = smoothstep((np.abs(x) - 45.0) / 15.0)
    return shape.ear_height * side * gauss(np.hypot((y + 12.0) / 24.0, (z + 14.0) / 13.0))


def _ellipsoid(points, shape):
    """Implicit cranium: < 1 inside."""
    q = (points - np.asarray(shape.cranium_centre)) / np.asarray(shape.cranium_radii)
    return (q ** 2).sum(axis=-1)


def _face_solid(points, shape):
    """Implicit face and jaw: a superquadric flattened at top and bottom, < 1 inside.

    The horizontal radius narrows below the face centre (the jaw taper).
    """
    centre = np.asarray(shape.face_centre)
    a, b, c = shape.face_radii
    x, y, z = (points - centre).T
    taper = 1.0 - shape.jaw_taper * smoothstep(-y / b)
    horizontal = (x / (a * taper)) ** 2 + (z / c) ** 2
    return horizontal ** (shape.face_exponent / 2.0) + np.abs(y / b) ** shape.face_exponent


def _neck_radius(directions, centre, shape):
    """Radius of a vertical elliptic cylinder, faded out for rays above the chin."""
    nx, nz = shape.neck_centre
    ax, az = shape.neck_radii
    implicit = lambda p: ((p[:, 0] - nx) / ax) ** 2 + ((p[:, 2] - nz) / az) ** 2
    radius = _exit_radius(directions, centre, implicit)
    elevation = np.arcsin(np.clip(directions[:, 1], -1.0, 1.0))
    return radius * smoothstep((np.radians(10.0) - elevation) / np.radians(30.0))


def _exit_radius(directions, centre, implicit, iterations=40):
    """Distance from ``centre`` along each ray where ``implicit`` reaches 1.

    ``centre`` must be inside (implicit < 1) and each ray must cross the
    level once; rays that never leave within :data:`RADIUS_SEARCH_LIMIT` get
    that limit.
    """
    low = np.zeros(len(directions))
    high = np.full(len(directions), RADIUS_SEARCH_LIMIT)
    for _ in range(iterations):
        middle = 0.5 * (low + high)
        inside = implicit(centre + middle[:, None] * directions) < 1.0
        low = np.where(inside, middle, low)
        high = np.where(inside, high, middle)
    return 0.5 * (low + high)


def _smooth_max(a, b, width):
    """Polynomial smooth maximum: max(a, b) rounded over a band of ``width``."""
    h = np.clip(width - np.abs(a - b), 0.0, None) / width
    return np.maximum(a, b) + 0.25 * width * h ** 2


def gauss(u, power=2):
    """exp(-|u|^power)."""
    return np.exp(-np.abs(u) ** power)


def smoothstep(u):
    """C1 step from 0 (u <= 0) to 1 (u >= 1)."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)
