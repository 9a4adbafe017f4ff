"""The bundled samples: regenerated identically (floats within tolerance), ground truth on the scan surface."""

import filecmp
import json
import re

import numpy as np
import pytest

import facemorph_cli

SAMPLES = facemorph_cli.ROOT / "samples"
EXPORTER_VERSION = re.compile(rb"^(# Blender|comment Created in Blender version) [^\n]*\n", re.MULTILINE)
"""The header line in which Blender's OBJ and PLY exporters name their Blender version."""


def sample_files(folder):
    return sorted(p.relative_to(folder) for p in folder.rglob("*") if p.is_file())


def without_exporter_version(path):
    """The bytes of a mesh file without the exporter's Blender-version header line."""
    return EXPORTER_VERSION.sub(b"", path.read_bytes(), count=1)


def same_sample_file(expected, actual):
    """Equal text and integer arrays byte for byte, mesh files byte for byte but for the
    Blender version their exporter names (samples made on Blender 4.2 and 5.0 compare);
    float arrays within a tolerance tied to their scale, since the last bits differ
    between CPUs and BLAS thread counts."""
    if expected.suffix in (".obj", ".ply"):
        return without_exporter_version(expected) == without_exporter_version(actual)
    if expected.suffix != ".npy":
        return filecmp.cmp(expected, actual, shallow=False)
    a, b = np.load(expected), np.load(actual)
    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    if not np.issubdtype(a.dtype, np.floating):
        return np.array_equal(a, b)
    scale = max(float(np.max(np.abs(a), initial=0.0)), 1.0)
    return bool(np.allclose(a, b, rtol=0.0, atol=1e-9 * scale))


def test_samples_regenerate_identically(cli, facemorph, tmp_path):
    facemorph.operators.data.scene.empty_scene()  # an earlier test's object would rename an exported one
    assert cli("make-samples", "-o", tmp_path) == 0
    assert sample_files(tmp_path) == sample_files(SAMPLES)
    differing = [str(p) for p in sample_files(SAMPLES) if not same_sample_file(SAMPLES / p, tmp_path / p)]
    assert differing == []


def test_float_samples_compare_within_tolerance_only(tmp_path):
    truth = np.linspace(-100.0, 100.0, 30).reshape(10, 3)
    np.save(tmp_path / "a.npy", truth)
    np.save(tmp_path / "b.npy", truth + 6e-14)
    np.save(tmp_path / "c.npy", truth + 1e-3)
    np.save(tmp_path / "d.npy", truth.astype(np.int64))
    np.save(tmp_path / "e.npy", truth.astype(np.int64) + 1)
    assert same_sample_file(tmp_path / "a.npy", tmp_path / "b.npy")
    assert not same_sample_file(tmp_path / "a.npy", tmp_path / "c.npy")
    assert not same_sample_file(tmp_path / "d.npy", tmp_path / "e.npy")


def test_mesh_samples_compare_but_for_the_exporter_version(tmp_path):
    body = b"o head\nv 0.000000 12.000000 111.812340\n"
    (tmp_path / "a.obj").write_bytes(b"# Blender 5.0.1\n# www.blender.org\n" + body)
    (tmp_path / "b.obj").write_bytes(b"# Blender 4.2.23 LTS\n# www.blender.org\n" + body)
    (tmp_path / "c.obj").write_bytes(b"# Blender 5.0.1\n# www.blender.org\n" + body.replace(b"12.0", b"12.1"))
    (tmp_path / "a.ply").write_bytes(b"ply\ncomment Created in Blender version 5.0.1\nend_header\n\x01")
    (tmp_path / "b.ply").write_bytes(b"ply\ncomment Created in Blender version 4.2.23\nend_header\n\x02")
    assert same_sample_file(tmp_path / "a.obj", tmp_path / "b.obj")
    assert not same_sample_file(tmp_path / "a.obj", tmp_path / "c.obj")
    assert not same_sample_file(tmp_path / "a.ply", tmp_path / "b.ply")


def test_samples_stay_small():
    assert sum((SAMPLES / p).stat().st_size for p in sample_files(SAMPLES)) < 20e6


@pytest.fixture(scope="module")
def scans(facemorph):
    return facemorph.operators.cli.samples.read_scans(SAMPLES)


def test_sample_set_covers_identities_and_expressions(scans):
    assert len({s.person for s in scans}) >= 3
    assert {"neutral", "smile", "surprise", "anger"} <= {s.expression for s in scans}


def test_ground_truth_lies_on_the_scan_surface(facemorph, core, scans, empty_scene):
    
    closest_points = core("geometry.closest_points")
    listing = json.loads((SAMPLES / "scans" / "scans.json").read_text())
    noise = {entry["name"]: entry["noise_sigma"] for entry in listing["scans"]}
    mesh_data = facemorph.operators.data.mesh_data
    for scan in scans:
        obj = mesh_data.import_mesh_file(scan.mesh_path)
        vertices, faces = mesh_data.mesh_vertices(obj.data), mesh_data.mesh_faces(obj.data)
        visible = scan.visible()
        assert 0.3 < visible.mean() < 0.95, scan.name
        distances = closest_points.point_surface_distance(scan.truth()[visible], vertices, faces).distance
        sigma = noise[scan.name]
        assert np.median(distances) < 1.5 * sigma, scan.name
        assert np.percentile(distances, 99) < 4 * sigma, scan.name
