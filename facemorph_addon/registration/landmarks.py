"""Landmark files: JSON objects mapping a landmark name to its xyz position.

Positions are in the scan's units. Example: ``{"nose_tip": [1.5, -80.2, 20.0], ...}``.
"""

import json
import math

import numpy as np

from ..files.atomic import write_text_atomic
from ..files.reads import read_limited

MAX_LANDMARK_FILE_BYTES = 1 << 20
"""A landmark file larger than this (a few hundred bytes per landmark) is refused."""

REQUIRED_LANDMARKS = ("eye_outer_right", "eye_outer_left", "nose_tip",
                      "mouth_corner_right", "mouth_corner_left")
"""The thesis's five landmarks (section 4.2.1): every reference of the product needs them."""
OPTIONAL_LANDMARKS = ("eye_inner_right", "eye_inner_left", "nasion", "subnasale",
                      "nose_ala_right", "nose_ala_left", "upper_lip_centre", "lower_lip_centre", "chin")
"""Further landmarks the placement tool asks for after the required ones."""


def missing_required(names):
    """The :data:`REQUIRED_LANDMARKS` absent from ``names`` (any iterable of str), in order."""
    present = set(names)
    return [name for name in REQUIRED_LANDMARKS if name not in present]


class LandmarkFileError(ValueError):
    """A landmark file cannot be used; the message names the file and the problem."""


def read_landmarks(path):
    """Read a landmark file; return ``{name: ndarray (3,)}`` in file order.

    The text is UTF-8, with or without a byte-order mark.

    Raises
    ------
    LandmarkFileError
        If the file is missing, not a regular file (a FIFO, a device), larger than
        :data:`MAX_LANDMARK_FILE_BYTES`, not UTF-8 JSON, not an object of names to three
        finite numbers, or repeats a name.
    """
    data = read_limited(path, MAX_LANDMARK_FILE_BYTES, "landmark file", LandmarkFileError)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        raise LandmarkFileError(f"landmark file '{path}' is not UTF-8 text (byte {error.start}; "
                                "save it as UTF-8)") from None
    try:
        pairs = json.loads(text, object_pairs_hook=list)
    except json.JSONDecodeError as error:
        raise LandmarkFileError(f"landmark file '{path}' is not valid JSON: {error}") from error
    if not isinstance(pairs, list) or not all(isinstance(p, tuple) for p in pairs):
        raise LandmarkFileError(f"landmark file '{path}' must hold a JSON object of name -> [x, y, z]")
    landmarks = {}
    for name, value in pairs:
        if name in landmarks:
            raise LandmarkFileError(f"landmark file '{path}' names '{name}' twice")
        landmarks[name] = _position(path, name, value)
    return landmarks


def _position(path, name, value):
    """Validate one landmark value as three finite numbers."""
    if (not isinstance(value, list) or len(value) != 3
            or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in value)):
        raise LandmarkFileError(f"landmark file '{path}': '{name}' must be three finite numbers, got {value!r}")
    return np.array(value, dtype=np.float64)


def landmarks_json(landmarks, decimals=6):
    """JSON text for ``{name: xyz}``, one landmark per line, rounded to ``decimals``."""
    lines = [f"  {json.dumps(name)}: {json.dumps([round(float(v), decimals) for v in xyz])}"
             for name, xyz in landmarks.items()]
    return "{\n" + ",\n".join(lines) + "\n}\n"


def write_landmarks(path, landmarks, decimals=6):
    """Write ``{name: xyz}`` to ``path`` atomically."""
    write_text_atomic(path, landmarks_json(landmarks, decimals))
