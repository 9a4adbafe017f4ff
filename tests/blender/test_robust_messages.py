"""Bad arguments and bad files give a message naming the file, never a traceback, and
are never coerced silently into something else (exit 1 for a file whose content is unusable,
2 for bad usage: a missing input, an output that cannot be written)."""

import json
import shutil

import bpy
import numpy as np
import pytest

import facemorph_cli

SAMPLES = facemorph_cli.ROOT / "samples"
REFERENCE = SAMPLES / "reference" / "reference.json"
HEAD = SAMPLES / "reference" / "head_closed.obj"


@pytest.fixture(autouse=True)
def empty_scene_afterwards(facemorph):
    """Commands run in this process leave their imported objects behind: start the next
    test from an empty scene (a leftover 'head_closed' would rename later exports)."""
    yield
    facemorph.operators.data.scene.empty_scene()


def reference_with(tmp_path, change):
    """A copy of the sample reference file with ``change(info)`` applied."""
    info = json.loads(REFERENCE.read_text())
    info["mesh"] = str(SAMPLES / "reference" / info["mesh"])
    change(info)
    path = tmp_path / "reference.json"
    path.write_text(json.dumps(info))
    return path


def set_region(name, value):
    return lambda info: info["regions"].__setitem__(name, value)


def set_landmark(value):
    return lambda info: info["landmarks"].__setitem__("nose_tip", value)


@pytest.mark.parametrize("change, message", [
    (set_region("face", [0, 10 ** 9]), "region 'face': vertex index 1000000000 is out of range"),
    (set_region("face", [0, -1]), "region 'face': vertex index -1 is out of range"),
    (set_region("face", [0, 1.5]), "region 'face': vertex indices must be whole numbers, got 1.5"),
    (lambda info: info.__setitem__("regions", [1, 2]), "'regions' must be an object"),
    (set_landmark(True), "vertex index must be an integer, got True"),
])
def test_bad_reference_files_are_refused_with_their_name(cli, tmp_path, capsys, change, message):
    reference = reference_with(tmp_path, change)
    shutil.copy(SAMPLES / "scans" / "anna_smile.ply", tmp_path / "anna.ply")
    assert cli("register", tmp_path / "anna.ply", "--reference", reference, "-o", tmp_path / "out") == 1
    error = capsys.readouterr().err
    assert message in error and "Traceback" not in error, error
    assert str(reference) in error


@pytest.mark.parametrize("content, message", [
    ("{not json", "is not valid JSON: expecting property name enclosed in double quotes at line 1, column 2"),
    ('{"landmarks": {}}', "has no 'mesh' entry (the mesh file's name)"),
    ('{"mesh": "head.obj", "landmarks": []}', "needs 'landmarks' to be an object of name -> vertex index"),
    ('[1, 2]', "must hold a JSON object with 'mesh' and 'landmarks'"),
])
def test_unreadable_reference_files_are_refused_in_plain_words(cli, tmp_path, capsys, content, message):
    reference = tmp_path / "reference.json"
    reference.write_text(content)
    assert cli("detect-landmarks", SAMPLES / "scans" / "anna_smile.ply", "--reference", reference,
               "-o", tmp_path / "out") == 1
    error = capsys.readouterr().err
    assert f"reference file '{reference}' {message}" in error, error
    assert "Error(" not in error and error.count(str(reference)) == 1, error


def two_persons(folder):
    shutil.copy(HEAD, folder / "a.obj")
    shutil.copy(SAMPLES / "reference" / "head_open.obj", folder / "b.obj")
    return folder / "a.obj", folder / "b.obj"


@pytest.mark.parametrize("config, message", [
    ("neutral = a.obj\n", "not a valid INI file"),
    ("[p]\nneutral = a.obj\nxps = b.obj\n[p]\nneutral = a.obj\nxps = b.obj\n", "not a valid INI file"),
])
def test_bad_expression_configs_are_refused(cli, tmp_path, capsys, config, message):
    two_persons(tmp_path)
    (tmp_path / "xp.ini").write_text(config)
    assert cli("build-model", "--xp", tmp_path / "xp.ini", "-o", tmp_path / "m.npz") == 1
    error = capsys.readouterr().err
    assert message in error and str(tmp_path / "xp.ini") in error and "Traceback" not in error, error


def test_a_percent_sign_in_a_config_path_is_a_path(cli, tmp_path, capsys):
    folder = tmp_path / "100%"
    folder.mkdir()
    a, b = two_persons(folder)
    (tmp_path / "xp.ini").write_text("[a]\nneutral = 100%/a.obj\nxps = 100%/b.obj\n[b]\nneutral = 100%/b.obj\nxps = 100%/a.obj\n")
    assert cli("build-model", "--xp", tmp_path / "xp.ini", "-o", tmp_path / "m.npz") == 0
    assert "Traceback" not in capsys.readouterr().err


def test_build_model_checks_its_inputs_and_options(cli, tmp_path, capsys):
    a, b = two_persons(tmp_path)
    assert cli("build-model", "-o", tmp_path / "m.npz") == 1
    assert "no example meshes" in capsys.readouterr().err
    assert cli("build-model", a, b, "--components", "0", "-o", tmp_path / "m.npz") == 2
    assert cli("build-model", a, b, "--variance", "1.5", "-o", tmp_path / "m.npz") == 2
    assert cli("import-model", "--ict", tmp_path, "--components", "0", "-o", tmp_path / "m.npz") == 2
    (tmp_path / "small.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    assert cli("build-model", a, b, "--topology", tmp_path / "small.obj", "-o", tmp_path / "m.npz") == 1
    assert "topology mesh" in capsys.readouterr().err and not (tmp_path / "m.npz").exists()


def test_a_model_with_negative_variances_and_a_non_ict_npz_are_refused(cli, tmp_path, capsys):
    a, b = two_persons(tmp_path)
    assert cli("build-model", a, b, "-o", tmp_path / "m.npz") == 0
    with np.load(tmp_path / "m.npz") as data:
        arrays = {key: data[key] for key in data.files}
    arrays["identity_variances"] = -arrays["identity_variances"]
    np.savez(tmp_path / "negative.npz", **arrays)
    assert cli("fit", a, "--model", tmp_path / "negative.npz", "-o", tmp_path / "fit.json") == 1
    assert "variances must be >= 0" in capsys.readouterr().err
    assert cli("import-model", "--ict", tmp_path / "m.npz", "-o", tmp_path / "ict.npz") == 1
    error = capsys.readouterr().err
    assert "not an ICT-FaceKit npz (missing arrays" in error and "Traceback" not in error, error


@pytest.mark.parametrize("missing, message", [
    ("{}", "must be a list of vertex indices, got dict"),
    ("[1, 2.0]", "whole numbers, got 2.0"),
    ("[true]", "whole numbers, got True"),
    ("[1, 2", "is not valid JSON"),
])
def test_fill_holes_refuses_what_it_would_coerce(cli, tmp_path, capsys, missing, message):
    (tmp_path / "missing.json").write_text(missing)
    assert cli("fill-holes", HEAD, "--missing", tmp_path / "missing.json", "--method", "laplace",
               "-o", tmp_path / "out.obj") == 1
    error = capsys.readouterr().err
    assert message in error and str(tmp_path / "missing.json") in error and "Traceback" not in error, error


def test_fill_holes_writes_only_mesh_formats_and_never_its_input(cli, tmp_path, capsys):
    (tmp_path / "missing.json").write_text("[0]")
    shutil.copy(HEAD, tmp_path / "head.obj")
    before = (tmp_path / "head.obj").read_bytes()
    for output, message in ((tmp_path / "x.stl", "unsupported mesh format '.stl'"),
                            (tmp_path / "head.obj", "is the input mesh")):
        assert cli("fill-holes", tmp_path / "head.obj", "--missing", tmp_path / "missing.json",
                   "--method", "laplace", "-o", output) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "x.stl").exists() and (tmp_path / "head.obj").read_bytes() == before


def test_n_gons_are_triangulated_on_import(facemorph, tmp_path):
    (tmp_path / "ngon.obj").write_text("v 0 0 0\nv 2 0 0\nv 3 1 0\nv 1 3 0\nv -1 1 0\nf 1 2 3 4 5\nf 1 2 3\n")
    mesh_data = facemorph.operators.data.mesh_data
    faces = mesh_data.mesh_faces(mesh_data.import_mesh_file(tmp_path / "ngon.obj").data)
    assert faces.shape == (4, 3)


@pytest.mark.parametrize("content, message", [
    (None, "cannot be read: No such file or directory"),
    ("{not json", "is not valid JSON: expecting property name enclosed in double quotes at line 1, column 2"),
    ('{"mesh": "head_closed.obj"}', "has no 'landmarks' entry (an object of name -> vertex index)"),
    ('{"mesh": "gone.obj", "landmarks": {}}', "names the mesh"),
    ('{"mesh": "head_closed.obj", "landmarks": {"nose_tip": "7"}}', "vertex indices must be whole numbers, got '7'"),
    ('{"mesh": "head_closed.obj", "landmarks": {"nasion": 3, "nose_tip": 99999999, "chin": 5}}',
     ": landmarks nose_tip: vertex index 99999999 is out of range for"),
])
def test_load_reference_says_what_is_wrong_in_words_naming_the_file(empty_scene, tmp_path, content, message):
    reference = tmp_path / "reference.json"
    shutil.copy(HEAD, tmp_path / "head_closed.obj")
    if content is not None:
        reference.write_text(content)
    with pytest.raises(RuntimeError) as raised:
        bpy.ops.facemorph.load_reference(filepath=str(reference))
    assert f"reference file '{reference}'" in str(raised.value) and message in str(raised.value), raised.value
    assert "Error(" not in str(raised.value) and "Errno" not in str(raised.value)
    assert [obj.name for obj in bpy.data.objects] == []
