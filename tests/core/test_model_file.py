"""The versioned face-model file, its validation, and model building from shapes and ICT."""

import os
import zipfile

import numpy as np
import pytest

from facemorph_addon.models.ict import FACE_VERTEX_COUNT
from facemorph_addon.models.model_file import (FORMAT_VERSION, ModelFileError,
                                        check_face_model, check_topology, load_model, save_model)
from facemorph_addon.models.ppca import PPCAModel, fit_ppca, infer
from facemorph_addon.models.shape_import import model_from_examples, model_from_ict

FACES = np.array([[0, 1, 4, 3], [1, 2, 5, 4], [3, 4, 7, 6], [4, 5, 8, -1]])
"""Three quads and a triangle over a 3 x 3 grid of vertices."""


def grid(rng, count, noise=1.0):
    """``count`` random faces (count, 9, 3) around a flat 3 x 3 grid."""
    base = np.stack(np.meshgrid(np.arange(3.0), np.arange(3.0), [0.0]), -1).reshape(9, 3) * 10
    return base + noise * rng.standard_normal((count, 9, 3))


def small_model(dtype=np.float64):
    rng = np.random.default_rng(0)
    neutrals = grid(rng, 6)
    expressions = neutrals[[0, 0, 1, 1, 2]] + grid(rng, 5, 0.5) - grid(rng, 1, 0)[0]
    model = model_from_examples(
        neutrals, FACES, expressions, [0, 0, 1, 1, 2], n_identity=3, units="mm",
        person_names=[f"p{i}" for i in range(6)],
        expression_names=["smile", "frown", "smile", "frown", "smile"],
        uv=rng.random((9, 2)), uv_faces=FACES, landmarks={"nose": 4, "chin": 7},
        region_masks={"centre": np.arange(9) == 4})
    if dtype != np.float64:
        model.identity = PPCAModel(**{name: getattr(model.identity, name).astype(dtype)
                                      for name in ("mean", "components", "variances", "spectrum")},
                                   sigma2=model.identity.sigma2)
    return model


def assert_models_equal(first, second):
    for part in ("identity", "expression"):
        one, other = getattr(first, part), getattr(second, part)
        assert (one is None) == (other is None)
        if one is not None:
            assert one.sigma2 == other.sigma2
            for name in ("mean", "components", "variances", "spectrum"):
                assert getattr(one, name).dtype == getattr(other, name).dtype
                np.testing.assert_array_equal(getattr(one, name), getattr(other, name))
    for name in ("faces", "uv", "uv_faces"):
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name))
    assert first.landmarks == second.landmarks and first.units == second.units
    assert list(first.person_names) == second.person_names
    assert list(first.expression_names) == second.expression_names
    for name in ("named_expressions", "region_masks"):
        one, other = getattr(first, name), getattr(second, name)
        assert list(one) == list(other)
        for key in one:
            np.testing.assert_array_equal(one[key], other[key])


def saved_arrays(tmp_path, model=None):
    path = tmp_path / "model.npz"
    save_model(path, small_model() if model is None else model)
    with np.load(path) as data:
        return path, dict(data)


def rewrite(path, arrays):
    with open(path, "wb") as stream:
        np.savez(stream, **arrays)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_save_load_round_trips_exactly(tmp_path, dtype):
    model = small_model(dtype)
    path = tmp_path / "face.npz"
    save_model(path, model)
    assert_models_equal(model, load_model(path))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["face.npz"]


def test_model_without_expression_or_uv_round_trips(tmp_path):
    model = small_model()
    model.expression, model.uv, model.uv_faces = None, None, None
    model.named_expressions = {}
    path = tmp_path / "face.npz"
    save_model(path, model)
    loaded = load_model(path)
    assert loaded.expression is None and loaded.uv is None
    assert_models_equal(model, loaded)


def test_model_is_saved_into_a_new_folder_with_the_usual_permissions(tmp_path):
    path = tmp_path / "new" / "folder" / "face.npz"
    save_model(path, small_model())
    assert_models_equal(small_model(), load_model(path))
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask
    assert [entry.name for entry in path.parent.iterdir()] == ["face.npz"]


def test_named_expressions_are_mean_labelled_deltas():
    rng = np.random.default_rng(5)
    neutrals = grid(rng, 5)
    persons = [0, 1, 2, 0]
    expressions = neutrals[persons] + rng.standard_normal((4, 9, 3))
    model = model_from_examples(neutrals, FACES, expressions, persons,
                                expression_names=np.array(["smile", "frown", "smile", "smile"]))
    deltas = (expressions - neutrals[persons]).reshape(4, -1)
    assert list(model.named_expressions) == ["smile", "frown"]
    np.testing.assert_allclose(model.named_expressions["smile"], deltas[[0, 2, 3]].mean(axis=0))
    np.testing.assert_allclose(model.named_expressions["frown"], deltas[1])
    np.testing.assert_allclose(model.expression.mean, deltas.mean(axis=0))
    assert model.identity.n_components == 4 and model.expression.dim == 27


def test_wrong_version_is_reported(tmp_path):
    path, arrays = saved_arrays(tmp_path)
    arrays["format_version"] = np.array(FORMAT_VERSION + 1)
    rewrite(path, arrays)
    message = f"model.npz: format version {FORMAT_VERSION + 1} is not supported; .*reads version {FORMAT_VERSION}$"
    with pytest.raises(ModelFileError, match=message):
        load_model(path)


def test_truncated_file_is_reported(tmp_path):
    path, _ = saved_arrays(tmp_path)
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 2])
    with pytest.raises(ModelFileError, match="model.npz: not a readable"):
        load_model(path)


def test_missing_array_is_reported(tmp_path):
    path, arrays = saved_arrays(tmp_path)
    del arrays["identity_sigma2"]
    rewrite(path, arrays)
    with pytest.raises(ModelFileError, match="missing arrays identity_sigma2 \\(truncated"):
        load_model(path)


def test_partial_expression_group_is_reported(tmp_path):
    path, arrays = saved_arrays(tmp_path)
    del arrays["expression_components"]
    rewrite(path, arrays)
    with pytest.raises(ModelFileError, match="expression_components"):
        load_model(path)


def test_pickled_objects_are_refused(tmp_path):
    path, arrays = saved_arrays(tmp_path)
    arrays["person_names"] = np.array(["a", object()], dtype=object)
    with open(path, "wb") as stream:
        np.savez(stream, **arrays)
    with pytest.raises(ModelFileError, match="model.npz: not a readable.*pickle"):
        load_model(path)


@pytest.mark.parametrize("key, value, message", [
    ("identity_components", lambda a: a[:-3], "components must have shape"),
    ("identity_mean", lambda a: np.where(np.arange(a.size) == 5, np.nan, a), "NaN"),
    ("identity_sigma2", lambda a: np.array(-1.0), "sigma2"),
    ("faces", lambda a: a + 9, "out of range"),
    ("landmark_indices", lambda a: a + 100, "landmark"),
    ("named_expression_deltas", lambda a: a[:, :6], "named expression"),
    ("region_masks", lambda a: a.astype(np.int64), "region_masks"),
    ("uv_faces", lambda a: a[:2], "uv_faces"),
    ("units", lambda a: np.array(3), "units"),
])
def test_tampered_arrays_are_reported(tmp_path, key, value, message):
    path, arrays = saved_arrays(tmp_path)
    arrays[key] = value(arrays[key])
    rewrite(path, arrays)
    with pytest.raises(ModelFileError, match=message) as error:
        load_model(path)
    assert "model.npz" in str(error.value)


def test_unknown_arrays_and_other_files_are_reported(tmp_path):
    path, arrays = saved_arrays(tmp_path)
    arrays["extra"] = np.zeros(3)
    rewrite(path, arrays)
    with pytest.raises(ModelFileError, match="unknown arrays extra$"):
        load_model(path)
    other = tmp_path / "other.npz"
    with zipfile.ZipFile(other, "w") as archive:
        archive.writestr("readme.txt", "hello")
    with pytest.raises(ModelFileError, match="other.npz"):
        load_model(other)
    with pytest.raises(FileNotFoundError, match="absent.npz"):
        load_model(tmp_path / "absent.npz")


def test_invalid_model_is_not_saved_and_the_old_file_survives(tmp_path):
    path = tmp_path / "face.npz"
    save_model(path, small_model())
    before = path.read_bytes()
    broken = small_model()
    broken.landmarks = {"nose": 99}
    with pytest.raises(ModelFileError, match="landmark 'nose'"):
        save_model(path, broken)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["face.npz"]


def test_check_face_model_rejects_mismatched_parts():
    model = small_model()
    model.expression = fit_ppca(np.random.default_rng(1).standard_normal((4, 30)))
    with pytest.raises(ModelFileError, match="expression model has length 30"):
        check_face_model(model, "mine")


def test_check_topology_names_the_target():
    model = small_model()
    check_topology(model, 9, FACES, name="Head")
    check_topology(model, 9)
    with pytest.raises(ModelFileError, match="9 vertices but Head has 10"):
        check_topology(model, 10, name="Head")
    with pytest.raises(ModelFileError, match="Head: faces differ .*first at face 2"):
        check_topology(model, 9, FACES[[0, 1, 3, 2]], name="Head")
    with pytest.raises(ModelFileError, match="4 faces but Head has 3"):
        check_topology(model, 9, FACES[:3], name="Head")
    triangles = FACES[:, :3]
    with pytest.raises(ModelFileError, match="Head: faces differ"):
        check_topology(model, 9, triangles, name="Head")


def test_check_topology_equates_triangles_with_padded_quads():
    model = small_model()
    model.faces = FACES[3:, :3]
    check_topology(model, 9, FACES[3:], name="tri")


def test_ict_model_round_trips_and_reproduces_ict_heads(ict, tmp_path):
    model = model_from_ict(ict, n_identity=20)
    assert model.n_vertices == FACE_VERTEX_COUNT and model.units == "mm"
    assert model.identity.n_components == 20 and model.expression.n_components == 57
    assert len(model.landmarks) == 68 and "jawOpen" in model.named_expressions
    check_topology(model, FACE_VERTEX_COUNT, ict.face_faces(), name="ICT face")
    weights = np.linspace(-1, 1, 20)
    head = ict.head(weights, {"jawOpen": 0.7})[:FACE_VERTEX_COUNT].reshape(-1) * 10
    expected = model.identity.mean + model.identity.components @ weights
    expected += 0.7 * model.named_expressions["jawOpen"]
    np.testing.assert_allclose(head, expected, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(infer(model.identity, ict.head(weights)[:FACE_VERTEX_COUNT]
                                     .reshape(-1) * 10), weights, atol=1e-5)
    path = tmp_path / "ict.npz"
    save_model(path, model)
    assert_models_equal(model, load_model(path))
    centimetres = model_from_ict(ict, n_identity=5, face_only=False, units="cm")
    assert centimetres.n_vertices == len(ict.neutral)
    assert centimetres.region_masks["face"].sum() == FACE_VERTEX_COUNT
    np.testing.assert_allclose(centimetres.identity.mean, ict.neutral.reshape(-1))
