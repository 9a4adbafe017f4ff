"""The Blender layer: operators, panels, properties and the command line.

Thin by design: convert Blender data to arrays, call ``facemorph_addon``, write the
results back. No algorithm lives here.
"""

import bpy

from . import cli

CLI_COMMAND = "facemorph"
_cli_handle = None


def register():
    global _cli_handle
    _cli_handle = bpy.utils.register_cli_command(CLI_COMMAND, cli.main)


def unregister():
    global _cli_handle
    if _cli_handle is not None:
        bpy.utils.unregister_cli_command(_cli_handle)
        _cli_handle = None
