"""Register Scan on the installed extension, with the bundled samples."""

import hashlib

import bpy
import numpy as np
import pytest

MM_TO = {"mm": 1.0, "cm": 0.1, "m": 0.001}


def vertex_hash(obj):
    values = np.empty(len(obj.data.vertices) * 3, dtype=np.float32)
    obj.data.vertices.foreach_get("co", values)
    return hashlib.sha256(values.tobytes()).hexdigest()


@pytest.fixture
def sample_scene(load_sample):
    return load_sample("anna_smile")


def median_error_mm(vertices, sample, measured):
    """Median distance of ``vertices`` from the ground truth over ``measured`` vertices, in mm."""
    errors = np.linalg.norm(vertices - sample.truth(), axis=1)[measured]
    return float(np.median(errors)) / MM_TO[sample.units]


def test_register_scan_creates_the_registered_object_and_leaves_the_scan_alone(facemorph, core, sample_scene):
    ref, scan, sample = sample_scene
    before = vertex_hash(scan)
    assert bpy.ops.facemorph.register_scan(morph_target=True) == {"FINISHED"}
    result = bpy.data.objects["anna_smile_registered"]
    assert vertex_hash(scan) == before
    assert len(result.data.vertices) == len(ref.data.vertices)
    assert result.data.uv_layers.active is not None
    for name in ("facemorph_distance", "facemorph_smoothness", "facemorph_no_data"):
        assert name in result.data.attributes
    assert result.data.color_attributes.active_color.name == "facemorph_heatmap"
    assert "anna_smile" in ref.data.shape_keys.key_blocks
    local = facemorph.operators.mesh_data.mesh_vertices(result.data)
    to_scan = np.array(scan.matrix_world.inverted() @ result.matrix_world)
    values = local @ to_scan[:3, :3].T + to_scan[:3, 3]
    face = np.zeros(len(values), dtype=bool)
    face[facemorph.operators.samples.read_reference().regions["face"]] = True
    measured = face & sample.visible()
    error = median_error_mm(values, sample, measured)
    reference_vertices = facemorph.operators.mesh_data.mesh_vertices(ref.data)
    targets = {name: reference_vertices[i] for name, i in facemorph.operators.landmark_objects.reference_landmarks(ref).items()}
    aligned = core("geometry.alignment").align_landmarks(targets, sample.landmarks()).transform.apply(reference_vertices)
    baseline = median_error_mm(aligned, sample, measured)
    print(f"face-region median correspondence error {error:.2f} mm (landmark alignment alone: {baseline:.2f} mm)")
    assert error < 3.0 and error < 0.95 * baseline


def test_register_scan_refuses_a_scan_without_landmarks(facemorph, sample_scene):
    _, scan, _ = sample_scene
    facemorph.operators.landmark_objects.set_scan_landmarks(scan, {})
    with pytest.raises(RuntimeError, match="has 0 landmarks, needs at least 3"):
        bpy.ops.facemorph.register_scan()
    assert "anna_smile_registered" not in bpy.data.objects


def test_register_scan_refuses_a_scan_with_many_nan_coordinates(facemorph, sample_scene):
    _, scan, _ = sample_scene
    mesh_data = facemorph.operators.mesh_data
    vertices = mesh_data.mesh_vertices(scan.data)
    vertices[::50] = np.nan
    mesh_data.set_vertex_coordinates(scan.data, vertices)
    with pytest.raises(RuntimeError, match="NaN or infinite coordinates .* the scan is damaged"):
        bpy.ops.facemorph.register_scan()


def test_the_panel_settings_reach_the_registration_options(facemorph, empty_scene):
    settings = empty_scene.facemorph
    options = facemorph.facemorph_addon.registration.options.options_from_knobs
    assert options(settings).fill_with_expression is False
    settings.fill_with_expression, settings.norm_cos = True, 0.25
    assert options(settings).fill_with_expression is True
    assert options(settings).norm_cos == pytest.approx(0.25)
