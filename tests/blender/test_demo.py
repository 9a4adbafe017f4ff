"""The main job on the bundled samples: a .blend with everything and a preview PNG."""

import bpy
import numpy as np
import pytest


@pytest.fixture(scope="module")
def demo_output(facemorph, tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "new" / "folder"
    assert facemorph.operators.cli.main.main(["demo", "-o", str(out)]) == 0
    return out


def test_demo_saves_a_blend_with_references_and_landmarked_scans(facemorph, demo_output):
    scans = facemorph.operators.cli.samples.read_scans()
    bpy.ops.wm.open_mainfile(filepath=str(demo_output / "facemorph_demo.blend"))
    references = bpy.data.collections["Reference"].objects
    assert sorted(o.name for o in references) == ["reference_closed", "reference_open"]
    assert len(references["reference_closed"].data.vertices) == len(references["reference_open"].data.vertices)
    scan_objects = [o for o in bpy.data.collections["Scans"].objects if o.type == "MESH"]
    assert sorted(o.name for o in scan_objects) == sorted(s.name for s in scans)
    for obj in scan_objects:
        assert len(facemorph.operators.data.landmark_objects.scan_landmarks(obj)) >= 5
    registered = bpy.data.collections["Registered"].objects
    assert sorted(o.name for o in registered) == sorted(f"{s.name}_registered" for s in scans)
    for obj in registered:
        assert len(obj.data.vertices) == len(references["reference_closed"].data.vertices)
        assert obj.data.color_attributes.active_color.name == "facemorph_heatmap"


def test_demo_builds_a_model_and_a_fitted_model_head(facemorph, demo_output):
    model = facemorph.operators.data.model_cache.load_cached(demo_output / "facemorph_demo_model.npz")
    assert model.person_names == ["anna", "ben", "chen"]
    assert set(model.named_expressions) == {"smile", "surprise", "anger"}
    bpy.ops.wm.open_mainfile(filepath=str(demo_output / "facemorph_demo.blend"))
    head, neutral = bpy.data.objects["model_head"], bpy.data.objects["model_head_neutral"]
    heads = facemorph.operators.data.model_head
    assert np.abs(heads.coefficients(head, "xp_")).sum() > 0
    assert not heads.coefficients(neutral, "xp_").any()
    np.testing.assert_allclose(heads.coefficients(neutral, "id_"), heads.coefficients(head, "id_"))


def test_demo_preview_shows_the_heads(demo_output):
    image = bpy.data.images.load(str(demo_output / "facemorph_demo.png"))
    width, height = image.size
    pixels = np.empty(width * height * image.channels, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    rgb = pixels.reshape(height, width, image.channels)[..., :3]
    background = np.median(rgb.reshape(-1, 3), axis=0)
    covered = np.abs(rgb - background).sum(axis=2) > 0.1
    assert (width, height) == (1600, 3 * 420)
    for row in np.split(covered, 3, axis=0):
        assert 0.03 < row.mean() < 0.8
        columns = np.flatnonzero(row.any(axis=0))
        assert columns.max() - columns.min() > 0.6 * width
