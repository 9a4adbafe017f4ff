"""Tests of the colour transform (thesis 4.3) and of the PPCA texture model and its file."""

import numpy as np
import pytest

from facemorph_addon.texture.color_transform import (ColorTransform, apply_color_transform,
                                             contrast_matrix, fit_color_transform,
                                             invert_color_transform)
from facemorph_addon.models.ppca import PPCAModel
from facemorph_addon.texture.model import (FORMAT_VERSION, TextureModel, TextureModelError,
                                           fit_texture_and_color, fit_texture_model,
                                           load_texture_model, save_texture_model,
                                           texture_coefficients)

KNOWN = ColorTransform(gains=np.array([1.2, 0.85, 1.05]), contrast=0.6,
                       offset=np.array([0.04, -0.03, 0.08]))


def assert_same_transform(found, expected, atol):
    assert np.allclose(found.gains, expected.gains, atol=atol)
    assert found.contrast == pytest.approx(expected.contrast, abs=atol)
    assert np.allclose(found.offset, expected.offset, atol=atol)


def test_contrast_matrix_blends_to_luminance():
    assert np.allclose(contrast_matrix(1.0), np.eye(3))
    grey = contrast_matrix(0.0) @ np.array([1.0, 0.0, 0.0])
    assert np.allclose(grey, 0.3)


def test_transform_matches_the_thesis_formula_and_inverts():
    colors = np.random.default_rng(0).random((50, 3))
    expected = colors @ contrast_matrix(KNOWN.contrast).T @ np.diag(KNOWN.gains) + KNOWN.offset
    assert np.allclose(apply_color_transform(colors, KNOWN), expected)
    assert np.allclose(invert_color_transform(expected, KNOWN), colors)


def test_fit_recovers_known_gains_contrast_and_offset():
    rng = np.random.default_rng(1)
    source = rng.random((64, 64, 3))
    target = apply_color_transform(source, KNOWN)
    assert_same_transform(fit_color_transform(source, target), KNOWN, 1e-7)
    noisy = target + rng.normal(scale=0.01, size=target.shape)
    assert_same_transform(fit_color_transform(source, noisy), KNOWN, 0.01)


def test_fit_ignores_nan_and_zero_weight_colours():
    rng = np.random.default_rng(2)
    source = rng.random((500, 3))
    target = apply_color_transform(source, KNOWN)
    weights = np.ones(500)
    target[:50] = rng.random((50, 3))
    weights[:50] = 0.0
    target[50:60] = np.nan
    assert_same_transform(fit_color_transform(source, target, weights), KNOWN, 1e-7)


def test_grey_source_gives_unit_contrast():
    grey = np.repeat(np.linspace(0, 1, 20)[:, None], 3, axis=1)
    found = fit_color_transform(grey, 2.0 * grey + 0.1)
    assert found.contrast == 1.0
    assert np.allclose(found.gains, 2.0) and np.allclose(found.offset, 0.1)


def low_rank_textures(rng, shape, count=12, rank=3):
    mean = 0.5 + 0.1 * rng.random(shape + (3,))
    modes = 0.05 * rng.standard_normal((rank,) + shape + (3,))
    weights = rng.standard_normal((count, rank))
    return mean + np.tensordot(weights, modes, axes=1)


@pytest.mark.parametrize("shape", [(300,), (24, 32)])
def test_texture_ppca_round_trips(shape):
    rng = np.random.default_rng(4)
    textures = low_rank_textures(rng, shape)
    model = fit_texture_model(textures, n_components=3)
    assert model.kind == ("vertex" if len(shape) == 1 else "uv")
    coefficients = texture_coefficients(model, textures[0])
    assert np.allclose(model.texture(coefficients), textures[0], atol=1e-9)
    observed = rng.random(shape) > 0.5
    partial = np.where(observed[..., None], textures[1], np.nan)
    assert np.allclose(model.texture(texture_coefficients(model, partial, observed)),
                       textures[1], atol=1e-6)


def test_uv_model_downsamples():
    textures = low_rank_textures(np.random.default_rng(5), (64, 64))
    model = fit_texture_model(textures, size=16)
    assert model.texture_shape == (16, 16)
    assert model.texture().shape == (16, 16, 3)


def test_texture_and_colour_fit_recovers_texture_and_transform():
    rng = np.random.default_rng(6)
    textures = low_rank_textures(rng, (400,), count=20)
    model = fit_texture_model(textures, n_components=3)
    truth = model.texture(np.array([1.0, -0.5, 0.3]))
    target = apply_color_transform(truth, KNOWN)
    observed = rng.random(400) > 0.3
    fit = fit_texture_and_color(model, np.where(observed[:, None], target, np.nan), observed,
                                iterations=50)
    assert np.abs(fit.texture - target).max() < 1e-3
    assert_same_transform(fit.transform, KNOWN, 0.05)


def test_texture_model_file_round_trip(tmp_path):
    rng = np.random.default_rng(7)
    uv = rng.random((10, 2))
    uv_faces = np.array([[0, 1, 2, -1], [2, 3, 4, 5]])
    model = fit_texture_model(low_rank_textures(rng, (8, 8)), n_components=2, uv=uv,
                              uv_faces=uv_faces)
    path = tmp_path / "texture.npz"
    save_texture_model(path, model)
    loaded = load_texture_model(path)
    assert loaded.kind == "uv" and loaded.texture_shape == (8, 8)
    assert np.array_equal(loaded.ppca.components, model.ppca.components)
    assert np.array_equal(loaded.uv, uv) and np.array_equal(loaded.uv_faces, uv_faces)
    assert list(tmp_path.iterdir()) == [path]


def write_arrays(path, **changes):
    model = fit_texture_model(low_rank_textures(np.random.default_rng(8), (20,)), n_components=2)
    save_texture_model(path, model)
    with np.load(path) as data:
        arrays = dict(data)
    arrays.update(changes)
    arrays = {key: value for key, value in arrays.items() if value is not None}
    np.savez(path, **arrays)


@pytest.mark.parametrize("changes, message", [
    ({"format_version": np.array(FORMAT_VERSION + 1)}, "format version"),
    ({"mean": None}, "missing"),
    ({"extra": np.zeros(2)}, "unknown"),
    ({"kind": np.array("voxel")}, "kind"),
    ({"texture_shape": np.array([21])}, "model length"),
    ({"mean": np.full(60, np.nan)}, "NaN"),
])
def test_damaged_texture_model_files_are_refused(tmp_path, changes, message):
    path = tmp_path / "texture.npz"
    write_arrays(path, **changes)
    with pytest.raises(TextureModelError, match=message):
        load_texture_model(path)


def test_pickles_and_garbage_are_refused(tmp_path):
    path = tmp_path / "texture.npz"
    np.save(tmp_path / "object.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    path.write_bytes((tmp_path / "object.npy").read_bytes())
    with pytest.raises(TextureModelError, match="not a readable"):
        load_texture_model(path)
    with pytest.raises(FileNotFoundError):
        load_texture_model(tmp_path / "missing.npz")


def test_inconsistent_model_is_not_saved(tmp_path):
    ppca = PPCAModel(np.zeros(9), np.zeros((9, 1)), 0.0, np.zeros(1), np.zeros(1))
    with pytest.raises(TextureModelError):
        TextureModel(ppca, "vertex", (4,))
    assert not list(tmp_path.iterdir())
