"""The main job: everything facemorph can do, on the bundled samples.

``blender -b -c facemorph demo -o OUT``:

1. loads the reference heads and the sample scans with their landmarks (each scan is
   shown through its landmark similarity, so scans in any pose and units line up);
2. registers every scan onto the closed-mouth reference (``<scan>_registered``, with
   the quality measures and a distance heatmap);
3. builds identity and expression models from the registered scans, writes
   ``OUT/facemorph_demo_model.npz`` and creates the model head with its sliders, fitted
   to one registered expression scan, beside its expression-free copy;
4. saves ``OUT/facemorph_demo.blend`` and renders ``OUT/facemorph_demo.png``: inputs,
   registered results and model heads, and the distance heatmaps, in three rows.
"""

from pathlib import Path

from mathutils import Matrix

from ...facemorph_addon.geometry.alignment import align_landmarks
from ...facemorph_addon.models.coefficients import fit_coefficients
from ...facemorph_addon.models.model_file import save_model
from ...facemorph_addon.words import listed_names
from ..data import landmark_objects, mesh_data, model_head, reference, render, scene
from ..ops import build_model
from ..ops.registration import RegistrationJob
from ..ui.progress import progress
from . import samples
from .arguments import existing_path, output_folder

BLEND_NAME = "facemorph_demo.blend"
PREVIEW_NAME = "facemorph_demo.png"
MODEL_NAME = "facemorph_demo_model.npz"
FITTED_SCAN = "anna_smile"
SPACING = 1.25
"""Gap between heads in the preview, as a multiple of the reference head's width."""
SKIN, SCAN, MODEL = (0.85, 0.72, 0.62, 1.0), (0.62, 0.72, 0.85, 1.0), (0.75, 0.85, 0.65, 1.0)


def load_samples(folder):
    """Import the reference heads and the sample scans; return (references, scans)."""
    info = samples.read_reference(folder)
    references = scene.ensure_collection("Reference")
    closed = reference.import_reference(info.closed_path, "reference_closed", info, references)
    opened = reference.import_reference(info.open_path, "reference_open", info, references)
    progress(f"reference heads: {len(closed.data.vertices)} vertices, landmarks {listed_names(sorted(info.landmarks))}")
    scans_collection = scene.ensure_collection("Scans")
    scan_objects = []
    for sample in samples.read_scans(folder):
        obj = mesh_data.import_mesh_file(sample.mesh_path)
        obj.name = sample.name
        for owner in list(obj.users_collection):
            owner.objects.unlink(obj)
        scans_collection.objects.link(obj)
        landmark_objects.set_scan_landmarks(obj, sample.landmarks())
        obj.facemorph_person, obj.facemorph_expression = sample.person, sample.expression
        scan_objects.append(obj)
        progress(f"scan {sample.name}: {len(obj.data.vertices)} vertices ({sample.units})")
    return (closed, opened), scan_objects


def line_up(reference_obj, others, scans):
    """Place the other references and the scans in a row beside ``reference_obj``.

    Each scan is shown through the similarity that maps its landmarks onto the
    reference's, so scans in any pose and units appear upright at the reference's size.
    """
    reference_vertices = mesh_data.mesh_vertices(reference_obj.data)
    targets = {name: reference_vertices[index]
               for name, index in landmark_objects.reference_landmarks(reference_obj).items()}
    step = SPACING * reference_obj.dimensions.x
    for position, obj in enumerate(others, start=1):
        obj.location.x += position * step
    for position, scan in enumerate(scans, start=1 + len(others)):
        alignment = align_landmarks(landmark_objects.scan_landmarks(scan), targets).transform
        scan.matrix_world = Matrix.Translation((position * step, 0.0, 0.0)) @ Matrix(alignment.matrix().tolist())
    return step


def register_scans(reference_obj, scans):
    """Register every scan onto ``reference_obj``; return the result objects."""
    collection = scene.ensure_collection("Registered")
    results = []
    for scan in scans:
        job = RegistrationJob(scan, reference_obj)
        job.run()
        if job.error is not None:
            raise job.error
        obj, line = job.finish()
        for owner in list(obj.users_collection):
            owner.objects.unlink(obj)
        collection.objects.link(obj)
        obj.facemorph_person, obj.facemorph_expression = scan.facemorph_person, scan.facemorph_expression
        results.append(obj)
        progress(line)
    return results


def model_heads(registered, out_dir, step):
    """Build the model from the registered scans; a fitted model head and its neutral copy."""
    model = build_model.build_from_objects(registered, None, "mm")
    path = out_dir / MODEL_NAME
    save_model(path, model)
    progress(f"model: {model.identity.n_components} identity and {model.expression.n_components} "
             f"expression components, written to {path}")
    head = build_model.show_model_head(model, path)
    fitted = next(obj for obj in registered if obj.name.startswith(FITTED_SCAN))
    fit = fit_coefficients(model, mesh_data.mesh_vertices(fitted.data), name=fitted.name)
    model_head.apply_fit(head, fit)
    neutral = head.copy()
    neutral.data = head.data.copy()
    neutral.name = f"{head.name}_neutral"
    head.users_collection[0].objects.link(neutral)
    model_head.clear_expression(neutral, model)
    neutral.location.x += step
    progress(f"model head fitted to {fitted.name}: residual {fit.rms:.3f} mm RMS; "
             f"'{neutral.name}' shows it without the expression")
    return [head, neutral]


def run(args):
    out_dir = Path(args.output)
    out_dir.mkdir(parents=True, exist_ok=True)
    scene.empty_scene()
    (closed, opened), scans = load_samples(args.samples)
    step = line_up(closed, [opened], scans)
    registered = register_scans(closed, scans)
    heads = model_heads(registered, out_dir, step)
    for objects, color in (([closed, opened], SKIN), (scans, SCAN), (registered, SKIN), (heads, MODEL)):
        for obj in objects:
            obj.color = color
    blend_path = out_dir / BLEND_NAME
    scene.save_blend(blend_path)
    progress(f"saved {blend_path}")
    preview_path = out_dir / PREVIEW_NAME
    render.render_rows(preview_path, [([closed, opened, *scans], "OBJECT"), ([*heads, *registered], "OBJECT"),
                                      (registered, "VERTEX")])
    progress(f"rendered {preview_path}: inputs, registered results and model heads, distance heatmaps")
    return 0


def add_command(subparsers):
    parser = subparsers.add_parser(
        "demo", help="run the main job on the bundled samples",
        description="Load the sample scans, register them, build a model with sliders, save a .blend "
                    "and render a preview PNG.")
    parser.add_argument("-o", "--output", type=output_folder, required=True, metavar="OUT", help="output folder")
    parser.add_argument("--samples", type=existing_path("sample folder"), default=samples.BUNDLED_SAMPLES,
                        metavar="DIR",
                        help="sample folder (default: the samples bundled with the extension)")
    parser.set_defaults(run=run)
