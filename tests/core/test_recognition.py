"""Face recognition across expressions (thesis 5.1): distances, ranks, CMC, models, leave-one-out."""

import numpy as np
import pytest

from facemorph_addon.models.bilinear import fit_bilinear, infer_bilinear
from facemorph_addon.models.ppca import fit_ppca, ppca_from_components, reconstruct, select_components
from facemorph_addon.recognition.identification import (NORMS, bilinear_identity_features, cmc_curve, evaluate,
                                         identification_from_distances, identify, leave_one_out,
                                         neutralize, pairwise_distances,
                                         sweep_identity_components, training_spectra)

D, K_ID, K_XP = 60, 6, 3


def world(seed=0, identity_scale=1.0, expression_scale=1.0):
    """Random identity and expression generators of shape vectors of length D."""
    rng = np.random.default_rng(seed)
    identity = ppca_from_components(rng.standard_normal(D) * 10,
                                    rng.standard_normal((D, K_ID)) * identity_scale)
    expression = rng.standard_normal((D, K_XP)) * expression_scale
    return rng, identity, expression


def faces(rng, identity, expression, n_persons, n_expressions, noise=0.01):
    """Neutrals (p, D) and expressions (p, e, D) with a little isotropic noise."""
    neutrals = reconstruct(identity, rng.standard_normal((n_persons, K_ID)))
    weights = rng.standard_normal((n_persons, n_expressions, K_XP))
    grid = neutrals[:, None, :] + weights @ expression.T
    neutrals = neutrals + noise * rng.standard_normal(neutrals.shape)
    return neutrals, grid + noise * rng.standard_normal(grid.shape)


def names(count):
    return [f"person{i:02d}" for i in range(count)]


def test_pairwise_distances_by_hand():
    probes, gallery = np.array([[1.0, 0.0]]), np.array([[0.0, 1.0], [2.0, 0.0]])
    np.testing.assert_allclose(pairwise_distances(probes, gallery, "l2"), [[np.sqrt(2), 1.0]])
    np.testing.assert_allclose(pairwise_distances(probes, gallery, "angle"), [[np.pi / 2, 0.0]],
                               atol=1e-12)


def test_l2_and_angle_choose_differently():
    gallery, labels = np.array([[1.0, 0.0], [3.0, 1.0]]), ["A", "B"]
    probe = np.array([[2.5, 0.0]])
    assert identify(probe, ["A"], gallery, labels, "l2").predicted == ["B"]
    assert identify(probe, ["A"], gallery, labels, "angle").predicted == ["A"]


def test_ranks_cmc_and_average_distances_by_hand():
    distances = np.array([[1.0, 2.0, 3.0],     # own entry A nearest: rank 1
                          [0.5, 1.0, 0.2],     # own B behind A and C: rank 3
                          [2.0, 2.0, 2.0],     # tie with both others: counted against, rank 3
                          [4.0, 1.0, 3.0]])    # own C behind B: rank 2
    result = identification_from_distances(distances, ["A", "B", "C", "C"], ["A", "B", "C"])
    np.testing.assert_array_equal(result.ranks, [1, 3, 3, 2])
    assert result.rank1 == 0.25
    np.testing.assert_allclose(result.cmc(), [0.25, 0.5, 1.0])
    same, other = result.average_distances()
    assert same == pytest.approx((1.0 + 1.0 + 2.0 + 3.0) / 4)
    assert other == pytest.approx((2 + 3 + 0.5 + 0.2 + 2 + 2 + 4 + 1) / 8)
    assert result.predicted == ["A", "C", "A", "B"]


def test_cmc_is_monotone_and_reaches_one_at_the_gallery_size():
    rng = np.random.default_rng(3)
    gallery, probes = rng.standard_normal((12, 5)), rng.standard_normal((40, 5))
    labels = names(12)
    truth = [labels[i] for i in rng.integers(0, 12, 40)]
    for norm in NORMS:
        curve = identify(probes, truth, gallery, labels, norm).cmc()
        assert curve.shape == (12,)
        assert np.all(np.diff(curve) >= 0) and curve[-1] == 1.0
    assert cmc_curve([1, 1, 2], 4).tolist() == [2 / 3, 1.0, 1.0, 1.0]


@pytest.mark.parametrize("call, message", [
    (lambda: identify(np.ones((1, 3)), ["A"], np.ones((0, 3)), [], "l2"), "count, k"),
    (lambda: identify(np.ones((1, 3)), ["A"], np.ones((2, 4)), ["A", "B"]), "length"),
    (lambda: identify(np.ones((1, 3)), ["A"], np.eye(3)[:2], ["A", "A"]), "duplicated"),
    (lambda: identify(np.ones((1, 3)), ["Z"], np.eye(3)[:2], ["A", "B"]), "not in the gallery"),
    (lambda: identify(np.ones((1, 3)), ["A"], np.eye(3)[:2], ["A"]), "1 gallery names for 2"),
    (lambda: identify(np.ones((1, 3)), ["A"], np.zeros((2, 3)), ["A", "B"], "angle"), "zero"),
    (lambda: identify(np.ones((1, 3)), ["A"], np.eye(3)[:2], ["A", "B"], "l1"), "norm"),
    (lambda: identify(np.full((1, 3), np.nan), ["A"], np.eye(3)[:2], ["A", "B"]), "NaN"),
    (lambda: cmc_curve([0, 1], 3), "ranks"),
])
def test_bad_input_is_refused_clearly(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_far_apart_persons_are_all_recognised_from_shape_vectors():
    rng, identity, expression = world(identity_scale=20.0, expression_scale=0.5)
    neutrals, grid = faces(rng, identity, expression, 10, 4)
    (row, *_) = evaluate(neutrals, names(10), grid.reshape(-1, D), np.repeat(names(10), 4),
                         norms=("l2",))
    assert row.features == "shape" and row.rank1 == 1.0 and row.n_identity is None
    assert row.mean_same < row.mean_other


def training_and_test(seed=1):
    """D1 (80 neutrals), D2 (2 persons x 12 expressions) and D3 (10 persons x 5 expressions)."""
    rng, identity, expression = world(seed, identity_scale=1.0, expression_scale=8.0)
    d1, _ = faces(rng, identity, expression, 80, 1)
    d2_neutrals, d2 = faces(rng, identity, expression, 2, 12)
    spectra = training_spectra(d1, d2.reshape(-1, D), d2_neutrals, np.repeat([0, 1], 12))
    gallery, probes = faces(rng, identity, expression, 10, 5)
    return spectra, gallery, probes


def test_combined_model_removes_expressions_that_confuse_shape_vectors():
    spectra, gallery, probes = training_and_test()
    labels, truth = names(10), np.repeat(names(10), 5)
    flat = probes.reshape(-1, D)
    shape_rows = evaluate(gallery, labels, flat, truth)
    identity, expression = spectra.models(K_ID)
    id_rows = evaluate(gallery, labels, flat, truth, identity)
    idxp_rows = evaluate(gallery, labels, flat, truth, identity, expression)
    assert max(row.rank1 for row in shape_rows) < 0.8
    assert [row.features for row in idxp_rows] == ["identity+expression"] * 2
    assert all(row.rank1 == 1.0 for row in idxp_rows)
    assert idxp_rows[0].mean_same < id_rows[0].mean_same
    assert idxp_rows[0].n_expression == expression.n_components > 0


def test_sweep_couples_noise_and_expression_components():
    spectra, gallery, probes = training_and_test(2)
    labels, truth = names(10), np.repeat(names(10), 5)
    values = [3, K_ID, 20]
    rows = sweep_identity_components(spectra, values, gallery, labels, probes.reshape(-1, D),
                                     truth)
    assert len(rows) == 2 * len(values)
    assert [row.n_identity for row in rows] == [3, 3, K_ID, K_ID, 20, 20]
    sigmas = [row.sigma for row in rows[::2]]
    assert sigmas[0] > sigmas[1] > sigmas[2] > 0
    for row in rows[::2]:
        expected = select_components(spectra.expression.spectrum, D,
                                     target_sigma2=row.sigma ** 2)
        assert row.n_expression == expected
    only = sweep_identity_components(spectra, [K_ID], gallery, labels, probes.reshape(-1, D),
                                     truth, combined=False, norms=("angle",))
    assert len(only) == 1 and only[0].n_expression == 0 and only[0].features == "identity"
    with pytest.raises(ValueError, match="outside"):
        spectra.models(500)


def test_neutralize_recovers_the_neutral_face():
    spectra, gallery, probes = training_and_test(3)
    identity, expression = spectra.models(K_ID)
    neutral = neutralize(identity, expression, probes[0])
    before = np.abs(probes[0] - gallery[0]).mean()
    after = np.abs(neutral - gallery[0]).mean(axis=1)
    assert after.max() < 0.1 * before


def test_projected_bilinear_inference_matches_the_full_one():
    rng, identity, expression = world(4, expression_scale=3.0)
    neutrals, grid = faces(rng, identity, expression, 8, 4)
    model = fit_bilinear(fit_ppca(neutrals, 5), neutrals, grid, n_identity_modes=3)
    shape = grid[0, 1]
    full = infer_bilinear(model, shape, max_iterations=50, tolerance=0.0).identity_coefficients
    fast = bilinear_identity_features(model, shape[None], max_iterations=50)
    np.testing.assert_allclose(fast[0], full, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("kind", ["linear", "bilinear"])
def test_leave_one_out_runs_and_recognises(kind):
    rng, identity, expression = world(5, expression_scale=4.0)
    d1, _ = faces(rng, identity, expression, 60, 1)
    model = fit_ppca(d1, K_ID)
    neutrals, grid = faces(rng, identity, expression, 8, 4)
    result = leave_one_out(model, neutrals, grid, names(8), kind=kind, n_identity_modes=1,
                           max_iterations=20)
    assert result.distances.shape == (32, 8)
    assert result.probe_names[:4] == ["person00"] * 4
    assert result.rank1 >= 0.9
    with pytest.raises(ValueError, match="expressions must have shape"):
        leave_one_out(model, neutrals, grid[:5], names(8), kind=kind)


@pytest.mark.parametrize("seed", [1, 2])
def test_bilinear_leave_one_out_does_not_mistake_own_variation_for_identity(seed):
    """Expressions independent of identity, each person's own variation on top."""
    rng, identity, expression = world(seed, expression_scale=3.0)
    d1, _ = faces(rng, identity, expression, 60, 1)
    model = fit_ppca(d1, K_ID)
    neutrals, grid = faces(rng, identity, expression, 12, 4, noise=0.3)
    rates = {kind: leave_one_out(model, neutrals, grid, names(12), kind=kind,
                                 max_iterations=20).rank1 for kind in ("linear", "bilinear")}
    assert rates["linear"] == 1.0
    assert rates["bilinear"] >= 0.95


def test_leave_one_out_in_the_reduced_span_matches_the_full_computation():
    from facemorph_addon.models.expression import fit_expression_model
    from facemorph_addon.recognition.identification import combined_identity_features

    rng, identity, expression = world(6, expression_scale=4.0)
    d1, _ = faces(rng, identity, expression, 60, 1)
    model = fit_ppca(d1, K_ID)
    neutrals, grid = faces(rng, identity, expression, 6, 3)
    result = leave_one_out(model, neutrals, grid, names(6), kind="linear", norm="l2")
    others = np.arange(1, 6)
    full = fit_expression_model(grid[others].reshape(-1, D), neutrals[others],
                                np.repeat(np.arange(5), 3), sigma2=model.sigma2)
    probes = combined_identity_features(model, full, grid[0])
    gallery = combined_identity_features(model, full, neutrals)
    np.testing.assert_allclose(result.distances[:3], pairwise_distances(probes, gallery),
                               rtol=1e-8, atol=1e-10)
