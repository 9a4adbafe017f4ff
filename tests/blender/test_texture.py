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
    colors = colour_field(facemorph.operators.data.mesh_data.mesh_vertices(scan.data), wavelength)
    attribute = scan.data.color_attributes.new("Col", "FLOAT_COLOR", "POINT")
    attribute.data.foreach_set("color", np.hstack([colors, np.ones((len(colors), 1))]).astype(np.float32).ravel())
    scan.data.color_attributes.active_color = attribute
    return ref, scan, sample, wavelength, facemorph.operators.cli.samples.read_reference()


def test_registered_object_carries_the_scan_colours_on_the_reference_uvs(facemorph, core, coloured_scan):
    ref, scan, sample, wavelength, info = coloured_scan
    bpy.context.scene.facemorph.texture_size = 512
    assert bpy.ops.facemorph.register_scan() == {"FINISHED"}
    result = bpy.data.objects["chen_neutral_registered"]
    material = result.data.materials[0]
    image = next(n.image for n in material.node_tree.nodes if n.type == "TEX_IMAGE")
    assert tuple(image.size) == (512, 512) and image.packed_file is not None
    texture = facemorph.operators.data.texture_data.image_pixels(image)
    mesh_data = facemorph.operators.data.mesh_data
    uv, uv_faces = mesh_data.mesh_uv(result.data)
    faces = mesh_data.mesh_faces(result.data)
    sampled = core("texture.registration").vertex_colors_from_texture(texture, uv, uv_faces, faces, len(result.data.vertices))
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


def uv_pattern(size, phase=0.0):
    """Fine stripes over texture space (16 and 11 periods), (size, size, 3) in [0.1, 0.9]."""
    rows, columns = np.mgrid[0:size, 0:size] + 0.5
    u, v = columns / size, 1.0 - rows / size
    channel = np.arange(3)
    return 0.5 + 0.4 * (np.sin(2 * np.pi * 16 * u[..., None] + channel + phase)
                        * np.cos(2 * np.pi * 11 * v[..., None] - channel))


@pytest.fixture
def textured_reference_scan(facemorph, empty_scene):
    """The sample reference (the scene's reference) and a copy of it textured with
    :func:`uv_pattern` on the same UVs, with the reference's landmarks, active."""
    ops = facemorph.operators
    info = ops.cli.samples.read_reference()
    ref = ops.data.reference.import_reference(info.closed_path, "reference", info)
    bpy.context.scene.facemorph.reference = ref
    scan = ops.data.mesh_data.import_mesh_file(info.closed_path)
    scan.name = "eyescan"
    ops.data.texture_data.apply_texture(scan, uv_pattern(512))
    vertices = ops.data.mesh_data.mesh_vertices(scan.data)
    ops.data.landmark_objects.set_scan_landmarks(scan, {name: vertices[index] for name, index in info.landmarks.items()})
    bpy.context.view_layer.objects.active = scan
    bpy.context.scene.facemorph.texture_size = 256
    return ref, scan, info


def registered_image(facemorph):
    obj = bpy.data.objects["eyescan_registered"]
    return obj, facemorph.operators.data.texture_data.material_image(obj)


def layout_of(core, ref, facemorph, size=256):
    mesh_data = facemorph.operators.data.mesh_data
    uv, uv_faces = mesh_data.mesh_uv(ref.data)
    return core("texture.warp").uv_layout(uv, uv_faces, mesh_data.mesh_faces(ref.data), size)


def test_eye_texels_without_surface_data_get_the_scan_image_colour(facemorph, core, textured_reference_scan):
    ref, scan, info = textured_reference_scan
    assert bpy.ops.facemorph.register_scan() == {"FINISHED"}
    obj, image = registered_image(facemorph)
    eyes = np.zeros(len(obj.data.vertices), dtype=bool)
    eyes[info.regions["eyes"]] = True
    assert facemorph.operators.data.mesh_data.bool_attribute(obj.data, "facemorph_no_data")[eyes].all()
    texture = facemorph.operators.data.texture_data.image_pixels(image)
    layout = layout_of(core, ref, facemorph)
    region = core("texture.registration").vertex_mask_texels(layout, eyes)
    truth = uv_pattern(256)
    error = np.abs(texture - truth)[region].mean()
    diffused = core("texture.push_pull").push_pull(texture, layout.inside & ~region)
    plain_error = np.abs(diffused - truth)[region].mean()
    print(f"{region.sum()} eye texels: mean error {error:.4f}, push-pull fill {plain_error:.4f}")
    assert region.sum() > 150
    assert error < 0.03 and plain_error > 4 * error


def test_texture_model_beside_the_model_fills_the_texels_without_data(facemorph, core, textured_reference_scan,
                                                                      tmp_path):
    ref, scan, info = textured_reference_scan
    mesh_data = facemorph.operators.data.mesh_data
    vertices, faces = mesh_data.mesh_vertices(ref.data), mesh_data.mesh_faces(ref.data)
    uv, uv_faces = mesh_data.mesh_uv(ref.data)
    bump = np.zeros((1, len(vertices), 3))
    bump[0, :, 2] = 0.001
    model = core("models.shape_import").model_from_modes(vertices, bump, faces, units=info.units)
    core("models.model_file").save_model(tmp_path / "model.npz", model)
    textures = np.stack([uv_pattern(128, phase) for phase in (0.0, 0.2, -0.2, 0.4)])
    texture_model = core("texture.model").fit_texture_model(textures, uv=uv, uv_faces=uv_faces)
    core("texture.model").save_texture_model(tmp_path / "model.texture.npz", texture_model)
    bpy.context.scene.facemorph.model_path = str(tmp_path / "model.npz")
    assert bpy.ops.facemorph.register_scan() == {"FINISHED"}
    obj, image = registered_image(facemorph)
    no_data = mesh_data.bool_attribute(obj.data, "facemorph_no_data")
    layout = layout_of(core, ref, facemorph)
    without = layout.inside & core("texture.registration").vertex_mask_texels(layout, no_data) & \
        ~core("texture.registration").vertex_mask_texels(layout, ~no_data)
    texture = facemorph.operators.data.texture_data.image_pixels(image)
    error = np.abs(texture - uv_pattern(256))[without].mean()
    print(f"{without.sum()} texels without data: mean error {error:.4f}")
    assert without.sum() > 5000 and error < 0.03


def test_registered_texture_saved_as_png_beside_the_blend_file(facemorph, coloured_scan, tmp_path):
    settings = bpy.context.scene.facemorph
    settings.texture_size, settings.texture_storage, settings.texture_folder = 128, "SAVE", "//textures/"
    with pytest.raises(RuntimeError, match="has not been saved yet"):
        bpy.ops.facemorph.register_scan()
    assert "chen_neutral_registered" not in bpy.data.objects
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "scene.blend"))
    assert bpy.ops.facemorph.register_scan() == {"FINISHED"}
    image = facemorph.operators.data.texture_data.material_image(bpy.data.objects["chen_neutral_registered"])
    path = tmp_path / "textures" / "chen_neutral_registered_texture.png"
    assert path.is_file() and image.packed_file is None
    assert image.filepath == "//textures/chen_neutral_registered_texture.png"
    saved = facemorph.operators.data.texture_data.image_pixels(bpy.data.images.load(str(path)))
    np.testing.assert_allclose(saved, facemorph.operators.data.texture_data.image_pixels(image), atol=1 / 255)


def register_command_error(facemorph, core, cli, folder, truth, uv, uv_faces, faces, *model_args):
    """Mean colour error at the vertices without data of ``register`` on ``folder/vscan.ply``."""
    out = folder / ("with_model" if model_args else "plain")
    assert cli("register", folder / "vscan.ply", "--reference", facemorph.operators.cli.samples.BUNDLED_SAMPLES
               / "reference" / "reference.json", "-o", out, "--tsize", 256, *model_args) == 0
    png = facemorph.operators.data.texture_data.image_pixels(bpy.data.images.load(str(out / "vscan_registered.png")))
    with np.load(out / "vscan_registered.npz") as data:
        no_data = data["no_data"]
    colours = core("texture.registration").vertex_colors_from_texture(png, uv, uv_faces, faces, len(truth))
    return float(np.abs(colours - truth)[no_data].mean())


def test_register_command_fills_from_the_texture_model_beside_the_model(facemorph, core, cli, empty_scene,
                                                                         tmp_path):
    ops = facemorph.operators
    mesh_data = ops.data.mesh_data
    info = ops.cli.samples.read_reference()
    scan = mesh_data.import_mesh_file(info.closed_path)
    vertices, faces = mesh_data.mesh_vertices(scan.data), mesh_data.mesh_faces(scan.data)
    uv, uv_faces = mesh_data.mesh_uv(scan.data)
    wavelength = 40.0 * MM_TO[info.units]
    attribute = scan.data.color_attributes.new("Col", "FLOAT_COLOR", "POINT")
    attribute.data.foreach_set("color", np.hstack([colour_field(vertices, wavelength), np.ones((len(vertices), 1))])
                               .astype(np.float32).ravel())
    scan.data.color_attributes.active_color = attribute
    bpy.context.view_layer.objects.active = scan
    scan.select_set(True)
    bpy.ops.wm.ply_export(filepath=str(tmp_path / "vscan.ply"), export_selected_objects=True, export_colors="LINEAR",
                          export_uv=False, export_normals=False, forward_axis="Y", up_axis="Z")
    core("registration.landmarks").write_landmarks(tmp_path / "vscan.landmarks.json",
                                          {name: vertices[index] for name, index in info.landmarks.items()})
    truth = ops.data.texture_data.texture_source(mesh_data.import_mesh_file(tmp_path / "vscan.ply")).colors
    assert truth.shape == vertices.shape
    bump = np.zeros((1, len(vertices), 3))
    bump[0, :, 2] = 0.001
    core("models.model_file").save_model(tmp_path / "model.npz", core("models.shape_import").model_from_modes(
        vertices, bump, faces, units=info.units))
    examples = np.stack([colour_field(vertices, wavelength * scale) for scale in (0.9, 1.0, 1.1, 1.2)])
    core("texture.model").save_texture_model(tmp_path / "model.texture.npz",
                                             core("texture.model").fit_texture_model(examples))
    plain = register_command_error(facemorph, core, cli, tmp_path, truth, uv, uv_faces, faces)
    with_model = register_command_error(facemorph, core, cli, tmp_path, truth, uv, uv_faces, faces,
                                        "--model", tmp_path / "model.npz")
    print(f"colour error without data: {with_model:.4f} with the texture model, {plain:.4f} without")
    assert with_model < 0.08 and plain > 3 * with_model
