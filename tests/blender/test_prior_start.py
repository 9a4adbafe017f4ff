"""Build Model and ``register --bootstrap`` start from the reference's transferred prior, not from nothing."""

import json
import shutil
from pathlib import Path

import bpy
import numpy as np

SAMPLES = Path(__file__).resolve().parents[2] / "samples"


def example_object(ops, reference, name, vertices, collection):
    """A copy of the reference's mesh with other vertices (n, 3): an example in its topology."""
    mesh = reference.data.copy()
    mesh.name = name
    ops.data.mesh_data.set_vertex_coordinates(mesh, vertices)
    return ops.data.mesh_data.new_object(name, mesh, collection)


def test_build_model_grows_the_reference_s_prior_and_keeps_its_sliders(facemorph, empty_scene, tmp_path):
    ops = facemorph.operators
    assert bpy.ops.facemorph.load_ict_reference() == {"FINISHED"}
    settings = empty_scene.facemorph
    reference = settings.reference
    prior = ops.data.model_cache.load_cached(settings.model_path)
    examples = bpy.data.collections.new("examples")
    empty_scene.collection.children.link(examples)
    settings.examples = examples
    assert not bpy.ops.facemorph.build_model.poll(), "the prior's own file must not be overwritten"
    base = ops.data.mesh_data.mesh_vertices(reference.data)
    rng = np.random.default_rng(7)
    persons = {name: base + rng.normal(0.0, 0.5, base.shape) for name in ("p0", "p1")}
    smile = 2.0 * prior.named_expressions["mouthSmile_L"].reshape(-1, 3)
    for person, neutral in persons.items():
        example_object(ops, reference, f"{person}_neutral", neutral, examples)
    example_object(ops, reference, "p0_smile", persons["p0"] + smile, examples)
    settings.model_path = str(tmp_path / "built.npz")
    assert bpy.ops.facemorph.build_model() == {"FINISHED"}
    model = ops.data.model_cache.load_cached(settings.model_path)
    assert model.identity.n_components == prior.identity.n_components + 2
    assert model.expression.n_components == prior.expression.n_components + 1
    assert model.expression_names == [*prior.expression_names, "smile"]
    assert list(model.named_expressions) == [*prior.named_expressions, "smile"]
    np.testing.assert_allclose(model.named_expressions["smile"], smile.reshape(-1), atol=1e-3)
    head = bpy.context.view_layer.objects.active
    keys = set(head.data.shape_keys.key_blocks.keys())
    assert {"jawOpen", "mouthSmile_L", "smile", "id_41", "xp_57"} <= keys


def test_a_bootstrap_batch_starts_from_the_prior_beside_the_reference_file(cli, tmp_path):
    folder = tmp_path / "reference"
    shutil.copytree(SAMPLES / "reference", folder)
    assert cli("transfer-model", "--reference", folder / "reference.json") == 0
    out = tmp_path / "out"
    scans = [SAMPLES / "scans" / f"{name}.ply" for name in ("ben_neutral", "ben_anger")]
    assert cli("register", *scans, "--reference", folder / "reference.json", "-o", out, "--no-texture",
               "--bootstrap", "both") == 0
    components = {name: json.loads((out / f"{name}_registered.json").read_text())["model_components"]
                  for name in ("ben_neutral", "ben_anger")}
    assert components["ben_neutral"] == {"identity": 40, "expression": 57}
    assert components["ben_anger"] == {"identity": 41, "expression": 57}


def test_the_build_model_command_grows_a_prior_given_with_prior(facemorph, empty_scene, cli, core, tmp_path,
                                                                  capsys):
    ops = facemorph.operators
    assert bpy.ops.facemorph.load_ict_reference() == {"FINISHED"}
    settings = empty_scene.facemorph
    reference = settings.reference
    prior = ops.data.model_cache.load_cached(settings.model_path)
    base = ops.data.mesh_data.mesh_vertices(reference.data)
    rng = np.random.default_rng(8)
    files = []
    for person in ("p0", "p1"):
        example = example_object(ops, reference, f"{person}_neutral", base + rng.normal(0.0, 0.5, base.shape),
                                 empty_scene.collection)
        files.append(tmp_path / f"{person}_neutral.ply")
        ops.data.mesh_data.export_mesh_file(example, files[-1])
    out = tmp_path / "grown.npz"
    assert cli("build-model", *files, "--prior", settings.model_path, "-o", out) == 0
    model = core("models.model_file").load_model(out)
    assert model.identity.n_components == prior.identity.n_components + 2
    assert model.expression.n_components == prior.expression.n_components
    assert list(model.named_expressions) == list(prior.named_expressions)
    np.testing.assert_allclose(model.identity.mean, prior.identity.mean, atol=1e-6)
    np.testing.assert_array_equal(model.expression.components, prior.expression.components)
    added = np.linalg.norm(model.identity.components[:, -2:], axis=0)
    np.testing.assert_allclose(added, 0.5 * np.sqrt(base.size / 2), rtol=0.05)
    assert cli("build-model", *files, "--prior", "ict", "--components", "3", "-o", out) == 2
    assert cli("build-model", *files, "--prior", tmp_path / "missing.npz", "-o", tmp_path / "m.npz") == 2
    assert not (tmp_path / "m.npz").exists()
    z_up = example_object(ops, reference, "p1_neutral_z_up", base @ np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),
                          empty_scene.collection)
    ops.data.mesh_data.export_mesh_file(z_up, tmp_path / "p1_neutral.ply")
    capsys.readouterr()
    assert cli("build-model", files[0], tmp_path / "p1_neutral.ply", "--prior", settings.model_path,
               "-o", tmp_path / "m.npz") == 1
    error = capsys.readouterr().err
    assert "p1_neutral.ply' is" in error and "it looks rotated by 90 degrees" in error, error
    assert "p0_neutral.ply' is" not in error and "Traceback" not in error
    assert not (tmp_path / "m.npz").exists()


def test_settings_a_grown_prior_keeps_are_greyed_out_and_reported_as_not_applied(
        facemorph, empty_scene, tmp_path, capfd):
    import recording_layout

    ops = facemorph.operators
    panel_class = ops.ops.build_model.FACEMORPH_PT_build_model
    settings = empty_scene.facemorph
    assert recording_layout.draw(panel_class, bpy.context).inactive == []
    assert bpy.ops.facemorph.load_ict_reference() == {"FINISHED"}
    examples = bpy.data.collections.new("examples")
    empty_scene.collection.children.link(examples)
    base = ops.data.mesh_data.mesh_vertices(settings.reference.data)
    for person, offset in (("p0", 0.3), ("p1", -0.3)):
        example_object(ops, settings.reference, f"{person}_neutral", base + offset, examples)
    settings.examples, settings.model_path = examples, str(tmp_path / "built.npz")
    settings.standard_names = True
    panel = recording_layout.draw(panel_class, bpy.context)
    assert panel.inactive == ["identity_components", "identity_variance", "standard_names"]
    assert any(label.startswith("Not applied: the reference's prior keeps") for label in panel.labels)
    capfd.readouterr()
    assert bpy.ops.facemorph.build_model() == {"FINISHED"}
    assert ("; ARKit / FACS Names not applied: the reference's prior keeps its own components and names"
            in capfd.readouterr().out)
