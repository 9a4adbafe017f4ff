"""The scene's face model, loaded once per file version."""

from pathlib import Path

import bpy

from ...facemorph_addon.models.model_file import load_model

_cache = {}


def load_cached(path):
    """The FaceModel at ``path``, reloaded only when the file changes."""
    path = Path(bpy.path.abspath(str(path))).resolve()
    key = (str(path), path.stat().st_mtime_ns) if path.is_file() else None
    if key is None:
        raise FileNotFoundError(f"face model file not found: {path}")
    if key not in _cache:
        _cache.clear()
        _cache[key] = load_model(path)
    return _cache[key]


def scene_model(context, required=True):
    """The model named in the scene settings, or None when none is set and not ``required``."""
    path = context.scene.facemorph.model_path
    if not path:
        if required:
            raise ValueError("no face model is set: choose one in the facemorph panel (Model)")
        return None
    return load_cached(path)


def stored_path(path):
    """How a model head keeps the model file ``path``: relative to the .blend file (``//...``)
    when that is saved and on the same drive, so moving the project folder keeps it; else as given."""
    path = str(path)
    if path.startswith("//") or not bpy.data.filepath:
        return path
    try:
        return bpy.path.relpath(path)
    except ValueError:
        return path
