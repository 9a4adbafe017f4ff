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
