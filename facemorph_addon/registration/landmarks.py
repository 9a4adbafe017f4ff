"""Landmark files: JSON objects mapping a landmark name to its xyz position.

Positions are in the scan's units. Example: ``{"nose_tip": [1.5, -80.2, 20.0], ...}``.
"""

import difflib
import json
import math
from dataclasses import dataclass

import numpy as np

from ..files.atomic import write_text_atomic
from ..files.reads import read_json
from ..words import listed_names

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


MIN_MATCHING_LANDMARKS = 3
"""A scan needs this many landmarks of its reference's names to be aligned onto it."""


@dataclass(frozen=True)
class LandmarkNames:
    """How the landmark names of a scan meet its reference's (:func:`match_landmark_names`).

    Attributes
    ----------
    common : list of str
        The names both have, in the scan's order.
    unknown : list of str
        The scan's names the reference does not have (ignored by the alignment), in the
        scan's order.
    missing : list of str
        The reference's names the scan lacks, in the reference's order.
    suggestions : dict of str to str
        For an unknown name, the reference name closest to it, where one is close (a typo).
    """

    common: list
    unknown: list
    missing: list
    suggestions: dict

    def unknown_text(self):
        """The unknown names with their suggestions: ``"nose_tpi (did you mean nose_tip?), x"``
        (at most :data:`~facemorph_addon.words.LISTED_NAMES` of them)."""
        return listed_names([f"{name} (did you mean {self.suggestions[name]}?)" if name in self.suggestions
                             else name for name in self.unknown])

    def lacking_required(self):
        """The :data:`REQUIRED_LANDMARKS` of the reference that the scan lacks (the others are
        optional: a scan may well have fewer landmarks than its reference)."""
        return [name for name in self.missing if name in REQUIRED_LANDMARKS]

    def warning(self, unknown_lead="landmarks the reference does not have, ignored"):
        """What a user should know about names that do not match, or None: the unknown names
        after ``unknown_lead`` (what becomes of them), and the required landmarks the scan lacks."""
        lacking = self.lacking_required()
        parts = ([f"{unknown_lead}: {self.unknown_text()}"] if self.unknown else []) \
            + ([f"the reference's required landmarks it lacks: {', '.join(lacking)}"] if lacking else [])
        return "; ".join(parts) or None

    def too_few(self):
        """Whether too few names match to align the scan (fewer than :data:`MIN_MATCHING_LANDMARKS`)."""
        return len(self.common) < MIN_MATCHING_LANDMARKS

    def too_few_text(self):
        """Why the scan cannot be aligned, for a message that names the scan before it."""
        text = (f"only {len(self.common)} of its landmarks are the reference's "
                f"({listed_names(self.common) or 'none'}); at least {MIN_MATCHING_LANDMARKS} are needed")
        if self.unknown:
            text += f"; unknown: {self.unknown_text()}"
        return text + (f"; missing: {listed_names(self.missing)}" if self.missing else "")


def match_landmark_names(names, reference_names):
    """Compare a scan's landmark names with its reference's.

    Parameters
    ----------
    names : iterable of str
        The scan's landmark names.
    reference_names : iterable of str
        The reference's landmark names.

    Returns
    -------
    LandmarkNames
    """
    names, reference_names = list(names), list(reference_names)
    known, given = set(reference_names), set(names)
    unknown = [name for name in names if name not in known]
    missing = [name for name in reference_names if name not in given]
    suggestions = {name: close[0] for name in unknown
                   if (close := difflib.get_close_matches(name, missing or reference_names, n=1))}
    return LandmarkNames([name for name in names if name in known], unknown, missing, suggestions)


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
    pairs = read_json(path, MAX_LANDMARK_FILE_BYTES, "landmark file", LandmarkFileError, object_pairs_hook=list)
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
