"""Tests of the registration pipeline (thesis chapter 4) on the procedural reference head."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from facemorph_addon.geometry.mesh import triangulate, vertex_normals
from facemorph_addon.models.model_file import FaceModel
from facemorph_addon.models.ppca import ppca_from_components
from facemorph_addon.registration.pipeline import (Reference, RegistrationError, RegistrationOptions,
                                          prepare, register)
from facemorph_addon.registration.quality import caricature_bounds, displacement_smoothness
from facemorph_addon.synthetic.reference_head import reference_head

FAST = RegistrationOptions(fit=RegistrationOptions().fit.__class__(iterations=8))
"""Fewer model-fit iterations keep the suite quick."""


@pytest.fixture(scope="module")
def head():
    return reference_head()


@pytest.fixture(scope="module")
def reference(head):
    return Reference.from_mesh(head.vertices, head.faces, head.landmarks, head.regions["face"])


@pytest.fixture(scope="module")
def setup(reference):
    return prepare(reference, options=FAST)


def landmarks_of(vertices, reference):
    return {name: vertices[index] for name, index in reference.landmarks.items()}


def face_error(result, truth, reference):
    return np.linalg.norm(result.vertices - truth, axis=1)[reference.face_mask]


def test_reference_onto_itself_does_not_move(reference, setup):
    result = register(reference.vertices, reference.faces,
                      landmarks_of(reference.vertices, reference), reference, setup=setup,
                      options=FAST)
    error = face_error(result, reference.vertices, reference)
    assert error.mean() < 0.1 and np.percentile(error, 99) < 1.0
    assert not result.no_data[reference.face_mask].any()
    assert np.nanmedian(result.distance) < 0.05 and np.nanpercentile(result.distance, 99) < 0.3


def test_moved_and_scaled_copy_is_recovered(reference, setup):
    rotation = Rotation.from_rotvec([0.3, -0.5, 0.2]).as_matrix()
    scale = 0.001
    scan = scale * reference.vertices @ rotation.T + np.array([1.0, 2.0, -3.0])
    result = register(scan, reference.faces, landmarks_of(scan, reference), reference,
                      setup=setup, options=FAST)
    error = face_error(result, scan, reference) / scale
    assert error.mean() < 0.1 and np.percentile(error, 99) < 1.0
    assert result.alignment.transform.scale == pytest.approx(1 / scale, rel=1e-6)


def test_scan_wound_the_other_way_registers_as_well(reference, setup):
    rng = np.random.default_rng(3)
    scan = reference.vertices + rng.normal(0.0, 0.2, reference.vertices.shape)
    triangles = triangulate(reference.faces)
    results = [register(scan, faces, landmarks_of(scan, reference), reference, setup=setup,
                        options=FAST) for faces in (triangles, triangles[:, ::-1])]
    errors = [face_error(result, scan, reference).mean() for result in results]
    assert errors[1] < 0.7
    assert errors[1] == pytest.approx(errors[0], abs=0.02)


def _cheek_centre(head, reference, side):
    """The face-region vertex position nearest a point on one cheek (side +1 or -1)."""
    guess = reference.vertices[head.landmarks["nose_tip"]] + np.array([35.0 * side, 0.0, -20.0])
    face = np.flatnonzero(reference.face_mask)
    return reference.vertices[face[np.argmin(np.linalg.norm(reference.vertices[face] - guess,
                                                            axis=1))]]


def test_hole_is_flagged_and_filled_smoothly(head, reference, setup):
    triangles = triangulate(reference.faces)
    centre = _cheek_centre(head, reference, 1)
    in_hole = np.linalg.norm(reference.vertices - centre, axis=1) < 15.0
    kept = triangles[~in_hole[triangles].any(axis=1)]
    result = register(reference.vertices, kept, landmarks_of(reference.vertices, reference),
                      reference, setup=setup, options=FAST)
    inner = np.linalg.norm(reference.vertices - centre, axis=1) < 10.0
    assert result.no_data[inner].all()
    outside = np.linalg.norm(reference.vertices - centre, axis=1) > 20.0
    assert not result.no_data[reference.face_mask & outside].any()
    error = np.linalg.norm(result.vertices - reference.vertices, axis=1)
    assert error[inner].max() < 1.0
    smoothness = displacement_smoothness(result.vertices - reference.vertices,
                                         reference.vertices, reference.faces)
    assert np.nanmax(smoothness[inner]) < 0.01


def _cheek_bump(head, reference, side, radius=8.0):
    """A smooth outward bump (n, 3), 1 at the centre of one cheek (side +1 or -1)."""
    distance = np.linalg.norm(reference.vertices - _cheek_centre(head, reference, side), axis=1)
    weight = np.exp(-(distance / radius) ** 2)
    return weight[:, None] * vertex_normals(reference.vertices, reference.faces), weight


@pytest.mark.parametrize("fill_with_expression, low, high", [(False, 0.0, 1.0), (True, 3.0, 9.0)])
def test_unseen_vertices_follow_the_expression_model_only_when_asked(head, reference,
                                                                     fill_with_expression, low,
                                                                     high):
    """The expression moves a seen cheek and, falsely, an unseen one: by default the hole is
    filled from the (identity) model refit and stays where the scan is."""
    seen_bump, _ = _cheek_bump(head, reference, 1, radius=20.0)
    unseen_bump, weight = _cheek_bump(head, reference, -1)
    n = len(reference.vertices)
    identity = ppca_from_components(reference.vertices.ravel(), np.zeros((3 * n, 0)))
    expression = ppca_from_components(np.zeros(3 * n), (5.0 * seen_bump + 8.0 * unseen_bump)
                                      .reshape(-1, 1))
    model = FaceModel(identity=identity, expression=expression, faces=reference.faces)
    scan = reference.vertices + 5.0 * seen_bump
    triangles = triangulate(reference.faces)
    hole = weight > 0.02
    kept = triangles[~hole[triangles].any(axis=1)]
    options = replace(FAST, fill_with_expression=fill_with_expression)
    result = register(scan, kept, landmarks_of(scan, reference), reference, model,
                      options=options)
    error = np.linalg.norm(result.vertices - scan, axis=1)
    assert result.no_data[weight > 0.5].all()
    assert low <= error[weight > 0.9].mean() < high
    assert error[(weight < 0.01) & reference.face_mask].mean() < 0.3


def test_degenerate_and_non_manifold_faces_are_handled(reference, setup):
    triangles = triangulate(reference.faces)
    extra_vertex = reference.vertices[:1] + [[0.0, 0.0, -30.0]]
    vertices = np.concatenate([reference.vertices, extra_vertex])
    edge = triangles[0]
    fin = [[edge[0], edge[1], len(reference.vertices)]]
    degenerate = [[edge[0], edge[0], edge[1]]]
    faces = np.concatenate([triangles, fin, degenerate])
    result = register(vertices, faces, landmarks_of(vertices, reference), reference,
                      setup=setup, options=FAST)
    assert any("degenerate" in warning for warning in result.warnings)
    assert any("non-manifold" in warning for warning in result.warnings)
    assert face_error(result, reference.vertices, reference).mean() < 0.1


@pytest.mark.parametrize("case, message", [
    ("no_faces", "no faces"),
    ("nan", "the scan is damaged"),
    ("two_landmarks", "at least 3"),
    ("collinear", "collinear"),
    ("duplicated", "duplicated"),
    ("off_surface", "from the scan surface"),
    ("exclude_all", "removes every face"),
    ("not_a_face", "do not match"),
])
def test_bad_input_is_refused_clearly(reference, setup, case, message):
    vertices, faces = reference.vertices.copy(), reference.faces
    landmarks = landmarks_of(vertices, reference)
    exclude = None
    names = sorted(landmarks)
    if case == "no_faces":
        faces = np.zeros((0, 3), dtype=int)
    elif case == "nan":
        vertices[::50] = np.nan
    elif case == "two_landmarks":
        landmarks = {name: landmarks[name] for name in names[:2]}
    elif case == "collinear":
        a, b = landmarks[names[0]], landmarks[names[1]]
        landmarks = {name: a + (b - a) * i for i, name in enumerate(names[:4])}
    elif case == "duplicated":
        landmarks = list(landmarks.items()) + [(names[0], landmarks[names[0]])]
    elif case == "off_surface":
        landmarks[names[0]] = landmarks[names[0]] + np.array([0.0, 0.0, 40.0])
    elif case == "exclude_all":
        exclude = np.ones(len(vertices), dtype=bool)
    elif case == "not_a_face":
        rng = np.random.default_rng(0)
        picks = rng.choice(len(vertices), len(landmarks), replace=False)
        landmarks = {name: vertices[index] for name, index in zip(names, picks)}
    with pytest.raises(RegistrationError, match=message):
        register(vertices, faces, landmarks, reference, exclude=exclude, setup=setup,
                 options=FAST)


def test_model_with_other_topology_is_refused(reference):
    other = ppca_from_components(np.zeros(30), np.eye(30)[:, :2])
    model = FaceModel(identity=other, faces=np.array([[0, 1, 2]]))
    with pytest.raises(RegistrationError, match="not in correspondence"):
        prepare(reference, model)


def test_caricature_bounds_of_a_scaled_shape():
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    lower, upper = caricature_bounds(vertices * 2.0, vertices, [[0, 1, 2]])
    assert lower[0] == pytest.approx(-1.0) and upper[0] == np.inf


def test_ict_expression_scan_registers(ict):
    from facemorph_addon.models.ict import FACE_VERTEX_COUNT
    from facemorph_addon.models.shape_import import model_from_ict
    from facemorph_addon.synthetic.scanner import ScannerOptions, virtual_scan

    n = FACE_VERTEX_COUNT
    picks = {f"multipie_{i:02d}": int(ict.landmarks_multipie68[i]) for i in (36, 39, 42, 45, 30, 48, 54)}
    reference = Reference.from_mesh(ict.neutral[:n], ict.face_faces(), picks)
    model = model_from_ict(ict, n_identity=20, units="cm")
    model.expression = None
    weights = np.random.default_rng(4).standard_normal(100)
    source = ict.head(weights, {"mouthSmile_L": 0.7, "mouthSmile_R": 0.7, "browInnerUp_L": 0.5,
                                "browInnerUp_R": 0.5})
    scan = virtual_scan(source, ict.scanned_faces(), picks, ScannerOptions(units="mm"), seed=2,
                        source_units="cm")
    result = register(scan.vertices, scan.faces, scan.landmarks, reference, model)
    error = np.linalg.norm(result.vertices - scan.truth[:n], axis=1)
    assert error.mean() < 3.5
    assert np.nanmedian(result.distance) < 0.3
