"""A model head's model file packed into the .blend, so that the head works after the .blend
moves without the model file (the other way is a ``//`` path relative to the .blend).

Blender packs arbitrary files only through the datablocks that can hold a packed file; the
model file is held by a hidden image datablock (``.facemorph_model_<file>``, never
decoded as an image, kept with a fake user). The head names it in an object property; to
read the model the packed bytes are written once into the session's temporary folder and
read from there through the model file's own checks.
"""

import hashlib
import tempfile
from pathlib import Path

import bpy

from ...facemorph_addon.files.atomic import atomic_path

PACKED_MODEL_PROPERTY = "facemorph_packed_model"
"""Object property of a model head: the name of the image datablock holding its packed model file."""
HOLDER_PREFIX = ".facemorph_model_"


def pack_model_file(obj, path):
    """Pack the model file ``path`` into the .blend as the model of head ``obj``; return its size in bytes.

    An earlier packed model of the head is removed.

    Raises
    ------
    FileNotFoundError
        If there is no file at ``path``.
    """
    path = Path(bpy.path.abspath(str(path)))
    if not path.is_file():
        raise FileNotFoundError(f"face model file not found: {path}")
    remove_packed_model(obj)
    holder = bpy.data.images.load(str(path), check_existing=False)
    holder.name = f"{HOLDER_PREFIX}{path.name}"
    holder.pack()
    holder.use_fake_user = True
    obj[PACKED_MODEL_PROPERTY] = holder.name
    return holder.packed_file.size


def remove_packed_model(obj):
    """Drop the head's packed model (if any) from the .blend."""
    holder = packed_holder(obj)
    if holder is not None:
        bpy.data.images.remove(holder)
    if PACKED_MODEL_PROPERTY in obj:
        del obj[PACKED_MODEL_PROPERTY]


def packed_holder(obj):
    """The image datablock holding the head's packed model file, or None."""
    holder = bpy.data.images.get(obj.get(PACKED_MODEL_PROPERTY, ""))
    return holder if holder is not None and holder.packed_file is not None else None


def packed_model_path(obj):
    """A file with the head's packed model (written once per content into the session's
    temporary folder), or None when the head has none packed."""
    holder = packed_holder(obj)
    if holder is None:
        return None
    data = holder.packed_file.data
    folder = Path(bpy.app.tempdir or tempfile.gettempdir()) / "facemorph_packed_models"
    path = folder / f"{hashlib.sha256(data).hexdigest()[:24]}.npz"
    if not path.is_file():
        with atomic_path(path) as temporary:
            temporary.write_bytes(data)
    return path
