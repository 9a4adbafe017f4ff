"""Automatic landmarks: known answers on the reference, a sample scan, and refused non-faces."""

import json
import sys

import numpy as np
import pytest
from scipy.spatial import ConvexHull, Delaunay
from scipy.spatial.transform import Rotation

from conftest import PROJECT_ROOT
from facemorph_addon.landmark_detection import (LandmarkDetectionError, Template,
                                                detect_landmarks, ict_template)
from facemorph_addon.synthetic import reference_head

sys.path.insert(0, str(PROJECT_ROOT / "benchmarks"))
from texture import read_obj, read_ply  # noqa: E402

UNIT_PER_MM = {"mm": 1.0, "cm": 0.1, "m": 0.001}


@pytest.fixture(scope="module")
def head():
    return reference_head()


@pytest.fixture(scope="module")
def template(head):
    return Template.from_arrays(head.vertices, head.faces, head.landmarks, "mm",
                                head.regions["face"], name="reference")


@pytest.mark.parametrize("pose", range(20))
def test_the_reference_in_any_pose_and_units_gives_its_own_landmarks(head, template, pose):
    rng = np.random.default_rng(pose)
    units = ("mm", "cm", "m")[pose % 3]
    turn = Rotation.random(random_state=rng).as_matrix()
    shift = rng.uniform(-200.0, 200.0, 3)
    vertices = (head.vertices @ turn.T + shift) * UNIT_PER_MM[units]
    found = detect_landmarks(vertices, head.faces, template, name=f"pose {pose}")
    errors = [np.linalg.norm(found.positions[name] - vertices[index]) / UNIT_PER_MM[units]
              for name, index in head.landmarks.items()]
    assert max(errors) < 1.0
    assert min(found.confidence.values()) > 0.5


def test_a_sample_scan_is_detected_within_a_few_millimetres(template):
    scans = PROJECT_ROOT / "samples" / "scans"
    vertices, faces = read_ply(scans / "anna_neutral.ply")
    truth = json.loads((scans / "anna_neutral.landmarks.json").read_text())
    found = detect_landmarks(vertices, faces, template, name="anna_neutral")
    errors = np.array([np.linalg.norm(found.positions[name] - np.array(xyz))
                       for name, xyz in truth.items()])
    assert errors.mean() < 4.0
    assert errors.max() < 10.0


def _sphere(count=3000, seed=0):
    """Unit-sphere points (n, 3) and the triangles of their convex hull."""
    points = np.random.default_rng(seed).normal(size=(count, 3))
    points /= np.linalg.norm(points, axis=1, keepdims=True)
    return points, ConvexHull(points).simplices


def _plane():
    grid = np.stack(np.meshgrid(np.linspace(-100, 100, 60), np.linspace(-100, 100, 60)),
                    axis=-1).reshape(-1, 2)
    return np.column_stack([grid, np.zeros(len(grid))]), Delaunay(grid).simplices


def _not_faces():
    points, triangles = _sphere()
    bumps = 1.0 + 0.25 * np.sin(3 * points[:, 0] + 1) * np.cos(2 * points[:, 1]) \
        + 0.15 * np.sin(5 * points[:, 2])
    return {"sphere": (100.0 * points, triangles),
            "cube": (100.0 * points / np.abs(points).max(axis=1, keepdims=True), triangles),
            "plane": _plane(),
            "blob": (100.0 * points * bumps[:, None], triangles)}


@pytest.mark.parametrize("name", ["sphere", "cube", "plane", "blob"])
def test_a_mesh_that_is_not_a_face_is_refused_by_name(template, name):
    vertices, faces = _not_faces()[name]
    with pytest.raises(LandmarkDetectionError, match=f"{name}: is not a face"):
        detect_landmarks(vertices, faces, template, name=name)




LEE_PERRY_SMITH_LANDMARKS = PROJECT_ROOT / "tests" / "fixtures" / "lee_perry_smith.landmarks.json"


def test_the_lee_perry_smith_head_gives_the_hand_placed_landmarks(ict, shared_data):
    vertices, faces = read_obj(shared_data / "lee-perry-smith" / "head_mcguire.obj")
    truth = json.loads(LEE_PERRY_SMITH_LANDMARKS.read_text())["landmarks"]
    found = detect_landmarks(vertices, faces, ict_template(ict), name="Lee Perry-Smith")
    multipie = {"eye_outer_right": 36, "eye_outer_left": 45, "nose_tip": 30,
                "mouth_corner_right": 48, "mouth_corner_left": 54}
    millimetres_per_unit = 1000.0  # the head is in metres (inner eye corners 32 mm apart)
    errors = np.array([np.linalg.norm(found.positions[f"multipie_{index:02d}"] - truth[name])
                       for name, index in multipie.items()]) * millimetres_per_unit
    assert errors.mean() < 6.0
    assert errors.max() < 12.0
