"""Shared ``poll()`` checks that explain in the status bar why an operator is unavailable."""

from . import scan_queue


def active_mesh(cls, context, hint, object_mode=False):
    """The active mesh object, or None after showing ``hint`` (or what is active instead, or
    the mode problem)."""
    obj = context.active_object
    if obj is None:
        cls.poll_message_set(hint)
        return None
    if obj.type != "MESH":
        cls.poll_message_set(f"The active object '{obj.name}' is {with_article(obj.type.lower())}, "
                             f"not a mesh: {lower_first(hint)}")
        return None
    if object_mode and obj.mode != "OBJECT":
        cls.poll_message_set("Switch to Object Mode first")
        return None
    return obj


def active_scan(cls, context, hint):
    """The active scan (a mesh in Object Mode, :func:`~.scan_queue.is_scan`), or None after
    showing ``hint`` or what the active object is instead."""
    obj = active_mesh(cls, context, hint, object_mode=True)
    if obj is None:
        return None
    other = scan_queue.not_a_scan(obj, context)
    if other is not None:
        cls.poll_message_set(f"'{obj.name}' is {other}: {lower_first(hint)}")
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


def lower_first(hint):
    """``hint`` (a sentence) to follow a colon: its first letter in lower case."""
    return hint[:1].lower() + hint[1:]


def with_article(noun):
    """``noun`` after "a" or "an": ``an empty``, ``a curve``."""
    return f"{'an' if noun[:1] in 'aeiou' else 'a'} {noun}"
