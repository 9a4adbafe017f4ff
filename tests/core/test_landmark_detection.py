"""Automatic landmarks: known answers on the reference, a sample scan, and refused non-faces."""

import json
import re
import sys

import numpy as np
import pytest
from scipy.spatial import ConvexHull, Delaunay
from scipy.spatial.transform import Rotation

from conftest import PROJECT_ROOT
from facemorph_addon.landmark_detection import (LandmarkDetectionError, Template, TemplateError,
                                                detect_landmarks, ict_template,
                                                template_from_reference)
from facemorph_addon.landmark_detection.detection import (MIN_ANCHOR_FRACTION, MIN_FIT_FRACTION,
                                                          _bounded_minimum)
from facemorph_addon.landmark_detection.template import expression_starts
from facemorph_addon.models.shape_import import model_from_examples, model_from_modes
from facemorph_addon.prior import load_prior, prior_reference
from facemorph_addon.registration.pipeline import Reference
from facemorph_addon.synthetic import reference_head
from facemorph_addon.synthetic.scanner import ScannerOptions, virtual_scan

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


def test_the_not_a_face_message_names_a_reference_template_without_nested_quotes(head):
    reference = Reference.from_mesh(head.vertices, head.faces, head.landmarks,
                                    head.regions["face"],
                                    name="reference 'samples/reference/reference.json'")
    vertices, faces = _not_faces()["sphere"]
    with pytest.raises(LandmarkDetectionError) as refused:
        detect_landmarks(vertices, faces, template_from_reference(reference), name="sphere")
    message = str(refused.value)
    assert "% of reference 'samples/reference/reference.json' fits it, " in message
    assert "''" not in message and "template '" not in message


def test_a_face_unlike_the_template_around_the_nose_is_refused_with_what_to_do_instead():
    """The samples' procedural heads fit the ICT face as a whole but not around its nose."""
    prior = load_prior("ict")
    template = template_from_reference(prior_reference(prior), prior, units=prior.units)
    vertices, faces = read_ply(PROJECT_ROOT / "samples" / "scans" / "anna_smile.ply")
    with pytest.raises(LandmarkDetectionError) as refused:
        detect_landmarks(vertices, faces, template, name="anna_smile")
    message = str(refused.value)
    shares = re.search(r"is not a face like the template 'ICT face' around the nose tip \((\d+)% of "
                       r"the template 'ICT face' fits it, (\d+)% around the nose tip", message)
    assert shares is not None, message
    assert int(shares[1]) >= 100 * MIN_FIT_FRACTION and int(shares[2]) < 100 * MIN_ANCHOR_FRACTION
    assert message.endswith("place or import its landmarks instead of detecting them")


@pytest.mark.parametrize("name, label", [
    ("reference 'samples/reference/reference.json'", "reference 'samples/reference/reference.json'"),
    ("reference 'Bob's head'", "reference 'Bob's head'"),
    ("ICT-FaceKit face", "the template 'ICT-FaceKit face'"),
    ("template", "the template"),
    ("reference", "the reference")])
def test_a_template_is_named_once_whichever_way_its_name_is_given(head, name, label):
    template = Template.from_arrays(head.vertices, head.faces, head.landmarks, name=name)
    assert template.label == label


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


@pytest.fixture(scope="module")
def ict_face(ict):
    return ict_template(ict)


def _posed_ict_scan(ict, expression, seed):
    """A virtual scan of a random ICT identity showing ``expression`` (blendshape weights),
    turned up to 40 degrees about each axis: (vertices, faces, truth 68 (68, 3), mm per unit)."""
    rng = np.random.default_rng(seed)
    head = ict.head(rng.standard_normal(100), expression)
    scan = virtual_scan(head, ict.scanned_faces(), None,
                        ScannerOptions(max_rotation=0.0, crop=(0.15, 0.85)), seed=seed,
                        source_units="cm")
    turn = Rotation.from_euler("YXZ", rng.uniform(-40.0, 40.0, 3), degrees=True).as_matrix()
    truth = scan.truth[ict.landmarks_multipie68] @ turn.T
    return scan.vertices @ turn.T, scan.faces, truth, 10.0 / scan.scale


@pytest.mark.parametrize("seed", [7, 8])
def test_an_open_mouth_gives_its_mouth_corners_back(ict, ict_face, seed):
    """A wide-open mouth (jawOpen 0.8): the fit started from the closed mouth alone put the
    lips together on the teeth (these two scans: the 20 mouth landmarks 22 and 13 mm off)."""
    vertices, faces, truth, mm = _posed_ict_scan(ict, {"jawOpen": 0.8}, seed)
    found = detect_landmarks(vertices, faces, ict_face, name="open mouth")
    errors = np.array([np.linalg.norm(found.positions[f"multipie_{i:02d}"] - truth[i])
                       for i in range(68)]) * mm
    assert errors[[48, 54]].max() < 5.0
    assert errors[48:68].mean() < 4.0


def test_the_ict_template_starts_its_fit_closed_and_with_the_jaw_open(ict, ict_face):
    starts = ict_face.prepared.starts
    expression = [start[-len(ict.expression_names):] for start in starts]
    assert np.all(expression[0] == 0.0)
    jaw = ict.expression_names.index("jawOpen")
    assert any(np.argmax(weights) == jaw and weights[jaw] == pytest.approx(1.0)
               for weights in expression[1:])
    assert all((weights >= 0.0).all() and (weights <= 1.0).all() for weights in expression)
    assert np.all(ict_face.prepared.lower[:-len(ict.expression_names)] == -np.inf)


def test_expression_starts_are_both_ways_of_the_largest_motion_and_distinct():
    modes = np.zeros((4, 3, 2))
    modes[:, 1, 0] = 3.0  # the first mode moves most
    modes[:, 2, 1] = 1.0
    starts = expression_starts(modes, np.full(2, -np.inf), np.full(2, np.inf))
    assert [start.tolist() for start in starts] == [[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0]] \
        or [start.tolist() for start in starts] == [[0.0, 0.0], [-1.0, 0.0], [1.0, 0.0]]
    bounded = expression_starts(modes, np.zeros(2), np.ones(2))
    assert [start.tolist() for start in bounded] == [[0.0, 0.0], [1.0, 0.0]]
    assert [start.tolist() for start in expression_starts(modes[:, :, :0], np.zeros(0),
                                                           np.zeros(0))] == [[]]


def test_the_bounded_minimum_of_a_quadratic_keeps_within_its_bounds():
    hessian = np.array([[2.0, 1.0], [1.0, 2.0]])
    free = np.array([2.0, -1.0])
    gradient = hessian @ free
    unbounded = np.full(2, np.inf)
    assert _bounded_minimum(hessian, gradient, -unbounded, unbounded) == pytest.approx(free)
    # with a >= 0 the second coordinate sits on its bound, the first minimises 2 a^2 - 2 * 3 a
    bounded = _bounded_minimum(hessian, gradient, np.zeros(2), unbounded)
    assert bounded == pytest.approx([1.5, 0.0], abs=1e-9)


@pytest.mark.parametrize("options, message", [
    ({"expression_modes": 1}, "expression_modes must be in 0 .. 0"),
    ({"expression_bounds": (1.0, 0.0)}, "expression_bounds must be"),
])
def test_a_template_with_bad_expression_settings_is_refused_by_name(head, options, message):
    with pytest.raises(TemplateError, match=f"reference: {message}"):
        Template.from_arrays(head.vertices, head.faces, head.landmarks, "mm",
                             head.regions["face"], name="reference", **options)


def _head_models(head):
    """A blendshape model of the head (3 identity modes, 4 named blendshapes) and a PCA model
    learnt from 6 persons' 2 named expressions each."""
    rng = np.random.default_rng(3)
    n = len(head.vertices)
    deltas = rng.normal(scale=2.0, size=(4, n, 3))
    blendshapes = model_from_modes(head.vertices, rng.normal(size=(3, n, 3)), head.faces,
                                   deltas, units="mm", expression_names=list("abcd"))
    persons = head.vertices + rng.normal(scale=3.0, size=(6, n, 3))
    expressions = np.concatenate([persons + deltas[0], persons + deltas[1]])
    pca = model_from_examples(persons, head.faces, expressions, np.tile(np.arange(6), 2),
                              units="mm", expression_names=["a"] * 6 + ["b"] * 6)
    return blendshapes, pca


def test_a_reference_model_of_blendshapes_has_its_weights_bounded_and_a_pca_model_not(head):
    reference = Reference.from_mesh(head.vertices, head.faces, head.landmarks,
                                    head.regions["face"])
    blendshapes, pca = _head_models(head)
    bounded = template_from_reference(reference, blendshapes)
    assert bounded.expression_modes == 4 and bounded.expression_bounds == (0.0, 1.0)
    assert np.all(bounded.prepared.lower[3:] == 0.0) and np.all(bounded.prepared.upper[3:] == 1.0)
    signed = template_from_reference(reference, pca)
    assert signed.expression_modes == pca.expression.components.shape[1] > 0
    assert signed.expression_bounds is None
    assert np.all(np.isinf(signed.prepared.lower))


def test_a_reference_template_takes_its_units_and_refuses_a_model_of_another_mesh(head):
    reference = Reference.from_mesh(head.vertices, head.faces, head.landmarks,
                                    head.regions["face"], name="reference 'head'")
    assert template_from_reference(reference, units="cm").units == "cm"
    assert template_from_reference(reference, units="reference units").units == "mm"
    half = len(head.vertices) // 2
    smaller = model_from_modes(head.vertices[:half], np.ones((2, half, 3)),
                               head.faces[(head.faces < half).all(axis=1)], units="mm")
    with pytest.raises(TemplateError, match=f"{half} vertices but reference 'head' has "
                                            f"{len(head.vertices)}"):
        template_from_reference(reference, smaller)
