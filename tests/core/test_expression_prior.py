"""The expression prior the scan can overrule (issue 23, item 4): its strength, the fallback to
the identity part when the scan's expression is outside the model, and what each result and
batch summary records about the prior."""

import json
from dataclasses import replace

import numpy as np
import pytest

from facemorph_addon.geometry.mesh import vertex_normals
from facemorph_addon.models.model_file import FaceModel, load_model, save_model
from facemorph_addon.models.ppca import ppca_from_components
from facemorph_addon.registration.batch import BatchScan, register_batch
from facemorph_addon.registration.expression_prior import overruled
from facemorph_addon.registration.model_fit import ModelFit, shape_basis
from facemorph_addon.registration.options import RegistrationOptions, options_record
from facemorph_addon.registration.pipeline import Reference, register
from facemorph_addon.registration.results_folder import ResultsFolder
from facemorph_addon.synthetic.reference_head import reference_head

FAST = RegistrationOptions(fit=RegistrationOptions().fit.__class__(iterations=8), color_rounds=0)
BUMP_MM = 5.0


@pytest.fixture(scope="module")
def reference():
    head = reference_head()
    return Reference.from_mesh(head.vertices, head.faces, head.landmarks, head.regions["face"])


def _bump(reference, offset, radius):
    """A smooth outward displacement (n, 3), ``BUMP_MM`` at the face vertex nearest
    ``nose tip + offset`` (mm), falling off over ``radius`` mm."""
    nose = reference.vertices[reference.landmarks["nose_tip"]]
    face = np.flatnonzero(reference.face_mask)
    centre = reference.vertices[face[np.argmin(np.linalg.norm(reference.vertices[face] - nose - offset,
                                                              axis=1))]]
    weight = np.exp(-(np.linalg.norm(reference.vertices - centre, axis=1) / radius) ** 2)
    return BUMP_MM * weight[:, None] * vertex_normals(reference.vertices, reference.faces)


@pytest.fixture(scope="module")
def bumps(reference):
    """Four displacements (n, 3): left cheek, right cheek, chin (the model's expressions) and
    the forehead (an expression the model does not know)."""
    return {"left": _bump(reference, (35.0, 0.0, -20.0), 15.0),
            "right": _bump(reference, (-35.0, 0.0, -20.0), 15.0),
            "chin": _bump(reference, (0.0, -55.0, -5.0), 15.0),
            "forehead": _bump(reference, (0.0, 50.0, -10.0), 25.0)}


@pytest.fixture(scope="module")
def model(reference, bumps):
    """No identity variation; the expression part spans the cheeks and the chin."""
    n = len(reference.vertices)
    identity = ppca_from_components(reference.vertices.ravel(), np.zeros((3 * n, 0)))
    components = np.stack([bumps[key].ravel() for key in ("left", "right", "chin")], axis=1)
    return FaceModel(identity=identity, expression=ppca_from_components(np.zeros(3 * n), components),
                     faces=reference.faces)


def _register(reference, model, vertices, options=FAST):
    landmarks = {name: vertices[index] for name, index in reference.landmarks.items()}
    return register(vertices, reference.faces, landmarks, reference, model, options=options)


def _error(result, truth, reference):
    return float(np.linalg.norm(result.vertices - truth, axis=1)[reference.face_mask].mean())


def test_expression_sigma_scales_the_expression_components_and_zero_leaves_them_out(model):
    full = shape_basis(model)
    half = shape_basis(model, expression_sigma=0.5)
    assert full.n_components == half.n_components == 3
    assert np.allclose(half.components, 0.5 * full.components)
    assert shape_basis(model, expression_sigma=0.0).n_components == 0


def test_an_expression_in_the_prior_is_fitted_as_before(reference, model, bumps):
    """1 sigma of the left cheek and 0.5 of the chin: the fallback keeps the expression part,
    the coefficients are found, and the result is the one without the fallback."""
    truth = reference.vertices + bumps["left"] + 0.5 * bumps["chin"]
    result = _register(reference, model, truth)
    without_fallback = _register(reference, model, truth, replace(FAST, expression_min_gain=0.0))
    prior = result.prior
    assert (prior.kind, prior.fallback, prior.expression_components) == ("identity+expression", False, 3)
    assert f"explains {prior.surface_share:.0%} of the surface" in prior.text()
    assert without_fallback.prior.surface_share is None  # no fallback test
    assert 0.6 < prior.expression_max_sigma <= 1.05  # the MAP estimate shrinks towards 0
    assert prior.expression_mahalanobis / prior.expression_max_sigma == pytest.approx(np.hypot(1.0, 0.5),
                                                                                       abs=0.1)
    assert np.allclose(result.vertices, without_fallback.vertices, atol=1e-9)
    assert _error(result, truth, reference) < 0.3


def test_an_expression_outside_the_prior_falls_back_to_the_identity_part(reference, model, bumps):
    """A raised forehead the model's cheeks and chin cannot explain: the fallback fires, and
    the result is no worse than the identity-only prior's (it is that registration)."""
    truth = reference.vertices + bumps["forehead"] + 0.3 * bumps["left"]
    result = _register(reference, model, truth)
    identity_only = _register(reference, model, truth, replace(FAST, expression_sigma=0.0))
    prior = result.prior
    assert (prior.kind, prior.fallback, prior.expression_components) == ("identity", True, 0)
    assert "outside the model" in prior.reason and prior.expression_max_sigma > 0
    assert prior.surface_share < FAST.expression_min_gain
    assert prior.landmark_share < FAST.expression_min_landmark_gain
    assert _error(result, truth, reference) <= _error(identity_only, truth, reference) + 0.05
    assert identity_only.prior.kind == "identity" and not identity_only.prior.fallback


def _fit(rms, landmark_distances=()):
    """A model fit with the surface residual and landmark distances :func:`overruled` reads."""
    return ModelFit(*(None,) * 8, rms, np.asarray(landmark_distances, dtype=np.float64), 0.0)


@pytest.mark.parametrize("surface, landmarks, kept", [
    ((1.0, 0.7), (4.0, 3.8), True),     # surface share 0.51: an expression seen on the surface
    ((1.0, 0.8), (4.0, 2.0), True),     # landmark share 0.75: an open jaw, pulled corners
    ((1.0, 0.8), (4.0, 3.2), False),    # 0.36 and 0.36: a foreign face the blendshapes bend to
    ((1.0, 0.8), (4.0, 3.0), False),    # 0.36 and 0.44: the landmarks' threshold is the higher
    ((1.0, 0.8), (None, None), False),  # no landmarks: the surface share 0.36 alone
])
def test_the_expression_part_stays_when_it_explains_enough_of_the_surface_or_of_the_landmarks(
        surface, landmarks, kept):
    distances = [[] if value is None else [value] * 3 for value in landmarks]
    identity_fit, fit = _fit(surface[0], distances[0]), _fit(surface[1], distances[1])
    reason = overruled(fit, identity_fit, min_gain=0.4, min_landmark_gain=0.5)
    assert (reason == "") == kept
    if not kept:
        assert "need 40% of the surface" in reason and "outside the model" in reason
        assert ("50% of the landmarks" in reason) == (landmarks[0] is not None)


def test_detected_landmarks_are_no_evidence_for_the_expression_part():
    """Landmark share 0.75 over the placed landmarks keeps the expression part; the same
    distances on detected landmarks do not, and the reason says they did not count."""
    identity_fit, fit = _fit(1.0, [4.0, 4.0, 4.0]), _fit(0.9, [2.0, 2.0, 2.0])
    assert overruled(fit, identity_fit, 0.4, 0.5) == ""
    assert overruled(fit, identity_fit, 0.4, 0.5, placed=np.array([True, False, True])) == ""
    reason = overruled(fit, identity_fit, 0.4, 0.5, placed=np.zeros(3, dtype=bool))
    assert "3 detected landmarks do not count" in reason and "need 40% of the surface" in reason


def test_register_counts_only_the_landmarks_not_detected(reference, model, bumps):
    """The forehead scan falls back either way (its landmarks do not move); with every landmark
    detected, the fallback's reason names them as not counted and the result is the same."""
    truth = reference.vertices + bumps["forehead"] + 0.3 * bumps["left"]
    landmarks = {name: truth[index] for name, index in reference.landmarks.items()}
    placed = register(truth, reference.faces, landmarks, reference, model, options=FAST)
    detected = register(truth, reference.faces, landmarks, reference, model, options=FAST,
                        detected_landmarks=set(landmarks))
    assert placed.prior.fallback and detected.prior.fallback
    assert detected.prior.landmark_share is None and placed.prior.landmark_share is not None
    assert "placed landmarks" in placed.prior.reason
    assert f"{len(landmarks)} detected landmarks do not count" in detected.prior.reason
    assert np.allclose(placed.vertices, detected.vertices, atol=1e-9)
    scan = BatchScan.from_arrays(truth, reference.faces, landmarks, detected_landmarks=["chin"])
    batched = register_batch([scan], reference, model, options=FAST, keep_results=True).outcomes[0]
    assert f"{len(landmarks) - 1} placed landmarks" in batched.result.prior.reason


def test_the_batch_summary_records_the_prior(tmp_path, reference, model, bumps):
    """Each summary names the prior's kind and file, the expression extent and the fallback."""
    path = tmp_path / "model.npz"
    save_model(path, model)
    loaded = load_model(path)
    vertices = reference.vertices + bumps["left"]
    landmarks = {name: vertices[index] for name, index in reference.landmarks.items()}
    scans = [BatchScan.from_arrays(vertices, reference.faces, landmarks, name="cheek")]
    store = ResultsFolder(tmp_path / "out", reference, {"registration": options_record(FAST)},
                          lambda path, *arrays: np.savetxt(path, arrays[0]))
    with store.open():
        register_batch(scans, reference, loaded, options=FAST, store=store)
    prior = json.loads((tmp_path / "out" / "cheek_registered.json").read_text())["prior"]
    assert prior["kind"] == "identity+expression" and prior["model"] == "model.npz"
    assert (prior["identity_components"], prior["expression_components"]) == (0, 3)
    assert prior["fallback"] is False and prior["reason"] == ""
    assert 0.6 < prior["expression_max_sigma"] <= 1.05
    assert prior["surface_share"] >= FAST.expression_min_gain or \
        prior["landmark_share"] >= FAST.expression_min_landmark_gain


def test_no_model_and_no_model_fit_record_no_prior(reference, model):
    vertices = reference.vertices
    assert _register(reference, None, vertices).prior.kind == "none"
    assert _register(reference, model, vertices, replace(FAST, no_rec=True)).prior.kind == "none"
