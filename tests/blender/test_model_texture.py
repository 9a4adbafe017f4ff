"""The texture model beside a face model: Build Model from textured examples, the model
head's mean texture, Random Face and Fit to Selected with textures (thesis 4.3, 4.6)."""

import bpy
import numpy as np
import pytest
from test_models import GRID, examples, select  # noqa: F401  (fixtures)

SIZE = 32


def grid_uv(facemorph, obj):
    """Give a grid example UVs (its vertex x, y scaled into [0, 1]) and return them."""
    mesh_data = facemorph.operators.data.mesh_data
    vertices, faces = mesh_data.mesh_vertices(obj.data), mesh_data.mesh_faces(obj.data)
    uv = (vertices[:, :2] - vertices[:, :2].min(axis=0)) / np.ptp(vertices[:, :2], axis=0)
    layer = obj.data.uv_layers.new(name="UVMap")
    layer.data.foreach_set("uv", uv[faces.ravel()].astype(np.float32).ravel())
    return uv


def person_texture(seed):
    """A smooth texture that differs per example."""
    rng = np.random.default_rng(seed)
    ys, xs = np.mgrid[0:SIZE, 0:SIZE] / SIZE
    return np.stack([0.5 + 0.3 * np.sin(2 * np.pi * (rng.uniform(0.5, 2) * xs + rng.uniform(0, 1) * ys) + c)
                     for c in range(3)], axis=-1)


@pytest.fixture
def textured_examples(facemorph, examples):  # noqa: F811
    texture_data = facemorph.operators.data.texture_data
    textures = {}
    for index, obj in enumerate(sorted(examples.objects, key=lambda o: o.name)):
        grid_uv(facemorph, obj)
        textures[obj.name] = person_texture(index)
        texture_data.apply_texture(obj, textures[obj.name])
    return examples, textures


def head_texture(facemorph, head):
    return facemorph.operators.data.texture_data.image_pixels(facemorph.operators.data.texture_data.material_image(head))


def test_textured_examples_give_a_texture_model_and_a_textured_head(facemorph, textured_examples, tmp_path):
    collection, textures = textured_examples
    settings = bpy.context.scene.facemorph
    settings.examples, settings.model_path = collection, str(tmp_path / "model.npz")
    assert bpy.ops.facemorph.build_model() == {"FINISHED"}
    assert (tmp_path / "model.texture.npz").is_file()
    head = bpy.context.view_layer.objects.active
    mean = np.mean([t for name, t in textures.items() if name.endswith("_neutral")] + [
        t for name, t in textures.items() if not name.endswith("_neutral")], axis=0)
    np.testing.assert_allclose(head_texture(facemorph, head), mean, atol=2e-2)
    assert bpy.ops.facemorph.random_face(seed=5) == {"FINISHED"}
    assert np.abs(head_texture(facemorph, head) - mean).max() > 0.05
    target = bpy.data.objects["p3_smile"]
    select(head, target)
    assert bpy.ops.facemorph.fit_to_selected() == {"FINISHED"}
    np.testing.assert_allclose(head_texture(facemorph, head), textures["p3_smile"], atol=2e-2)


def test_untextured_examples_leave_no_texture_model(examples, tmp_path):  # noqa: F811
    (tmp_path / "model.texture.npz").write_bytes(b"stale")
    settings = bpy.context.scene.facemorph
    settings.examples, settings.model_path = examples, str(tmp_path / "model.npz")
    assert bpy.ops.facemorph.build_model() == {"FINISHED"}
    assert not (tmp_path / "model.texture.npz").exists()
