"""Standard names of expressions: Apple ARKit's 52 blendshapes and FACS action units.

A model head's named-expression sliders take their examples' expression labels. With
standard names (:func:`standard_name`) a label that is an ARKit blendshape name (in any
case, or in ICT-FaceKit's spelling with ``_L`` / ``_R``) becomes the ARKit name, so the
head drives ARKit pipelines and Faceit-style tools, and the six basic expressions become
their FACS prototype (:data:`BASIC_EXPRESSION_UNITS`, after Ekman, Friesen and Hager's
EMFACS), e.g. ``smile`` -> ``AU6+AU12``. Any other label is kept.
"""

ARKIT_BLENDSHAPES = (
    "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight",
    "eyeBlinkLeft", "eyeBlinkRight", "eyeLookDownLeft", "eyeLookDownRight", "eyeLookInLeft",
    "eyeLookInRight", "eyeLookOutLeft", "eyeLookOutRight", "eyeLookUpLeft", "eyeLookUpRight",
    "eyeSquintLeft", "eyeSquintRight", "eyeWideLeft", "eyeWideRight",
    "jawForward", "jawLeft", "jawOpen", "jawRight",
    "mouthClose", "mouthDimpleLeft", "mouthDimpleRight", "mouthFrownLeft", "mouthFrownRight",
    "mouthFunnel", "mouthLeft", "mouthLowerDownLeft", "mouthLowerDownRight", "mouthPressLeft",
    "mouthPressRight", "mouthPucker", "mouthRight", "mouthRollLower", "mouthRollUpper",
    "mouthShrugLower", "mouthShrugUpper", "mouthSmileLeft", "mouthSmileRight", "mouthStretchLeft",
    "mouthStretchRight", "mouthUpperUpLeft", "mouthUpperUpRight",
    "noseSneerLeft", "noseSneerRight", "tongueOut")
"""Apple ARKit's face blendshape locations (``ARFaceAnchor.BlendShapeLocation``), in order."""

BASIC_EXPRESSION_UNITS = {
    "smile": (6, 12),
    "surprise": (1, 2, 5, 26),
    "sadness": (1, 4, 15),
    "anger": (4, 5, 7, 23),
    "disgust": (9, 15, 16),
    "fear": (1, 2, 4, 5, 7, 20, 26),
}
"""FACS action units of the six basic expressions' prototypes (EMFACS), by their labels
here (``smile`` is happiness)."""

_ARKIT_BY_KEY = {name.lower(): name for name in ARKIT_BLENDSHAPES}
_SIDES = {"_l": "left", "_r": "right"}


def arkit_name(label):
    """The ARKit blendshape name a label spells (any case; ``_L`` / ``_R`` for Left / Right), or None."""
    key = label.lower()
    if key[-2:] in _SIDES:
        key = key[:-2] + _SIDES[key[-2:]]
    return _ARKIT_BY_KEY.get(key)


def facs_name(label):
    """The FACS prototype of a basic expression label (``"AU6+AU12"``), or None."""
    units = BASIC_EXPRESSION_UNITS.get(label.lower())
    return None if units is None else "+".join(f"AU{unit}" for unit in units)


def standard_name(label):
    """The slider name of an expression label with standard names: its ARKit name, else its
    FACS prototype, else the label itself."""
    return arkit_name(label) or facs_name(label) or label
