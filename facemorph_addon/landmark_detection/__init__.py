"""Automatic landmarks: a template's landmarks found on a raw scan mesh with no clicks.

A :class:`Template` is a face mesh with its landmark vertices (the user's
reference, :func:`template_from_reference`, or any other face such as
ICT-FaceKit's with its 68 Multi-PIE landmarks, :func:`ict_template`), optionally with a face region
and a linear shape model. :func:`detect_landmarks` finds its pose on a scan in
any rotation and units by protrusion-anchored pose hypotheses and a robust
similarity ICP, fits the shape model, and reads the landmarks off the fitted
template with a confidence each; a mesh that is not a face is refused with
:class:`LandmarkDetectionError`. numpy and scipy only, no learned weights.
"""

from .detection import DetectedLandmarks, LandmarkDetectionError, detect_landmarks
from .template import Template, TemplateError, ict_template, template_from_reference

__all__ = ["DetectedLandmarks", "LandmarkDetectionError", "Template", "TemplateError",
           "detect_landmarks", "ict_template", "template_from_reference"]
