"""The bundled ICT face prior: its contents, and that make-prior regenerates it."""

import numpy as np

from facemorph_addon.models.ict import FACE_VERTEX_COUNT
from facemorph_addon.prior import BUNDLED_PRIORS, build_ict_prior, load_prior
from facemorph_addon.prior.ict_prior import MULTIPIE_NAMES, region_pca

MAX_PRIOR_BYTES = 15 * 1024 * 1024
PROJECT_LANDMARKS = ("eye_outer_right", "eye_outer_left", "nose_tip", "mouth_corner_right",
                     "mouth_corner_left", "eye_inner_right", "eye_inner_left", "nasion",
                     "subnasale", "nose_ala_right", "nose_ala_left", "upper_lip_centre",
                     "lower_lip_centre", "chin")


def test_bundled_prior_holds_face_modes_blendshapes_landmarks_and_regions():
    path = BUNDLED_PRIORS["ict"]
    assert path.stat().st_size <= MAX_PRIOR_BYTES
    assert (path.parent / "LICENSE").is_file() and (path.parent / "CREDITS.md").is_file()
    prior = load_prior("ict")
    assert prior.n_vertices == FACE_VERTEX_COUNT and prior.units == "mm"
    assert prior.identity.n_components == 40
    assert prior.expression.n_components == 57
    assert {"jawOpen", "mouthSmile_L", "eyeBlink_R", "browInnerUp_L"} <= set(prior.named_expressions)
    assert list(prior.named_expressions) == prior.expression_names
    assert len(prior.landmarks) == 68 and set(PROJECT_LANDMARKS) <= set(prior.landmarks)
    regions = prior.region_masks
    assert set(regions) == {"face", "eyes", "lips", "mouth_interior"}
    assert regions["face"].all()
    assert 300 < regions["eyes"].sum() < 1500 and 500 < regions["lips"].sum() < 2000
    assert not (regions["lips"] & regions["mouth_interior"]).any()
    vertices = prior.identity.mean.reshape(-1, 3)
    landmarks = prior.landmarks
    assert vertices[landmarks["eye_outer_right"], 0] < 0 < vertices[landmarks["eye_outer_left"], 0]
    assert regions["lips"][[landmarks["upper_lip_centre"], landmarks["lower_lip_centre"]]].all()


def test_region_pca_keeps_the_variance_fraction_and_the_distribution():
    rng = np.random.default_rng(3)
    deltas = rng.standard_normal((6, 30)) * np.array([5, 4, 3, 0.3, 0.2, 0.1])[:, None]
    components, explained = region_pca(deltas, 0.95)
    assert explained[len(components) - 1] >= 0.95 > explained[len(components) - 2]
    kept = components.T @ components
    full = deltas.T @ deltas
    assert np.trace(kept) / np.trace(full) >= 0.95
    gram = components @ components.T
    np.testing.assert_allclose(gram, np.diag(np.diag(gram)), atol=1e-9 * gram.max())


def test_make_prior_regenerates_the_bundled_file(ict):
    model, explained = build_ict_prior(ict)
    bundled = load_prior("ict")
    assert explained >= 0.98
    assert model.identity.n_components == bundled.identity.n_components
    scale = np.abs(bundled.identity.components).max()
    np.testing.assert_allclose(model.identity.mean, bundled.identity.mean, atol=1e-6 * scale)
    np.testing.assert_allclose(model.identity.components, bundled.identity.components,
                               atol=1e-4 * scale)
    np.testing.assert_allclose(model.expression.components, bundled.expression.components,
                               atol=1e-6 * scale)
    assert model.landmarks == bundled.landmarks
    assert set(model.landmarks) == set(MULTIPIE_NAMES)
    for name, mask in model.region_masks.items():
        np.testing.assert_array_equal(mask, bundled.region_masks[name])
    np.testing.assert_array_equal(model.faces, bundled.faces)
