"""facemorph: register 3D face scans onto a shared topology and drive identity and
expression models in Blender.

The extension entry point. The algorithms live in ``facemorph_addon`` (no ``bpy``);
the Blender layer (operators, panels, properties, the ``blender -c facemorph`` command
line) lives in ``operators``.
"""

from . import operators


def register():
    operators.register()


def unregister():
    operators.unregister()
