"""Fill Holes in Blender: the operator and `blender -c facemorph fill-holes`."""

import json

import bpy
import numpy as np
import pytest

GRID = 12


@pytest.fixture
def grid(facemorph, empty_scene):
    """A bumpy grid mesh object, its vertices, faces and a hole mask in its middle."""
    ys, xs = np.mgrid[0:GRID, 0:GRID].astype(float)
    vertices = np.stack([xs.ravel(), ys.ravel(), np.zeros(GRID * GRID)], axis=1)
    index = np.arange(GRID * GRID).reshape(GRID, GRID)
    faces = np.stack([index[:-1, :-1], index[:-1, 1:], index[1:, 1:], index[1:, :-1]], axis=-1).reshape(-1, 4)
    hole = ((np.abs(xs - 5.5) < 2.6) & (np.abs(ys - 5.5) < 2.6)).ravel()
    mesh_data = facemorph.operators.data.mesh_data
    obj = mesh_data.new_object("grid", mesh_data.new_mesh("grid", vertices, faces))
    obj.vertex_groups.new(name="hole").add(np.flatnonzero(hole).tolist(), 1.0, "REPLACE")
    bpy.context.view_layer.objects.active = obj
    return obj, vertices, faces, hole


def key_coordinates(obj, name):
    values = np.empty(len(obj.data.vertices) * 3, dtype=np.float32)
    obj.data.shape_keys.key_blocks[name].data.foreach_get("co", values)
    return values.reshape(-1, 3)


def grid_model(core, vertices, faces, tmp_path):
    """A model whose identity modes are two smooth bumps over the grid; saved to a file."""
    x, y = vertices[:, 0], vertices[:, 1]
    bump = np.zeros((2, len(vertices), 3))
    bump[0, :, 2] = np.exp(-((x - 5.5) ** 2 + (y - 5.5) ** 2) / 18.0)
    bump[1, :, 2] = np.sin(x / 3.0) * np.cos(y / 4.0)
    model = core("models.shape_import").model_from_modes(vertices, bump, faces, units="mm")
    path = tmp_path / "grid_model.npz"
    core("models.model_file").save_model(path, model)
    return path, bump


def test_laplace_fills_a_flat_hole_into_a_shape_key(grid):
    obj, vertices, _, hole = grid
    damaged = vertices.copy()
    damaged[hole, 2] += 3.0
    obj.data.vertices.foreach_set("co", damaged.astype(np.float32).ravel())
    assert bpy.ops.facemorph.fill_holes(method="laplace", missing="hole", output="SHAPE_KEY") == {"FINISHED"}
    np.testing.assert_allclose(key_coordinates(obj, "filled_laplace"), vertices, atol=1e-5)
    np.testing.assert_allclose(key_coordinates(obj, "Basis"), damaged, atol=1e-6)
    assert hole.sum() == 36


def test_statistical_poisson_recovers_a_face_in_the_model_span(grid, core, tmp_path):
    obj, vertices, faces, hole = grid
    path, bump = grid_model(core, vertices, faces, tmp_path)
    truth = vertices + 1.5 * bump[0] - 0.7 * bump[1]
    damaged = truth.copy()
    damaged[hole] += 5.0
    obj.data.vertices.foreach_set("co", damaged.astype(np.float32).ravel())
    bpy.context.scene.facemorph.model_path = str(path)
    for method in ("statistical", "poisson", "poisson_umbrella"):
        assert bpy.ops.facemorph.fill_holes(method=method, missing="hole") == {"FINISHED"}
        np.testing.assert_allclose(key_coordinates(obj, f"filled_{method}"), truth, atol=1e-4)
    assert bpy.ops.facemorph.fill_holes(method="laplace", missing="hole", output="OBJECT") == {"FINISHED"}
    assert "grid_filled_laplace" in bpy.data.objects


def test_undo_and_bad_input(grid, tmp_path):
    obj, _, _, _ = grid
    bpy.context.scene.facemorph.model_path = str(tmp_path / "missing.npz")
    with pytest.raises(RuntimeError, match="not found"):
        bpy.ops.facemorph.fill_holes(method="statistical", missing="hole")
    assert obj.data.shape_keys is None
    bpy.context.scene.facemorph.model_path = ""
    with pytest.raises(RuntimeError, match="no face model"):
        bpy.ops.facemorph.fill_holes(method="poisson", missing="hole")
    with pytest.raises(RuntimeError, match="no 'facemorph_no_data'"):
        bpy.ops.facemorph.fill_holes(method="laplace", missing="NO_DATA")


def test_fill_holes_command_line(grid, facemorph, cli, tmp_path):
    obj, vertices, _, hole = grid
    mesh_data = facemorph.operators.data.mesh_data
    damaged = vertices.copy()
    damaged[hole, 2] -= 2.0
    obj.data.vertices.foreach_set("co", damaged.astype(np.float32).ravel())
    mesh_path, missing_path, out = tmp_path / "grid.ply", tmp_path / "missing.json", tmp_path / "filled.ply"
    mesh_data.export_mesh_file(obj, mesh_path)
    missing_path.write_text(json.dumps(np.flatnonzero(hole).tolist()))
    before = mesh_path.read_bytes()
    assert cli("fill-holes", mesh_path, "--missing", missing_path, "--method", "laplace", "-o", out) == 0
    assert mesh_path.read_bytes() == before
    result = mesh_data.import_mesh_file(out)
    np.testing.assert_allclose(mesh_data.mesh_vertices(result.data), vertices, atol=1e-5)
    assert cli("fill-holes", mesh_path, "--missing", missing_path, "--method", "poisson", "-o", out) == 2
