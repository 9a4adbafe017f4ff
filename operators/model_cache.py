"""The scene's face model, loaded once per file version."""

from pathlib import Path

import bpy

from ..facemorph_addon.models.model_file import load_model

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
