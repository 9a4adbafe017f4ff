"""Combined identity + expression model (2.1.1, 2.1.2), synthetic and on ICT-FaceKit faces."""

import numpy as np
import pytest

from facemorph_addon.models.expression import (combined_infer, combined_shape, expression_deltas,
                                              expression_free, fit_expression_model,
                                              transfer_expression)
from facemorph_addon.models.ict import CENTIMETRES_TO_MILLIMETRES, FACE_VERTEX_COUNT
from facemorph_addon.models.quality import per_vertex_distance
from facemorph_addon.models.ppca import fit_ppca, infer, ppca_from_components, reconstruct


def linear_faces(seed=0, n_vertices=40, k_id=6, k_xp=4):
    """Random identity and expression bases and a face generator."""
    rng = np.random.default_rng(seed)
    mean = rng.standard_normal(3 * n_vertices) * 50
    identity_basis = rng.standard_normal((3 * n_vertices, k_id))
    expression_basis = rng.standard_normal((3 * n_vertices, k_xp))
    return rng, mean, identity_basis, expression_basis


def fitted_pair(seed=0, k_id=4):
    """Identity and expression PPCA models fit from noisy synthetic faces."""
    rng, mean, identity_basis, expression_basis = linear_faces(seed)
    noise = 0.05
    neutrals = mean + rng.standard_normal((30, 6)) @ identity_basis.T
    neutrals += noise * rng.standard_normal(neutrals.shape)
    persons = np.repeat([0, 1, 2], 8)
    expressions = neutrals[persons] + rng.standard_normal((24, 4)) @ expression_basis.T
    expressions += noise * rng.standard_normal(expressions.shape)
    identity = fit_ppca(neutrals, k_id)
    expression = fit_expression_model(expressions, neutrals, persons, sigma2=identity.sigma2)
    return rng, identity, expression


def brute_force(identity, expression, shape, observed=None):
    rows = slice(None) if observed is None else np.repeat(observed, 3)
    c = np.hstack([identity.components, expression.components])[rows]
    lhs = c.T @ c + identity.sigma2 * np.eye(c.shape[1])
    return np.linalg.solve(lhs, c.T @ (shape - identity.mean - expression.mean)[rows])


def test_expression_deltas_subtract_each_persons_neutral():
    neutrals = np.arange(12.0).reshape(2, 6)
    expressions = np.ones((3, 6)) * 100
    deltas = expression_deltas(expressions, neutrals, [1, 0, 1])
    np.testing.assert_array_equal(deltas, expressions - neutrals[[1, 0, 1]])
    with pytest.raises(ValueError, match="index"):
        expression_deltas(expressions, neutrals, [0, 2, 1])


def test_expression_k_is_the_one_whose_sigma2_is_closest():
    rng, mean, identity_basis, expression_basis = linear_faces(1)
    neutrals = mean + rng.standard_normal((20, 6)) @ identity_basis.T
    neutrals += rng.standard_normal((20, 120))
    persons = np.repeat([0, 1], 10)
    expressions = (neutrals[persons] + rng.standard_normal((20, 4)) @ expression_basis.T
                   + rng.standard_normal((20, 120)))
    identity = fit_ppca(neutrals, 5)
    expression = fit_expression_model(expressions, neutrals, persons, sigma2=identity.sigma2)
    deltas = expressions - neutrals[persons]
    gaps = [abs(fit_ppca(deltas, k).sigma2 - identity.sigma2) for k in range(20)]
    assert expression.n_components == int(np.argmin(gaps))
    np.testing.assert_allclose(expression.mean, deltas.mean(axis=0), rtol=1e-12)


def test_combined_inference_equals_brute_force_solve():
    rng, identity, expression = fitted_pair()
    shapes = identity.mean + expression.mean + rng.standard_normal((3, identity.dim))
    fit = combined_infer(identity, expression, shapes)
    for shape, a_id, a_xp in zip(shapes, fit.identity_coefficients, fit.expression_coefficients):
        expected = brute_force(identity, expression, shape)
        np.testing.assert_allclose(np.concatenate([a_id, a_xp]), expected, rtol=1e-9,
                                   atol=1e-9 * np.abs(expected).max())
    np.testing.assert_allclose(fit.reconstruction,
                               combined_shape(identity, expression, fit.identity_coefficients,
                                              fit.expression_coefficients), rtol=1e-12)


def test_partial_combined_inference_equals_brute_force_solve():
    rng, identity, expression = fitted_pair(seed=2)
    shape = identity.mean + expression.mean + rng.standard_normal(identity.dim)
    observed = rng.random(identity.dim // 3) < 0.5
    shape[~np.repeat(observed, 3)] = np.nan
    fit = combined_infer(identity, expression, shape, observed)
    expected = brute_force(identity, expression, shape, observed)
    actual = np.concatenate([fit.identity_coefficients, fit.expression_coefficients])
    np.testing.assert_allclose(actual, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())
    assert np.isfinite(fit.reconstruction).all()


def exact_pair(seed=3):
    """Noise-free identity and expression models with independent bases."""
    _, mean, identity_basis, expression_basis = linear_faces(seed)
    identity = ppca_from_components(mean, identity_basis)
    expression = ppca_from_components(np.zeros_like(mean), expression_basis)
    return identity, expression


def test_noise_free_model_separates_identity_and_expression_exactly():
    identity, expression = exact_pair()
    a_id, a_xp = np.arange(1.0, 7.0), np.array([0.5, -1.0, 2.0, 0.25])
    shape = combined_shape(identity, expression, a_id, a_xp)
    observed = np.arange(identity.dim // 3) % 4 != 0
    for mask in (None, observed):
        fit = combined_infer(identity, expression, shape, mask)
        np.testing.assert_allclose(fit.identity_coefficients, a_id, rtol=1e-9)
        np.testing.assert_allclose(fit.expression_coefficients, a_xp, rtol=1e-9)
        np.testing.assert_allclose(expression_free(identity, fit), reconstruct(identity, a_id),
                                   rtol=1e-12)


def test_transfer_expression_swaps_the_expression_only():
    identity, expression = exact_pair(seed=4)
    source = combined_shape(identity, expression, np.ones(6), np.array([1.0, 0, 0, 2]))
    target = combined_shape(identity, expression, -np.ones(6), np.array([0, 3.0, 0, 0]))
    expected = combined_shape(identity, expression, -np.ones(6), np.array([1.0, 0, 0, 2]))
    np.testing.assert_allclose(transfer_expression(identity, expression, source, target),
                               expected, rtol=1e-9, atol=1e-9)


def test_mismatched_models_are_rejected():
    identity, expression = exact_pair()
    short = ppca_from_components(np.zeros(9), np.ones((9, 1)))
    with pytest.raises(ValueError, match="length"):
        combined_infer(identity, short, identity.mean)
    with pytest.raises(ValueError, match="observed"):
        combined_infer(identity, expression, identity.mean, np.ones(5, bool))


def ict_faces(ict, rng):
    """A face generator in mm over ICT's face region and a random-expression sampler."""
    n = FACE_VERTEX_COUNT
    scale = CENTIMETRES_TO_MILLIMETRES
    neutral = ict.neutral[:n].reshape(-1) * scale
    identity_modes = ict.identity_deltas[:, :n].reshape(len(ict.identity_deltas), -1) * scale
    blendshapes = ict.expression_deltas[:, :n].reshape(len(ict.expression_deltas), -1) * scale

    def faces(identity_weights, expression_weights=None):
        shapes = neutral + identity_weights @ identity_modes
        return shapes if expression_weights is None else shapes + expression_weights @ blendshapes

    def expressions(count, active=6):
        weights = np.zeros((count, len(blendshapes)))
        for row in weights:
            row[rng.choice(len(blendshapes), active, replace=False)] = rng.uniform(0.3, 1.0, active)
        return weights

    return faces, expressions


def test_ict_combined_model_separates_identity_from_expression(ict, capsys):
    """Identity model from 120 ICT identities (60 components), expressions from 2 persons x 40;
    held out: 20 new identities with new random expressions, in mm."""
    rng = np.random.default_rng(0)
    faces, expressions = ict_faces(ict, rng)
    n_modes = len(ict.identity_deltas)
    identity = fit_ppca(faces(rng.standard_normal((120, n_modes))), 60)
    persons = rng.standard_normal((2, n_modes))
    expression = fit_expression_model(faces(np.repeat(persons, 40, axis=0), expressions(80)),
                                      faces(persons), np.repeat([0, 1], 40), sigma2=identity.sigma2)
    held_out = rng.standard_normal((20, n_modes))
    truth, scans = faces(held_out), faces(held_out, expressions(20))
    observed = rng.random(FACE_VERTEX_COUNT) < 0.7

    true_coefficients = infer(identity, truth)
    identity_only = infer(identity, scans)
    combined = combined_infer(identity, expression, scans)
    partial = combined_infer(identity, expression, scans, observed)
    coefficient_error = np.linalg.norm(combined.identity_coefficients - true_coefficients, axis=1)
    baseline_error = np.linalg.norm(identity_only - true_coefficients, axis=1)
    free_error = per_vertex_distance(expression_free(identity, combined), truth)
    partial_error = per_vertex_distance(expression_free(identity, partial), truth)
    baseline_free = per_vertex_distance(reconstruct(identity, identity_only), truth)
    capacity = per_vertex_distance(reconstruct(identity, true_coefficients), truth)
    with capsys.disabled():
        print(f"\nICT separation (k_id={identity.n_components}, k_xp={expression.n_components}, "
              f"sigma={np.sqrt(identity.sigma2):.3f} mm): identity-coefficient error "
              f"{coefficient_error.mean():.2f} (identity-only model {baseline_error.mean():.2f}, "
              f"|a_id| {np.linalg.norm(true_coefficients, axis=1).mean():.2f}); expression-free "
              f"reconstruction vs true neutral {free_error.mean():.3f} mm (70% observed "
              f"{partial_error.mean():.3f} mm, identity-only {baseline_free.mean():.3f} mm, "
              f"model limit {capacity.mean():.3f} mm)")
    assert coefficient_error.mean() < 0.3 * baseline_error.mean()
    assert coefficient_error.mean() < 0.3 * np.linalg.norm(true_coefficients, axis=1).mean()
    assert free_error.mean() < 0.5 * baseline_free.mean()
    assert free_error.mean() < 1.0 and partial_error.mean() < 1.0
    assert free_error.mean() < capacity.mean() + 0.3
