"""``blender -b -c facemorph register``: register folders of scans, fault-tolerant.

For each scan file (``.ply`` / ``.obj``) with its landmark file (``<stem>.landmarks.json``
beside it, or in ``--landmarks DIR``), write into OUTDIR::

    <name>_registered.obj    the reference topology at the registered positions, with UVs, in the
                             reference's frame and units (ready for build-model)
    <name>_registered.npz    per-vertex no_data, distance, smoothness; per-triangle caricature bounds
    <name>_registered.png    the scan's texture or vertex colours on the reference's UVs (if it has any),
                             filled from the texture model beside --model when there is one
    <name>_registered.json   summary figures and ``reference_to_scan`` (4 x 4) that maps the mesh
                             onto the scan; written last, it marks the scan as done

Every file is written atomically. A scan whose ``.json`` exists is skipped (resume after
a kill); a bad scan is reported and the batch goes on; the exit code is 1 if any failed.

With ``--bootstrap`` (thesis 4.2) each registered scan joins the model before the next:
scans are labelled ``<person>_<expression>`` by file name (a name without ``_`` is the
person's neutral face), neutral faces are registered first, and an expression adds its
displacement from its person's registered neutral face to the expression model
(``both``: the neutral faces join the identity model too). A resumed batch rebuilds the
model from the ``model_vertices`` of the scans already done. ``--bootstrap-passes N``
registers the scans again N - 1 times, each with the model of the other persons' shapes of
the pass before (:func:`~facemorph_addon.registration.bootstrapping.other_persons_model`) and overwriting
its outputs; the summary records the pass (``bootstrap_pass``), so a resumed batch goes on
with the pass it was in.
"""

import argparse
import json
import re
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np

from ..facemorph_addon.registration.bootstrapping import bootstrapped_model, is_neutral, other_persons_model
from ..facemorph_addon.models.example_sets import label_from_name
from ..facemorph_addon.files.atomic import atomic_path, write_text_atomic
from ..facemorph_addon.registration.landmarks import missing_required, read_landmarks
from ..facemorph_addon.registration.pipeline import Reference, RegistrationOptions, prepare, register
from ..facemorph_addon.files.pictures import save_picture
from ..facemorph_addon.registration.debug import save_debug_pictures
from . import mesh_data, model_cache, model_texture, texture_data
from .progress import progress
from .registration import BLENDER_UP, EYES_GROUP, FACE_GROUP, REGISTERED_SUFFIX, scan_colours

PARTIAL_PATTERN = ".*.partial.*"
"""Temporary files of :func:`atomic_path`; left behind only by a killed run."""


@dataclass
class Colour:
    """The texture model (thesis 4.3; None without one) and the reference's eyes region (n,) (or None)."""

    model: object = None
    eyes: np.ndarray = None


@dataclass
class Outcome:
    """What happened to one scan of the batch."""

    name: str
    status: str
    seconds: float = 0.0
    median_distance: float = float("nan")
    no_data_percent: float = float("nan")
    message: str = ""


def safe_name(stem):
    """A file-name-safe version of a scan name (no path separators, no leading dots)."""
    cleaned = re.sub(r"[^A-Za-z0-9._-]+", "_", stem).lstrip(".")
    return cleaned or "scan"


def unique_names(paths):
    """Safe output names for scan paths, made unique with a numeric suffix where needed."""
    names, used = [], set()
    for path in paths:
        base = name = safe_name(path.stem)
        counter = 2
        while name in used:
            name, counter = f"{base}_{counter}", counter + 1
        used.add(name)
        names.append(name)
    return names


def scan_paths(inputs):
    """Scan files from files and folders (every .ply / .obj in a folder), in order."""
    paths = []
    for item in inputs:
        item = Path(item)
        if item.is_dir():
            paths += sorted(p for p in item.iterdir() if p.suffix.lower() in mesh_data.MESH_SUFFIXES)
        else:
            paths.append(item)
    return paths


def read_reference_file(path):
    """``(Reference, units, eyes)`` from a reference JSON file.

    The file names its mesh (``"mesh"``, relative to the file), ``"landmarks"``
    (name -> vertex index), ``"units"`` and ``"regions"`` (name -> vertex indices; the
    ``face`` region is registered, the ``eyes`` region's texture coordinates are
    reconstructed). ``samples/reference/reference.json`` is one. ``eyes`` is an (n,) mask
    or None.
    """
    path = Path(path)
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
        mesh_path = path.parent / info["mesh"]
        stored = {name: int(index) for name, index in info["landmarks"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as error:
        raise ValueError(f"reference file '{path}' is not usable: {error!r}") from error
    lacking = missing_required(stored)
    if lacking:
        raise ValueError(f"reference file '{path}' lacks the landmarks {lacking}")
    vertices, faces, uv, uv_faces = read_mesh_arrays(mesh_path)
    regions = info.get("regions", {})
    face_mask, eyes = (region_mask(regions.get(name), len(vertices)) for name in (FACE_GROUP, EYES_GROUP))
    reference = Reference.from_mesh(vertices, faces, stored, face_mask, uv=uv, uv_faces=uv_faces,
                                    up=BLENDER_UP, name=f"reference '{path}'")
    return reference, str(info.get("units", "reference units")), eyes


def region_mask(indices, count):
    """An (count,) bool mask of a region's vertex indices, or None for a missing region."""
    if indices is None:
        return None
    mask = np.zeros(count, dtype=bool)
    mask[np.asarray(indices, dtype=np.int64)] = True
    return mask


def read_mesh_arrays(path):
    """``(vertices, faces, uv, uv_faces)`` of a mesh file; the temporary object is removed."""
    source = read_scan_file(path)
    return source.vertices, source.faces, source.uv, source.uv_faces


def read_scan_file(path):
    """A mesh file as a :class:`~operators.texture_data.TextureSource` (arrays, colour if any)."""
    obj = mesh_data.import_mesh_file(path)
    mesh = obj.data
    try:
        source = texture_data.texture_source(obj)
        if source is None:
            uv, uv_faces = mesh_data.mesh_uv(mesh)
            source = texture_data.TextureSource(mesh_data.mesh_vertices(mesh), mesh_data.mesh_faces(mesh),
                                                uv, uv_faces)
    finally:
        bpy.data.objects.remove(obj)
        bpy.data.meshes.remove(mesh)
    return source


def landmark_path(scan_path, landmark_dir):
    folder = Path(landmark_dir) if landmark_dir else scan_path.parent
    return folder / f"{scan_path.stem}.landmarks.json"


def output_paths(out_dir, name):
    stem = Path(out_dir) / f"{name}{REGISTERED_SUFFIX}"
    return {suffix: stem.with_suffix(suffix) for suffix in (".obj", ".npz", ".png", ".json")}


def write_result(paths, reference, result, outcome, model, bootstrap_pass=None):
    """Write mesh, measures and (last) the summary of one registered scan, atomically."""
    mesh = mesh_data.new_mesh(outcome.name, result.model_vertices, reference.faces, reference.uv,
                              reference.uv_faces)
    obj = mesh_data.new_object(outcome.name, mesh)
    try:
        with atomic_path(paths[".obj"]) as temporary:
            mesh_data.export_mesh_file(obj, temporary)
    finally:
        bpy.data.objects.remove(obj)
        bpy.data.meshes.remove(mesh)
    with atomic_path(paths[".npz"]) as temporary:
        np.savez_compressed(temporary, no_data=result.no_data, distance=result.distance,
                            smoothness=result.smoothness, caricature_lower=result.caricature_lower,
                            caricature_upper=result.caricature_upper,
                            model_vertices=result.model_vertices)
    summary = {"scan": outcome.name, "seconds": outcome.seconds, "median_distance_reference_units": outcome.median_distance,
               "no_data_percent": outcome.no_data_percent, "landmark_rms": float(result.alignment.rms),
               "reference_to_scan": result.pose.matrix().tolist(),
               "timings": result.timings, "warnings": list(result.warnings),
               "model_components": model_components(model)}
    if bootstrap_pass is not None:
        summary["bootstrap_pass"] = bootstrap_pass
    write_text_atomic(paths[".json"], json.dumps(summary, indent=1) + "\n")


def model_components(model):
    """``{"identity": k_id, "expression": k_xp}`` of a model (zeros without one)."""
    if model is None:
        return {"identity": 0, "expression": 0}
    return {"identity": model.identity.n_components,
            "expression": model.expression.n_components if model.expression is not None else 0}


def register_one(path, name, args, reference, model, options, setup, colour, bootstrap_pass=None):
    """Register one scan file and write its outputs; return its :class:`Outcome` and the
    registered shape (n, 3) in the reference frame. ``setup`` None prepares one for ``model``;
    ``bootstrap_pass`` goes into the summary."""
    started = time.perf_counter()
    source = read_scan_file(path)
    placed = read_landmarks(landmark_path(path, args.landmarks))
    result = register(source.vertices, source.faces, placed, reference, model, scan_colors=scan_colours(source),
                      options=options, name=f"scan '{path}'", setup=setup, texture_model=colour.model)
    with_data = ~result.no_data
    to_reference_units = result.alignment.transform.scale
    median = float(np.median(result.distance[with_data])) * to_reference_units if with_data.any() else float("nan")
    outcome = Outcome(name, "ok", time.perf_counter() - started, median, 100.0 * float(result.no_data.mean()))
    paths = output_paths(args.output, name)
    has_colour = source.image is not None or source.colors is not None
    if args.texture and has_colour and reference.uv is not None:
        texture = texture_data.registered_texture(source, reference, result, args.tsize, colour.model, colour.eyes)
        save_picture(paths[".png"], texture.texture)
    write_result(paths, reference, result, outcome, model, bootstrap_pass)
    if result.debug:
        save_debug_pictures(result.debug, Path(args.output) / "debug", name)
    return outcome, result.model_vertices


def attempt(path, name, args, reference, model, options, setup, colour, bootstrap_pass=None,
            failure_prefix=""):
    """:func:`register_one`, or a failed :class:`Outcome` (message: the error) and no shape."""
    try:
        return register_one(path, name, args, reference, model, options, setup, colour,
                            bootstrap_pass)
    except (ValueError, OSError) as error:
        return Outcome(name, "failed", message=f"{failure_prefix}{error}"), None


def neutral_first(paths, names):
    """Paths and names reordered so that every neutral face (by name) comes before the
    expressions, each group in its given order."""
    order = sorted(range(len(names)), key=lambda i: not is_neutral(label_from_name(names[i])[1]))
    return [paths[i] for i in order], [names[i] for i in order]


def finished_pass(paths):
    """The bootstrap pass a finished scan's summary records (1 if it records none), 0 if
    the summary is unreadable."""
    try:
        return int(json.loads(paths[".json"].read_text(encoding="utf-8")).get("bootstrap_pass", 1))
    except (OSError, ValueError, AttributeError, TypeError):
        return 0


def bootstrap_pass(number, paths, names, labels, shapes, args, reference, initial, options, colour,
                   outcomes):
    """Pass ``number`` of ``--bootstrap-passes``: every scan with a registered shape again,
    with the initial model grown by the other persons' ``shapes`` (:func:`other_persons_model`).

    Updates ``outcomes`` and returns the new shapes. A scan whose summary records this
    pass already is skipped; one that fails keeps its outputs of the pass before.
    """
    again = list(shapes)
    for index, (path, name) in enumerate(zip(paths, names)):
        if shapes[index] is None:
            continue
        if finished_pass(output_paths(args.output, name)) >= number:
            outcomes[index] = Outcome(name, "skipped", message=f"bootstrap pass {number} already done")
        else:
            model = other_persons_model(initial, reference, labels, shapes, index,
                                        grow_identity=args.bootstrap == "both")
            outcomes[index], shape = attempt(path, name, args, reference, model, options, None,
                                             colour, number, f"bootstrap pass {number}: ")
            again[index] = shape if shape is not None else shapes[index]
        report(f"pass {number}, ", index, len(paths), outcomes[index])
    return again


def report(prefix, index, count, outcome):
    """The progress line of one scan of the batch (``index`` from 0)."""
    progress(f"[{prefix}{index + 1}/{count}] {outcome.name}: {outcome.status}"
             + (f" in {outcome.seconds:.1f} s" if outcome.status == "ok" else f" ({outcome.message})"))


def registered_shape(paths):
    """The registered shape (n, 3) a finished scan's ``.npz`` holds, or None (unreadable, or
    written by a version without it)."""
    try:
        with np.load(paths[".npz"]) as data:
            return data["model_vertices"] if "model_vertices" in data else None
    except (OSError, ValueError, zipfile.BadZipFile):
        return None


def remove_partial_files(out_dir):
    """Delete temporary files a killed run left in ``out_dir``."""
    for stale in Path(out_dir).glob(PARTIAL_PATTERN):
        stale.unlink()


def summary_table(outcomes, units):
    """The batch summary as text, one row per scan; distances in the reference's ``units``."""
    rows = [f"{'scan':<32} {'status':<8} {'seconds':>8} {'median dist':>12} {'no data %':>10}  message",
            f"{'':<32} {'':<8} {'':>8} {f'({units})':>12}"]
    for o in outcomes:
        rows.append(f"{o.name:<32} {o.status:<8} {o.seconds:>8.1f} {o.median_distance:>12.4g} "
                    f"{o.no_data_percent:>10.1f}  {o.message}")
    counts = {status: sum(o.status == status for o in outcomes) for status in ("ok", "skipped", "failed")}
    rows.append(f"{len(outcomes)} scans: {counts['ok']} registered, {counts['skipped']} already done, "
                f"{counts['failed']} failed")
    return "\n".join(rows)


def run(args):
    out_dir = Path(args.output)
    out_dir.mkdir(parents=True, exist_ok=True)
    remove_partial_files(out_dir)
    reference, units, eyes = read_reference_file(args.reference)
    model = model_cache.load_cached(args.model) if args.model else None
    colour = Colour(model_texture.texture_model_beside(args.model) if args.model else None, eyes)
    options = RegistrationOptions(fsm_low=args.fsm_low, wsmooth=args.wsmooth, norm_cos=args.norm_cos,
                                  no_rec=args.no_rec, fill_with_expression=args.fill_with_expression,
                                  debug=args.debug)
    setup = prepare(reference, model, options)
    paths = scan_paths(args.scans)
    names = unique_names(paths)
    if args.bootstrap:
        paths, names = neutral_first(paths, names)
    initial, labels, shapes = model, [label_from_name(name) for name in names], [None] * len(paths)
    first_pass = 1 if args.bootstrap else None
    outcomes = []
    for index, (path, name) in enumerate(zip(paths, names)):
        if output_paths(out_dir, name)[".json"].is_file():
            outcome = Outcome(name, "skipped", message="already registered")
            shape = registered_shape(output_paths(out_dir, name)) if args.bootstrap else None
        else:
            outcome, shape = attempt(path, name, args, reference, model, options, setup, colour,
                                     first_pass)
        if args.bootstrap and shape is not None:
            shapes[index] = shape
            model = bootstrapped_model(initial, reference, labels, shapes,
                                       grow_identity=args.bootstrap == "both")
            setup = prepare(reference, model, options)
        outcomes.append(outcome)
        report("", index, len(paths), outcome)
    for number in range(2, args.bootstrap_passes + 1 if args.bootstrap else 2):
        shapes = bootstrap_pass(number, paths, names, labels, shapes, args, reference, initial,
                                options, colour, outcomes)
    print(summary_table(outcomes, units), flush=True)
    return 1 if any(o.status == "failed" for o in outcomes) else 0


def positive_count(text):
    """An argparse type: an integer of at least 1."""
    value = int(text) if text.strip().isdigit() else 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number of at least 1, got {text!r}")
    return value


def add_command(subparsers):
    defaults = RegistrationOptions()
    parser = subparsers.add_parser(
        "register", help="register scans onto a reference (batch, resumable)",
        description="Register scans onto the reference: one registered mesh, measures and summary "
                    "per scan in OUTDIR. Done scans are skipped; bad scans are reported and the batch "
                    "goes on; the exit code is 1 if any scan failed.")
    parser.add_argument("scans", nargs="+", type=Path, help="scan files or folders of them")
    parser.add_argument("--reference", type=Path, required=True,
                        help="reference JSON (mesh, landmarks, regions), e.g. samples/reference/reference.json")
    parser.add_argument("--model", type=Path, help="face model (.npz) in the reference's topology; a texture model "
                                                   "beside it (<model>.texture.npz) fills the textures")
    parser.add_argument("--landmarks", type=Path, help="folder of <scan>.landmarks.json (default: beside each scan)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="output folder")
    parser.add_argument("--fsm-low", type=float, default=defaults.fsm_low)
    parser.add_argument("--wsmooth", type=float, default=defaults.wsmooth)
    parser.add_argument("--norm-cos", type=float, default=defaults.norm_cos)
    parser.add_argument("--no-rec", action="store_true", help="skip the model fit")
    parser.add_argument("--fill-with-expression", action="store_true",
                        help="fill what a scan lacks from the expression model too (for a model built "
                             "from complete shapes; one built from registrations knows only its own fills)")
    parser.add_argument("--debug", action="store_true", help="save the intermediate images into OUTDIR/debug")
    parser.add_argument("--no-texture", dest="texture", action="store_false",
                        help="do not register the scans' textures or vertex colours")
    parser.add_argument("--tsize", type=int, default=texture_data.DEFAULT_TEXTURE_SIZE,
                        help="side of the registered texture in pixels (default %(default)s)")
    parser.add_argument("--bootstrap", choices=("expressions", "both"),
                        help="grow the model from each registered scan before the next (thesis 4.2): "
                             "<person>_<expression> names, neutral faces first; 'expressions' grows "
                             "the expression model, 'both' the identity model too")
    parser.add_argument("--bootstrap-passes", type=positive_count, default=1, metavar="N",
                        help="with --bootstrap, register all scans N times: every pass after the first "
                             "registers each scan with the model of the other persons' results "
                             "(default %(default)s)")
    parser.set_defaults(run=run)
