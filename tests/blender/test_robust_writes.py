"""What is written is checked before it replaces anything: a full disk (a small loop-mounted
file system made by the test) fails the command with "disk full writing FILE" and leaves
no file under the final name; a saved .blend leaves no .partial.blend1 behind."""

import os
import shutil
import subprocess

import numpy as np
import pytest

import facemorph_cli

REFERENCE_MESH = facemorph_cli.ROOT / "samples" / "reference" / "head_closed.obj"
OPEN_MESH = facemorph_cli.ROOT / "samples" / "reference" / "head_open.obj"


@pytest.fixture(autouse=True)
def empty_scene_afterwards(facemorph):
    """Commands run in this process leave their imported objects behind: start the next
    test from an empty scene (a leftover 'head_closed' would rename later exports)."""
    yield
    facemorph.operators.data.scene.empty_scene()


@pytest.fixture
def full_disk(tmp_path):
    """A 2 MB ext4 file system mounted on ``tmp_path / 'disk'`` with about 40 kB left;
    skips where loop mounts are not available (not root, no loop devices)."""
    image, mount = tmp_path / "disk.img", tmp_path / "disk"
    mount.mkdir()
    with open(image, "wb") as file:
        file.truncate(2 * 1024 * 1024)
    made = subprocess.run(["mkfs.ext4", "-q", str(image)], capture_output=True)
    if made.returncode or os.geteuid() != 0 or subprocess.run(
            ["mount", "-o", "loop", str(image), str(mount)], capture_output=True).returncode:
        pytest.skip("cannot mount a small loop file system here")
    try:
        free = shutil.disk_usage(mount).free
        with open(mount / "filler", "wb") as filler:
            filler.write(b"\0" * max(free - 40_000, 0))
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], check=True)


def test_a_mesh_export_on_a_full_disk_fails_and_leaves_nothing(cli, full_disk, tmp_path, capsys):
    (tmp_path / "missing.json").write_text("[0, 1, 2]")
    for output in (full_disk / "filled.obj", full_disk / "filled.ply"):
        code = cli("fill-holes", REFERENCE_MESH, "--missing", tmp_path / "missing.json", "--method", "laplace",
                   "-o", output)
        error = capsys.readouterr().err
        assert code == 1 and f"disk full writing '{output}'" in error, error
        assert "Traceback" not in error
    assert sorted(p.name for p in full_disk.iterdir()) == ["filler", "lost+found"]


def model_inputs(folder):
    """Two meshes of one topology as two persons' neutral faces."""
    shutil.copy(REFERENCE_MESH, folder / "a.obj")
    shutil.copy(OPEN_MESH, folder / "b.obj")
    return folder / "a.obj", folder / "b.obj"


def test_a_blend_save_on_a_full_disk_fails_and_leaves_nothing(cli, full_disk, tmp_path, capsys):
    a, b = model_inputs(tmp_path)
    code = cli("build-model", a, b, "-o", tmp_path / "model.npz", "--blend", full_disk / "model.blend")
    error = capsys.readouterr().err
    assert code == 1 and f"'{full_disk / 'model.blend'}'" in error, error
    assert "disk full writing" in error or "No space left" in error, error
    assert sorted(p.name for p in full_disk.iterdir()) == ["filler", "lost+found"]


def test_a_saved_blend_leaves_no_partial_backup(cli, tmp_path):
    a, b = model_inputs(tmp_path)
    out = tmp_path / "out"
    assert cli("build-model", a, b, "-o", out / "model.npz", "--blend", out / "model.blend") == 0
    assert sorted(p.name for p in out.iterdir()) == ["model.blend", "model.npz"]
    assert cli("build-model", a, b, "-o", out / "model.npz", "--blend", out / "model.blend") == 0
    assert sorted(p.name for p in out.iterdir()) == ["model.blend", "model.npz"]


def test_an_exported_mesh_is_read_back_equal(facemorph, tmp_path):
    mesh_data = facemorph.operators.data.mesh_data
    obj = mesh_data.import_mesh_file(REFERENCE_MESH)
    mesh_data.export_mesh_file(obj, tmp_path / "copy.ply")
    copy = mesh_data.import_mesh_file(tmp_path / "copy.ply")
    np.testing.assert_allclose(mesh_data.mesh_vertices(copy.data), mesh_data.mesh_vertices(obj.data), atol=1e-4)
