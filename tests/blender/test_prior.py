"""The ICT face preset, Transfer Prior and the prior commands, on the installed extension."""

import json
import shutil
from pathlib import Path

import bpy
import numpy as np

SAMPLES = Path(__file__).resolve().parents[2] / "samples"
PRIOR_REGIONS = {"face", "eyes", "lips", "mouth_interior"}


def test_ict_preset_is_the_reference_with_landmarks_regions_uvs_and_its_model(facemorph,
                                                                              empty_scene):
    assert bpy.ops.facemorph.load_ict_reference() == {"FINISHED"}
    settings = empty_scene.facemorph
    obj = settings.reference
    ops = facemorph.operators
    landmarks = ops.landmarks.reference_landmarks(obj)
    assert len(obj.data.vertices) == 9409 and len(landmarks) == 68
    assert PRIOR_REGIONS <= {group.name for group in obj.vertex_groups}
    assert len(obj.data.uv_layers) == 1
    vertices = ops.mesh_data.mesh_vertices(obj.data)
    assert vertices[landmarks["eye_outer_left"], 2] > vertices[landmarks["mouth_corner_left"], 2]
    assert vertices[landmarks["nose_tip"], 1] < vertices[landmarks["eye_outer_left"], 1]
    model = ops.model_cache.load_cached(settings.model_path)
    np.testing.assert_allclose(model.identity.mean.reshape(-1, 3), vertices, atol=1e-3)
    assert model.identity.n_components == 40 and "jawOpen" in model.named_expressions


def test_transfer_prior_on_the_sample_head_gives_sliders_that_move_its_face(facemorph,
                                                                           empty_scene):
    ops = facemorph.operators
    info = ops.samples.read_reference()
    ref = ops.reference.import_reference(info.closed_path, "reference", info)
    empty_scene.facemorph.reference = ref
    before = ops.mesh_data.mesh_vertices(ref.data).copy()
    assert bpy.ops.facemorph.transfer_prior() == {"FINISHED"}
    model = ops.model_cache.load_cached(empty_scene.facemorph.model_path)
    assert model.n_vertices == len(ref.data.vertices)
    np.testing.assert_array_equal(ops.mesh_data.mesh_vertices(ref.data), before)
    head = next(obj for obj in bpy.data.objects if ops.model_head.is_model_head(obj))
    keys = head.data.shape_keys.key_blocks
    assert {"jawOpen", "mouthSmile_L", "eyeBlink_R", "id_00", "id_39"} <= set(keys.keys())
    chin = info.landmarks["chin"]
    jaw = ops.mesh_data.mesh_vertices(head.data)
    opened = np.array([list(point.co) for point in keys["jawOpen"].data])
    drop = opened[chin] - jaw[chin]
    assert drop[2] < -5.0, f"jawOpen should lower the chin (Blender Z up), moved it by {drop}"
    eye = info.landmarks["eye_outer_left"]
    assert np.linalg.norm(opened[eye] - jaw[eye]) < 0.2 * np.linalg.norm(drop)


def test_transfer_model_command_writes_the_model_and_its_report(cli, tmp_path):
    out = tmp_path / "sample_prior.npz"
    assert cli("transfer-model", "--prior", "ict", "--reference",
               SAMPLES / "reference" / "reference.json", "-o", out) == 0
    report = json.loads(out.with_suffix(".transfer.json").read_text())
    assert report["registered"] and 0.4 < report["matched_vertices"] / report["vertices"] < 1.0
    assert set(report["extrapolated_share"]) >= {"identity_00", "jawOpen"}


def test_transfer_model_with_unknown_landmarks_fails_and_writes_nothing(cli, tmp_path):
    for name in ("head_closed.obj",):
        shutil.copy(SAMPLES / "reference" / name, tmp_path / name)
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


def test_register_with_the_ict_preset_uses_the_bundled_prior(cli, tmp_path):
    scan = SAMPLES / "scans" / "anna_neutral.ply"
    assert cli("register", scan, "--reference", "ict", "-o", tmp_path, "--no-texture") == 0
    summary = json.loads((tmp_path / "anna_neutral_registered.json").read_text())
    assert summary["model_components"] == {"identity": 40, "expression": 57}
    assert summary["median_distance_reference_units"] < 1.0
