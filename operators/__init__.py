"""The Blender layer: operators, panels, properties and the command line.

Thin by design: convert Blender data to arrays, call ``facemorph_addon``, write the
results back. No algorithm lives here.

Each module in ``MODULES`` may define ``CLASSES`` (registered in order, unregistered in
reverse) and ``register_properties()`` / ``unregister_properties()``. Subcommands of the
command line are listed in ``cli.COMMANDS``.
"""

import bpy

from . import (build_model, cli, detect_landmarks_tool, fill_holes, identify, landmark_tool, panels, prior,
               prior_reference, properties, reference_file, registration, sliders)

MODULES = (properties, panels, detect_landmarks_tool, landmark_tool, registration, build_model, sliders,
           identify, fill_holes, prior_reference, prior, reference_file)
CLI_COMMAND = "facemorph"
_cli_handle = None


def _classes():
    return [cls for module in MODULES for cls in getattr(module, "CLASSES", ())]


def register():
    global _cli_handle
    for cls in _classes():
        bpy.utils.register_class(cls)
    for module in MODULES:
        if hasattr(module, "register_properties"):
            module.register_properties()
    _cli_handle = bpy.utils.register_cli_command(CLI_COMMAND, cli.main)


def unregister():
    global _cli_handle
    if _cli_handle is not None:
        bpy.utils.unregister_cli_command(_cli_handle)
        _cli_handle = None
    for module in reversed(MODULES):
        if hasattr(module, "unregister_properties"):
            module.unregister_properties()
    for cls in reversed(_classes()):
        bpy.utils.unregister_class(cls)
