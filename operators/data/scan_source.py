"""The mesh a scan is registered from: what the viewport shows (its modifiers applied) by
default, or its base mesh."""

from contextlib import contextmanager

import bpy


def active_modifiers(obj):
    """Names of the modifiers that change what the viewport shows of ``obj``."""
    return [modifier.name for modifier in obj.modifiers if modifier.show_viewport]


@contextmanager
def scan_geometry(context, obj, use_modifiers=True):
    """Yield ``(source, description)``: the object whose mesh is registered, and which mesh it is.

    With ``use_modifiers`` and active modifiers, ``source`` is a temporary object (linked to
    the scene while the ``with`` block runs, then removed) holding the evaluated mesh in the
    scan's local coordinates, with the scan's vertex groups and materials; else it is ``obj``.
    """
    modifiers = active_modifiers(obj) if use_modifiers else []
    if not modifiers:
        ignored = " (its modifiers ignored)" if active_modifiers(obj) else ""
        yield obj, f"base mesh{ignored}"
        return
    depsgraph = context.evaluated_depsgraph_get()
    mesh = bpy.data.meshes.new_from_object(obj.evaluated_get(depsgraph), preserve_all_data_layers=True,
                                           depsgraph=depsgraph)
    temporary = bpy.data.objects.new(f"{obj.name}_evaluated", mesh)
    for group in obj.vertex_groups:
        temporary.vertex_groups.new(name=group.name)
    context.scene.collection.objects.link(temporary)
    try:
        yield temporary, f"evaluated mesh (modifiers {', '.join(modifiers)})"
    finally:
        bpy.data.objects.remove(temporary)
        bpy.data.meshes.remove(mesh)
