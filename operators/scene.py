"""Scene housekeeping shared by the commands: collections, empty scenes, saving."""

import bpy

from ..facemorph_addon.files.atomic import atomic_path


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
    """Save the current file to ``path`` atomically (a copy: the session keeps its file)."""
    with atomic_path(path) as temporary:
        bpy.ops.wm.save_as_mainfile(filepath=str(temporary), copy=True, compress=True)
