"""`register` survives crafted scan files and landmark files: one crash-prone PLY, a FIFO or
/dev/zero as a landmark file fail their scan with a message; the batch goes on, writes its
summary, accepts a UTF-8 BOM, and can write into its own input folder."""

import json
import os
import shutil
import struct
import subprocess
import sys

import numpy as np
import pytest

import facemorph_cli

SAMPLES = facemorph_cli.ROOT / "samples"
REFERENCE = SAMPLES / "reference" / "reference.json"
LANDMARKS = SAMPLES / "scans" / "anna_smile.landmarks.json"


def crafted_ply(path, vertex_count):
    """A 250-byte binary PLY whose header claims ``vertex_count`` vertices."""
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {vertex_count}\nproperty float x\n"
              "property float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\n"
              "end_header\n").encode()
    path.write_bytes(header + struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0) + b"\x03" + struct.pack("<3i", 0, 1, 2))
    shutil.copy(LANDMARKS, path.with_suffix(".landmarks.json"))


def nan_scan(path, fraction=0.002):
    """anna_smile with ``fraction`` of its vertices NaN (Blender's importer reads them as the
    origin), written by rewriting the binary PLY's vertex rows."""
    data = (SAMPLES / "scans" / "anna_smile.ply").read_bytes()
    start = data.index(b"end_header\n") + len(b"end_header\n")
    count = int(data.split(b"element vertex ")[1].split()[0])
    vertices = np.frombuffer(data, dtype="<f4", count=3 * count, offset=start).reshape(-1, 3).copy()
    vertices[np.random.default_rng(1).choice(count, int(fraction * count), replace=False)] = np.nan
    path.write_bytes(data[:start] + vertices.tobytes() + data[start + vertices.nbytes:])
    shutil.copy(LANDMARKS, path.with_suffix(".landmarks.json"))


@pytest.fixture(scope="module")
def battery(tmp_path_factory):
    """A folder of crafted inputs and two good scans, registered by a separate process into
    the folder itself (a crash there cannot take the test session down)."""
    folder = tmp_path_factory.mktemp("scans")
    crafted_ply(folder / "segfault.ply", 2 ** 31 - 1)
    crafted_ply(folder / "abort.ply", 10 ** 10)
    (folder / "oob.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 2000000000\n")
    shutil.copy(LANDMARKS, folder / "oob.landmarks.json")
    for name in ("fifo", "zero", "utf16"):
        shutil.copy(SAMPLES / "scans" / "ben_neutral.ply", folder / f"{name}.ply")
    os.mkfifo(folder / "fifo.landmarks.json")
    (folder / "zero.landmarks.json").symlink_to("/dev/zero")
    (folder / "utf16.landmarks.json").write_text(LANDMARKS.read_text(), encoding="utf-16")
    shutil.copy(SAMPLES / "scans" / "anna_smile.ply", folder / "anna_smile.ply")
    shutil.copy(LANDMARKS, folder / "anna_smile.landmarks.json")
    shutil.copy(SAMPLES / "scans" / "chen_neutral.ply", folder / "bom.ply")
    (folder / "bom.landmarks.json").write_bytes(
        b"\xef\xbb\xbf" + (SAMPLES / "scans" / "chen_neutral.landmarks.json").read_bytes())
    nan_scan(folder / "nan_origin.ply")
    env = dict(os.environ, FACEMORPH_BLENDER_USER=str(tmp_path_factory.mktemp("user")))
    command = [sys.executable, "-m", "facemorph_cli", "register", str(folder), "--reference", str(REFERENCE),
               "-o", str(folder), "--no-texture"]
    result = subprocess.run(command, cwd=facemorph_cli.ROOT, env=env, capture_output=True, text=True, timeout=900)
    return folder, result, command, env


def rows(text):
    """The summary table's rows by scan name."""
    return {line.split()[0]: line for line in text.splitlines() if len(line.split()) > 1}


def test_crafted_files_fail_their_scan_and_the_batch_goes_on(battery):
    folder, result, _, _ = battery
    assert result.returncode == 1, (result.returncode, result.stderr[-3000:])
    assert "Traceback" not in result.stderr
    table = rows(result.stdout)
    reasons = {"segfault": "2147483647 vertex", "abort": "10000000000 vertex", "oob": "names v 2000000000",
               "fifo": "fifo.landmarks.json' is not a regular file",
               "zero": "zero.landmarks.json' is not a regular file",
               "utf16": "utf16.landmarks.json' is not UTF-8 text"}
    for name, reason in reasons.items():
        assert "failed" in table[name] and reason in table[name], table[name]
    assert all("ok" in table[name].split() for name in ("anna_smile", "bom", "nan_origin"))
    assert "9 scans: 3 registered, 0 already done, 6 failed" in result.stdout
    assert json.loads((folder / "bom_registered.json").read_text())["median_distance_reference_units"] < 0.5


def test_nan_vertices_are_dropped_with_a_warning_and_spoil_nothing(battery):
    folder = battery[0]
    clean, spoiled = (json.loads((folder / f"{name}_registered.json").read_text())
                      for name in ("anna_smile", "nan_origin"))
    assert any("dropped 103 vertices with NaN" in warning for warning in spoiled["warnings"]), spoiled["warnings"]
    assert spoiled["median_distance_reference_units"] < 1.2 * clean["median_distance_reference_units"] + 0.01
    assert spoiled["seconds"] < 2.0 * clean["seconds"] + 2.0


def test_a_rerun_into_the_input_folder_skips_its_own_outputs(battery):
    folder, _, command, env = battery
    result = subprocess.run(command, cwd=facemorph_cli.ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert result.returncode == 1 and "9 scans: 0 registered, 3 already done, 6 failed" in result.stdout
    assert "anna_smile_registered" not in rows(result.stdout)


def test_an_empty_folder_is_an_error(cli, tmp_path, capsys):
    assert cli("register", tmp_path, "--reference", REFERENCE, "-o", tmp_path / "out") == 1
    assert f"no .ply or .obj scan files in '{tmp_path}'" in capsys.readouterr().err


def test_the_reference_mesh_is_named_as_such(cli, tmp_path, capsys):
    info = json.loads(REFERENCE.read_text())
    info["mesh"] = "missing.obj"
    (tmp_path / "reference.json").write_text(json.dumps(info))
    shutil.copy(SAMPLES / "scans" / "anna_smile.ply", tmp_path / "anna.ply")
    assert cli("register", tmp_path / "anna.ply", "--reference", tmp_path / "reference.json", "-o", tmp_path) == 1
    assert (f"reference file '{tmp_path / 'reference.json'}' names the mesh '{tmp_path / 'missing.obj'}', "
            "which does not exist") in capsys.readouterr().err
