"""Register Scan on the installed extension, with the bundled samples."""

import hashlib
import time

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
    local = facemorph.operators.data.mesh_data.mesh_vertices(result.data)
    to_scan = np.array(scan.matrix_world.inverted() @ result.matrix_world)
    values = local @ to_scan[:3, :3].T + to_scan[:3, 3]
    face = np.zeros(len(values), dtype=bool)
    face[facemorph.operators.cli.samples.read_reference().regions["face"]] = True
    measured = face & sample.visible()
    error = median_error_mm(values, sample, measured)
    reference_vertices = facemorph.operators.data.mesh_data.mesh_vertices(ref.data)
    targets = {name: reference_vertices[i] for name, i in facemorph.operators.data.landmark_objects.reference_landmarks(ref).items()}
    aligned = core("geometry.alignment").align_landmarks(targets, sample.landmarks()).transform.apply(reference_vertices)
    baseline = median_error_mm(aligned, sample, measured)
    print(f"face-region median correspondence error {error:.2f} mm (landmark alignment alone: {baseline:.2f} mm)")
    assert error < 3.0 and error < 0.95 * baseline


def test_register_scan_refuses_a_scan_without_landmarks(facemorph, sample_scene):
    _, scan, _ = sample_scene
    facemorph.operators.data.landmark_objects.set_scan_landmarks(scan, {})
    with pytest.raises(RuntimeError, match="has 0 landmarks, needs at least 3"):
        bpy.ops.facemorph.register_scan()
    assert "anna_smile_registered" not in bpy.data.objects


def test_register_scan_refuses_a_scan_with_many_nan_coordinates(facemorph, sample_scene):
    _, scan, _ = sample_scene
    mesh_data = facemorph.operators.data.mesh_data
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


def select_only(objects, active):
    for obj in bpy.context.view_layer.objects:
        obj.select_set(obj in objects)
    bpy.context.view_layer.objects.active = active


def test_a_deleted_reference_is_refused_with_a_message(sample_scene):
    ref, scan, _ = sample_scene
    select_only([ref], ref)
    bpy.ops.object.delete()
    select_only([scan], scan)
    with pytest.raises(RuntimeError, match="'reference' is no longer in the scene"):
        bpy.ops.facemorph.register_scan()
    assert "anna_smile_registered" not in bpy.data.objects


def test_a_reference_in_edit_mode_is_refused_by_poll(sample_scene):
    ref, scan, _ = sample_scene
    select_only([ref], ref)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.context.view_layer.objects.active = scan
    assert ref.mode == "EDIT"
    with pytest.raises(RuntimeError, match="Switch the reference 'reference' to Object Mode"):
        bpy.ops.facemorph.register_scan()
    assert "anna_smile_registered" not in bpy.data.objects


SCAN_OPERATORS = ("register_scan", "detect_landmarks")
"""The operators on the active scan with the scene's reference: one set of poll rules."""


def poll_refusal(name):
    """The message with which ``bpy.ops.facemorph.<name>`` refuses to run ('' if it ran)."""
    try:
        getattr(bpy.ops.facemorph, name)()
    except RuntimeError as error:
        return str(error)
    return ""


def test_the_scan_operators_refuse_a_deleted_reference_alike(sample_scene):
    ref, scan, _ = sample_scene
    select_only([ref], ref)
    bpy.ops.object.delete()
    select_only([scan], scan)
    for name in SCAN_OPERATORS:
        assert "The reference 'reference' is no longer in the scene" in poll_refusal(name), name


def test_the_scan_operators_refuse_without_a_reference_alike(sample_scene):
    bpy.context.scene.facemorph.reference = None
    for name in SCAN_OPERATORS:
        assert "Choose the reference (Load Reference, the ICT preset" in poll_refusal(name), name


def test_the_scan_operators_refuse_a_scan_in_edit_mode_alike(sample_scene):
    _, scan, _ = sample_scene
    bpy.ops.object.mode_set(mode="EDIT")
    for name in (*SCAN_OPERATORS, "fill_holes"):
        assert "Switch to Object Mode first" in poll_refusal(name), name


def test_the_scan_operators_say_what_the_active_object_is_instead_of_a_scan(sample_scene):
    ref, scan, _ = sample_scene
    empty = bpy.data.objects.new("marker", None)
    bpy.context.scene.collection.objects.link(empty)
    select_only([scan, empty], empty)
    assert ("The active object 'marker' is an empty, not a mesh: select the scan to register"
            in poll_refusal("register_scan"))
    select_only([ref], ref)
    for name, task in zip(SCAN_OPERATORS, ("register", "detect landmarks on")):
        assert f"'reference' is the reference: select the scan to {task}" in poll_refusal(name), name


def test_a_scan_removed_while_it_registers_cancels_cleanly(facemorph, sample_scene):
    _, scan, _ = sample_scene
    job = facemorph.operators.ops.registration.RegistrationJob.from_context(bpy.context)
    bpy.data.objects.remove(scan)
    job.run()
    assert "the scan 'anna_smile' was removed" in job.removed()
    with pytest.raises(ValueError, match="was removed"):
        job.finish()
    assert "anna_smile_registered" not in bpy.data.objects


def add_non_manifold_fin(scan):
    """Two triangles on one edge of the scan: that edge joins three faces or more (non-manifold)."""
    import bmesh

    mesh = bmesh.new()
    mesh.from_mesh(scan.data)
    mesh.edges.ensure_lookup_table()
    a, b = mesh.edges[0].verts
    height = (b.co - a.co).length
    for side in (1.0, -1.0):
        tip = mesh.verts.new((a.co + b.co) / 2 + side * height * (b.co - a.co).orthogonal().normalized())
        mesh.faces.new((a, b, tip))
    mesh.to_mesh(scan.data)
    mesh.free()


def test_a_second_registration_keeps_the_label_and_the_report_names_units_rms_and_warnings(
        facemorph, sample_scene):
    import recording_layout

    ref, scan, sample = sample_scene
    add_non_manifold_fin(scan)
    assert bpy.ops.facemorph.register_scan() == {"FINISHED"}
    assert bpy.ops.facemorph.register_scan() == {"FINISHED"}
    second = bpy.data.objects["anna_smile_registered.001"]
    assert facemorph.operators.data.object_labels.object_label(second) == ("anna", "smile")
    result_info = facemorph.operators.data.result_info
    info = result_info.stored_info(second)
    assert info["units"] == "mm" and info["scan_units"] == sample.units == "cm"
    assert "1 non-manifold edges" in info["warnings"]
    assert 0.0 < info["landmark_rms"] < 5.0 and 0.0 < info["median_distance"] < 0.5
    line = result_info.summary_line(info, 1.0)
    assert "landmark RMS" in line and " mm" in line and "scan in cm" in line and "non-manifold" in line
    assert info["prior"] in line and info["prior"].endswith("prior")  # the scene has no model
    bpy.context.view_layer.objects.active = second
    panel = recording_layout.draw(facemorph.operators.ops.registration.FACEMORPH_PT_register, bpy.context)
    assert any("non-manifold" in text for text in panel.labels)
    assert any(text.startswith("blue 0 mm") for text in panel.labels)
    assert {"morph_target", "use_modifiers"} <= set(panel.props)
    assert "facemorph.show_heatmap" in panel.operators
    assert bpy.ops.facemorph.show_heatmap() == {"FINISHED"}
    heatmap = second.material_slots[0].material
    assert second.material_slots[0].link == "OBJECT" and heatmap.name == "facemorph_heatmap"
    assert any(getattr(node, "layer_name", "") == "facemorph_heatmap" for node in heatmap.node_tree.nodes)
    assert bpy.ops.facemorph.show_heatmap() == {"FINISHED"}
    assert all(slot.link == "DATA" for slot in second.material_slots)


def test_register_scan_reports_a_misspelled_landmark_and_refuses_too_few_matching(facemorph, sample_scene, capfd):
    _, scan, sample = sample_scene
    landmark_objects = facemorph.operators.data.landmark_objects
    landmarks = dict(sample.landmarks())
    landmarks["nose_tpi"] = landmarks.pop("nose_tip")
    landmark_objects.set_scan_landmarks(scan, landmarks)
    capfd.readouterr()
    assert bpy.ops.facemorph.register_scan() == {"FINISHED"}
    warning = ("scan 'anna_smile': landmarks the reference does not have, ignored: nose_tpi (did you mean "
               "nose_tip?); the reference's required landmarks it lacks: nose_tip")
    assert warning in capfd.readouterr().out
    result = bpy.data.objects["anna_smile_registered"]
    assert facemorph.operators.data.result_info.stored_info(result)["warnings"] == warning
    landmark_objects.set_scan_landmarks(scan, {name: landmarks[name] for name in ("nose_tpi", "chin", "nasion")})
    with pytest.raises(RuntimeError, match=r"scan 'anna_smile': only 2 of its landmarks are the reference's "
                                           r"\(chin, nasion\); at least 3 are needed; unknown: nose_tpi "
                                           r"\(did you mean nose_tip\?\)"):
        bpy.ops.facemorph.register_scan()


def displaced_error_mm(facemorph, scan, sample):
    """Face-region median error (mm) of the newest registration of ``scan`` against the truth."""
    result = max((obj for obj in bpy.data.objects if obj.name.startswith(f"{scan.name}_registered")),
                 key=lambda obj: obj.name)
    local = facemorph.operators.data.mesh_data.mesh_vertices(result.data)
    to_scan = np.array(scan.matrix_world.inverted() @ result.matrix_world)
    face = np.zeros(len(local), dtype=bool)
    face[facemorph.operators.cli.samples.read_reference().regions["face"]] = True
    values = local @ to_scan[:3, :3].T + to_scan[:3, 3]
    return median_error_mm(values, sample, face & sample.visible()), result


def test_modifiers_are_registered_by_default_and_the_base_mesh_on_request(facemorph, sample_scene):
    _, scan, sample = sample_scene
    offset_mm = 4.0
    displace = scan.modifiers.new("Displace", "DISPLACE")
    displace.mid_level, displace.strength = 0.0, offset_mm * MM_TO[sample.units]
    assert bpy.ops.facemorph.register_scan() == {"FINISHED"}
    evaluated_error, evaluated = displaced_error_mm(facemorph, scan, sample)
    bpy.context.scene.facemorph.use_modifiers = False
    assert bpy.ops.facemorph.register_scan() == {"FINISHED"}
    base_error, base = displaced_error_mm(facemorph, scan, sample)
    info = facemorph.operators.data.result_info.stored_info
    assert info(evaluated)["source"] == "evaluated mesh (modifiers Displace)"
    assert info(base)["source"] == "base mesh (its modifiers ignored)"
    print(f"error against the undisplaced truth: evaluated {evaluated_error:.2f} mm, base {base_error:.2f} mm")
    assert base_error < 2.0 and evaluated_error > base_error + 0.5 * offset_mm
    assert scan.name + "_evaluated" not in bpy.data.objects


def add_sample_scan(facemorph, name):
    """Import sample scan ``name`` with its landmarks (not active)."""
    ops = facemorph.operators
    sample = next(s for s in ops.cli.samples.read_scans() if s.name == name)
    scan = ops.data.mesh_data.import_mesh_file(sample.mesh_path)
    scan.name = sample.name
    ops.data.landmark_objects.set_scan_landmarks(scan, sample.landmarks())
    return scan


def test_every_selected_scan_is_registered(facemorph, sample_scene):
    _, scan, _ = sample_scene
    other = add_sample_scan(facemorph, "ben_neutral")
    select_only([scan, other], scan)
    assert facemorph.operators.ui.scan_queue.selected_scans(bpy.context) == ["anna_smile", "ben_neutral"]
    assert bpy.ops.facemorph.register_scan() == {"FINISHED"}
    assert {"anna_smile_registered", "ben_neutral_registered"} <= set(bpy.data.objects.keys())


def queue_run(facemorph, names):
    """The modal Register Scan's queue over ``names``, completing each job as the operator does."""
    job = facemorph.operators.ops.registration.RegistrationJob

    def complete(done):
        done.finish()
        return 1

    return facemorph.operators.ui.scan_queue.QueueRun(
        names, lambda name: job.from_context(bpy.context, bpy.data.objects[name]), complete)


def drive(run, interrupt=None):
    """Tick ``run`` as the modal's timer does until it ends; ``interrupt()`` after the first tick."""
    assert run.start_next()
    ticks = 0
    while (ended := run.step()) is None:
        if ticks == 0 and interrupt is not None:
            interrupt()
        ticks += 1
        time.sleep(0.05)
    return ended


def test_the_modal_queue_registers_each_scan_and_cancels_cleanly_when_its_scan_is_removed(
        facemorph, core, sample_scene):
    add_sample_scan(facemorph, "ben_neutral")
    run = queue_run(facemorph, ["anna_smile", "ben_neutral"])
    assert drive(run) == "" and run.finished == 2
    assert {"anna_smile_registered", "ben_neutral_registered"} <= set(bpy.data.objects.keys())
    run = queue_run(facemorph, ["anna_smile", "ben_neutral"])
    ended = drive(run, interrupt=lambda: bpy.data.objects.remove(bpy.data.objects["anna_smile"]))
    assert "the scan 'anna_smile' was removed" in ended and "1 queued scans not registered" in ended
    run.thread.join(60)
    assert isinstance(run.job.error, core("registration.cancellation").RegistrationCancelled)
    assert run.finished == 0 and "ben_neutral_registered.001" not in bpy.data.objects


def test_the_status_bar_names_the_stage_and_the_queue_progress(facemorph):
    queue = facemorph.operators.ui.scan_queue
    text = queue.status_text("anna_smile", 1, 2, 1, 12.4)
    assert text == "facemorph: registering 'anna_smile' (2 of 2): model fit, 60%, 12 s - Esc to cancel"
    assert queue.queue_percent(1, 2, len(queue.STAGES)) == pytest.approx(100.0)
