"""The README's walk-through ("your first registration"), steps 1-5, as an artist does it, and
its result against the command line's with the reference file."""

import bpy
import numpy as np

import recording_layout
import walkthrough

SCANS = ("ben_neutral", "anna_smile")
"""ben_neutral: 6.10 mm median error with the bare head (no regions), 1.05 mm with the file's."""
PRIOR_REGIONS = {"face", "eyes", "lips", "mouth_interior"}


def test_the_walk_through_matches_the_command_line(facemorph, empty_scene, cli, tmp_path):
    ops = facemorph.operators
    info = ops.cli.samples.read_reference()
    samples = [next(s for s in ops.cli.samples.read_scans() if s.name == name) for name in SCANS]
    head = walkthrough.make_bare_reference(ops, info)
    assert ops.data.landmark_objects.reference_landmarks(head) == info.landmarks
    panel = recording_layout.draw(ops.ops.landmark_tool.FACEMORPH_PT_landmarks, bpy.context)
    assert "facemorph.regions_from_prior" in panel.operators
    assert any("whole head is registered" in label for label in panel.labels)
    assert bpy.ops.facemorph.regions_from_prior() == {"FINISHED"}
    assert PRIOR_REGIONS <= {group.name for group in head.vertex_groups}
    assert "facemorph.regions_from_prior" not in recording_layout.draw(
        ops.ops.landmark_tool.FACEMORPH_PT_landmarks, bpy.context).operators
    face = ops.data.mesh_data.vertex_group_mask(head, "face")
    file_face = np.zeros(len(face), dtype=bool)
    file_face[info.regions["face"]] = True
    assert (face & file_face).sum() > 0.95 * file_face.sum() and face.sum() < 0.8 * len(face)
    walked = {}
    for sample in samples:
        scan, result = walkthrough.register_scan(sample)
        walked[sample.name] = walkthrough.walked_errors_mm(ops, scan, result, sample)
    command_line = walkthrough.command_line_errors_mm(cli, info, samples, tmp_path)
    for sample in samples:
        measured = walkthrough.measured_vertices(info, sample)
        ours, theirs = (float(np.median(errors[sample.name][measured])) for errors in (walked, command_line))
        print(f"{sample.name}: face-region median error, walk-through (regions from the prior) "
              f"{ours:.3f} mm, command line (the file's regions) {theirs:.3f} mm")
        assert ours < 1.5 and ours < 1.1 * theirs
