"""Landmarks in Blender.

On a scan, each landmark is an empty parented to the scan object, named
``<scan>.<landmark>``, with the custom property ``facemorph_landmark`` holding the
landmark name; its location is in the scan's local coordinates (the scan's units).
Detect Landmarks records on the scan where it put each landmark (``facemorph_detected_landmarks``)
and how confident it was (``facemorph_landmark_confidence``): a landmark still there counts as
detected, one the artist dragged or placed again as placed.
On a reference, landmarks are vertex indices in the object property ``facemorph_landmarks``.
"""

import bpy
import numpy as np

LANDMARK_PROPERTY = "facemorph_landmark"
REFERENCE_LANDMARKS_PROPERTY = "facemorph_landmarks"
CONFIDENCE_PROPERTY = "facemorph_landmark_confidence"
DETECTED_PROPERTY = "facemorph_detected_landmarks"
"""Where Detect Landmarks put each landmark (the scan's local coordinates)."""
MOVED_FRACTION = 1e-6
"""A landmark farther than this fraction of its coordinates from where it was detected has been
moved by the artist."""


def landmark_empties(scan):
    """The landmark empties parented to ``scan``, in creation order."""
    return [child for child in scan.children if LANDMARK_PROPERTY in child]


def set_scan_landmarks(scan, landmarks, display_size=None):
    """Replace the landmark empties of ``scan`` with ``{name: xyz}`` (local coordinates)."""
    for empty in landmark_empties(scan):
        bpy.data.objects.remove(empty)
    if display_size is None:
        display_size = 0.01 * float(max(scan.dimensions)) or 1.0
    collection = scan.users_collection[0] if scan.users_collection else bpy.context.scene.collection
    for name, xyz in landmarks.items():
        empty = bpy.data.objects.new(f"{scan.name}.{name}", None)
        empty.empty_display_type = "SPHERE"
        empty.empty_display_size = display_size
        empty[LANDMARK_PROPERTY] = name
        empty.parent = scan
        empty.location = [float(v) for v in xyz]
        collection.objects.link(empty)


def scan_landmarks(scan):
    """``{name: ndarray (3,)}`` from the landmark empties of ``scan`` (local coordinates)."""
    return {empty[LANDMARK_PROPERTY]: np.array(empty.location, dtype=np.float64)
            for empty in landmark_empties(scan)}


def record_detection(scan, confidence):
    """Record the landmarks of ``scan`` as detected, with their ``confidence`` ({name: 0..1})."""
    scan[CONFIDENCE_PROPERTY] = confidence
    scan[DETECTED_PROPERTY] = {name: xyz.tolist() for name, xyz in scan_landmarks(scan).items()}


def still_detected(scan, placed=None):
    """Names of the landmarks of ``scan`` still where Detect Landmarks put them; ``placed``:
    ``scan``'s landmarks ``{name: xyz}`` if already read."""
    detected = scan.get(DETECTED_PROPERTY) or {}
    placed = scan_landmarks(scan) if placed is None else placed
    return {name for name, xyz in placed.items() if name in detected
            and np.allclose(xyz, detected[name], rtol=MOVED_FRACTION, atol=0.0)}


def detection_confidence(scan):
    """``{name: confidence}`` recorded by Detect Landmarks on ``scan`` (empty if none)."""
    return dict(scan.get(CONFIDENCE_PROPERTY) or {})


def set_reference_landmarks(obj, landmarks):
    """Store ``{name: vertex index}`` on a reference object."""
    obj[REFERENCE_LANDMARKS_PROPERTY] = {name: int(index) for name, index in landmarks.items()}


def reference_landmarks(obj):
    """``{name: vertex index}`` stored on a reference object (empty if none)."""
    stored = obj.get(REFERENCE_LANDMARKS_PROPERTY)
    return {} if stored is None else {name: int(index) for name, index in stored.items()}
