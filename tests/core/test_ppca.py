"""PPCA fit (eq. 2.5), inference (eq. 2.7, 3.1), sampling and the reduced model (2.2)."""

import numpy as np
import pytest

from facemorph_addon.models.ppca import (fit_ppca, infer, mahalanobis_norm, noise_variances,
                                  ppca_from_components, reconstruct, sample, select_components)
from facemorph_addon.models.reduced import fit_reduced_ppca


def examples(m, d, seed=0, offset=100.0):
    """m examples of length d with a decaying, well separated spectrum around a large mean."""
    rng = np.random.default_rng(seed)
    scales = 10.0 * 0.8 ** np.arange(d)
    basis = np.linalg.qr(rng.standard_normal((d, d)))[0]
    return offset + (rng.standard_normal((m, d)) * scales) @ basis.T


def reference_pca(data):
    """Mean, eigenvalues w^2 / m and directions from a plain SVD of the centred data."""
    mean = data.mean(axis=0)
    _, singular, right_t = np.linalg.svd(data - mean, full_matrices=False)
    return mean, singular ** 2 / len(data), right_t.T


def assert_same_columns(actual, expected, rtol=1e-8):
    """Columns equal up to sign."""
    signs = np.sign(np.sum(actual * expected, axis=0))
    np.testing.assert_allclose(actual * signs, expected, rtol=rtol,
                               atol=rtol * np.abs(expected).max())


def brute_force(model, shape, observed=None):
    rows = slice(None) if observed is None else np.repeat(observed, 3)
    c = model.components[rows]
    lhs = c.T @ c + model.sigma2 * np.eye(model.n_components)
    return np.linalg.solve(lhs, c.T @ (shape[rows] - model.mean[rows]))


@pytest.mark.parametrize("m, d", [(20, 90), (60, 12)])
def test_all_components_is_plain_pca(m, d):
    data = examples(m, d)
    model = fit_ppca(data)
    mean, variances, directions = reference_pca(data)
    rank = min(m - 1, d)
    assert model.n_components == rank and model.sigma2 == 0.0
    np.testing.assert_allclose(model.mean, mean, rtol=1e-12)
    np.testing.assert_allclose(model.spectrum, variances[:rank], rtol=1e-9)
    assert_same_columns(model.components, directions[:, :rank] * np.sqrt(variances[:rank]))


@pytest.mark.parametrize("m, d, k", [(30, 150, 7), (200, 27, 5)])
def test_sigma2_and_components_follow_eq_2_5(m, d, k):
    data = examples(m, d, seed=1)
    model = fit_ppca(data, k)
    _, singular, right_t = np.linalg.svd(data - data.mean(axis=0), full_matrices=False)
    sigma2 = np.sum(singular[k:] ** 2) / (m * (d - k))
    assert model.sigma2 == pytest.approx(sigma2, rel=1e-10)
    expected = right_t[:k].T * np.sqrt(singular[:k] ** 2 / m - sigma2)
    assert_same_columns(model.components, expected)
    np.testing.assert_allclose(model.variances, singular[:k] ** 2 / m, rtol=1e-9)


def test_m_greater_than_dimension_matches_svd():
    data = examples(500, 9, seed=2)
    model = fit_ppca(data, 4)
    mean, variances, directions = reference_pca(data)
    assert model.spectrum.shape == (9,)
    np.testing.assert_allclose(model.spectrum, variances, rtol=1e-9)
    assert model.sigma2 == pytest.approx(variances[4:].mean(), rel=1e-10)
    assert_same_columns(model.components, directions[:, :4] * np.sqrt(variances[:4] - model.sigma2))


def test_float32_examples_give_the_float64_model():
    data = examples(25, 300, seed=3).astype(np.float32)
    single = fit_ppca(data, 10)
    double = fit_ppca(data.astype(np.float64), 10)
    assert single.components.dtype == np.float64
    np.testing.assert_allclose(single.components, double.components, rtol=1e-10, atol=1e-12)


def test_fraction_keeps_the_smallest_count_reaching_it():
    data = examples(40, 60, seed=4)
    spectrum = fit_ppca(data).spectrum
    cumulative = np.cumsum(spectrum) / spectrum.sum()
    for fraction in (0.5, 0.9, 0.99, 1.0):
        k = fit_ppca(data, fraction).n_components
        assert cumulative[k - 1] >= fraction - 1e-12
        assert k == 1 or cumulative[k - 2] < fraction


def test_target_sigma2_picks_the_closest_noise_variance():
    data = examples(40, 60, seed=5)
    spectrum = fit_ppca(data).spectrum
    candidates = [fit_ppca(data, k).sigma2 for k in range(len(spectrum) + 1)]
    target = 0.5 * (candidates[6] + candidates[7]) * 1.01
    model = fit_ppca(data, target_sigma2=target)
    assert model.n_components == int(np.argmin(np.abs(np.array(candidates) - target))) == 6
    np.testing.assert_allclose(noise_variances(spectrum, 60), candidates, rtol=1e-12)


@pytest.mark.parametrize("bad", [0.0, 1.5, -1, 40, True, "all"])
def test_invalid_component_counts_are_rejected(bad):
    with pytest.raises((ValueError, TypeError)):
        select_components(np.ones(39), 60, bad)


def test_non_finite_examples_are_rejected():
    data = examples(10, 30)
    data[3, 7] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        fit_ppca(data)


@pytest.mark.parametrize("k", [5, 29])
def test_inference_equals_brute_force_solve(k):
    data = examples(30, 90, seed=6)
    model = fit_ppca(data, k)
    shape = examples(1, 90, seed=7)[0]
    expected = brute_force(model, shape)
    np.testing.assert_allclose(infer(model, shape), expected, rtol=1e-9,
                               atol=1e-9 * np.abs(expected).max())


def test_partial_inference_equals_brute_force_solve():
    data = examples(30, 120, seed=8)
    model = fit_ppca(data, 8)
    shape = examples(1, 120, seed=9)[0]
    observed = np.random.default_rng(0).random(40) < 0.6
    shape[~np.repeat(observed, 3)] = np.nan
    expected = brute_force(model, shape, observed)
    np.testing.assert_allclose(infer(model, shape, observed), expected, rtol=1e-9,
                               atol=1e-9 * np.abs(expected).max())


def test_non_orthogonal_components_infer_like_brute_force():
    rng = np.random.default_rng(10)
    model = ppca_from_components(rng.standard_normal(60), rng.standard_normal((60, 6)), sigma2=0.3)
    shape = rng.standard_normal(60)
    np.testing.assert_allclose(infer(model, shape), brute_force(model, shape), rtol=1e-9)
    assert model.variances == pytest.approx(
        np.sort(np.linalg.eigvalsh(model.components.T @ model.components))[::-1] + 0.3)


def test_noise_free_inference_recovers_coefficients_and_batches():
    data = examples(12, 60, seed=11)
    model = fit_ppca(data)
    coefficients = np.random.default_rng(1).standard_normal((3, model.n_components))
    shapes = reconstruct(model, coefficients)
    np.testing.assert_allclose(infer(model, shapes), coefficients, atol=1e-9)
    observed = np.zeros(20, bool)
    observed[:15] = True
    np.testing.assert_allclose(infer(model, shapes, observed), coefficients, atol=1e-7)


def test_too_few_observed_vertices_give_minimum_norm_solution():
    data = examples(12, 60, seed=12)
    model = fit_ppca(data)
    observed = np.zeros(20, bool)
    observed[:2] = True
    shape = data[0]
    rows = np.repeat(observed, 3)
    expected = np.linalg.lstsq(model.components[rows], shape[rows] - model.mean[rows],
                               rcond=None)[0]
    np.testing.assert_allclose(infer(model, shape, observed), expected, rtol=1e-8, atol=1e-10)


def test_posterior_shrinks_towards_the_mean_as_eq_2_8():
    data = examples(30, 90, seed=13)
    model = fit_ppca(data, 6)
    shape = data[0]
    directions = model.components / np.sqrt(model.variances - model.sigma2)
    expected = model.mean + directions @ ((1 - model.sigma2 / model.variances)
                                          * (directions.T @ (shape - model.mean)))
    np.testing.assert_allclose(reconstruct(model, infer(model, shape)), expected, rtol=1e-10)


def test_samples_follow_the_model_covariance():
    model = fit_ppca(examples(8, 15, seed=14))
    shapes = sample(model, rng=3, count=40000)
    covariance = np.cov(shapes.T)
    expected = model.components @ model.components.T
    assert np.abs(covariance - expected).max() < 0.05 * np.abs(expected).max()
    np.testing.assert_allclose(shapes.mean(axis=0), model.mean, atol=0.05 * np.sqrt(expected.max()))


def test_mahalanobis_norm_is_the_coefficient_norm():
    model = fit_ppca(examples(8, 15))
    coefficients = np.arange(14.0).reshape(2, 7)
    np.testing.assert_allclose(mahalanobis_norm(model, coefficients),
                               np.linalg.norm(coefficients, axis=1))
    with pytest.raises(ValueError):
        mahalanobis_norm(model, np.ones(3))


def test_reduced_model_matches_the_reduced_fit_and_extends_by_examples():
    data = examples(25, 90, seed=15)
    excluded = np.zeros(30, bool)
    excluded[[2, 5, 11, 29]] = True
    rows = ~np.repeat(excluded, 3)
    model = fit_reduced_ppca(data, excluded, 6)
    reduced = fit_ppca(data[:, rows], 6)
    assert model.sigma2 == pytest.approx(reduced.sigma2, rel=1e-12)
    assert_same_columns(model.components[rows], reduced.components)
    centred = data - data.mean(axis=0)
    left, singular, _ = np.linalg.svd(centred[:, rows], full_matrices=False)
    weights = left[:, :6] * np.sqrt(1 / 25 - reduced.sigma2 / singular[:6] ** 2)
    assert_same_columns(model.components, centred.T @ weights)


def test_noisy_samples_add_the_isotropic_noise_variance():
    model = fit_ppca(examples(30, 20, seed=16), 3)
    clean = np.var(sample(model, rng=4, count=20000), axis=0).sum()
    noisy = np.var(sample(model, rng=4, count=20000, noise=True), axis=0).sum()
    assert model.sigma2 > 0
    assert noisy - clean == pytest.approx(20 * model.sigma2, rel=0.05)
