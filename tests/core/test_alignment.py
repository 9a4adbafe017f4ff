"""Similarity / rigid alignment from corresponding points and named landmarks."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from skimage.transform import SimilarityTransform

from facemorph_addon.geometry.alignment import (LandmarkError, Similarity, align_landmarks, fit_rigid,
                                       fit_similarity, landmark_positions, match_landmarks)

NAMES = ["eye_l", "eye_r", "nose", "mouth_l", "mouth_r", "chin"]


def random_similarity(rng, scale):
    rotation = Rotation.random(random_state=rng).as_matrix()
    return Similarity(scale, rotation, rng.normal(scale=50.0, size=3))


def face_points(rng, count=6):
    return rng.normal(scale=5.0, size=(count, 3))


@pytest.mark.parametrize("scale", [10.0, 0.001, 1.0])
def test_known_similarity_is_recovered(scale):
    rng = np.random.default_rng(1)
    truth = random_similarity(rng, scale)
    source = face_points(rng)
    fit = fit_similarity(source, truth.apply(source))
    assert fit.transform.scale == pytest.approx(scale, rel=1e-9)
    np.testing.assert_allclose(fit.transform.rotation, truth.rotation, atol=1e-9)
    np.testing.assert_allclose(fit.transform.translation, truth.translation, atol=1e-9 * 50)
    assert fit.rms < 1e-9 * max(scale, 1.0) * 50


def test_three_points_are_enough():
    rng = np.random.default_rng(2)
    truth = random_similarity(rng, 2.5)
    source = face_points(rng, 3)
    fit = fit_similarity(source, truth.apply(source))
    np.testing.assert_allclose(fit.transform.matrix(), truth.matrix(), atol=1e-9)


def test_rigid_keeps_unit_scale_and_recovers_motion():
    rng = np.random.default_rng(3)
    truth = random_similarity(rng, 1.0)
    source = face_points(rng, 50)
    fit = fit_rigid(source, truth.apply(source))
    assert fit.transform.scale == 1.0
    np.testing.assert_allclose(fit.transform.rotation, truth.rotation, atol=1e-9)
    scaled = fit_rigid(source, 2.0 * truth.apply(source))
    assert scaled.transform.scale == 1.0
    assert scaled.rms > 1.0


def test_residuals_are_in_target_units():
    rng = np.random.default_rng(4)
    truth = random_similarity(rng, 10.0)
    source = face_points(rng)
    target = truth.apply(source)
    target[2] += [0.0, 0.0, 3.0]
    fit = fit_similarity(source, target)
    assert fit.residuals.argmax() == 2
    assert fit.rms == pytest.approx(np.sqrt(np.mean(fit.residuals ** 2)))
    assert 0.5 < fit.residuals[2] < 3.0


def test_noisy_fit_matches_scikit_image_umeyama():
    rng = np.random.default_rng(10)
    source, target = face_points(rng, 12), face_points(rng, 12) * 3.0 + 7.0
    expected = SimilarityTransform.from_estimate(source, target).params
    np.testing.assert_allclose(fit_similarity(source, target).transform.matrix(), expected,
                               atol=1e-9)


def test_weights_ignore_an_outlier():
    rng = np.random.default_rng(5)
    truth = random_similarity(rng, 0.001)
    source = face_points(rng, 8)
    target = truth.apply(source)
    target[0] += 1.0
    weights = np.ones(8)
    weights[0] = 0.0
    fit = fit_similarity(source, target, weights)
    np.testing.assert_allclose(fit.transform.matrix(), truth.matrix(), atol=1e-9)
    assert fit.residuals[0] == pytest.approx(np.sqrt(3.0), rel=1e-6)


def test_weighted_fit_matches_repeated_points():
    rng = np.random.default_rng(6)
    source, target = face_points(rng), face_points(rng)
    weights = np.array([1, 2, 3, 1, 1, 2], dtype=float)
    repeated = np.repeat(np.arange(6), weights.astype(int))
    weighted = fit_similarity(source, target, weights).transform
    plain = fit_similarity(source[repeated], target[repeated]).transform
    np.testing.assert_allclose(weighted.matrix(), plain.matrix(), atol=1e-12)


def test_reflection_is_never_returned():
    rng = np.random.default_rng(7)
    source = face_points(rng)
    mirrored = source * [-1.0, 1.0, 1.0]
    rotation = fit_similarity(source, mirrored).transform.rotation
    assert np.linalg.det(rotation) == pytest.approx(1.0)


def test_inverse_and_matrix():
    rng = np.random.default_rng(8)
    transform = random_similarity(rng, 3.0)
    points = face_points(rng)
    round_trip = transform.inverse().apply(transform.apply(points))
    np.testing.assert_allclose(round_trip, points, atol=1e-9)
    homogeneous = np.c_[points, np.ones(len(points))] @ transform.matrix().T
    np.testing.assert_allclose(homogeneous[:, :3], transform.apply(points), atol=1e-12)


def test_align_landmarks_by_name():
    rng = np.random.default_rng(9)
    truth = random_similarity(rng, 10.0)
    points = face_points(rng)
    source = dict(zip(NAMES, points))
    target = {name: truth.apply(p) for name, p in zip(NAMES[::-1], points[::-1])}
    target["forehead"] = np.zeros(3)
    result = align_landmarks(source, target)
    assert result.names == sorted(NAMES)
    np.testing.assert_allclose(result.transform.matrix(), truth.matrix(), atol=1e-8)
    assert set(result.residual_by_name) == set(NAMES)
    assert result.rms < 1e-8


def test_landmark_positions_from_vertex_indices():
    vertices = np.arange(30, dtype=float).reshape(10, 3)
    positions = landmark_positions({"a": 2, "b": np.int64(5)}, vertices)
    np.testing.assert_array_equal(positions["b"], vertices[5])


def test_fewer_than_three_common_landmarks():
    source = {"a": [0, 0, 0], "b": [1, 0, 0], "c": [0, 1, 0]}
    target = {"a": [0, 0, 0], "b": [1, 0, 0], "d": [0, 1, 0]}
    with pytest.raises(LandmarkError, match=r"at least 3 .* found 2 .*source only: \['c'\]"):
        match_landmarks(source, target)


def test_collinear_landmarks():
    line = {name: [float(i), 2.0 * i, 0.0] for i, name in enumerate(NAMES[:4])}
    with pytest.raises(LandmarkError, match="source: points are collinear"):
        align_landmarks(line, {name: np.random.default_rng(0).normal(size=3) for name in line})
    with pytest.raises(LandmarkError, match="target: points are collinear"):
        fit_similarity(face_points(np.random.default_rng(0), 4), list(line.values()))


def test_coincident_landmarks():
    with pytest.raises(LandmarkError, match="all points coincide"):
        fit_similarity(np.ones((4, 3)), face_points(np.random.default_rng(0), 4))


def test_duplicated_landmark_names():
    pairs = [("nose", [0, 0, 0]), ("eye", [1, 0, 0]), ("nose", [0, 1, 0])]
    with pytest.raises(LandmarkError, match="'nose' is duplicated"):
        match_landmarks(pairs, dict(pairs))


def test_nan_landmark_is_named():
    source = {"a": [0, 0, 0], "b": [1, 0, 0], "c": [0, np.nan, 0]}
    with pytest.raises(LandmarkError, match="source: landmark 'c' has NaN"):
        match_landmarks(source, source)
    with pytest.raises(LandmarkError, match="NaN or infinite coordinates .*index 2"):
        fit_similarity(list(source.values()), np.eye(3))


def test_bad_vertex_indices():
    vertices = np.zeros((4, 3))
    with pytest.raises(LandmarkError, match="'b': vertex index 9 is out of range for 4"):
        landmark_positions({"a": 0, "b": 9}, vertices)
    with pytest.raises(LandmarkError, match="'a' and 'b' are both on vertex 1"):
        landmark_positions({"a": 1, "b": 1}, vertices)
    with pytest.raises(LandmarkError, match="must be an integer"):
        landmark_positions({"a": 1.5}, vertices)


def test_bad_shapes_and_weights():
    points = face_points(np.random.default_rng(0), 4)
    with pytest.raises(LandmarkError, match="source has 4 points but target has 3"):
        fit_similarity(points, points[:3])
    with pytest.raises(LandmarkError, match="positive weight, got 2"):
        fit_similarity(points, points, [1, 1, 0, 0])
    with pytest.raises(LandmarkError, match="non-negative"):
        fit_similarity(points, points, [1, 1, -1, 1])
    with pytest.raises(LandmarkError, match="must be 3 coordinates"):
        match_landmarks({"a": [0, 0], "b": [0, 0, 1], "c": [1, 0, 0]}, {"a": 0, "b": 0, "c": 0})
