"""Scene housekeeping shared by the commands: collections, empty scenes, saving."""

import shutil
from pathlib import Path

import bpy

from ...facemorph_addon.files.atomic import atomic_path, incomplete_write
from ...facemorph_addon.files.blend import blend_problem


def ensure_collection(name, parent=None):
    """The collection ``name`` linked under ``parent`` (the scene's by default), created if needed."""
    collection = bpy.data.collections.get(name) or bpy.data.collections.new(name)
    parent = parent or bpy.context.scene.collection
    if collection.name not in parent.children:
        parent.children.link(collection)
    return collection


def empty_scene():
    """Start from an empty factory scene (no cube, camera or light); preferences stay."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)


LOW_SPACE_BYTES = 1024 * 1024
"""Below this much free space a failed save is reported as the disk being full (Blender 4.2
reports a full disk as ``No such file or directory``)."""


def save_failure(path, error):
    """The ``OSError`` for Blender's failure ``error`` to save ``path``, naming a full disk
    when its device has less than :data:`LOW_SPACE_BYTES` free."""
    message = str(error).strip()
    folder = Path(path).parent
    free = shutil.disk_usage(folder).free if folder.is_dir() else None
    if free is not None and free < LOW_SPACE_BYTES:
        message = f"No space left on its device ({free // 1024} kB free; Blender: {message})"
    return OSError(f"cannot save '{path}': {message}")


def save_blend(path):
    """Save the current file to ``path`` atomically (a copy: the session keeps its file).

    The empty temporary file is removed before Blender saves onto its name, so Blender
    makes no ``.blend1`` backup of it; the saved file is checked complete
    (:func:`~facemorph_addon.files.blend.blend_problem`) before it is moved into place.

    Raises
    ------
    OSError
        When Blender cannot save (``cannot save 'PATH': ...``, e.g. no space left on the
        device); :class:`~facemorph_addon.files.IncompleteWriteError` (``disk full writing
        'PATH'``) when it reports success but the saved file is incomplete.
    """
    with atomic_path(path) as temporary:
        temporary.unlink()
        try:
            bpy.ops.wm.save_as_mainfile(filepath=str(temporary), copy=True, compress=True)
        except RuntimeError as error:
            raise save_failure(path, error) from error
        problem = blend_problem(temporary.read_bytes()) if temporary.is_file() else "nothing was saved"
        if problem:
            raise incomplete_write(path, problem)
