"""Landmarks in Blender: clicks (ray casts) onto scans and references, JSON round trips."""

import bpy
import numpy as np
import pytest


@pytest.fixture
def tools(facemorph):
    return facemorph.operators.ops.landmark_tool


@pytest.fixture
def sphere(empty_scene):
    bpy.ops.mesh.primitive_uv_sphere_add(radius=10.0, location=(5.0, 0.0, 0.0))
    obj = bpy.context.active_object
    obj.name = "scan"
    return obj


def test_clicks_place_landmarks_on_a_scan_and_survive_a_reload(tools, facemorph, sphere, tmp_path):
    hit = tools.hit_on_object(sphere, origin=(5.0, -50.0, 0.0), direction=(0.0, 1.0, 0.0))
    np.testing.assert_allclose(hit, (0.0, -10.0, 0.0), atol=0.2)
    assert tools.hit_on_object(sphere, origin=(50.0, -50.0, 0.0), direction=(0.0, 1.0, 0.0)) is None
    tools.place_landmark(sphere, "nose_tip", hit)
    tools.place_landmark(sphere, "chin", (0.0, -9.0, -3.0))
    tools.place_landmark(sphere, "nose_tip", (0.0, -9.5, 1.0))
    path = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    placed = facemorph.operators.data.landmark_objects.scan_landmarks(bpy.data.objects["scan"])
    assert set(placed) == {"chin", "nose_tip"}
    np.testing.assert_allclose(placed["nose_tip"], (0.0, -9.5, 1.0), atol=1e-6)
    tools.remove_landmark(bpy.data.objects["scan"], "chin")
    assert set(facemorph.operators.data.landmark_objects.scan_landmarks(bpy.data.objects["scan"])) == {"nose_tip"}


def test_reference_landmarks_are_nearest_vertex_indices(tools, facemorph, sphere):
    bpy.context.view_layer.objects.active = sphere
    assert bpy.ops.facemorph.make_reference() == {"FINISHED"}
    assert bpy.context.scene.facemorph.reference == sphere
    stored = facemorph.operators.data.landmark_objects.reference_landmarks
    assert tools.missing_required(stored(sphere)) == list(tools.REQUIRED_LANDMARKS)
    vertices = facemorph.operators.data.mesh_data.mesh_vertices(sphere.data)
    tools.place_landmark(sphere, "nose_tip", vertices[17] + 0.01)
    assert stored(sphere) == {"nose_tip": 17}
    assert "nose_tip" not in tools.missing_required(stored(sphere))
    assert tools.landmark_order(bpy.context) == ["nose_tip"]


def test_landmark_json_import_export(tools, facemorph, sphere, tmp_path):
    path = tmp_path / "landmarks.json"
    path.write_text('{"nose_tip": [0, -10, 0], "chin": [0, -8, -5]}')
    bpy.context.view_layer.objects.active = sphere
    assert bpy.ops.facemorph.import_landmarks(filepath=str(path)) == {"FINISHED"}
    out = tmp_path / "out.json"
    assert bpy.ops.facemorph.export_landmarks(filepath=str(out)) == {"FINISHED"}
    from_file = facemorph.facemorph_addon.registration.landmarks.read_landmarks(out)
    np.testing.assert_allclose(from_file["chin"], (0, -8, -5))
    path.write_text('{"nose_tip": [0, "x", 0]}')
    with pytest.raises(RuntimeError, match="three finite numbers"):
        bpy.ops.facemorph.import_landmarks(filepath=str(path))


def test_landmarks_imported_before_make_reference_are_kept(tools, facemorph, sphere, tmp_path, capfd):
    vertices = facemorph.operators.data.mesh_data.mesh_vertices(sphere.data)
    wanted = {"nose_tip": 17, "chin": 40, "eye_outer_left": 123}
    path = tmp_path / "landmarks.json"
    facemorph.facemorph_addon.registration.landmarks.write_landmarks(path, {n: vertices[i] for n, i in wanted.items()})
    bpy.context.view_layer.objects.active = sphere
    assert bpy.ops.facemorph.import_landmarks(filepath=str(path)) == {"FINISHED"}
    assert bpy.ops.facemorph.make_reference() == {"FINISHED"}
    assert facemorph.operators.data.landmark_objects.reference_landmarks(sphere) == wanted
    assert facemorph.operators.data.landmark_objects.landmark_empties(sphere) == []
    assert bpy.ops.facemorph.export_landmarks(filepath=str(tmp_path / "out.json")) == {"FINISHED"}
    assert f"wrote 3 landmarks of 'scan' to {tmp_path / 'out.json'}" in capfd.readouterr().out


def test_import_landmarks_names_what_the_reference_lacks_and_suggests_the_closest(
        tools, facemorph, load_sample, tmp_path, capfd):
    _, scan, sample = load_sample("anna_smile")
    landmarks = dict(sample.landmarks())
    landmarks["nose_tpi"] = landmarks.pop("nose_tip")
    path = tmp_path / "typo.landmarks.json"
    facemorph.facemorph_addon.registration.landmarks.write_landmarks(path, landmarks)
    capfd.readouterr()
    assert bpy.ops.facemorph.import_landmarks(filepath=str(path)) == {"FINISHED"}
    report = capfd.readouterr().out
    assert f"read {len(landmarks)} landmarks onto '{scan.name}'; not the reference's, so Register Scan ignores " \
           "them until renamed: nose_tpi (did you mean nose_tip?); the reference's required landmarks it lacks: " \
           "nose_tip" in report
    assert "nose_tpi" in facemorph.operators.data.landmark_objects.scan_landmarks(scan), "kept to be renamed"
    facemorph.facemorph_addon.registration.landmarks.write_landmarks(path, sample.landmarks())
    assert bpy.ops.facemorph.import_landmarks(filepath=str(path)) == {"FINISHED"}
    assert "the reference" not in capfd.readouterr().out
