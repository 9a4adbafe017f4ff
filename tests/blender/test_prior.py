"""The ICT face preset, Transfer Prior and the prior commands, on the installed extension."""

import json
import shutil
from pathlib import Path

import bpy
import numpy as np
import pytest

SAMPLES = Path(__file__).resolve().parents[2] / "samples"
PRIOR_REGIONS = {"face", "eyes", "lips", "mouth_interior"}


def test_ict_preset_is_the_reference_with_landmarks_regions_uvs_and_its_model(facemorph,
                                                                              empty_scene):
    assert bpy.ops.facemorph.load_ict_reference() == {"FINISHED"}
    settings = empty_scene.facemorph
    obj = settings.reference
    ops = facemorph.operators
    landmarks = ops.data.landmark_objects.reference_landmarks(obj)
    assert len(obj.data.vertices) == 9409 and len(landmarks) == 68
    assert PRIOR_REGIONS <= {group.name for group in obj.vertex_groups}
    assert len(obj.data.uv_layers) == 1
    vertices = ops.data.mesh_data.mesh_vertices(obj.data)
    assert vertices[landmarks["eye_outer_left"], 2] > vertices[landmarks["mouth_corner_left"], 2]
    assert vertices[landmarks["nose_tip"], 1] < vertices[landmarks["eye_outer_left"], 1]
    model = ops.data.model_cache.load_cached(settings.model_path)
    np.testing.assert_allclose(model.identity.mean.reshape(-1, 3), vertices, atol=1e-3)
    assert model.identity.n_components == 40 and "jawOpen" in model.named_expressions


def test_transfer_prior_on_the_sample_head_gives_sliders_that_move_its_face(facemorph,
                                                                           empty_scene):
    ops = facemorph.operators
    info = ops.cli.samples.read_reference()
    ref = ops.data.mesh_data.import_mesh_file(info.closed_path)
    ops.data.reference.mark_reference(ref, info.landmarks, {}, info.units)
    empty_scene.facemorph.reference = ref
    before = ops.data.mesh_data.mesh_vertices(ref.data).copy()
    assert bpy.ops.facemorph.transfer_prior() == {"FINISHED"}
    model = ops.data.model_cache.load_cached(empty_scene.facemorph.model_path)
    assert model.n_vertices == len(ref.data.vertices)
    report = json.loads(Path(empty_scene.facemorph.model_path).with_suffix(".transfer.json").read_text())
    assert len(report["extrapolated_share"]) == model.identity.n_components + model.expression.n_components \
        + len(model.named_expressions)
    assert all(0.0 <= share <= 1.0 for share in report["extrapolated_share"].values())
    assert ops.data.reference.reference_prior(ref) == empty_scene.facemorph.model_path
    np.testing.assert_array_equal(ops.data.mesh_data.mesh_vertices(ref.data), before)
    face = ops.data.mesh_data.vertex_group_mask(ref, "face")
    assert 0.2 < face.mean() < 0.8 and face[info.landmarks["nose_tip"]]
    assert {"eyes", "lips", "mouth_interior"} <= {group.name for group in ref.vertex_groups}
    head = next(obj for obj in bpy.data.objects if ops.data.model_head.is_model_head(obj))
    keys = head.data.shape_keys.key_blocks
    assert {"jawOpen", "mouthSmile_L", "eyeBlink_R", "id_00", "id_39"} <= set(keys.keys())
    chin = info.landmarks["chin"]
    jaw = ops.data.mesh_data.mesh_vertices(head.data)
    opened = np.array([list(point.co) for point in keys["jawOpen"].data])
    drop = opened[chin] - jaw[chin]
    assert drop[2] < -5.0, f"jawOpen should lower the chin (Blender Z up), moved it by {drop}"
    eye = info.landmarks["eye_outer_left"]
    assert np.linalg.norm(opened[eye] - jaw[eye]) < 0.2 * np.linalg.norm(drop)


def test_register_scan_uses_the_prior_transferred_onto_the_reference(facemorph, load_sample):
    import walkthrough

    ops = facemorph.operators
    _, scan, sample = load_sample("anna_smile")
    assert bpy.ops.facemorph.transfer_prior() == {"FINISHED"}
    for obj in bpy.context.selected_objects:
        obj.select_set(False)
    scan.select_set(True)
    bpy.context.view_layer.objects.active = scan
    assert bpy.ops.facemorph.register_scan() == {"FINISHED"}
    result = bpy.data.objects[f"{scan.name}_registered"]
    prior = ops.data.result_info.stored_info(result)["prior"]
    assert "prior (reference_prior.npz, 40 identity" in prior
    errors = walkthrough.walked_errors_mm(ops, scan, result, sample)
    measured = walkthrough.measured_vertices(ops.cli.samples.read_reference(), sample)
    assert np.median(errors[measured]) < 2.0


def test_the_ict_preset_registers_a_sample_scan_by_its_landmark_file_and_refuses_to_detect_it(
        facemorph, empty_scene):
    """The README's ICT path: the preset, step 3 with the sample's landmark file (detection
    refuses the procedural head around its nose and says what to do), Register Scan."""
    assert bpy.ops.facemorph.load_ict_reference() == {"FINISHED"}
    bpy.ops.wm.ply_import(filepath=str(SAMPLES / "scans" / "anna_smile.ply"), forward_axis="Y",
                          up_axis="Z")
    scan = bpy.context.selected_objects[0]
    bpy.context.view_layer.objects.active = scan
    with pytest.raises(RuntimeError, match="around the nose tip.*place or import its landmarks"):
        bpy.ops.facemorph.detect_landmarks()
    landmarks = SAMPLES / "scans" / "anna_smile.landmarks.json"
    assert bpy.ops.facemorph.import_landmarks(filepath=str(landmarks)) == {"FINISHED"}
    assert bpy.ops.facemorph.register_scan() == {"FINISHED"}
    result = bpy.data.objects[f"{scan.name}_registered"]
    assert len(result.data.vertices) == 9409
    info = facemorph.operators.data.result_info.stored_info(result)
    assert "prior (ict_face" in info["prior"]
    assert info["median_distance"] < 0.1


def test_transfer_model_command_writes_the_model_and_its_report(cli, tmp_path):
    out = tmp_path / "sample_prior.npz"
    assert cli("transfer-model", "--prior", "ict", "--reference",
               SAMPLES / "reference" / "reference.json", "-o", out) == 0
    report = json.loads(out.with_suffix(".transfer.json").read_text())
    assert report["registered"] and 0.4 < report["matched_vertices"] / report["vertices"] < 1.0
    assert set(report["extrapolated_share"]) >= {"identity_00", "jawOpen"}


def test_transfer_model_with_unknown_landmarks_fails_and_writes_nothing(cli, tmp_path):
    shutil.copy(SAMPLES / "reference" / "head_closed.obj", tmp_path / "head_closed.obj")
    info = json.loads((SAMPLES / "reference" / "reference.json").read_text())
    info["landmarks"] = {f"{name}_x": index for name, index in info["landmarks"].items()}
    info["landmarks"].update({name: info["landmarks"][f"{name}_x"] for name in (
        "eye_outer_right", "eye_outer_left", "nose_tip", "mouth_corner_right", "mouth_corner_left")})
    (tmp_path / "renamed.json").write_text(json.dumps(info))
    out = tmp_path / "out.npz"
    assert cli("transfer-model", "--reference", tmp_path / "renamed.json", "-o", out,
               "--landmark-map", "nose_tip=not_a_landmark",
               "--landmark-map", "eye_outer_left=nor_this") == 1
    assert not out.exists() and not out.with_suffix(".transfer.json").exists()


def reference_with_own_names(folder):
    """The sample reference file with every landmark under a name of its own (``L_<name>``)
    and the mapping of the five required ones onto the prior's names."""
    shutil.copy(SAMPLES / "reference" / "head_closed.obj", folder / "head_closed.obj")
    info = json.loads((SAMPLES / "reference" / "reference.json").read_text())
    info["landmarks"] = {f"L_{name}": index for name, index in info["landmarks"].items()}
    (folder / "own_names.json").write_text(json.dumps(info))
    required = ("eye_outer_right", "eye_outer_left", "nose_tip", "mouth_corner_right", "mouth_corner_left")
    return folder / "own_names.json", {f"L_{name}": name for name in required}


def test_transfer_model_maps_a_reference_s_own_landmark_names(cli, tmp_path, capsys):
    path, mapping = reference_with_own_names(tmp_path)
    out = tmp_path / "out.npz"
    assert cli("transfer-model", "--reference", path, "-o", out) == 1
    assert "lacks the landmarks" in capsys.readouterr().err and not out.exists()
    pairs = [argument for ours, theirs in mapping.items() for argument in ("--landmark-map", f"{ours}={theirs}")]
    assert cli("transfer-model", "--reference", path, "-o", out, *pairs) == 0
    line = next(line for line in capsys.readouterr().out.splitlines() if "most extrapolated modes" in line)
    listed = line.split("most extrapolated modes: ")[1].split(";")[0].split(", ")
    assert len(listed) == 5 and not any(mode.startswith("named:") for mode in listed)
    report = json.loads(out.with_suffix(".transfer.json").read_text())
    own_names = json.loads(path.read_text())["landmarks"]
    assert report["registered"] and report["ignored_landmarks"] == sorted(set(own_names) - set(mapping))


def test_transfer_prior_takes_the_landmark_map_of_the_panel(facemorph, empty_scene, tmp_path):
    path, mapping = reference_with_own_names(tmp_path)
    assert bpy.ops.facemorph.load_reference(filepath=str(path)) == {"FINISHED"}
    with pytest.raises(RuntimeError, match="lacks the landmarks.*Landmark Map"):
        bpy.ops.facemorph.transfer_prior()
    empty_scene.facemorph.prior_landmark_map = "L_nose_tip=nose_tip, oops"
    with pytest.raises(RuntimeError, match="Landmark Map expects NAME=PRIOR_NAME"):
        bpy.ops.facemorph.transfer_prior()
    empty_scene.facemorph.prior_landmark_map = ", ".join(f"{ours} = {theirs}" for ours, theirs in mapping.items())
    assert bpy.ops.facemorph.transfer_prior() == {"FINISHED"}
    model = facemorph.operators.data.model_cache.load_cached(empty_scene.facemorph.model_path)
    assert model.n_vertices == len(empty_scene.facemorph.reference.data.vertices)
    assert "L_nose_tip" in model.landmarks


def test_transfer_model_onto_a_reference_that_is_not_a_face_fails_and_writes_nothing(cli, tmp_path,
                                                                                   capsys):
    bpy.ops.mesh.primitive_uv_sphere_add(radius=100.0, segments=64, ring_count=32)
    ball = bpy.context.active_object
    bpy.ops.wm.obj_export(filepath=str(tmp_path / "ball.obj"), export_selected_objects=True,
                          export_materials=False)
    names = json.loads((SAMPLES / "reference" / "reference.json").read_text())["landmarks"]
    step = len(ball.data.vertices) // len(names)
    (tmp_path / "ball.json").write_text(json.dumps({
        "mesh": "ball.obj", "units": "mm", "landmarks": {name: i * step for i, name in enumerate(names)}}))
    bpy.data.objects.remove(ball)
    out = tmp_path / "ball_prior.npz"
    assert cli("transfer-model", "--reference", tmp_path / "ball.json", "-o", out) == 1
    error = capsys.readouterr().err
    assert "the prior does not fit reference" in error and "Traceback" not in error
    assert not out.exists() and not out.with_suffix(".transfer.json").exists()


def test_register_with_the_ict_preset_uses_the_bundled_prior(cli, tmp_path):
    scan = SAMPLES / "scans" / "anna_neutral.ply"
    assert cli("register", scan, "--reference", "ict", "-o", tmp_path, "--no-texture") == 0
    summary = json.loads((tmp_path / "anna_neutral_registered.json").read_text())
    assert summary["model_components"] == {"identity": 40, "expression": 57}
    assert summary["median_distance_reference_units"] < 1.0
    prior = summary["prior"]
    assert prior["model"] == "ict_face_prior.npz" and prior["identity_components"] == 40
    assert (prior["kind"], prior["expression_components"]) == (
        ("identity", 0) if prior["fallback"] else ("identity+expression", 57))
    assert prior["expression_mahalanobis"] >= prior["expression_max_sigma"] > 0.0


def test_load_and_save_reference_round_trip_landmarks_regions_and_mesh(facemorph, empty_scene,
                                                                       tmp_path):
    source = SAMPLES / "reference" / "reference.json"
    assert bpy.ops.facemorph.load_reference(filepath=str(source)) == {"FINISHED"}
    ops = facemorph.operators
    first = empty_scene.facemorph.reference
    info = json.loads(source.read_text())
    assert ops.data.landmark_objects.reference_landmarks(first) == info["landmarks"]
    assert {group.name for group in first.vertex_groups} == set(info["regions"])
    face = ops.data.mesh_data.vertex_group_mask(first, "face")
    assert np.array_equal(np.flatnonzero(face), sorted(info["regions"]["face"]))
    saved = tmp_path / "mine.json"
    assert bpy.ops.facemorph.save_reference(filepath=str(saved)) == {"FINISHED"}
    assert bpy.ops.facemorph.load_reference(filepath=str(saved)) == {"FINISHED"}
    second = empty_scene.facemorph.reference
    assert second != first
    assert ops.data.landmark_objects.reference_landmarks(second) == info["landmarks"]
    for name, indices in info["regions"].items():
        assert np.array_equal(np.flatnonzero(ops.data.mesh_data.vertex_group_mask(second, name)),
                              sorted(indices)), name
    np.testing.assert_allclose(ops.data.mesh_data.mesh_vertices(second.data),
                               ops.data.mesh_data.mesh_vertices(first.data), atol=1e-4)


def test_save_reference_onto_a_folder_writes_nothing(facemorph, empty_scene, tmp_path):
    assert bpy.ops.facemorph.load_reference(
        filepath=str(SAMPLES / "reference" / "reference.json")) == {"FINISHED"}
    (tmp_path / "adir.json").mkdir()
    with pytest.raises(RuntimeError, match="cannot write '.*adir.json': is a directory"):
        bpy.ops.facemorph.save_reference(filepath=str(tmp_path / "adir.json"))
    assert [path.name for path in tmp_path.iterdir()] == ["adir.json"]
    assert not any((tmp_path / "adir.json").iterdir())


def test_save_reference_adds_json_so_that_two_names_cannot_share_a_mesh(facemorph, empty_scene, tmp_path):
    assert bpy.ops.facemorph.load_reference(
        filepath=str(SAMPLES / "reference" / "reference.json")) == {"FINISHED"}
    for name in ("ref", "ref.txt"):
        assert bpy.ops.facemorph.save_reference(filepath=str(tmp_path / name)) == {"FINISHED"}
    assert sorted(path.name for path in tmp_path.iterdir()) == [
        "ref.json", "ref.txt.json", "ref.txt_mesh.obj", "ref_mesh.obj"]
    for name in ("ref.json", "ref.txt.json"):
        assert bpy.ops.facemorph.load_reference(filepath=str(tmp_path / name)) == {"FINISHED"}


def test_save_reference_keeps_the_reference_s_units_and_prior_and_load_reference_takes_them(
        facemorph, empty_scene, tmp_path):
    ops = facemorph.operators
    source = SAMPLES / "reference" / "reference.json"
    info = json.loads(source.read_text())
    in_cm = tmp_path / "head_cm.json"
    in_cm.write_text(json.dumps({**info, "mesh": str(source.parent / info["mesh"]), "units": "cm"}))
    assert bpy.ops.facemorph.load_reference(filepath=str(in_cm)) == {"FINISHED"}
    assert empty_scene.facemorph.units == "cm" and empty_scene.facemorph.model_path == ""
    prior = tmp_path / "transferred.npz"
    shutil.copyfile(facemorph.facemorph_addon.prior.prior_path("ict"), prior)
    ops.data.reference.set_reference_prior(empty_scene.facemorph.reference, str(prior))
    empty_scene.facemorph.units = "mm"
    saved = tmp_path / "saved" / "mine.json"
    saved.parent.mkdir()
    assert bpy.ops.facemorph.save_reference(filepath=str(saved)) == {"FINISHED"}
    assert json.loads(saved.read_text())["units"] == "cm"
    beside = saved.with_name("mine.prior.npz")
    assert beside.read_bytes() == prior.read_bytes()
    assert bpy.ops.facemorph.load_reference(filepath=str(saved)) == {"FINISHED"}
    loaded = empty_scene.facemorph.reference
    assert empty_scene.facemorph.units == "cm"
    assert Path(bpy.path.abspath(empty_scene.facemorph.model_path)) == beside
    assert ops.data.reference.reference_prior(loaded) == empty_scene.facemorph.model_path


def test_save_reference_without_a_prior_renames_an_older_prior_there_and_keeps_its_bytes(
        facemorph, empty_scene, tmp_path, capfd):
    assert bpy.ops.facemorph.load_reference(
        filepath=str(SAMPLES / "reference" / "reference.json")) == {"FINISHED"}
    assert not facemorph.operators.data.reference.reference_prior(empty_scene.facemorph.reference)
    saved = tmp_path / "mine.json"
    stale = tmp_path / "mine.prior.npz"
    older = []
    for content in (b"first stale prior", b"second stale prior"):
        stale.write_bytes(content)
        capfd.readouterr()
        assert bpy.ops.facemorph.save_reference(filepath=str(saved)) == {"FINISHED"}
        older.append(content)
        report = capfd.readouterr()
        assert "mine.prior.npz already there (not its prior) is now mine.prior.npz.old" in (
            report.out + report.err)
        assert not stale.exists()
    assert (tmp_path / "mine.prior.npz.old").read_bytes() == older[0]
    assert (tmp_path / "mine.prior.npz.old2").read_bytes() == older[1]
    assert bpy.ops.facemorph.load_reference(filepath=str(saved)) == {"FINISHED"}
    assert empty_scene.facemorph.model_path == ""


def test_load_reference_with_a_missing_mesh_fails_and_adds_nothing(facemorph, empty_scene,
                                                                   tmp_path):
    broken = tmp_path / "broken.json"
    broken.write_text(json.dumps({"mesh": "absent.obj", "landmarks": {}, "units": "mm"}))
    count = len(bpy.data.objects)
    with pytest.raises(RuntimeError, match="absent.obj', which does not exist"):
        bpy.ops.facemorph.load_reference(filepath=str(broken))
    assert len(bpy.data.objects) == count and empty_scene.facemorph.reference is None


def test_register_uses_the_prior_transferred_beside_the_reference_file(cli, tmp_path):
    folder = tmp_path / "reference"
    shutil.copytree(SAMPLES / "reference", folder)
    assert cli("transfer-model", "--reference", folder / "reference.json") == 0
    assert (folder / "reference.prior.npz").is_file()
    out = tmp_path / "out"
    assert cli("register", SAMPLES / "scans" / "ben_neutral.ply", "--reference",
               folder / "reference.json", "-o", out, "--no-texture") == 0
    summary = json.loads((out / "ben_neutral_registered.json").read_text())
    assert summary["model_components"] == {"identity": 40, "expression": 57}
