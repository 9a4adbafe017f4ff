"""Tests of bootstrapping (thesis 4.2): registered scans grow the identity and expression models,
as the batch driver registers them."""

import numpy as np
import pytest

from facemorph_addon.registration import batch
from facemorph_addon.registration.batch import BatchScan, register_batch
from facemorph_addon.models.shape_import import model_from_modes
from facemorph_addon.prior import load_prior
from facemorph_addon.registration.bootstrapping import (bootstrapped_model, extend_expressions, extend_model,
                                                        grown_prior, neutral_first, other_persons_model,
                                                        plausible_distance)
from facemorph_addon.registration.pipeline import Reference, RegistrationOptions, register
from facemorph_addon.synthetic.reference_head import reference_head

FAST = RegistrationOptions(fit=RegistrationOptions().fit.__class__(iterations=8))


@pytest.fixture(scope="module")
def reference():
    head = reference_head()
    return Reference.from_mesh(head.vertices, head.faces, head.landmarks, head.regions["face"])


def bump(reference, landmark, height, width=400.0):
    """Displacement (n, 3) of a smooth bump along +z around a landmark, in the head's units."""
    centre = reference.vertices[reference.landmarks[landmark]]
    weight = np.exp(-np.sum((reference.vertices - centre) ** 2, axis=1) / width)
    return weight[:, None] * np.array([0.0, 0.0, height])


def scan_of(reference, vertices, name, person=None, expression=None):
    landmarks = {key: vertices[index] for key, index in reference.landmarks.items()}
    return BatchScan.from_arrays(vertices, reference.faces, landmarks, name=name, person=person,
                                 expression=expression)


def two_persons_smiling(reference):
    """Scans of persons p0 and p1 (different chins), each neutral and smiling."""
    scans = []
    for person, chin in (("p0", 2.0), ("p1", 5.0)):
        neutral = reference.vertices + bump(reference, "chin", chin)
        scans.append(scan_of(reference, neutral, f"{person} neutral", person, "neutral"))
        smile = neutral + bump(reference, "mouth_corner_left", 4.0, width=300.0)
        scans.append(scan_of(reference, smile, f"{person} smile", person, "smile"))
    return scans


def test_extend_expressions_keeps_a_zero_mean_and_spans_the_displacements(reference):
    model = extend_model(None, reference, [reference.vertices + bump(reference, "chin", 3.0)])
    displacements = np.stack([bump(reference, "nose_tip", h) for h in (1.0, -2.0)])
    extended = extend_expressions(model, displacements)
    assert np.all(extended.expression.mean == 0)
    assert extended.expression.n_components == 2
    covariance_diagonal = np.sum(extended.expression.components ** 2, axis=1)
    expected = np.mean(displacements.reshape(2, -1) ** 2, axis=0)
    np.testing.assert_allclose(covariance_diagonal, expected, atol=1e-12)
    assert extended.identity is model.identity


def test_bootstrapped_model_pairs_expressions_with_their_persons_neutral(reference):
    neutral_a = reference.vertices + bump(reference, "chin", 3.0)
    smile_a = neutral_a + bump(reference, "nose_tip", 2.0)
    labels = [("a", None), ("a", "smile"), ("b", "smile")]
    model = bootstrapped_model(None, reference, labels, [neutral_a, smile_a, smile_a + 5.0])
    assert model.identity.n_components == 1
    assert model.expression.n_components == 1
    np.testing.assert_allclose(model.expression.components[:, 0],
                               bump(reference, "nose_tip", 2.0).reshape(-1), atol=1e-12)
    expressions_only = bootstrapped_model(model, reference, labels[:2], [neutral_a, smile_a],
                                          grow_identity=False)
    assert expressions_only.identity is model.identity
    assert expressions_only.expression.n_components == 2


def test_a_bootstrapped_batch_grows_both_models(reference):
    scans = two_persons_smiling(reference)
    done = register_batch(scans, reference, options=FAST, bootstrap=True)
    model = done.model
    assert [outcome.status for outcome in done.outcomes] == ["ok"] * 4
    assert model.identity.n_components == 2
    assert model.expression.n_components == 2
    learned = model.expression.components.T.reshape(2, -1, 3)[..., 2] * np.sqrt(2)
    corner, chin = reference.landmarks["mouth_corner_left"], reference.landmarks["chin"]
    assert np.all(learned[:, corner] > 1.5)
    assert np.all(np.abs(learned[:, chin]) < 1.5)


def test_unlabelled_scans_all_join_the_identity_model(reference):
    scans = [scan_of(reference, reference.vertices + bump(reference, "chin", h), f"bump {h}")
             for h in (2.0, 3.5)]
    done = register_batch(scans, reference, options=FAST, bootstrap=True)
    assert not done.failed
    assert done.model.identity.n_components == 2 and done.model.expression is None


def test_a_second_pass_registers_each_scan_with_the_model_of_the_others(reference, monkeypatch):
    scans = two_persons_smiling(reference)
    seen = []

    def observed_register(*args, name, **kwargs):
        model = args[4]
        seen.append((name, 0 if model is None else model.identity.n_components,
                     0 if model is None or model.expression is None
                     else model.expression.n_components))
        return register(*args, name=name, **kwargs)

    monkeypatch.setattr(batch, "register", observed_register)
    done = register_batch(neutral_first(scans), reference, options=FAST, bootstrap=True, passes=2,
                          keep_results=True)
    results, model = done.outcomes, done.model
    assert seen == [("p0 neutral", 0, 0), ("p1 neutral", 1, 0), ("p0 smile", 2, 0),
                    ("p1 smile", 2, 1),
                    ("p0 neutral", 1, 1), ("p1 neutral", 1, 1), ("p0 smile", 2, 1),
                    ("p1 smile", 2, 1)]
    assert [outcome.bootstrap_pass for outcome in results] == [2] * 4
    shapes = [outcome.result.model_vertices for outcome in results]
    displacements = np.stack([shapes[2] - shapes[0], shapes[3] - shapes[1]]).reshape(2, -1)
    np.testing.assert_allclose(model.expression.components.T * np.sqrt(2), displacements,
                               atol=1e-9)
    with pytest.raises(ValueError, match="passes"):
        register_batch(scans, reference, options=FAST, bootstrap=True, passes=0)


def test_a_later_pass_leaves_out_the_persons_own_expressions(reference):
    labels = [("a", None), ("a", "smile"), ("b", None), ("b", "smile"), (None, None)]
    shapes = [reference.vertices + bump(reference, "chin", height) for height in range(1, 6)]

    def components(index, known=shapes):
        model = other_persons_model(None, reference, labels, known, index)
        return (model.identity.n_components,
                0 if model.expression is None else model.expression.n_components)

    assert components(0) == (2, 1)
    assert components(1) == (3, 1)
    assert components(4) == (2, 2)
    assert components(0, shapes[:2] + [None] + shapes[3:]) == (1, 0)


def completion_reversed(function, items):
    """A ``map_scans`` whose scans finish in the reverse order (as on workers that race)."""
    items = list(items)
    return reversed([function(item) for item in reversed(items)])


def test_parallel_passes_do_not_depend_on_the_order_workers_finish(reference):
    scans = two_persons_smiling(reference)
    runs = [register_batch(scans, reference, options=FAST, bootstrap=True, passes=2, grow_first_pass=False,
                           map_scans=map_scans) for map_scans in (map, completion_reversed)]
    size = np.ptp(reference.vertices, axis=0).max()
    for first, other in zip(*(run.outcomes for run in runs)):
        assert (first.status, first.bootstrap_pass) == (other.status, other.bootstrap_pass) == ("ok", 2)
        assert first.model_components == other.model_components
        np.testing.assert_allclose(other.shape, first.shape, rtol=0, atol=1e-9 * size)
    assert runs[0].model.expression.n_components == runs[1].model.expression.n_components == 2


def small_prior(reference):
    """A prior in the reference's topology: two identity bumps and two named blendshapes."""
    identity = np.stack([bump(reference, "chin", 1.0), bump(reference, "nose_tip", 1.0)])
    blendshapes = np.stack([bump(reference, "lower_lip_centre", -3.0),
                            bump(reference, "mouth_corner_right", 2.0, width=300.0)])
    return model_from_modes(reference.vertices, identity, reference.faces, expression_deltas=blendshapes,
                            units="mm", expression_names=["jawOpen", "mouthSmile_R"],
                            landmarks=dict(reference.landmarks))


def test_build_model_from_a_prior_grows_it_and_keeps_its_sliders(reference):
    prior = small_prior(reference)
    scans = two_persons_smiling(reference)
    shapes = [scan.load().vertices for scan in scans]
    labels = [(scan.person, scan.expression) for scan in scans]
    model = grown_prior(prior, shapes, labels)
    assert model.identity.n_components == 2 + 2 and model.expression.n_components == 2 + 2
    np.testing.assert_array_equal(model.identity.components[:, :2], prior.identity.components)
    np.testing.assert_array_equal(model.expression.components[:, :2], prior.expression.components)
    np.testing.assert_array_equal(model.identity.mean, prior.identity.mean)
    assert list(model.named_expressions) == ["jawOpen", "mouthSmile_R", "smile"]
    assert model.expression_names == ["jawOpen", "mouthSmile_R", "smile", "smile"]
    assert model.person_names == ["p0", "p1"]
    smile = bump(reference, "mouth_corner_left", 4.0, width=300.0).reshape(-1)
    np.testing.assert_allclose(model.named_expressions["smile"], smile, atol=1e-9)
    np.testing.assert_array_equal(model.named_expressions["jawOpen"], prior.named_expressions["jawOpen"])
    with pytest.raises(ValueError, match="not in the prior's topology"):
        grown_prior(prior, [shape[:-1] for shape in shapes], labels)
    with pytest.raises(ValueError, match="no neutral face"):
        grown_prior(prior, shapes[1:2], labels[1:2])


@pytest.fixture(scope="module")
def ict_prior():
    return load_prior("ict")


def plausible_faces(prior):
    """The prior's mean, a face two standard deviations along every identity component, and
    that face with its jaw opened wide (1.5 times ICT's jawOpen), each (n, 3) in mm."""
    mean = prior.identity.mean.reshape(-1, 3).astype(np.float64)
    signs = np.where(np.arange(prior.identity.n_components) % 2, 2.0, -2.0)
    face = mean + (prior.identity.components @ signs).reshape(-1, 3)
    return {"mean": mean, "face": face, "jaw": face + 1.5 * prior.named_expressions["jawOpen"].reshape(-1, 3)}


def test_build_model_from_a_prior_accepts_plausible_faces_of_it(ict_prior):
    faces = plausible_faces(ict_prior)
    model = grown_prior(ict_prior, list(faces.values()), [("p0", "neutral"), ("p1", "neutral"), ("p1", "jawOpen")])
    assert model.identity.n_components == ict_prior.identity.n_components + 2
    assert model.expression.n_components == ict_prior.expression.n_components + 1


Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""Blender's export of a Y-up mesh in Z-up: a rotation by 90 degrees about x."""


@pytest.mark.parametrize("change, words", [(lambda face: face @ Z_UP.T, "rotated by 90 degrees"),
                                           (lambda face: face / 10.0, "scaled by 0.1"),
                                           (lambda face: face * 10.0, "scaled by 10"),
                                           (lambda face: face + [0.0, 0.0, 300.0], "moved by 300 mm")])
def test_build_model_from_a_prior_refuses_faces_in_another_frame_or_units(ict_prior, change, words):
    mean = plausible_faces(ict_prior)["mean"]
    shapes = [mean, change(mean)]
    with pytest.raises(ValueError, match=rf"'p1_neutral.ply' is [0-9.]+ mm RMS from the prior's mean face "
                                         rf"\(at most [0-9.]+ mm is plausible\): it looks {words}") as refused:
        grown_prior(ict_prior, shapes, [("p0", "neutral"), ("p1", "neutral")],
                    names=["'p0_neutral.ply'", "'p1_neutral.ply'"])
    assert "p0_neutral" not in str(refused.value) and "units (mm)" in str(refused.value)


def test_the_plausible_distance_is_generous_but_below_a_frame_change(ict_prior):
    faces = plausible_faces(ict_prior)
    allowed = plausible_distance(ict_prior)
    distances = {name: np.sqrt(np.mean(np.sum((face - faces["mean"]) ** 2, axis=1))) for name, face in faces.items()}
    assert max(distances.values()) < allowed / 2
    rotated = faces["mean"] @ Z_UP.T
    assert np.sqrt(np.mean(np.sum((rotated - faces["mean"]) ** 2, axis=1))) > 2 * allowed


def test_a_bootstrapped_batch_starts_from_the_prior_and_keeps_its_sliders(reference):
    prior = small_prior(reference)
    done = register_batch(two_persons_smiling(reference), reference, prior, options=FAST, bootstrap=True)
    assert [outcome.status for outcome in done.outcomes] == ["ok"] * 4
    assert done.outcomes[0].model_components == (2, 2)
    assert done.model.identity.n_components == 2 + 2 and done.model.expression.n_components == 2 + 2
    np.testing.assert_array_equal(done.model.expression.components[:, :2], prior.expression.components)
    assert list(done.model.named_expressions) == ["jawOpen", "mouthSmile_R"]
    assert done.model.expression_names == ["jawOpen", "mouthSmile_R"]
