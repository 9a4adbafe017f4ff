"""Build Model, the model head's sliders and the model commands, on the installed extension."""

import json

import bpy
import numpy as np
import pytest

GRID = 10
PERSONS = 6
EXPRESSIONS = ("smile", "frown")


def grid_faces():
    index = np.arange(GRID * GRID).reshape(GRID, GRID)
    return np.stack([index[:-1, :-1], index[:-1, 1:], index[1:, 1:], index[1:, :-1]], axis=-1).reshape(-1, 4)


def smooth_modes(count, seed):
    """``count`` smooth random displacement fields over the grid, (count, n, 3)."""
    ys, xs = np.mgrid[0:GRID, 0:GRID] / (GRID - 1)
    rng = np.random.default_rng(seed)
    modes = []
    for _ in range(count):
        f = rng.uniform(0.5, 2.0, size=(3, 2))
        phase = rng.uniform(0, np.pi, size=3)
        modes.append(np.stack([np.sin(np.pi * (f[c, 0] * xs + f[c, 1] * ys) + phase[c]).ravel()
                               for c in range(3)], axis=1))
    return np.array(modes)


@pytest.fixture
def examples(facemorph, empty_scene):
    """A collection of `<person>_<expression>` grid meshes: 6 persons, neutral + 2 expressions.

    Identities and expression displacements span as many independent modes as the
    examples allow, so every model component is determined by the data.
    """
    ys, xs = np.mgrid[0:GRID, 0:GRID] - (GRID - 1) / 2
    base = np.stack([xs.ravel(), ys.ravel(), np.zeros(GRID * GRID)], axis=1)
    identity_modes, expression_modes = smooth_modes(5, seed=1), smooth_modes(12, seed=2)
    rng = np.random.default_rng(3)
    collection = bpy.data.collections.new("examples")
    bpy.context.scene.collection.children.link(collection)
    mesh_data = facemorph.operators.data.mesh_data
    for person in range(PERSONS):
        neutral = base + np.tensordot(rng.standard_normal(5), identity_modes, axes=1)
        faces = {"neutral": neutral}
        for index, name in enumerate(EXPRESSIONS):
            weights = rng.standard_normal(12) + (0.5 if index == 0 else -0.5)
            faces[name] = neutral + np.tensordot(weights, expression_modes, axes=1)
        for expression, vertices in faces.items():
            name = f"p{person}_{expression}"
            mesh_data.new_object(name, mesh_data.new_mesh(name, vertices, grid_faces()), collection)
    return collection


@pytest.fixture
def model_head(examples, tmp_path):
    settings = bpy.context.scene.facemorph
    settings.examples = examples
    settings.model_path = str(tmp_path / "model.npz")
    assert bpy.ops.facemorph.build_model() == {"FINISHED"}
    return bpy.context.view_layer.objects.active


def evaluated_vertices(obj):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    values = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", values)
    evaluated.to_mesh_clear()
    return values.reshape(-1, 3).astype(np.float64)


def select(active, other):
    for obj in bpy.context.view_layer.objects:
        obj.select_set(obj in (active, other))
    bpy.context.view_layer.objects.active = active


def test_build_model_creates_a_model_head_with_sliders(facemorph, model_head):
    model = facemorph.operators.data.model_head.head_model(model_head)
    keys = model_head.data.shape_keys.key_blocks
    assert model.person_names == [f"p{i}" for i in range(PERSONS)]
    assert model.identity.n_components == PERSONS - 1 and model.identity.sigma2 == 0
    identity_keys = [f"id_{i:02d}" for i in range(model.identity.n_components)]
    expression_keys = [f"xp_{i:02d}" for i in range(model.expression.n_components)]
    assert [k.name for k in keys] == ["Basis", *identity_keys, "xp_mean", *expression_keys, *EXPRESSIONS]
    assert all(keys[name].slider_min == -3 and keys[name].slider_max == 3 for name in identity_keys)


def test_identity_slider_moves_vertices_by_its_column(facemorph, model_head):
    model = facemorph.operators.data.model_head.head_model(model_head)
    mean = model.identity.mean.reshape(-1, 3)
    np.testing.assert_allclose(evaluated_vertices(model_head), mean, atol=1e-5)
    model_head.data.shape_keys.key_blocks["id_00"].value = 1.0
    np.testing.assert_allclose(evaluated_vertices(model_head),
                               mean + model.identity.components[:, 0].reshape(-1, 3), atol=1e-5)


def test_fit_to_selected_recovers_coefficients_and_remove_expression_gives_the_neutral(
        facemorph, core, model_head):
    heads = facemorph.operators.data.model_head
    model = heads.head_model(model_head)
    rng = np.random.default_rng(7)
    a_id = rng.standard_normal(model.identity.n_components)
    a_xp = rng.standard_normal(model.expression.n_components)
    face = core("models.coefficients").model_face(model, a_id, a_xp)
    mesh_data = facemorph.operators.data.mesh_data
    target = mesh_data.new_object("target", mesh_data.new_mesh("target", face, model.faces))
    select(model_head, target)
    assert bpy.ops.facemorph.fit_to_selected() == {"FINISHED"}
    fitted = np.concatenate([heads.coefficients(model_head, "id_"), heads.coefficients(model_head, "xp_")])
    truth = np.concatenate([a_id, a_xp])
    assert np.linalg.norm(fitted - truth) < 1e-6 * np.linalg.norm(truth)
    np.testing.assert_allclose(evaluated_vertices(model_head), face, atol=1e-4)
    assert bpy.ops.facemorph.remove_expression() == {"FINISHED"}
    np.testing.assert_allclose(evaluated_vertices(model_head), core("models.coefficients").model_face(model, a_id),
                               atol=1e-4)


def test_random_face_reset_and_transfer_expression(facemorph, model_head):
    heads = facemorph.operators.data.model_head
    assert bpy.ops.facemorph.random_face(seed=3) == {"FINISHED"}
    assert np.abs(heads.coefficients(model_head, "id_")).sum() > 0.1
    assert bpy.ops.facemorph.reset_identity() == {"FINISHED"}
    assert not heads.coefficients(model_head, "id_").any()
    source = model_head.copy()
    source.data = model_head.data.copy()
    bpy.context.scene.collection.objects.link(source)
    heads.set_coefficients(source, "xp_", np.full(len(heads.prefixed_keys(source, "xp_")), 0.5))
    select(model_head, source)
    assert bpy.ops.facemorph.transfer_expression() == {"FINISHED"}
    np.testing.assert_allclose(heads.coefficients(model_head, "xp_"), 0.5)


def test_build_model_refuses_persons_without_neutral(examples, tmp_path):
    bpy.data.objects.remove(bpy.data.objects["p2_neutral"])
    settings = bpy.context.scene.facemorph
    settings.examples, settings.model_path = examples, str(tmp_path / "model.npz")
    with pytest.raises(RuntimeError, match="person p2 has no neutral face .*; their examples: "
                                           "'p2_smile', 'p2_frown'$"):
        bpy.ops.facemorph.build_model()
    assert not (tmp_path / "model.npz").exists()


def test_build_model_labels_ignore_blender_s_duplicate_suffix(examples, tmp_path):
    """A second object of a name gets ``.001`` from Blender, before or after ``_registered``."""
    for name in ("p0_neutral", "p1_smile"):
        original = examples.objects[name]
        duplicate = original.copy()
        examples.objects.link(duplicate)
        bpy.data.objects.remove(original)
        assert duplicate.name == f"{name}.001"
    examples.objects["p2_neutral"].name = "p2_neutral.001_registered"
    examples.objects["p3_frown"].name = "p3_frown_registered.002"
    settings = bpy.context.scene.facemorph
    settings.examples, settings.model_path = examples, str(tmp_path / "model.npz")
    assert bpy.ops.facemorph.build_model() == {"FINISHED"}
    keys = bpy.context.view_layer.objects.active.data.shape_keys.key_blocks
    assert [key.name for key in keys][-2:] == list(EXPRESSIONS)


def test_poll_explains_why_an_operator_is_unavailable(facemorph, empty_scene):
    assert not bpy.ops.facemorph.build_model.poll()
    assert not bpy.ops.facemorph.fit_to_selected.poll()


def test_build_model_and_fit_commands(facemorph, core, examples, cli, tmp_path):
    mesh_data = facemorph.operators.data.mesh_data
    folder = tmp_path / "meshes"
    config = ["[p0]", "neutral = meshes/p0_neutral.ply", "xps = meshes/p0"]
    (folder / "p0").mkdir(parents=True)
    for obj in examples.objects:
        person = obj.name.split("_")[0]
        target = folder / "p0" / f"{obj.name}_registered.obj" if person == "p0" and "neutral" not in obj.name \
            else folder / f"{obj.name}.ply"
        mesh_data.export_mesh_file(obj, target)
    for person in range(1, PERSONS):
        config += [f"[p{person}]", f"neutral = meshes/p{person}_neutral.ply",
                   " ".join(["xps ="] + [f"meshes/p{person}_{e}.ply" for e in EXPRESSIONS])]
    (tmp_path / "xp.ini").write_text("\n".join(config) + "\n")
    model_path, blend = tmp_path / "cli_model.npz", tmp_path / "model.blend"
    assert cli("build-model", "--xp", tmp_path / "xp.ini", "-o", model_path, "--blend", blend) == 0
    assert model_path.is_file() and blend.is_file()
    assert set(core("models.model_file").load_model(model_path).named_expressions) == set(EXPRESSIONS)
    coefficients = tmp_path / "fit.json"
    assert cli("fit", "--model", model_path, folder / "p3_smile.ply", "-o", coefficients) == 0
    fit = json.loads(coefficients.read_text())[str(folder / "p3_smile.ply")]
    assert len(fit["identity"]) == PERSONS - 1 and fit["rms"] < 1e-4
    assert cli("fit", "--model", model_path, folder / "p0", "-o", coefficients) == 0
    assert sorted(json.loads(coefficients.read_text())) == [str(folder / "p0" / f"p0_{e}_registered.obj")
                                                           for e in sorted(EXPRESSIONS)]
    assert cli("fit", "--model", tmp_path / "missing.npz", folder / "p3_smile.ply", "-o", coefficients) == 2
    named = tmp_path / "named.npz"
    assert cli("build-model", "--xp", tmp_path / "xp.ini", "-o", named, "--standard-names") == 0
    assert set(core("models.model_file").load_model(named).named_expressions) == {"AU6+AU12", "frown"}


def test_import_model_from_ict(cli, core, shared_data, tmp_path):
    out = tmp_path / "ict.npz"
    assert cli("import-model", "--ict", shared_data / "ict-facekit", "--components", "20", "-o", out) == 0
    model = core("models.model_file").load_model(out)
    assert model.n_vertices == 9409 and model.identity.n_components == 20
    assert "mouthSmile_L" in model.named_expressions and model.units == "mm"


def test_the_model_head_finds_its_model_after_the_project_folder_moves(facemorph, examples, tmp_path):
    project, moved = tmp_path / "project", tmp_path / "moved"
    project.mkdir()
    bpy.ops.wm.save_as_mainfile(filepath=str(project / "faces.blend"))
    settings = bpy.context.scene.facemorph
    settings.examples, settings.model_path = examples, "//faces_model.npz"
    assert bpy.ops.facemorph.build_model() == {"FINISHED"}
    assert bpy.data.objects["model_head"][facemorph.operators.data.model_head.MODEL_PATH_PROPERTY] == "//faces_model.npz"
    bpy.ops.wm.save_mainfile()
    project.rename(moved)
    bpy.ops.wm.open_mainfile(filepath=str(moved / "faces.blend"))
    select(bpy.data.objects["model_head"], bpy.data.objects["p1_smile"])
    assert bpy.ops.facemorph.fit_to_selected() == {"FINISHED"}
    assert bpy.ops.facemorph.remove_expression() == {"FINISHED"}


def test_build_model_keeps_earlier_model_heads(facemorph, model_head):
    model_head.name = "anna_head"
    model_head.data.shape_keys.key_blocks["id_00"].value = 0.7
    assert bpy.ops.facemorph.build_model() == {"FINISHED"}
    assert bpy.data.objects["anna_head"].data.shape_keys.key_blocks["id_00"].value == pytest.approx(0.7)
    assert bpy.context.view_layer.objects.active.name == "model_head"


def test_random_face_draws_a_new_face_per_click_and_a_seed_repeats_one(facemorph, model_head):
    coefficients = facemorph.operators.data.model_head.coefficients
    clicks = []
    for _ in range(2):
        assert bpy.ops.facemorph.random_face() == {"FINISHED"}
        clicks.append(coefficients(model_head, "id_"))
    assert np.abs(clicks[0] - clicks[1]).max() > 0.1
    seeded = []
    for _ in range(2):
        assert bpy.ops.facemorph.random_face(seed=11) == {"FINISHED"}
        seeded.append(coefficients(model_head, "id_"))
    np.testing.assert_allclose(seeded[0], seeded[1])


def test_every_slider_tool_reports_what_it_did(facemorph, model_head, capfd):
    source = model_head.copy()
    source.data = model_head.data.copy()
    bpy.context.scene.collection.objects.link(source)
    bpy.ops.facemorph.random_face(seed=1)
    bpy.ops.facemorph.reset_identity()
    bpy.ops.facemorph.remove_expression()
    select(model_head, source)
    bpy.ops.facemorph.transfer_expression()
    out = capfd.readouterr().out
    for line in ("random face on 'model_head' (seed 1", "identity sliders back to zero",
                 "expression removed, identity kept", f"'model_head' has the expression of '{source.name}'"):
        assert line in out


def test_the_model_head_panel_draws_each_tool_once(facemorph, model_head):
    import recording_layout

    panel = recording_layout.draw(facemorph.operators.ops.sliders.FACEMORPH_PT_sliders, bpy.context)
    assert len(panel.operators) == len(set(panel.operators)) == 6


def test_build_model_names_sliders_by_arkit_and_facs_names(facemorph, examples, tmp_path):
    for obj in examples.objects:
        if obj.name.endswith("_frown"):
            obj.facemorph_expression = "mouthSmile_L"
    settings = bpy.context.scene.facemorph
    settings.examples, settings.model_path = examples, str(tmp_path / "named.npz")
    assert bpy.ops.facemorph.build_model() == {"FINISHED"}
    keys = bpy.context.view_layer.objects.active.data.shape_keys.key_blocks
    assert [key.name for key in keys][-2:] == ["smile", "mouthSmile_L"]
    settings.standard_names = True
    assert bpy.ops.facemorph.build_model() == {"FINISHED"}
    keys = bpy.context.view_layer.objects.active.data.shape_keys.key_blocks
    assert [key.name for key in keys][-2:] == ["AU6+AU12", "mouthSmileLeft"]


def test_a_packed_model_works_after_the_blend_moves_without_the_model_file(facemorph, model_head, tmp_path):
    model_file = tmp_path / "model.npz"
    bpy.context.view_layer.objects.active = model_head
    assert bpy.ops.facemorph.pack_model() == {"FINISHED"}
    project, moved = tmp_path / "project", tmp_path / "elsewhere"
    project.mkdir()
    moved.mkdir()
    bpy.ops.wm.save_as_mainfile(filepath=str(project / "faces.blend"))
    (project / "faces.blend").rename(moved / "faces.blend")
    model_file.unlink()
    bpy.ops.wm.open_mainfile(filepath=str(moved / "faces.blend"))
    head = bpy.data.objects["model_head"]
    assert facemorph.operators.data.packed_model.packed_holder(head) is not None
    select(head, bpy.data.objects["p1_smile"])
    assert bpy.ops.facemorph.fit_to_selected() == {"FINISHED"}
    assert head.data.shape_keys.key_blocks["id_00"].value != 0.0
    assert bpy.ops.facemorph.remove_expression() == {"FINISHED"}


def test_build_model_can_pack_its_model(facemorph, examples, tmp_path):
    settings = bpy.context.scene.facemorph
    settings.examples, settings.model_path, settings.pack_model = examples, str(tmp_path / "packed.npz"), True
    assert bpy.ops.facemorph.build_model() == {"FINISHED"}
    head = bpy.context.view_layer.objects.active
    holder = facemorph.operators.data.packed_model.packed_holder(head)
    assert holder is not None and holder.packed_file.size == (tmp_path / "packed.npz").stat().st_size
