"""Person and expression labels of Blender objects (Build Model, Identify, Register Scan's
results): their tags, else parsed from their names.

A name is read without Blender's duplicate suffix (``.001``, which Blender appends to a
second ``ben_neutral`` or ``anna_smile_registered``) and without the ``_registered`` of a
registration's result, wherever the one follows the other.
"""

import re

from ...facemorph_addon.files.meshes import without_registered_suffix
from ...facemorph_addon.models.example_sets import label_from_name

DUPLICATE_SUFFIX = re.compile(r"\.\d{3,}$")
"""Blender's suffix of a name already taken: ``.001``, ``.002``, ..."""


def label_name(name):
    """``name`` less Blender's duplicate suffixes and ``_registered``:
    ``ben_neutral.001_registered`` and ``anna_smile_registered.002`` -> ``ben_neutral``, ``anna_smile``."""
    unsuffixed = without_registered_suffix(DUPLICATE_SUFFIX.sub("", name))
    return DUPLICATE_SUFFIX.sub("", unsuffixed)


def object_label(obj):
    """``(person, expression)`` of a mesh object: its tags, else parsed from :func:`label_name`."""
    person, expression = label_from_name(label_name(obj.name))
    return obj.facemorph_person or person, obj.facemorph_expression or expression
