"""The README's walk-through ("your first registration"), steps 1-5, as an artist does it, and
its result against the command line's with the same reference file."""

import json

import bpy
import numpy as np

from test_register_scan import median_error_mm


def error_in_scan_frame_mm(registered, reference_to_scan, sample, measured):
    """Median error (mm) of reference-frame vertices (n, 3) placed by ``reference_to_scan`` (4, 4)."""
    placed = registered @ reference_to_scan[:3, :3].T + reference_to_scan[:3, 3]
    return median_error_mm(placed, sample, measured)


def test_the_walk_through_matches_the_command_line(facemorph, empty_scene, cli, tmp_path):
    ops = facemorph.operators
    info = ops.cli.samples.read_reference()
    sample = next(s for s in ops.cli.samples.read_scans() if s.name == "anna_smile")
    # 1. File > Import > Wavefront (.obj), Forward Axis Y, Up Axis Z.
    bpy.ops.wm.obj_import(filepath=str(info.closed_path), forward_axis="Y", up_axis="Z")
    head = bpy.context.selected_objects[0]
    bpy.context.view_layer.objects.active = head
    # 2. Make Reference, then Place Landmarks: each click lands where the tool puts it, on the landmark's vertex.
    assert bpy.ops.facemorph.make_reference() == {"FINISHED"}
    vertices = ops.data.mesh_data.mesh_vertices(head.data)
    for name in ops.ops.landmark_tool.landmark_order(bpy.context):
        ops.ops.landmark_tool.place_landmark(head, name, vertices[info.landmarks[name]])
    assert ops.data.landmark_objects.reference_landmarks(head) == info.landmarks
    # 3. File > Import > Stanford PLY (forward Y, up Z), then the import icon beside Place Landmarks.
    bpy.ops.wm.ply_import(filepath=str(sample.mesh_path), forward_axis="Y", up_axis="Z")
    scan = bpy.context.selected_objects[0]
    bpy.context.view_layer.objects.active = scan
    assert bpy.ops.facemorph.import_landmarks(filepath=str(sample.landmarks_path)) == {"FINISHED"}
    # 5. Registration > Register Scan.
    assert bpy.ops.facemorph.register_scan() == {"FINISHED"}
    face = np.zeros(len(vertices), dtype=bool)
    face[info.regions["face"]] = True
    measured = face & sample.visible()

    def walked_error(result_name):
        result = bpy.data.objects[result_name]
        to_scan = np.array(scan.matrix_world.inverted() @ result.matrix_world)
        return error_in_scan_frame_mm(ops.data.mesh_data.mesh_vertices(result.data), to_scan, sample, measured)

    as_written = walked_error("anna_smile_registered")
    reference_file = info.closed_path.parent / "reference.json"
    assert cli("register", "--reference", reference_file, "-o", tmp_path, sample.mesh_path) == 0
    with np.load(tmp_path / "anna_smile_registered.npz") as data:
        registered = data["model_vertices"]
    summary = json.loads((tmp_path / "anna_smile_registered.json").read_text())
    command_line = error_in_scan_frame_mm(registered, np.array(summary["reference_to_scan"]), sample, measured)
    # Make Reference cannot know the reference file's regions (face, eyes, ...): with them as
    # vertex groups (what loading the reference file gives) the walk-through is the command line.
    for region, indices in info.regions.items():
        head.vertex_groups.new(name=region).add([int(i) for i in indices], 1.0, "REPLACE")
    bpy.context.view_layer.objects.active = scan
    assert bpy.ops.facemorph.register_scan() == {"FINISHED"}
    with_regions = walked_error("anna_smile_registered.001")
    print(f"face-region median error: walk-through as written {as_written:.3f} mm, with the file's regions "
          f"{with_regions:.3f} mm, command line {command_line:.3f} mm (scan in {sample.units})")
    assert as_written < 2.0 and command_line < 2.0
    assert abs(with_regions - command_line) < 0.02
