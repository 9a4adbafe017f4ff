"""The main job: everything facemorph can do, on the bundled samples.

``blender -b -c facemorph demo -o OUT`` loads the reference heads and the sample scans
with their landmarks into a scene, lines every scan up with the reference through its
landmarks (for display; the scan's mesh data is left as it was read), saves
``OUT/facemorph_demo.blend`` and renders ``OUT/facemorph_demo.png``.
"""

from pathlib import Path

from mathutils import Matrix

from ..facemorph_addon.alignment import align_landmarks
from . import landmarks, mesh_data, reference, render, samples, scene
from .progress import progress

BLEND_NAME = "facemorph_demo.blend"
PREVIEW_NAME = "facemorph_demo.png"
SPACING = 1.25
"""Gap between heads in the preview, as a multiple of the reference head's width."""


def load_samples(folder, report):
    """Import the reference heads and the sample scans; return (references, scans)."""
    info = samples.read_reference(folder)
    references = scene.ensure_collection("Reference")
    closed = reference.import_reference(info.closed_path, "reference_closed", info, references)
    opened = reference.import_reference(info.open_path, "reference_open", info, references)
    report(f"reference heads: {len(closed.data.vertices)} vertices, landmarks {sorted(info.landmarks)}")
    scans_collection = scene.ensure_collection("Scans")
    scan_objects = []
    for sample in samples.read_scans(folder):
        obj = mesh_data.import_mesh_file(sample.mesh_path)
        obj.name = sample.name
        for owner in list(obj.users_collection):
            owner.objects.unlink(obj)
        scans_collection.objects.link(obj)
        landmarks.set_scan_landmarks(obj, sample.landmarks())
        obj["facemorph_person"] = sample.person
        obj["facemorph_expression"] = sample.expression
        obj["facemorph_units"] = sample.units
        scan_objects.append(obj)
        report(f"scan {sample.name}: {len(obj.data.vertices)} vertices ({sample.units})")
    return (closed, opened), scan_objects


def line_up(reference_obj, others, scans):
    """Place the other references and the scans in a row beside ``reference_obj``.

    Each scan is shown through the similarity that maps its landmarks onto the
    reference's, so scans in any pose and units appear upright at the reference's size.
    """
    reference_vertices = mesh_data.mesh_vertices(reference_obj.data)
    targets = {name: reference_vertices[index]
               for name, index in landmarks.reference_landmarks(reference_obj).items()}
    step = SPACING * reference_obj.dimensions.x
    for position, obj in enumerate(others, start=1):
        obj.location.x += position * step
    for position, scan in enumerate(scans, start=1 + len(others)):
        alignment = align_landmarks(landmarks.scan_landmarks(scan), targets).transform
        shift = Matrix.Translation((position * step, 0.0, 0.0))
        scan.matrix_world = shift @ Matrix(alignment.matrix().tolist())


def run(args):
    out_dir = Path(args.output)
    scene.empty_scene()
    (closed, opened), scans = load_samples(args.samples, progress)
    line_up(closed, [opened], scans)
    for index, obj in enumerate([closed, opened, *scans]):
        obj.color = (0.85, 0.72, 0.62, 1.0) if index < 2 else (0.62, 0.72, 0.85, 1.0)
    blend_path = out_dir / BLEND_NAME
    scene.save_blend(blend_path)
    progress(f"saved {blend_path}")
    preview_path = out_dir / PREVIEW_NAME
    render.render_preview(preview_path, [closed, opened, *scans])
    progress(f"rendered {preview_path}")
    return 0


def add_command(subparsers):
    parser = subparsers.add_parser(
        "demo", help="run the main job on the bundled samples",
        description="Load the reference heads and the sample scans with their landmarks, save a "
                    ".blend and render a preview PNG.")
    parser.add_argument("-o", "--output", type=Path, required=True, help="output folder")
    parser.add_argument("--samples", type=Path, default=samples.BUNDLED_SAMPLES,
                        help="sample folder (default: the samples bundled with the extension)")
    parser.set_defaults(run=run)
