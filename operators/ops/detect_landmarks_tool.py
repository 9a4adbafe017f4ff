"""Detect Landmarks: the reference's landmarks placed on the active scan with no clicks.

The template is the scene's reference in its units with the scene's face model, the one
Register Scan uses (:func:`..data.model_cache.scene_model`: Transfer Prior, the ICT
preset); with a model, its identity and expression are fitted to the scan while
detecting, as ``detect-landmarks --model`` does. The detected landmarks become the same
editable empties Place Landmarks makes (:mod:`..data.landmark_objects`), recorded as detected
with their confidences (0..1), so the landmarks panel can mark the doubtful ones until the
artist drags or places them again, and Register Scan does not take a detected landmark as
evidence for the expression fallback.
"""

from pathlib import Path

import bpy
import numpy as np

from ...facemorph_addon.files.reads import error_text
from ...facemorph_addon.landmark_detection import detect_landmarks, template_from_reference
from ..data import landmark_objects, mesh_data, model_cache, reference
from ..ui import polls
from .registration import core_reference

LOW_CONFIDENCE = 0.5
"""Landmarks below this confidence are marked in the panel."""

def scene_template(context):
    """The detection template of the scene's reference (in its units) and the scene's model.

    Raises
    ------
    ValueError, OSError
        If the reference lacks landmarks, or the model cannot be read or is not in the
        reference's topology.
    """
    reference_obj = context.scene.facemorph.reference
    return template_from_reference(core_reference(reference_obj),
                                   model_cache.scene_model(context, required=False),
                                   reference.reference_units(reference_obj))


def shape_fit_note(context, template):
    """How the report names the shape fit: the scene's model file, or that there was none."""
    if template.basis is None:
        return ("without a shape fit (the scene has no face model: Transfer Prior or "
                "ICT Face Reference gives one)")
    return f"with the shape fit of '{Path(context.scene.facemorph.model_path).name}'"


def low_confidence(obj, placed=None):
    """Names of the landmarks of ``obj`` detected with a confidence below :data:`LOW_CONFIDENCE`
    and still where detection put them (one dragged or placed again is the artist's);
    ``placed``: ``obj``'s landmarks ``{name: xyz}`` if already read."""
    confidence = landmark_objects.detection_confidence(obj)
    return {name for name in landmark_objects.still_detected(obj, placed)
            if confidence.get(name, 1.0) < LOW_CONFIDENCE}


class FACEMORPH_OT_detect_landmarks(bpy.types.Operator):
    """Find the reference's landmarks on the active scan (any pose and units), fitting the scene's face model; check and drag any that are off"""

    bl_idname = "facemorph.detect_landmarks"
    bl_label = "Detect Landmarks"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return (polls.scene_reference(cls, context) is not None
                and polls.active_scan(cls, context, "Select the scan to detect landmarks on") is not None)

    def execute(self, context):
        scan = context.active_object
        try:
            template = scene_template(context)
            found = detect_landmarks(mesh_data.mesh_vertices(scan.data),
                                     mesh_data.mesh_faces(scan.data), template,
                                     name=f"scan '{scan.name}'")
        except (ValueError, OSError) as error:
            self.report({"ERROR"}, error_text(error))
            return {"CANCELLED"}
        landmark_objects.set_scan_landmarks(scan, found.positions)
        landmark_objects.record_detection(scan, found.confidence)
        doubtful = sorted(low_confidence(scan))
        self.report({"WARNING"} if doubtful else {"INFO"},
                    f"detected {len(found.positions)} landmarks on '{scan.name}' "
                    f"{shape_fit_note(context, template)}"
                    + (f"; check {', '.join(doubtful)}" if doubtful else ""))
        return {"FINISHED"}


CLASSES = (FACEMORPH_OT_detect_landmarks,)
