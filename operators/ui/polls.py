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


def reference_problem(context):
    """Why the scene's reference cannot be used now, or None when it can.

    A reference deleted from the scene (the setting keeps the orphan object) and one in
    Edit Mode (its mesh data is stale until Object Mode) are refused.
    """
    ref = context.scene.facemorph.reference
    if ref is None:
        return "Choose the reference (Load Reference, the ICT preset, or Make Reference on a mesh with landmarks)"
    if context.scene.objects.get(ref.name) != ref:
        return f"The reference '{ref.name}' is no longer in the scene: choose or make another"
    if ref.mode != "OBJECT":
        return f"Switch the reference '{ref.name}' to Object Mode first"
    return None


def scene_reference(cls, context):
    """The scene's usable reference object, or None after showing :func:`reference_problem`."""
    problem = reference_problem(context)
    if problem is not None:
        cls.poll_message_set(problem)
        return None
    return context.scene.facemorph.reference
