"""Shared ``poll()`` checks that explain in the status bar why an operator is unavailable."""


def active_mesh(cls, context, hint, object_mode=False):
    """The active mesh object, or None after showing ``hint`` (or the mode problem)."""
    obj = context.active_object
    if obj is None or obj.type != "MESH":
        cls.poll_message_set(hint)
        return None
    if object_mode and obj.mode != "OBJECT":
        cls.poll_message_set("Switch to Object Mode first")
        return None
    return obj


def scene_reference(cls, context):
    """The scene's reference object, or None after asking for one."""
    obj = context.scene.facemorph.reference
    if obj is None:
        cls.poll_message_set("Choose the reference (Load Reference, the ICT preset, or Make "
                             "Reference on a mesh with landmarks)")
    return obj
