"""Scene housekeeping shared by the commands: collections, empty scenes, saving."""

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
            raise OSError(f"cannot save '{path}': {str(error).strip()}") from error
        problem = blend_problem(temporary.read_bytes()) if temporary.is_file() else "nothing was saved"
        if problem:
            raise incomplete_write(path, problem)
