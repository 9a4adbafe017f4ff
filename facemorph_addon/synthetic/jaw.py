"""Jaw opening: a weighted rotation of the lower face around the jaw axis.

Every vertex turns about an axis parallel to X through ``JAW_PIVOT`` (near the
temporomandibular joints) by ``angle * weight``. The weight is 1 on the lower
lip, chin and lower half of the mouth pocket, 0 on the upper lip, the upper
pocket and the rest of the head, and blends smoothly on the cheeks beside the
mouth corners and down the neck, so opening stretches the skin without tears.
The open-mouth reference head and every mouth-opening expression use this.
"""

import numpy as np

from .head_shape import smoothstep

JAW_PIVOT = (0.0, -22.0, -4.0)
"""A point (mm) on the jaw rotation axis, which is parallel to X."""

JAW_OPEN_ANGLE = np.radians(13.0)
"""Opening angle (radians) of the open-mouth reference head."""

SLIT_HALF_GAP = 0.75
"""Height (mm) of the upper and lower slit vertices off the mouth line in the weight."""

MANDIBLE_ANGLE_Y = -95.0
"""Height (mm) of the lower jaw edge at the jaw angle (z = 0)."""

MANDIBLE_CHIN_Y = -117.0
"""Height (mm) of the lower jaw edge under the chin (z = 80)."""

SOFT_TISSUE = 35.0
"""Distance (mm) below the jaw edge over which the skin stops following the jaw."""

CORNER_SPREAD = 0.7
"""Growth of the blend width (mm per mm) with distance beside a mouth corner."""


def jaw_weights(points, mouth_t, mouth_s, side, corner_x):
    """Per-vertex jaw weights in [0, 1].

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Vertices of the closed-mouth head, mm.
    mouth_t : ndarray, shape (n,)
        Azimuth relative to the mouth corners (-1, +1 at the corners).
    mouth_s : ndarray, shape (n,)
        Height above the mouth line, mm (0 on the slit and in the pocket).
    side : ndarray, shape (n,)
        +1 for the upper slit and upper pocket vertices, -1 for the lower
        ones, 0 elsewhere (mouth corners and skin).
    corner_x : float
        Distance (mm) of the mouth corners from the midline.

    Returns
    -------
    ndarray, shape (n,)
    """
    inside = np.sqrt(np.clip(1.0 - mouth_t ** 2, 0.0, None))
    below = np.where(side != 0, -side * SLIT_HALF_GAP * inside, -mouth_s)
    beside = np.clip(np.abs(mouth_t) - 1.0, 0.0, None) * corner_x
    width = SLIT_HALF_GAP + CORNER_SPREAD * beside
    across = smoothstep(0.5 + 0.5 * below / width)
    x, y, z = points.T
    mandible = MANDIBLE_ANGLE_Y + (MANDIBLE_CHIN_Y - MANDIBLE_ANGLE_Y) * np.clip(z / 80.0, 0.0, 1.0)
    region = smoothstep((z + 10.0) / 30.0) * smoothstep((y - mandible + SOFT_TISSUE) / SOFT_TISSUE)
    return across * region


def open_jaw(vertices, weights, angle, pivot=JAW_PIVOT):
    """Rotate each vertex about the jaw axis by ``angle * weight``.

    Parameters
    ----------
    vertices : ndarray, shape (n, 3)
    weights : ndarray, shape (n,)
        From :func:`jaw_weights`.
    angle : float
        Opening angle in radians; positive moves the chin down and back.
    pivot : array_like, shape (3,)
        A point on the rotation axis, which is parallel to X.

    Returns
    -------
    ndarray, shape (n, 3)
    """
    theta = angle * np.asarray(weights, dtype=np.float64)
    relative = np.asarray(vertices, dtype=np.float64) - np.asarray(pivot)
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    y = relative[:, 1] * cos_t - relative[:, 2] * sin_t
    z = relative[:, 1] * sin_t + relative[:, 2] * cos_t
    return np.stack([relative[:, 0], y, z], axis=1) + np.asarray(pivot)
