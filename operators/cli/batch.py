"""``blender -b -c facemorph register``: register folders of scans, fault-tolerant.

For each scan file (``.ply`` / ``.obj``) with its landmark file (``<stem>.landmarks.json``
beside it, or in ``--landmarks DIR``) the core's batch driver
(:func:`~facemorph_addon.registration.batch.register_batch`) registers the scan and its
results folder (:class:`~facemorph_addon.registration.results_folder.ResultsFolder`)
writes ``<name>_registered.obj / .npz / .png / .json`` into OUTDIR: the folder is locked
while the batch runs, a scan is skipped when its summary records the same source files
and options (resume after a kill), a bad scan is reported and the batch goes on, and the
exit code is 1 if any failed. Every option is checked before the first scan (exit 2).

``--jobs N`` and ``--scheduler tcp://HOST:PORT`` hand the independent scans of every pass
to Dask workers (:mod:`.cluster`, the driver's ``map_scans``), which write each scan's
outputs into OUTDIR themselves (the same folder at the same path; the coordinator holds its
lock); pass 1 of a parallel ``--bootstrap`` batch then registers every scan with the
initial model (the scan-by-scan growth is serial), so the results do not depend on the
number of workers.

This module keeps what Blender does: reading the reference, scan and mesh files through
Blender's importers, writing the OBJ files with its exporter, and printing.
"""

import argparse
import os
import time
from functools import partial
from pathlib import Path

from ...facemorph_addon.files.fingerprint import file_fingerprint, fingerprints
from ...facemorph_addon.models.example_sets import label_from_name
from ...facemorph_addon.registration.batch import BatchScan, ScanData, register_batch
from ...facemorph_addon.registration.bootstrapping import neutral_first
from ...facemorph_addon.registration.options import KNOBS, TEXTURE_SIZE, options_from_knobs, options_record
from ...facemorph_addon.registration.reference_file import read_reference_file
from ...facemorph_addon.registration.results_folder import ResultsFolder, output_names
from ...facemorph_addon.texture.scan_texture import register_scan_texture
from ..data import model_cache, model_texture
from ..data.mesh_files import read_mesh_arrays, read_scan_file, scan_paths, write_mesh_file
from ..ops import prior_reference
from ..ops.registration import BLENDER_UP, scan_colours
from ..ui.progress import progress
from . import cluster, main_thread
from .arguments import positive_count
from .detect_landmarks import LANDMARK_SUFFIX, confidence_path, file_template, scan_landmarks


def landmark_path(scan_path, landmark_dir):
    """The landmark file of ``scan_path``, absolute (a Dask worker started in another folder
    reads it): in ``landmark_dir`` when given, else beside the scan."""
    folder = Path(landmark_dir).absolute() if landmark_dir else scan_path.absolute().parent
    return folder / f"{scan_path.stem}{LANDMARK_SUFFIX}"


def load_scan(path, landmarks, template=None):
    """The :class:`ScanData` of a scan file and its landmark file (read through Blender, in
    the main thread: :mod:`.main_thread`); with a detection ``template``, a scan without a
    landmark file gets detected landmarks."""
    source = main_thread.call(read_scan_file, path)
    placed, detected = scan_landmarks(landmarks, source, template, f"scan '{path}'")
    return ScanData(source.vertices, source.faces, placed, colors=scan_colours(source),
                    source=source, detected_landmarks=detected)


def write_registered_mesh(path, vertices, faces, uv, uv_faces):
    """The results folder's ``write_mesh``: Blender's exporter (:func:`write_mesh_file`), in
    the main thread (:mod:`.main_thread`; on a Dask worker, in its event loop's thread)."""
    main_thread.call(write_mesh_file, path, vertices, faces, uv, uv_faces)


def batch_scans(paths, names, landmark_dir):
    """A :class:`BatchScan` per scan file: its loader (:func:`load_scan`), labels and source
    fingerprint."""
    scans = []
    for path, name in zip(paths, names):
        landmarks = landmark_path(path, landmark_dir)
        person, expression = label_from_name(name)
        scans.append(BatchScan(name, partial(load_scan, path, landmarks), person, expression,
                               fingerprints({"scan": path, "landmarks": landmarks,
                                             "landmark_confidence": confidence_path(landmarks)})))
    return scans


def detecting_loader(template):
    """The batch driver's ``loader`` for ``--auto-landmarks``: every scan loaded with the
    detection ``template`` (which so travels once to each worker, not with every scan)."""
    return partial(_load_detecting, template)


def _load_detecting(template, scan):
    return scan.load(template=template)


def batch_options(args, reference_path):
    """What the results depend on, as recorded in every summary."""
    model = file_fingerprint(args.model) if args.model else None
    return {"registration": options_record(args.options), "texture": args.texture,
            "texture_size": args.tsize, "model": model, "bootstrap": args.bootstrap,
            "reference": file_fingerprint(reference_path)}


def texture_writer(reference, tsize, colour_model, eyes):
    """``write_texture(data, result)`` of the results folder: the registered texture of a
    scan with colour, else None."""
    def write(data, result):
        texture = register_scan_texture(data.source, reference, result, tsize, colour_model, eyes)
        return None if texture is None else texture.texture
    return write


def report(outcome, index, count):
    """The progress line of one scan of the batch (``index`` from 0)."""
    prefix = f"pass {outcome.bootstrap_pass}, " if outcome.bootstrap_pass > 1 else ""
    progress(f"[{prefix}{index + 1}/{count}] {outcome.name}: {outcome.status}"
             + (f" in {outcome.seconds:.1f} s" if outcome.status == "ok" else f" ({outcome.message})"))


def summary_table(outcomes, units, seconds):
    """The batch summary as text, one row per scan; distances in the reference's ``units``;
    ``seconds``: the batch's wall time, from the workers being ready to the last result written."""
    rows = [f"{'scan':<32} {'status':<8} {'seconds':>8} {'median dist':>12} {'no data %':>10}  message",
            f"{'':<32} {'':<8} {'':>8} {f'({units})':>12}"]
    for o in outcomes:
        rows.append(f"{o.name:<32} {o.status:<8} {o.seconds:>8.1f} {o.median_distance:>12.4g} "
                    f"{o.no_data_percent:>10.1f}  {o.message}")
    counts = {status: sum(o.status == status for o in outcomes) for status in ("ok", "skipped", "failed")}
    rows.append(f"{len(outcomes)} scans: {counts['ok']} registered, {counts['skipped']} already done, "
                f"{counts['failed']} failed; batch {seconds:.1f} s"
                + (f" ({seconds / counts['ok']:.2f} s a registered scan)" if counts['ok'] else ""))
    return "\n".join(rows)


def run(args):
    if prior_reference.is_preset(args.reference):
        reference_file, reference_path = prior_reference.preset_reference(), prior_reference.preset_path()
    else:
        reference_file = read_reference_file(args.reference, read_mesh_arrays, up=BLENDER_UP)
        reference_path = args.reference
    args.model = args.model or prior_reference.default_model_path(args.reference)
    reference = reference_file.reference
    model = model_cache.load_cached(args.model) if args.model else None
    colour_model = model_texture.texture_model_beside(args.model) if args.model else None
    paths = scan_paths(args.scans)
    if not paths:
        raise ValueError(f"no .ply or .obj scan files in {', '.join(repr(str(i)) for i in args.scans)}")
    names, notes = output_names(paths)
    for note in notes:
        progress(note)
    template = file_template(reference_file, model) if args.auto_landmarks else None
    scans = batch_scans(paths, names, args.landmarks)
    if args.bootstrap:
        scans = neutral_first(scans)
    texture = texture_writer(reference, args.tsize, colour_model, reference_file.eyes) if args.texture else None
    folder = ResultsFolder(args.output, reference, batch_options(args, reference_path), write_registered_mesh,
                           texture, redo=args.redo, report=progress)
    with folder.open(), cluster.scan_executor(args.jobs, args.scheduler) as map_scans:
        started, serial = time.perf_counter(), map_scans is map
        result = register_batch(scans, reference, model, options=args.options,
                                bootstrap=args.bootstrap is not None, grow_identity=args.bootstrap == "both",
                                passes=args.bootstrap_passes, texture_model=colour_model, store=folder,
                                progress=report, map_scans=map_scans, grow_first_pass=serial,
                                returned=folder.written_parts if serial else None,
                                write_where_registered=not serial,
                                loader=detecting_loader(template) if template is not None else None)
        seconds = time.perf_counter() - started
    print(summary_table(result.outcomes, reference_file.units, seconds), flush=True)
    return 1 if result.failed else 0


def knob_type(knob):
    """An argparse type that checks a value against ``knob``'s range (a usage error otherwise)."""
    def convert(text):
        try:
            return knob.check(text)
        except ValueError as error:
            raise argparse.ArgumentTypeError(str(error).removeprefix(f"{knob.flag} ")) from None
    convert.__name__ = knob.kind.__name__
    return convert


def add_knob_arguments(parser):
    """One option per registration knob (:data:`KNOBS`) and ``--tsize``."""
    for knob in KNOBS:
        dest = knob.name
        if knob.kind is bool:
            parser.add_argument(knob.flag, dest=dest, action="store_true", help=knob.help)
        else:
            parser.add_argument(knob.flag, dest=dest, type=knob_type(knob), default=knob.default,
                                help=f"{knob.help} (thesis {knob.section}; default %(default)s)")
    parser.add_argument(TEXTURE_SIZE.flag, dest="tsize", type=knob_type(TEXTURE_SIZE),
                        default=TEXTURE_SIZE.default, help=f"{TEXTURE_SIZE.help} (default %(default)s)")


def check_output(parser, args):
    """Usage errors found before any work: an output folder that cannot be written."""
    output = Path(args.output)
    existing = next((folder for folder in (output, *output.parents) if folder.exists()), None)
    if existing is not None and (not existing.is_dir() or not _writable(existing)):
        parser.error(f"output folder '{output}' cannot be written ('{existing}' is not a writable folder)")


def _writable(folder):
    return os.access(folder, os.W_OK | os.X_OK)


def add_command(subparsers):
    parser = subparsers.add_parser(
        "register", help="register scans onto a reference (batch, resumable)",
        description="Register scans onto the reference: one registered mesh, measures and summary "
                    "per scan in OUTDIR. Done scans are skipped; bad scans are reported and the batch "
                    "goes on; the exit code is 1 if any scan failed.")
    parser.add_argument("scans", nargs="+", type=Path, help="scan files or folders of them")
    parser.add_argument("--reference", type=Path, required=True,
                        help="reference JSON (mesh, landmarks, regions), e.g. samples/reference/reference.json, "
                             "or 'ict' for the bundled ICT face (its prior is then the default --model)")
    parser.add_argument("--model", type=Path, help="face model (.npz) in the reference's topology; a texture model "
                                                   "beside it (<model>.texture.npz) fills the textures (default: "
                                                   "the prior transferred onto the reference, <reference>.prior.npz, "
                                                   "if there is one)")
    parser.add_argument("--landmarks", type=Path, help="folder of <scan>.landmarks.json (default: beside each scan)")
    parser.add_argument("--auto-landmarks", action="store_true",
                        help="detect the landmarks of scans that have no landmark file")
    parser.add_argument("-o", "--output", type=Path, required=True, help="output folder")
    add_knob_arguments(parser)
    parser.add_argument("--debug", action="store_true", help="save the intermediate images into OUTDIR/debug")
    parser.add_argument("--no-texture", dest="texture", action="store_false",
                        help="do not register the scans' textures or vertex colours")
    parser.add_argument("--bootstrap", choices=("expressions", "both"),
                        help="grow the model from each registered scan before the next (thesis 4.2): "
                             "<person>_<expression> names, neutral faces first; 'expressions' grows "
                             "the expression model, 'both' the identity model too")
    parser.add_argument("--bootstrap-passes", type=positive_count, default=1, metavar="N",
                        help="with --bootstrap, register all scans N times: every pass after the first "
                             "registers each scan with the model of the other persons' results "
                             "(default %(default)s)")
    workers = parser.add_mutually_exclusive_group()
    workers.add_argument("--jobs", type=positive_count, default=1, metavar="N",
                        help="register on N worker processes of this machine (Dask; default "
                             "%(default)s: this process, one scan after the other)")
    workers.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                        help="register on the workers of this running Dask scheduler (a cluster that "
                             "sees the scans at the same paths)")
    parser.add_argument("--redo", action="store_true",
                        help="register every scan again, also in an output folder registered with other options")
    parser.set_defaults(run=run, check=partial(finish_arguments, parser))


def finish_arguments(parser, args):
    """After parsing: the registration options from the knobs, and the output checked."""
    args.options = options_from_knobs(args, debug=args.debug)
    check_output(parser, args)
