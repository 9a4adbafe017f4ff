"""Compactness, generalization and specificity of PPCA models."""

import numpy as np
import pytest

from facemorph_addon.models.ict import CENTIMETRES_TO_MILLIMETRES, FACE_VERTEX_COUNT
from facemorph_addon.models.quality import (compactness, generalization, per_vertex_distance,
                                           specificity)
from facemorph_addon.models.ppca import fit_ppca, infer, reconstruct


def low_rank(m=40, d=60, rank=3, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    data = 5 + rng.standard_normal((m, rank)) @ rng.standard_normal((rank, d)) * 3
    return data + noise * rng.standard_normal((m, d))


def test_per_vertex_distance_is_the_mean_euclidean_vertex_distance():
    first = np.zeros(6)
    second = np.array([3.0, 4.0, 0.0, 0.0, 0.0, 1.0])
    assert per_vertex_distance(first, second) == pytest.approx(3.0)
    np.testing.assert_allclose(per_vertex_distance(np.zeros((2, 6)), second), [3.0, 3.0])
    with pytest.raises(ValueError, match="3n"):
        per_vertex_distance(np.zeros(4), np.zeros(4))


def test_compactness_is_the_cumulative_variance_fraction():
    model = fit_ppca(low_rank(noise=0.1), 5)
    curve = compactness(model)
    np.testing.assert_allclose(curve, np.cumsum(model.spectrum) / model.spectrum.sum())
    assert curve[-1] == pytest.approx(1.0) and np.all(np.diff(curve) >= 0)
    assert curve[2] > 0.99


def test_generalization_matches_a_manual_cross_validation():
    data = low_rank(m=20, noise=0.5, seed=1)
    errors = generalization(data, 4, folds=5, rng=7)
    order = np.random.default_rng(7).permutation(20)
    for held_out in np.array_split(order, 5):
        model = fit_ppca(np.delete(data, held_out, axis=0), 4)
        expected = per_vertex_distance(reconstruct(model, infer(model, data[held_out])),
                                       data[held_out])
        np.testing.assert_allclose(errors[held_out], expected, rtol=1e-12)


def test_generalization_vanishes_in_the_data_subspace():
    exact = generalization(low_rank(), 3, folds=10, rng=0)
    assert exact.max() < 1e-9
    noisy = low_rank(noise=0.3, seed=2)
    assert generalization(noisy, 3, rng=0).mean() < 0.5 * generalization(noisy, 1, rng=0).mean()
    with pytest.raises(ValueError, match="folds"):
        generalization(noisy, 3, folds=1)


def test_specificity_of_a_mean_only_model_is_the_mean_to_nearest_example_distance():
    data = low_rank(noise=0.2, seed=3)
    model = fit_ppca(data, 0)
    expected = per_vertex_distance(data, data.mean(axis=0)).min()
    np.testing.assert_allclose(specificity(model, data, count=3, rng=0), expected, rtol=1e-12)
    full = specificity(fit_ppca(data), data, count=50, rng=0)
    assert full.shape == (50,) and np.all(full > 0)


def test_ict_identity_model_quality(ict, capsys):
    rng = np.random.default_rng(0)
    n = FACE_VERTEX_COUNT
    modes = ict.identity_deltas[:, :n].reshape(len(ict.identity_deltas), -1)
    faces = (ict.neutral[:n].reshape(-1) + rng.standard_normal((60, len(modes))) @ modes)
    faces *= CENTIMETRES_TO_MILLIMETRES
    model = fit_ppca(faces, 0.95)
    general = generalization(faces, 0.95, folds=10, rng=0).mean()
    mean_only = generalization(faces, 0, folds=10, rng=0).mean()
    specific = specificity(model, faces, count=20, rng=0).mean()
    with capsys.disabled():
        print(f"\nICT identity model (60 faces, 95% variance, k={model.n_components}): "
              f"generalization {general:.3f} mm (mean face {mean_only:.3f} mm), "
              f"specificity {specific:.3f} mm")
    assert general < 0.6 * mean_only
    assert 0 < specific < 2 * mean_only
