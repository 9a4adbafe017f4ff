"""The core never needs Blender: every module imports with ``bpy`` unavailable."""

import importlib
import pkgutil
import subprocess
import sys
from pathlib import Path

import facemorph_addon

BLOCK_BLENDER = """
import importlib, pkgutil, sys
for name in ("bpy", "mathutils", "bmesh"):
    sys.modules[name] = None
import facemorph_addon
modules = [m.name for m in pkgutil.walk_packages(facemorph_addon.__path__, "facemorph_addon.")]
for name in modules:
    importlib.import_module(name)
print(len(modules))
"""


def core_module_names():
    return [m.name for m in pkgutil.walk_packages(facemorph_addon.__path__, "facemorph_addon.")]


def test_core_modules_import_with_blender_blocked():
    root = Path(facemorph_addon.__file__).resolve().parent.parent
    result = subprocess.run([sys.executable, "-c", BLOCK_BLENDER], cwd=root,
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert int(result.stdout.strip()) == len(core_module_names()) > 5


def test_no_core_module_loads_blender():
    for name in core_module_names():
        importlib.import_module(name)
    assert not {"bpy", "mathutils", "bmesh"} & set(sys.modules)
