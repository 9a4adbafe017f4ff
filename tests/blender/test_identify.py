"""Identify (operator, panel, command) on the installed extension: recognition across expressions."""

import csv
import json

import bpy
import numpy as np
import pytest
from test_models import EXPRESSIONS, GRID, PERSONS, examples, model_head  # noqa: F401  (fixtures)

EXAMPLES = [f"p{person}_{expression}" for person in range(PERSONS) for expression in EXPRESSIONS]
PROBES = [f"p{person}_probe" for person in range(PERSONS)]


@pytest.fixture
def gallery(examples, model_head):  # noqa: F811  (fixtures of test_models)
    """The scene's gallery: a collection of every person's neutral example; a model is built."""
    collection = bpy.data.collections.new("gallery")
    bpy.context.scene.collection.children.link(collection)
    for person in range(PERSONS):
        collection.objects.link(bpy.data.objects[f"p{person}_neutral"])
    bpy.context.scene.facemorph.identify_gallery = collection
    return collection


@pytest.fixture
def probes(facemorph, gallery):
    """``p<i>_probe``: each neutral plus a random displacement in the span of the expression components.

    Exact model faces whose combined-model identity coefficients are their neutral's.
    """
    model = facemorph.operators.data.model_cache.scene_model(bpy.context)
    mesh_data = facemorph.operators.data.mesh_data
    rng = np.random.default_rng(11)
    for person, name in enumerate(PROBES):
        neutral = mesh_data.mesh_vertices(bpy.data.objects[f"p{person}_neutral"].data)
        displacement = model.expression.components @ (2.0 * rng.standard_normal(model.expression.n_components))
        mesh_data.new_object(name, mesh_data.new_mesh(name, neutral + displacement.reshape(-1, 3), model.faces))
    return PROBES


def select(names):
    for obj in bpy.context.view_layer.objects:
        obj.select_set(obj.name in names)
    bpy.context.view_layer.objects.active = bpy.data.objects[names[0]]


def stored_ranking(facemorph):
    return json.loads(getattr(bpy.context.scene, facemorph.operators.ops.identify.RESULT_PROPERTY))


@pytest.mark.parametrize("norm", ["angle", "l2"])
def test_identify_finds_exact_model_faces_at_distance_zero(facemorph, probes, norm, capsys):
    select(probes)
    assert bpy.ops.facemorph.identify(norm=norm) == {"FINISHED"}
    ranking = stored_ranking(facemorph)
    assert (ranking["features"], ranking["norm"], ranking["rank1"]) == ("identity+expression", norm, 1.0)
    by_probe = {probe["probe"]: probe for probe in ranking["probes"]}
    assert sorted(by_probe) == probes
    for name, probe in by_probe.items():
        person = name.split("_")[0]
        assert probe["person"] == person and probe["rank"] == 1 and len(probe["matches"]) == PERSONS
        assert probe["matches"][0][0] == person
        assert probe["matches"][0][1] < 1e-3 < probe["matches"][1][1]
    assert "'p3_probe' -> p3 (" in capsys.readouterr().out


@pytest.mark.parametrize("norm", ["angle", "l2"])
def test_identify_recognises_the_training_expressions(facemorph, gallery, norm):
    select(EXAMPLES)
    assert bpy.ops.facemorph.identify(norm=norm) == {"FINISHED"}
    ranking = stored_ranking(facemorph)
    assert ranking["rank1"] == 1.0 and len(ranking["probes"]) == len(EXAMPLES)


def test_identify_reports_the_match_and_handles_unlabelled_probes(facemorph, gallery, capsys):
    stranger = bpy.data.objects["p4_smile"].copy()
    stranger.name = "stranger"
    bpy.context.scene.collection.objects.link(stranger)
    tagged = bpy.data.objects["p2_frown"]
    tagged.facemorph_person = "p5"
    select(["stranger", "p2_frown"])
    assert bpy.ops.facemorph.identify() == {"FINISHED"}
    out = capsys.readouterr().out
    assert "'stranger' -> p4" in out and "'p2_frown' -> p2" in out and "rank-1 rate 0/1" in out
    by_probe = {probe["probe"]: probe for probe in stored_ranking(facemorph)["probes"]}
    assert by_probe["stranger"]["person"] is None and by_probe["stranger"]["rank"] is None
    assert by_probe["p2_frown"]["person"] == "p5" and by_probe["p2_frown"]["rank"] > 1


def test_identify_names_a_probe_of_another_topology(facemorph, gallery):
    mesh_data = facemorph.operators.data.mesh_data
    mesh_data.new_object("odd", mesh_data.new_mesh("odd", np.zeros((3, 3)), [[0, 1, 2]]))
    select(["odd"])
    with pytest.raises(RuntimeError, match="'odd'"):
        bpy.ops.facemorph.identify()


def test_identify_poll_explains_what_is_missing(facemorph, empty_scene):
    assert not bpy.ops.facemorph.identify.poll()


def export(facemorph, names, folder):
    for name in names:
        facemorph.operators.data.mesh_data.export_mesh_file(bpy.data.objects[name], folder / f"{name}.ply")


def test_identify_command_writes_the_ranking_as_csv(facemorph, gallery, probes, cli, tmp_path, capsys):
    export(facemorph, [obj.name for obj in gallery.objects], tmp_path / "gallery")
    export(facemorph, probes, tmp_path / "probes")
    model, out = bpy.context.scene.facemorph.model_path, tmp_path / "ranking.csv"
    assert cli("identify", "--model", model, "--gallery", tmp_path / "gallery", "--probes", tmp_path / "probes",
               "-o", out) == 0
    rows = list(csv.DictReader(out.open()))
    assert [row["probe"] for row in rows] == probes
    for row in rows:
        person = row["probe"].split("_")[0]
        assert (row["person"], row["match"], row["rank"]) == (person, person, "1")
        assert float(row["distance"]) < 1e-3
    assert f"rank-1 rate {len(probes)}/{len(probes)} = 100.0 %" in capsys.readouterr().out


def test_identify_command_fails_on_a_bad_model_an_empty_gallery_or_another_topology(
        facemorph, gallery, cli, tmp_path, capsys):
    export(facemorph, ["p0_smile"], tmp_path / "probes")
    model = bpy.context.scene.facemorph.model_path
    probes = ("--probes", tmp_path / "probes")
    assert cli("identify", "--model", tmp_path / "missing.npz", "--gallery", tmp_path / "probes", *probes) == 2
    assert f"model file '{tmp_path / 'missing.npz'}' does not exist" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert cli("identify", "--model", model, "--gallery", tmp_path / "empty", *probes) == 1
    assert "no .ply or .obj meshes" in capsys.readouterr().err
    mesh_data = facemorph.operators.data.mesh_data
    mesh_data.new_object("odd", mesh_data.new_mesh("odd", np.zeros((GRID, 3)), [[0, 1, 2]]))
    export(facemorph, ["odd"], tmp_path / "odd")
    assert cli("identify", "--model", model, "--gallery", tmp_path / "odd", *probes) == 1
    assert "odd.ply" in capsys.readouterr().err


def test_identify_command_takes_folders_of_register_s_outputs(facemorph, gallery, probes, cli, tmp_path, capsys):
    mesh_data = facemorph.operators.data.mesh_data
    for folder, names in (("gallery", [obj.name for obj in gallery.objects]), ("probes", probes)):
        (tmp_path / folder).mkdir()
        for name in names:
            mesh_data.export_mesh_file(bpy.data.objects[name], tmp_path / folder / f"{name}_registered.obj")
            (tmp_path / folder / f"{name}_registered.json").write_text("{}")
    out = tmp_path / "ranking.csv"
    assert cli("identify", "--model", bpy.context.scene.facemorph.model_path, "--gallery", tmp_path / "gallery",
               "--probes", tmp_path / "probes", "-o", out) == 0
    rows = list(csv.DictReader(out.open()))
    assert [row["probe"] for row in rows] == [f"{name}_registered" for name in probes]
    assert all(row["person"] == row["match"] == row["probe"].split("_")[0] for row in rows)
    assert f"rank-1 rate {len(probes)}/{len(probes)} = 100.0 %" in capsys.readouterr().out
