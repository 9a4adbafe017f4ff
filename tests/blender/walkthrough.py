"""The README's walk-through ("your first registration") as an artist does it, in Blender with the
installed extension, and the same scans registered from the reference file on the command line.

Shared by ``tests/blender/test_walkthrough.py`` and ``benchmarks/prior_transfer.py`` (which
puts this folder on ``sys.path``); ``ops`` is the installed extension's ``operators`` package.
"""

import json

import bpy
import numpy as np

from test_register_scan import MM_TO


def make_bare_reference(ops, info):
    """Steps 1-2 up to the panel's offer: the bare head made the reference; returns the object.

    1. File > Import > Wavefront (.obj) ``head_closed.obj``, Forward Axis Y, Up Axis Z.
    2. Make Reference; Place Landmarks, each click landing on its landmark's vertex.
    """
    bpy.ops.wm.obj_import(filepath=str(info.closed_path), forward_axis="Y", up_axis="Z")
    head = bpy.context.selected_objects[0]
    bpy.context.view_layer.objects.active = head
    if bpy.ops.facemorph.make_reference() != {"FINISHED"}:
        raise RuntimeError(f"Make Reference on '{head.name}' failed")
    vertices = ops.data.mesh_data.mesh_vertices(head.data)
    for name in ops.ops.landmark_tool.landmark_order(bpy.context):
        ops.ops.landmark_tool.place_landmark(head, name, vertices[info.landmarks[name]])
    return head


def make_reference(ops, info):
    """Steps 1-2 as the README says them: :func:`make_bare_reference`, then the panel's offer
    Regions from Prior; returns the object."""
    head = make_bare_reference(ops, info)
    if bpy.ops.facemorph.regions_from_prior() != {"FINISHED"}:
        raise RuntimeError(f"Regions from Prior on '{head.name}' failed")
    return head


def register_scan(sample):
    """Steps 3 and 5: import the scan (forward Y, up Z), read its landmarks file by the import icon,
    Register Scan; returns ``(scan object, registered object)``."""
    bpy.ops.wm.ply_import(filepath=str(sample.mesh_path), forward_axis="Y", up_axis="Z")
    scan = bpy.context.selected_objects[0]
    bpy.context.view_layer.objects.active = scan
    if bpy.ops.facemorph.import_landmarks(filepath=str(sample.landmarks_path)) != {"FINISHED"}:
        raise RuntimeError(f"Import Landmarks onto '{scan.name}' failed")
    before = set(bpy.data.objects)
    if bpy.ops.facemorph.register_scan() != {"FINISHED"}:
        raise RuntimeError(f"Register Scan of '{scan.name}' failed")
    result, = set(bpy.data.objects) - before
    return scan, result


def errors_in_scan_frame_mm(registered, reference_to_scan, sample):
    """Distance (n,) in mm of every reference vertex from the scan's ground truth.

    Parameters
    ----------
    registered : ndarray, shape (n, 3)
        Registered vertices in the reference's frame.
    reference_to_scan : ndarray, shape (4, 4)
    sample : SampleScan
    """
    placed = registered @ reference_to_scan[:3, :3].T + reference_to_scan[:3, 3]
    return np.linalg.norm(placed - sample.truth(), axis=1) / MM_TO[sample.units]


def walked_errors_mm(ops, scan, result, sample):
    """:func:`errors_in_scan_frame_mm` of a registered object."""
    to_scan = np.array(scan.matrix_world.inverted() @ result.matrix_world)
    return errors_in_scan_frame_mm(ops.data.mesh_data.mesh_vertices(result.data), to_scan, sample)


def command_line_errors_mm(cli, info, samples, folder):
    """``register --reference reference.json -o folder`` the samples' scans; their errors (mm) by name."""
    reference_file = info.closed_path.parent / "reference.json"
    code = cli("register", "--reference", reference_file, "-o", folder,
               *[sample.mesh_path for sample in samples])
    if code != 0:
        raise RuntimeError(f"register exited with {code}")
    errors = {}
    for sample in samples:
        with np.load(folder / f"{sample.name}_registered.npz") as data:
            registered = data["model_vertices"]
        summary = json.loads((folder / f"{sample.name}_registered.json").read_text())
        errors[sample.name] = errors_in_scan_frame_mm(registered, np.array(summary["reference_to_scan"]),
                                                      sample)
    return errors


def measured_vertices(info, sample):
    """The reference file's ``face`` region where the scanner saw the truth: where errors are taken."""
    face = np.zeros(len(sample.visible()), dtype=bool)
    face[info.regions["face"]] = True
    return face & sample.visible()
