"""A small parametric identity and expression model on the reference topology.

Identity is linear: ``mean + sum_k c_k * mode_k`` with coefficients c ~ N(0, 1).
Each mode is the central difference of the procedural head
(:mod:`facemorph_addon.synthetic.head_shape`) when one group of proportions
changes by one standard deviation, so modes are smooth, keep the topology and
move features together (e.g. ``nose_size`` scales dorsum, tip and alae).

Expressions are built from action units: smooth displacement fields on the
reference head (brows, eyelids, cheeks, lip corners, lips, nose) plus the jaw
opening of :mod:`facemorph_addon.synthetic.jaw`, which is the same mechanism
that makes the open-mouth reference head. An expression such as ``smile`` is
a fixed mix of action units; :func:`synthetic_head` accepts both names with
any intensity (1 = the full expression). All lengths are millimetres.
"""

from dataclasses import replace
from functools import lru_cache

import numpy as np

from .head_shape import HeadShape, gauss, smoothstep
from .jaw import JAW_OPEN_ANGLE, open_jaw
from .reference_head import (closed_vertices, head_chart, head_vertices, reference_grid,
                             reference_jaw_weights)

IDENTITY_MODES = {
    "head_width": {"cranium_radii": (3.5, 0.0, 0.0), "face_radii": (3.0, 0.0, 0.0)},
    "head_length": {"cranium_radii": (0.0, 0.0, 4.0)},
    "head_height": {"cranium_radii": (0.0, 4.0, 0.0)},
    "face_length": {"face_radii": (0.0, 4.0, 0.0), "chin_y": -2.5},
    "jaw_width": {"jaw_taper": -0.04},
    "chin": {"chin_height": 2.5},
    "nose_size": {"nose_height": 2.5, "nose_tip_size": 1.0, "ala_height": 0.7},
    "nose_length": {"nose_tip_y": -2.5},
    "nose_width": {"nose_width": 0.8, "ala_offset": (1.2, 0.0)},
    "brow": {"brow_height": 1.5},
    "cheeks": {"cheek_height": 1.8},
    "lips": {"upper_lip_height": 1.2, "lower_lip_height": 1.4},
    "eye_depth": {"eye_socket_depth": 2.0},
    "eye_spacing": {"eye_centre": (1.5, 0.0)},
}
"""Identity modes: the change of :class:`HeadShape` fields for one standard deviation."""

ACTION_UNITS = ("brow_raise_inner", "brow_raise_outer", "brow_lower", "eye_wide", "cheek_raise",
                "lip_corner_pull", "lip_corner_depress", "lip_stretch", "lip_press",
                "upper_lip_raise", "nose_wrinkle", "jaw_open")
"""Elementary movements; ``jaw_open`` = 1 opens the jaw as in the open-mouth reference."""

EXPRESSIONS = {
    "smile": {"lip_corner_pull": 1.0, "cheek_raise": 0.7, "jaw_open": 0.1},
    "surprise": {"brow_raise_inner": 1.0, "brow_raise_outer": 1.0, "eye_wide": 1.0,
                 "jaw_open": 1.0},
    "anger": {"brow_lower": 1.0, "lip_press": 1.0, "nose_wrinkle": 0.3, "cheek_raise": 0.3},
    "sadness": {"brow_raise_inner": 0.9, "brow_lower": 0.35, "lip_corner_depress": 1.0},
    "disgust": {"upper_lip_raise": 1.0, "nose_wrinkle": 1.0, "brow_lower": 0.5,
                "lip_corner_depress": 0.4, "cheek_raise": 0.5},
    "fear": {"brow_raise_inner": 1.0, "brow_raise_outer": 0.5, "brow_lower": 0.4,
             "eye_wide": 1.0, "lip_stretch": 1.0, "jaw_open": 0.45},
}
"""Expressions as intensities of the action units."""


def random_identity(rng, n_modes=None, scale=1.0):
    """Identity coefficients ~ N(0, scale^2), shape (n_modes,).

    Parameters
    ----------
    rng : numpy.random.Generator
    n_modes : int, optional
        Number of modes, at most (and by default) ``len(IDENTITY_MODES)``.
    scale : float
        Standard deviation of the coefficients.
    """
    n_modes = len(IDENTITY_MODES) if n_modes is None else n_modes
    if not 0 <= n_modes <= len(IDENTITY_MODES):
        raise ValueError(f"n_modes must be in [0, {len(IDENTITY_MODES)}], got {n_modes}")
    return scale * rng.standard_normal(n_modes)


def synthetic_head(identity=None, expression=None):
    """Vertices (n, 3) in mm of a head on the reference topology.

    Parameters
    ----------
    identity : array_like, shape (k,), optional
        Coefficients of the first k identity modes (:data:`IDENTITY_MODES`
        order), in standard deviations; None is the reference identity.
    expression : dict of str to float, optional
        Intensities of expressions (:data:`EXPRESSIONS`) and/or action units
        (:data:`ACTION_UNITS`), summed; None is the neutral face.

    Returns
    -------
    ndarray, shape (n, 3)
    """
    vertices = identity_vertices(identity)
    units = action_unit_weights(expression)
    basis = action_unit_basis()
    vertices = vertices + np.tensordot(units[:-1], basis, axes=1)
    return open_jaw(vertices, reference_jaw_weights(), units[-1] * JAW_OPEN_ANGLE)


def identity_vertices(identity=None):
    """Neutral closed-mouth vertices (n, 3) for identity coefficients (k,)."""
    mean, modes = identity_basis()
    if identity is None:
        return mean.copy()
    identity = np.asarray(identity, dtype=np.float64)
    if identity.ndim != 1 or len(identity) > len(modes):
        raise ValueError(f"identity must have shape (k,) with k <= {len(modes)}, "
                         f"got {identity.shape}")
    return mean + np.tensordot(identity, modes[:len(identity)], axes=1)


@lru_cache(maxsize=1)
def identity_basis():
    """Mean vertices (n, 3) and identity modes (k, n, 3), mm per standard deviation."""
    mean = closed_vertices()
    modes = np.stack([0.5 * (head_vertices(_changed_shape(change, 1.0))
                             - head_vertices(_changed_shape(change, -1.0)))
                      for change in IDENTITY_MODES.values()])
    for array in (mean, modes):
        array.setflags(write=False)
    return mean, modes


def action_unit_weights(expression):
    """Action unit intensities (len(ACTION_UNITS),) of an expression dict."""
    weights = np.zeros(len(ACTION_UNITS))
    for name, intensity in (expression or {}).items():
        if name in EXPRESSIONS:
            for unit, amount in EXPRESSIONS[name].items():
                weights[ACTION_UNITS.index(unit)] += intensity * amount
        elif name in ACTION_UNITS:
            weights[ACTION_UNITS.index(name)] += intensity
        else:
            raise KeyError(f"unknown expression or action unit {name!r}; expressions: "
                           f"{sorted(EXPRESSIONS)}, action units: {list(ACTION_UNITS)}")
    return weights


@lru_cache(maxsize=1)
def action_unit_basis():
    """Displacements (len(ACTION_UNITS) - 1, n, 3), mm, of all units but ``jaw_open``."""
    points = closed_vertices()
    grid = reference_grid()
    chart = head_chart(HeadShape(), grid)
    pocket = np.zeros(len(points) - len(chart.mouth_s))
    mouth_s = np.concatenate([chart.mouth_s, pocket])
    corner = points[grid.ring_vertex(grid.mouth_ring, grid.mouth_corners[1])]
    upper = 1.0 - reference_jaw_weights()
    fields = _action_unit_fields(points, corner, mouth_s, upper)
    basis = np.stack([fields[name] for name in ACTION_UNITS[:-1]])
    basis.setflags(write=False)
    return basis


def _action_unit_fields(points, corner, mouth_s, upper):
    """Displacement field (n, 3) of each action unit, by name."""
    x, y, z = points.T
    side = np.sign(x)
    front = smoothstep((z - 25.0) / 40.0)
    lips = _bump(points, (0.0, corner[1]), (corner[0] + 6.0, 14.0))
    corners = _bump(points, corner[:2], (13.0, 11.0))
    return {
        "brow_raise_inner": _move(_bump(points, (14.0, 17.0), (12.0, 13.0)), 0.0, 5.0, 0.0),
        "brow_raise_outer": _move(_bump(points, (38.0, 16.0), (14.0, 13.0)), 0.0, 5.0, 0.0),
        "brow_lower": (_move(_bump(points, (20.0, 13.0), (18.0, 10.0)), -2.5 * side, -4.0, 0.5)
                       + _move(_bump(points, (0.0, 9.0), (9.0, 8.0)), 0.0, 0.0, 1.5)),
        "eye_wide": _move(_bump(points, (31.0, 6.0), (14.0, 4.0)), 0.0, 1.5, 0.0),
        "cheek_raise": (_move(_bump(points, (38.0, -22.0), (16.0, 14.0)), 0.0, 3.0, 1.0)
                        + _move(_bump(points, (31.0, -7.0), (13.0, 3.0)), 0.0, 1.5, 0.0)),
        "lip_corner_pull": _move(corners, 5.0 * side, 6.0, -3.0),
        "lip_corner_depress": _move(corners, 1.0 * side, -4.0, -0.5),
        "lip_stretch": _move(corners, 5.0 * side, -1.0, -2.0),
        "lip_press": _move(lips * front, 0.0, -0.3 * mouth_s, -2.0),
        "upper_lip_raise": _move(_bump(points, (8.0, corner[1] + 10.0), (18.0, 9.0)) * upper,
                                 0.0, 4.0, 1.0),
        "nose_wrinkle": (_move(_bump(points, (11.0, -20.0), (10.0, 10.0)), 0.0, 2.0, 1.0)
                         + _move(_bump(points, (14.0, -41.0), (7.0, 6.0)), 0.0, 2.0, 0.0)),
    }


def _bump(points, centre, radii):
    """Smooth weight (n,) around a point of the face, mirrored to both sides."""
    x, y, z = points.T
    weight = gauss(np.hypot((np.abs(x) - centre[0]) / radii[0], (y - centre[1]) / radii[1]))
    return weight * smoothstep((z - 25.0) / 40.0)


def _move(weight, dx, dy, dz):
    """Displacement (n, 3): ``weight`` times the vector (dx, dy, dz) (each may be per vertex)."""
    return weight[:, None] * np.stack(np.broadcast_arrays(dx, dy, dz, weight)[:3], axis=1)


def _changed_shape(change, amount):
    """``HeadShape()`` with each field in ``change`` moved by ``amount`` times its delta."""
    base = HeadShape()
    fields = {}
    for name, delta in change.items():
        value = getattr(base, name)
        if isinstance(value, tuple):
            fields[name] = tuple(v + amount * d for v, d in zip(value, delta))
        else:
            fields[name] = value + amount * delta
    return replace(base, **fields)
