"""`detect-landmarks` and `register --auto-landmarks` on the installed extension."""

import json
import shutil
from pathlib import Path

import bpy
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import facemorph_cli

SAMPLES = facemorph_cli.ROOT / "samples"
REFERENCE = SAMPLES / "reference" / "reference.json"
TURN = Rotation.from_rotvec(np.radians(120.0) * np.array([0.6, 0.0, 0.8])).as_matrix()
CM_PER_MM = 0.1
OPEN_MOUTH = {"jawOpen": 0.8}
MOUTH_BOUND_MM = 5.0
CORNER_BOUND_MM = 6.0


def turned_scan_in_cm(facemorph, name, folder):
    """Sample scan ``name`` turned by 120 degrees and written in cm; returns its true landmarks."""
    mesh_data = facemorph.operators.data.mesh_data
    obj = mesh_data.import_mesh_file(SAMPLES / "scans" / f"{name}.ply")
    vertices = mesh_data.mesh_vertices(obj.data)
    mesh_data.set_vertex_coordinates(obj.data, vertices @ TURN.T * CM_PER_MM)
    mesh_data.export_mesh_file(obj, folder / f"{name}.ply")
    bpy.data.objects.remove(obj)
    truth = json.loads((SAMPLES / "scans" / f"{name}.landmarks.json").read_text())
    return {key: np.array(xyz) @ TURN.T * CM_PER_MM for key, xyz in truth.items()}


def open_mouth_ict_scan(core, ict_folder, seed):
    """A virtual scan in metres of a random ICT-FaceKit identity with its mouth wide open
    (jawOpen 0.8), turned up to 40 degrees about each axis: (vertices, faces, the true
    positions of the ICT face's 68 landmarks by name, mm per unit)."""
    ict = core("models.ict").load_ict_facekit(ict_folder)
    scanner = core("synthetic.scanner")
    rng = np.random.default_rng(seed)
    head = ict.head(rng.standard_normal(len(ict.identity_deltas)), OPEN_MOUTH)
    scan = scanner.virtual_scan(head, ict.scanned_faces(), None,
                                scanner.ScannerOptions(max_rotation=0.0, units="m"), seed=seed,
                                source_units="cm")
    turn = Rotation.from_euler("YXZ", rng.uniform(-40.0, 40.0, 3), degrees=True).as_matrix()
    names = core("prior.ict_prior").MULTIPIE_NAMES
    truth = dict(zip(names, scan.truth[ict.landmarks_multipie68] @ turn.T))
    return scan.vertices @ turn.T, scan.faces, truth, 10.0 / scan.scale


def test_detect_landmarks_fits_the_scene_model_to_an_open_mouth(facemorph, core, empty_scene,
                                                                shared_data, capfd):
    """The ICT preset sets the bundled prior as the scene's model. Measured on this scan: with
    its fit the 20 mouth landmarks 1.2 mm off on average, the mouth corners at most 3.0 mm;
    without it (the mean face alone, as before) 13.0 and 10.8 mm."""
    ops = facemorph.operators
    assert bpy.ops.facemorph.load_ict_reference() == {"FINISHED"}
    vertices, faces, truth, mm = open_mouth_ict_scan(core, shared_data / "ict-facekit", seed=5)
    scan = ops.data.mesh_data.new_object("open_mouth", ops.data.mesh_data.new_mesh(
        "open_mouth", vertices, faces))
    bpy.context.view_layer.objects.active = scan
    capfd.readouterr()
    assert bpy.ops.facemorph.detect_landmarks() == {"FINISHED"}
    model_file = Path(empty_scene.facemorph.model_path).name
    assert f"landmarks on 'open_mouth' with the shape fit of '{model_file}'" in capfd.readouterr().out
    placed = ops.data.landmark_objects.scan_landmarks(scan)
    errors_mm = {name: np.linalg.norm(placed[name] - truth[name]) * mm for name in truth}
    mouth = [errors_mm[name] for name in list(truth)[48:]]
    assert np.mean(mouth) < MOUTH_BOUND_MM
    assert max(errors_mm["mouth_corner_left"], errors_mm["mouth_corner_right"]) < CORNER_BOUND_MM


def test_detect_landmarks_with_the_ict_preset_fits_its_prior_to_an_open_mouth(facemorph, core, cli, tmp_path,
                                                                           shared_data, capsys):
    """``--reference ict`` as ``register`` takes it: the bundled prior is the default model."""
    vertices, faces, truth, mm = open_mouth_ict_scan(core, shared_data / "ict-facekit", seed=5)
    scans = tmp_path / "scans"
    facemorph.operators.data.mesh_files.write_mesh_file(scans / "open_mouth.ply", vertices, faces)
    assert cli("detect-landmarks", scans, "--reference", "ict", "-o", tmp_path / "marks") == 0
    prior = facemorph.operators.ops.prior_reference.preset_path()
    assert f"model: {prior} (the reference's prior" in capsys.readouterr().out
    placed = json.loads((tmp_path / "marks" / "open_mouth.landmarks.json").read_text())
    errors_mm = {name: np.linalg.norm(np.array(placed[name]) - truth[name]) * mm for name in truth}
    assert np.mean([errors_mm[name] for name in list(truth)[48:]]) < MOUTH_BOUND_MM
    assert max(errors_mm["mouth_corner_left"], errors_mm["mouth_corner_right"]) < CORNER_BOUND_MM


def test_detected_landmarks_of_a_turned_scan_in_cm_register_it(facemorph, cli, tmp_path):
    scans, marks, out = tmp_path / "scans", tmp_path / "marks", tmp_path / "out"
    scans.mkdir()
    truth = turned_scan_in_cm(facemorph, "anna_neutral", scans)
    assert cli("detect-landmarks", scans, "--reference", REFERENCE, "-o", marks) == 0
    detected = json.loads((marks / "anna_neutral.landmarks.json").read_text())
    confidence = json.loads((marks / "anna_neutral.landmark_confidence.json").read_text())
    errors_mm = [np.linalg.norm(np.array(detected[key]) - truth[key]) / CM_PER_MM for key in truth]
    assert np.mean(errors_mm) < 4.0
    assert sorted(confidence) == sorted(detected) and all(0 <= c <= 1 for c in confidence.values())
    assert cli("register", scans, "--reference", REFERENCE, "--landmarks", marks, "-o", out) == 0
    summary = json.loads((out / "anna_neutral_registered.json").read_text())
    assert summary["median_distance_reference_units"] < 0.5
    assert sorted(summary["detected_landmarks"]) == sorted(detected)
    (marks / "anna_neutral.landmark_confidence.json").unlink()  # checked: now the user's own
    assert cli("register", scans, "--reference", REFERENCE, "--landmarks", marks, "-o", out) == 0
    assert json.loads((out / "anna_neutral_registered.json").read_text())["detected_landmarks"] == []


def test_auto_landmarks_batch_reports_a_non_face_and_finishes(facemorph, cli, tmp_path, capsys):
    scans, out = tmp_path / "scans", tmp_path / "out"
    scans.mkdir()
    shutil.copy(SAMPLES / "scans" / "anna_smile.ply", scans / "anna_smile.ply")
    bpy.ops.mesh.primitive_uv_sphere_add(radius=90.0, segments=96, ring_count=64)
    facemorph.operators.data.mesh_data.export_mesh_file(bpy.context.active_object, scans / "ball.ply")
    code = cli("register", scans, "--reference", REFERENCE, "--auto-landmarks", "-o", out)
    text = capsys.readouterr().out
    assert code == 1
    ball = next(line for line in text.splitlines() if line.split() and line.split()[0] == "ball")
    assert "failed" in ball and "is not a face" in ball
    summary = json.loads((out / "anna_smile_registered.json").read_text())
    reference_names = json.loads(REFERENCE.read_text())["landmarks"]
    assert sorted(summary["detected_landmarks"]) == sorted(reference_names)
    assert summary["median_distance_reference_units"] < 0.5
    assert not (scans / "anna_smile.landmarks.json").exists()


def test_detect_landmarks_on_a_turned_scan_in_cm_then_register_scan(facemorph, load_sample, capfd):
    ops = facemorph.operators
    reference, scan, sample = load_sample("anna_neutral")
    ops.data.landmark_objects.set_scan_landmarks(scan, {})
    vertices = ops.data.mesh_data.mesh_vertices(scan.data)
    ops.data.mesh_data.set_vertex_coordinates(scan.data, vertices @ TURN.T * CM_PER_MM)
    capfd.readouterr()
    assert bpy.ops.facemorph.detect_landmarks() == {"FINISHED"}
    assert "landmarks on 'anna_neutral' without a shape fit (the scene has no face model" \
        in capfd.readouterr().out
    placed = ops.data.landmark_objects.scan_landmarks(scan)
    truth = {name: xyz @ TURN.T * CM_PER_MM for name, xyz in sample.landmarks().items()}
    assert sorted(placed) == sorted(truth)
    errors_mm = [np.linalg.norm(placed[name] - truth[name]) / CM_PER_MM for name in truth]
    assert np.mean(errors_mm) < 4.0
    assert sorted(scan["facemorph_landmark_confidence"].keys()) == sorted(placed)
    assert ops.ops.registration.scan_inputs(scan, "")[-1] == set(placed)
    assert bpy.ops.facemorph.register_scan() == {"FINISHED"}
    result = bpy.data.objects[f"{scan.name}_registered"]
    assert len(result.data.vertices) == len(reference.data.vertices)


def test_the_registration_panel_offers_detect_landmarks_for_a_scan_without_landmarks(facemorph,
                                                                                    load_sample):
    import recording_layout

    ops = facemorph.operators
    _, scan, _ = load_sample("anna_neutral")
    ops.data.landmark_objects.set_scan_landmarks(scan, {})
    panel = recording_layout.draw(ops.ops.registration.FACEMORPH_PT_register, bpy.context)
    assert panel.operators[-2:] == ["facemorph.detect_landmarks", "facemorph.register_scan"]
    assert f"'{scan.name}' has 0 landmarks: detect them, check, then register" in panel.labels
    with pytest.raises(RuntimeError, match="find them with Detect Landmarks"):
        bpy.ops.facemorph.register_scan()
    assert bpy.ops.facemorph.detect_landmarks() == {"FINISHED"}
    panel = recording_layout.draw(ops.ops.registration.FACEMORPH_PT_register, bpy.context)
    assert "facemorph.detect_landmarks" not in panel.operators
    assert panel.operators[-1] == "facemorph.register_scan"


def test_the_panel_marks_doubtful_detected_landmarks_until_they_are_moved(facemorph, load_sample):
    import recording_layout

    ops = facemorph.operators
    _, scan, _ = load_sample("anna_neutral")
    ops.data.landmark_objects.set_scan_landmarks(scan, {})
    assert bpy.ops.facemorph.detect_landmarks() == {"FINISHED"}
    confidence = dict(scan["facemorph_landmark_confidence"])
    scan["facemorph_landmark_confidence"] = {**confidence, "nose_tip": 0.1, "chin": 0.2}
    icons = recording_layout.draw(ops.ops.landmark_tool.FACEMORPH_PT_landmarks, bpy.context).icons
    assert icons["nose_tip"] == icons["chin"] == "ERROR"
    assert all(icons[name] == "CHECKMARK" for name in confidence
               if name not in ("nose_tip", "chin") and confidence[name] >= 0.5)
    empty = next(e for e in ops.data.landmark_objects.landmark_empties(scan)
                 if e["facemorph_landmark"] == "chin")
    empty.location.z += 0.2
    placed = ops.data.landmark_objects.scan_landmarks(scan)
    ops.ops.landmark_tool.place_landmark(scan, "nose_tip", placed["nose_tip"] + 0.1)
    icons = recording_layout.draw(ops.ops.landmark_tool.FACEMORPH_PT_landmarks, bpy.context).icons
    assert icons["nose_tip"] == icons["chin"] == "CHECKMARK"
    detected = ops.ops.registration.scan_inputs(scan, "")[-1]
    assert detected == set(confidence) - {"nose_tip", "chin"}


def test_detect_landmarks_into_the_scan_folder_keeps_landmark_files_placed_by_hand(cli, tmp_path, capsys):
    for name in ("anna_neutral", "ben_neutral"):
        shutil.copy(SAMPLES / "scans" / f"{name}.ply", tmp_path / f"{name}.ply")
    by_hand = tmp_path / "anna_neutral.landmarks.json"
    shutil.copy(SAMPLES / "scans" / "anna_neutral.landmarks.json", by_hand)
    before = by_hand.read_bytes()
    for _ in range(2):
        assert cli("detect-landmarks", tmp_path, "--reference", REFERENCE, "-o", tmp_path) == 0
        assert by_hand.read_bytes() == before
        assert not (tmp_path / "anna_neutral.landmark_confidence.json").exists()
        assert "2 scans: 1 detected, 1 kept, 0 failed" in capsys.readouterr().out
        assert (tmp_path / "ben_neutral.landmark_confidence.json").exists()
