"""Register Scan over several selected scans: which scans, the stages and the progress shown."""

from . import model_head, reference

STAGES = ("alignment", "model fit", "correspondence and energy", "surface fit", "measures and texture")
"""The stages of one registration, in order: the core reports the end of each of the first four."""
RESULT_SCAN_PROPERTY = "facemorph_scan"
"""Object property of a registered result: the name of its scan."""


def is_scan(obj, context):
    """Whether ``obj`` can be registered: a mesh that is no reference, result or model head."""
    return (obj is not None and obj.type == "MESH" and obj != context.scene.facemorph.reference
            and not reference.is_reference(obj) and RESULT_SCAN_PROPERTY not in obj
            and not model_head.is_model_head(obj))


def selected_scans(context):
    """Names of the scans to register: the active one first, then the other selected scans."""
    names = []
    for obj in (context.active_object, *context.selected_objects):
        if is_scan(obj, context) and obj.name not in names:
            names.append(obj.name)
    return names


def stage_name(stages_done):
    """The stage running after ``stages_done`` finished ones."""
    return STAGES[min(stages_done, len(STAGES) - 1)]


def queue_percent(index, count, stages_done):
    """Progress (0-100) over a queue of ``count`` scans, in scan ``index`` (from 0)."""
    return 100.0 * (index + min(stages_done, len(STAGES)) / len(STAGES)) / count


def status_text(name, index, count, stages_done, seconds):
    """The status bar line while scan ``name`` registers."""
    return (f"facemorph: registering '{name}' ({index + 1} of {count}): {stage_name(stages_done)}, "
            f"{queue_percent(index, count, stages_done):.0f}%, {seconds:.0f} s - Esc to cancel")
