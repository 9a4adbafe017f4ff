"""`blender -c facemorph register`: batches with bad scans, resume after SIGKILL, safe names."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import bpy
import numpy as np
import pytest

import facemorph_cli

SAMPLES = facemorph_cli.ROOT / "samples"
REFERENCE = SAMPLES / "reference" / "reference.json"


def copy_scan(name, folder, new_name=None, landmarks=True):
    new_name = new_name or name
    shutil.copy(SAMPLES / "scans" / f"{name}.ply", folder / f"{new_name}.ply")
    if landmarks:
        shutil.copy(SAMPLES / "scans" / f"{name}.landmarks.json", folder / f"{new_name}.landmarks.json")


def ascii_ply(path, vertices, faces=()):
    lines = ["ply", "format ascii 1.0", f"element vertex {len(vertices)}",
             "property float x", "property float y", "property float z",
             f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    lines += [" ".join(str(v) for v in vertex) for vertex in vertices]
    lines += [f"3 {a} {b} {c}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


def nan_scan(folder, facemorph):
    """A real scan with one vertex at NaN, written by Blender's PLY exporter.

    Blender's PLY importer reads such a vertex as (0, 0, 0), so the batch sees a stray
    outlier vertex, which registration tolerates: this scan registers.
    """
    mesh_data = facemorph.operators.data.mesh_data
    obj = mesh_data.import_mesh_file(SAMPLES / "scans" / "anna_smile.ply")
    vertices = mesh_data.mesh_vertices(obj.data)
    vertices[100, 1] = np.nan
    mesh_data.set_vertex_coordinates(obj.data, vertices)
    mesh_data.export_mesh_file(obj, folder / "nan_vertices.ply")
    shutil.copy(SAMPLES / "scans" / "anna_smile.landmarks.json", folder / "nan_vertices.landmarks.json")


def sphere_scan(folder, facemorph):
    """A sphere (not a face) with the five landmarks placed where a face would have them."""
    bpy.ops.mesh.primitive_uv_sphere_add(radius=90.0, segments=96, ring_count=64)
    obj = bpy.context.active_object
    facemorph.operators.data.mesh_data.export_mesh_file(obj, folder / "sphere.ply")
    info = json.loads(REFERENCE.read_text())
    names = ["eye_outer_right", "eye_outer_left", "nose_tip", "mouth_corner_right", "mouth_corner_left"]
    reference_obj = facemorph.operators.data.mesh_data.import_mesh_file(SAMPLES / "reference" / "head_closed.obj")
    vertices = facemorph.operators.data.mesh_data.mesh_vertices(reference_obj.data)
    points = {n: vertices[info["landmarks"][n]] for n in names}
    (folder / "sphere.landmarks.json").write_text(json.dumps(
        {n: (90.0 * p / np.linalg.norm(p)).tolist() for n, p in points.items()}))


@pytest.fixture(scope="module")
def bad_batch(facemorph, tmp_path_factory):
    """A folder with one good scan and the bad cases, registered once."""
    folder = tmp_path_factory.mktemp("scans")
    copy_scan("anna_smile", folder)
    copy_scan("ben_anger", folder, "no_landmarks", landmarks=False)
    (folder / "unreadable.ply").write_bytes(os.urandom(4096))
    shutil.copy(SAMPLES / "scans" / "anna_smile.landmarks.json", folder / "unreadable.landmarks.json")
    ascii_ply(folder / "no_faces.ply", np.random.default_rng(0).normal(size=(50, 3)))
    shutil.copy(SAMPLES / "scans" / "anna_smile.landmarks.json", folder / "no_faces.landmarks.json")
    nan_scan(folder, facemorph)
    sphere_scan(folder, facemorph)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    out = tmp_path_factory.mktemp("out")
    code = facemorph.operators.cli.main.main(["register", str(folder), "--reference", str(REFERENCE), "-o", str(out)])
    return folder, out, code, before


def test_a_bad_scan_never_stops_the_batch(bad_batch):
    folder, out, code, before = bad_batch
    assert code == 1
    assert sorted(p.name for p in out.iterdir()) == [
        f"{name}_registered{suffix}" for name in ("anna_smile", "nan_vertices") for suffix in (".json", ".npz", ".obj")]
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    summary = json.loads((out / "anna_smile_registered.json").read_text())
    assert summary["median_distance_reference_units"] < 0.5


def test_each_failure_is_reported_with_its_reason(facemorph, bad_batch, capsys):
    folder, out, _, _ = bad_batch
    code = facemorph.operators.cli.main.main(["register", str(folder), "--reference", str(REFERENCE), "-o", str(out)])
    text = capsys.readouterr().out
    assert code == 1
    reasons = {"no_landmarks": "landmark file", "unreadable": "could not be read", "no_faces": "has no faces",
               "sphere": "not a face"}
    table = {line.split()[0]: line for line in text.splitlines() if line.split() and line.split()[0] in
             {*reasons, "anna_smile", "nan_vertices"}}
    assert "skipped" in table["anna_smile"] and "skipped" in table["nan_vertices"]
    for name, reason in reasons.items():
        assert "failed" in table[name] and reason in table[name], table[name]
    assert "6 scans: 0 registered, 2 already done, 4 failed" in text


def test_resume_after_sigkill_redoes_no_finished_scan(tmp_path):
    folder, out = tmp_path / "scans", tmp_path / "out"
    folder.mkdir()
    for name in ("anna_neutral", "ben_neutral", "chen_neutral"):
        copy_scan(name, folder)
    env = dict(os.environ, FACEMORPH_BLENDER_USER=str(tmp_path / "user"))
    command = [sys.executable, "-m", "facemorph_cli", "register", str(folder), "--reference", str(REFERENCE),
               "-o", str(out)]
    process = subprocess.Popen(command, cwd=facemorph_cli.ROOT, env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while not (out / "anna_neutral_registered.json").exists() and time.time() < deadline:
        time.sleep(0.2)
    process.send_signal(signal.SIGKILL)
    process.wait()
    first = (out / "anna_neutral_registered.obj").stat().st_mtime_ns
    result = subprocess.run(command, cwd=facemorph_cli.ROOT, env=env, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout[-2000:]
    assert "anna_neutral: skipped" in result.stdout
    assert (out / "anna_neutral_registered.obj").stat().st_mtime_ns == first
    registered = [name for name in ("ben_neutral", "chen_neutral") if f"{name}: ok" in result.stdout]
    batch = re.search(rf"3 scans: {len(registered)} registered, {3 - len(registered)} already done, 0 failed; "
                      r"batch ([\d.]+) s \(([\d.]+) s a registered scan\)", result.stdout)
    registering = sum(json.loads((out / f"{name}_registered.json").read_text())["seconds"] for name in registered)
    assert registered and batch and float(batch.group(1)) >= registering - 0.1, result.stdout[-2000:]
    assert float(batch.group(2)) == pytest.approx(float(batch.group(1)) / len(registered), abs=0.06)
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == []
    assert len(list(out.glob("*_registered.json"))) == 3


def test_output_names_cannot_leave_the_output_folder(core):
    results_folder = core("registration.results_folder")
    assert results_folder.safe_name("../x") == "_x"
    assert results_folder.safe_name("..") == "scan"
    names, _ = results_folder.output_names([Path("a/s.ply"), Path("b/s.ply")])
    assert len(set(names)) == 2 and all(name.startswith("s-") and "/" not in name for name in names)


def register_command(folder, out, *options):
    return ["register", str(folder), "--reference", str(REFERENCE), "-o", str(out), "--no-texture", *options]


def test_a_new_scan_whose_name_collides_is_registered_not_skipped(facemorph, tmp_path, capsys):
    folder, out = tmp_path / "scans", tmp_path / "out"
    folder.mkdir()
    copy_scan("anna_neutral", folder, "a_b")
    assert facemorph.operators.cli.main.main(register_command(folder, out)) == 0
    copy_scan("ben_neutral", folder, "a b")
    capsys.readouterr()
    assert facemorph.operators.cli.main.main(register_command(folder, out)) == 0
    text = capsys.readouterr().out
    renamed = next(line.split(" is written as ")[1].strip() for line in text.splitlines() if "'" in line
                   and "a b.ply' is written as" in line)
    assert "a_b: skipped" in text and f"{renamed}: ok" in text
    summary = json.loads((out / f"{renamed}_registered.json").read_text())
    assert summary["source"]["scan"]["path"] == str((folder / "a b.ply").absolute())
    assert summary["source"]["scan"]["size"] == (folder / "a b.ply").stat().st_size
    assert json.loads((out / "a_b_registered.json").read_text())["source"]["scan"]["path"].endswith("a_b.ply")


@pytest.mark.parametrize("option", [("--wsmooth", "-1"), ("--fsm-low", "nan"), ("--norm-cos", "5"),
                                    ("--wsmooth", "inf"), ("--tsize", "0"), ("--tsize", "-1"),
                                    ("--tsize", "100000")])
def test_an_option_out_of_range_is_a_usage_error_before_any_work(facemorph, tmp_path, capsys, option):
    out = tmp_path / "out"
    assert facemorph.operators.cli.main.main(register_command(SAMPLES / "scans", out, *option)) == 2
    assert option[0] in capsys.readouterr().err
    assert not out.exists()


def test_an_output_folder_that_cannot_be_written_is_a_usage_error(facemorph, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert facemorph.operators.cli.main.main(register_command(SAMPLES / "scans", blocker / "out")) == 2
    assert "cannot be written" in capsys.readouterr().err


def test_a_folder_another_batch_holds_is_refused_naming_it(facemorph, core, tmp_path, capsys):
    out = tmp_path / "out"
    with core("files.folder_lock").folder_lock(out):
        assert facemorph.operators.cli.main.main(register_command(SAMPLES / "scans", out)) == 1
    assert f"process {os.getpid()}" in capsys.readouterr().err
    assert list(out.iterdir()) == []


def test_a_folder_registered_with_other_options_is_resumed_only_with_redo(facemorph, tmp_path, capsys):
    folder, out = tmp_path / "scans", tmp_path / "out"
    folder.mkdir()
    copy_scan("chen_neutral", folder)
    assert facemorph.operators.cli.main.main(register_command(folder, out)) == 0
    first = json.loads((out / "chen_neutral_registered.json").read_text())
    assert first["options"]["registration"]["energy"]["wsmooth"] == 0.5
    assert facemorph.operators.cli.main.main(register_command(folder, out, "--wsmooth", "0.3")) == 1
    assert "other options" in capsys.readouterr().err
    assert facemorph.operators.cli.main.main(register_command(folder, out, "--wsmooth", "0.3", "--redo")) == 0
    again = json.loads((out / "chen_neutral_registered.json").read_text())
    assert again["options"]["registration"]["energy"]["wsmooth"] == 0.3


BOOTSTRAP_SCANS = ("anna_neutral", "ben_neutral", "anna_smile", "ben_anger")
"""Two persons, neutral and one expression each, in the order --bootstrap registers them."""


def bootstrap_batch(tmp_path, *options):
    """``(command, summaries)``: a --bootstrap both batch of :data:`BOOTSTRAP_SCANS` and a
    function reading each scan's summary JSON."""
    folder, out = tmp_path / "scans", tmp_path / "out"
    folder.mkdir()
    for name in BOOTSTRAP_SCANS:
        copy_scan(name, folder)
    command = ["register", str(folder), "--reference", str(REFERENCE), "-o", str(out),
               "--bootstrap", "both", "--no-texture", *options]

    def summaries():
        return {name: json.loads((out / f"{name}_registered.json").read_text())
                for name in BOOTSTRAP_SCANS}

    return command, summaries


def used_components(summaries):
    return {name: tuple(summary["model_components"].values()) for name, summary in summaries.items()}


def forget(out, name):
    """Delete a scan's outputs, as if the batch had been killed before it."""
    for path in out.glob(f"{name}_registered.*"):
        path.unlink()


def test_bootstrap_grows_the_model_scan_by_scan_and_again_after_a_resume(facemorph, tmp_path):
    command, summaries = bootstrap_batch(tmp_path)
    expected = {"anna_neutral": (0, 0), "ben_neutral": (1, 0), "anna_smile": (2, 0),
                "ben_anger": (2, 1)}
    assert facemorph.operators.cli.main.main(command) == 0
    assert used_components(summaries()) == expected
    forget(tmp_path / "out", "ben_anger")
    assert facemorph.operators.cli.main.main(command) == 0
    assert used_components(summaries()) == expected
    with np.load(tmp_path / "out" / "anna_smile_registered.npz") as data:
        assert data["model_vertices"].shape == (11352, 3)


def test_a_second_bootstrap_pass_uses_the_other_persons_and_resumes(facemorph, tmp_path):
    command, summaries = bootstrap_batch(tmp_path, "--bootstrap-passes", "2")
    expected = {"anna_neutral": (1, 1), "ben_neutral": (1, 1), "anna_smile": (2, 1),
                "ben_anger": (2, 1)}
    assert facemorph.operators.cli.main.main(command) == 0
    first = summaries()
    assert used_components(first) == expected
    assert {summary["bootstrap_pass"] for summary in first.values()} == {2}
    forget(tmp_path / "out", "ben_anger")
    assert facemorph.operators.cli.main.main(command) == 0
    again = summaries()
    assert used_components(again) == expected
    assert again["anna_smile"] == first["anna_smile"]
    assert again["ben_anger"]["bootstrap_pass"] == 2
    assert facemorph.operators.cli.main.main(command[:-1] + ["0"]) == 2


def test_scan_paths_given_relative_reach_workers_in_another_folder_as_absolute(core, tmp_path, monkeypatch):
    folder = tmp_path / "scans"
    folder.mkdir()
    copy_scan("anna_neutral", folder)
    (folder / "anna_neutral_registered.obj").write_text("")
    monkeypatch.chdir(tmp_path)
    paths = core("files.meshes").mesh_paths([Path("scans"), Path("scans/anna_neutral.ply")], registered=False)
    assert paths == [folder / "anna_neutral.ply"] * 2
    assert all(path.is_absolute() for path in paths)


def test_a_misspelled_landmark_is_a_warning_and_too_few_matching_an_error_naming_the_file(
        facemorph, tmp_path, capsys):
    scans = tmp_path / "scans"
    scans.mkdir()
    copy_scan("anna_neutral", scans, landmarks=False)
    copy_scan("ben_neutral", scans, landmarks=False)
    landmarks = json.loads((SAMPLES / "scans" / "anna_neutral.landmarks.json").read_text())
    landmarks["nose_tpi"] = landmarks.pop("nose_tip")
    (scans / "anna_neutral.landmarks.json").write_text(json.dumps(landmarks))
    few = {name: landmarks[name] for name in ("nose_tpi", "chin", "nasion")}
    (scans / "ben_neutral.landmarks.json").write_text(json.dumps(few))
    out = tmp_path / "out"
    assert facemorph.operators.cli.main.main(["register", "--reference", str(REFERENCE), "-o", str(out),
                                              str(scans)]) == 1
    warning = (f"anna_neutral (landmarks from '{scans / 'anna_neutral.landmarks.json'}'): landmarks the reference "
               "does not have, ignored: nose_tpi (did you mean nose_tip?); the reference's required landmarks it lacks: nose_tip")
    assert json.loads((out / "anna_neutral_registered.json").read_text())["warnings"] == [warning]
    captured = capsys.readouterr()
    text = captured.err + captured.out
    assert "anna_neutral: ok in" in text and f"; warning: {warning}" in text
    assert (f"ben_neutral (landmarks from '{scans / 'ben_neutral.landmarks.json'}'): only 2 of its landmarks are "
            "the reference's (chin, nasion); at least 3 are needed; unknown: nose_tpi (did you mean nose_tip?)") in text


def test_jobs_and_a_scheduler_together_are_a_usage_error(facemorph, tmp_path, capsys):
    out = tmp_path / "out"
    command = register_command(SAMPLES / "scans", out, "--jobs", "2", "--scheduler", "tcp://127.0.0.1:1")
    assert facemorph.operators.cli.main.main(command) == 2
    assert "not allowed with argument" in capsys.readouterr().err
    assert not out.exists()


def test_a_relative_landmark_folder_reaches_workers_as_an_absolute_path(facemorph, tmp_path,
                                                                       monkeypatch):
    monkeypatch.chdir(tmp_path)
    found = facemorph.operators.cli.batch.landmark_path(Path("/scans/ben_anger.ply"), Path("marks"))
    assert found == tmp_path / "marks" / "ben_anger.landmarks.json"
