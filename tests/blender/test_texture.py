"""Register Scan with colour: the registered object gets the scan's colours as a texture
on the reference's UVs (thesis 4.6)."""

import bpy
import numpy as np
import pytest

MM_TO = {"mm": 1.0, "cm": 0.1, "m": 0.001}


def colour_field(points, wavelength):
    """A smooth RGB pattern over space, in [0.1, 0.9]."""
    k = 2 * np.pi / wavelength
    return 0.5 + 0.4 * np.sin(k * points + np.array([0.0, 1.0, 2.0]))


@pytest.fixture
def coloured_scan(facemorph, load_sample):
    """The sample scan chen_neutral with a smooth colour field as its colour attribute."""
    ref, scan, sample = load_sample("chen_neutral")
    wavelength = 80.0 * MM_TO[sample.units]
    colors = colour_field(facemorph.operators.mesh_data.mesh_vertices(scan.data), wavelength)
    attribute = scan.data.color_attributes.new("Col", "FLOAT_COLOR", "POINT")
    attribute.data.foreach_set("color", np.hstack([colors, np.ones((len(colors), 1))]).astype(np.float32).ravel())
    scan.data.color_attributes.active_color = attribute
    return ref, scan, sample, wavelength, facemorph.operators.samples.read_reference()


def test_registered_object_carries_the_scan_colours_on_the_reference_uvs(facemorph, core, coloured_scan):
    ref, scan, sample, wavelength, info = coloured_scan
    bpy.context.scene.facemorph.texture_size = 512
    assert bpy.ops.facemorph.register_scan() == {"FINISHED"}
    result = bpy.data.objects["chen_neutral_registered"]
    material = result.data.materials[0]
    image = next(n.image for n in material.node_tree.nodes if n.type == "TEX_IMAGE")
    assert tuple(image.size) == (512, 512) and image.packed_file is not None
    texture = facemorph.operators.texture_data.image_pixels(image)
    mesh_data = facemorph.operators.mesh_data
    uv, uv_faces = mesh_data.mesh_uv(result.data)
    faces = mesh_data.mesh_faces(result.data)
    sampled = core("texture").vertex_colors_from_texture(texture, uv, uv_faces, faces, len(result.data.vertices))
    face = np.zeros(len(sampled), dtype=bool)
    face[info.regions["face"]] = True
    no_data = mesh_data.bool_attribute(result.data, "facemorph_no_data")
    measured = face & sample.visible() & ~no_data
    error = np.abs(sampled[measured] - colour_field(sample.truth()[measured], wavelength))
    print(f"colour error on {measured.sum()} face vertices: median {np.median(error):.4f}, p95 {np.percentile(error, 95):.4f}")
    assert np.median(error) < 0.03


def test_texture_can_be_switched_off(coloured_scan):
    bpy.context.scene.facemorph.register_texture = False
    assert bpy.ops.facemorph.register_scan() == {"FINISHED"}
    result = bpy.data.objects["chen_neutral_registered"]
    assert all(not m.name.endswith("_texture") for m in result.data.materials)
