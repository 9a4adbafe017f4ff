"""The Blender layer: operators, panels, properties and the command line.

Thin by design: convert Blender data to arrays, call ``facemorph_addon``, write the
results back. No algorithm lives here. Its modules are grouped by role: ``data/``
(Blender data to arrays and back), ``ops/`` (the operators, one module per job),
``ui/`` (panels, menus, properties, preferences, polls, progress) and ``cli/`` (the
``blender -c facemorph`` command line, batches, Dask).

Each module in ``MODULES`` may define ``CLASSES`` (registered in order, unregistered in
reverse), ``register_properties()`` / ``unregister_properties()`` and ``append_menus()`` /
``remove_menus()``. Subcommands of the command line are listed in ``cli.main.COMMANDS``.
"""

import bpy

from .cli import main as command_line
from .ops import (build_model, detect_landmarks_tool, fill_holes, heatmap_material, identify, landmark_tool, prior,
                  prior_reference, reference_file, registration, sliders)
from .ui import menus, panels, preferences, properties

MODULES = (properties, preferences, panels, detect_landmarks_tool, landmark_tool, registration, heatmap_material,
           build_model, sliders, identify, fill_holes, prior_reference, prior, reference_file, menus)
HOOKS = (("register_properties", "unregister_properties"), ("append_menus", "remove_menus"))
"""Optional module functions called after registering the classes, and before unregistering them."""
CLI_COMMAND = "facemorph"
_cli_handle = None


def _classes():
    return [cls for module in MODULES for cls in getattr(module, "CLASSES", ())]


def register():
    global _cli_handle
    for cls in _classes():
        bpy.utils.register_class(cls)
    for module in MODULES:
        for hook, _ in HOOKS:
            if hasattr(module, hook):
                getattr(module, hook)()
    _cli_handle = bpy.utils.register_cli_command(CLI_COMMAND, command_line.main)


def unregister():
    global _cli_handle
    if _cli_handle is not None:
        bpy.utils.unregister_cli_command(_cli_handle)
        _cli_handle = None
    for module in reversed(MODULES):
        for _, hook in reversed(HOOKS):
            if hasattr(module, hook):
                getattr(module, hook)()
    for cls in reversed(_classes()):
        bpy.utils.unregister_class(cls)
