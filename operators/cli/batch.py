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
import math
import time
from functools import partial
from pathlib import Path

from ...facemorph_addon.files.fingerprint import file_fingerprint, fingerprints
from ...facemorph_addon.models.example_sets import label_from_name
from ...facemorph_addon.registration.batch import BatchScan, ScanData, register_batch
from ...facemorph_addon.registration.bootstrapping import neutral_first
from ...facemorph_addon.registration.options import KNOBS, TEXTURE_SIZE, options_from_knobs, options_record
from ...facemorph_addon.registration.results_folder import ResultsFolder, output_names
from ...facemorph_addon.texture.scan_texture import register_scan_texture
from ..data import model_cache, model_texture
from ..data.mesh_files import read_scan_file, scan_files, write_mesh_file
from ..ops import prior_reference
from ..ops.registration import scan_colours
from ..ui.progress import progress
from . import cluster, main_thread
from .arguments import existing_path, output_folder, positive_count
from .detect_landmarks import (LANDMARK_SUFFIX, add_reference_arguments, confidence_path, file_template,
                               scan_landmarks)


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
    placed, detected, landmark_source = scan_landmarks(landmarks, source, template, f"scan '{path}'")
    return ScanData(source.vertices, source.faces, placed, colors=scan_colours(source),
                    source=source, detected_landmarks=detected, landmark_source=landmark_source)


def write_registered_mesh(path, vertices, faces, uv, uv_faces):
    """The results folder's ``write_mesh``: Blender's exporter (:func:`write_mesh_file`,
    atomic), in the main thread (:mod:`.main_thread`; on a Dask worker, in its event loop's thread)."""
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
             + (f" in {outcome.seconds:.1f} s" if outcome.status == "ok" else f" ({outcome.message})")
             + "".join(f"; warning: {warning}" for warning in outcome.warnings))


def summary_table(outcomes, units, seconds):
    """The batch summary as text, one row per scan; distances in the reference's ``units``;
    ``seconds``: the batch's wall time, from the workers being ready to the last result written."""
    rows = [f"{'scan':<32} {'status':<8} {'seconds':>8} {'median dist':>12} {'no data %':>10}  message",
            f"{'':<32} {'':<8} {'':>8} {f'({units})':>12}"]
    for o in outcomes:
        rows.append(f"{o.name:<32} {o.status:<8} {o.seconds:>8.1f} {_figure(o.median_distance, '.4g'):>12} "
                    f"{_figure(o.no_data_percent, '.1f'):>10}  {'; '.join(filter(None, (o.message, *o.warnings)))}")
    counts = {status: sum(o.status == status for o in outcomes) for status in ("ok", "skipped", "failed")}
    rows.append(f"{len(outcomes)} scans: {counts['ok']} registered, {counts['skipped']} already done, "
                f"{counts['failed']} failed; batch {seconds:.1f} s"
                + (f" ({seconds / counts['ok']:.2f} s a registered scan)" if counts['ok'] else ""))
    return "\n".join(rows)


def _figure(value, spec):
    """A figure of the summary table; ``-`` for one not known (NaN: a failed scan, or a done
    one whose summary lacks it)."""
    return "-" if math.isnan(value) else format(value, spec)


def run(args):
    paths = scan_files(args.scans)
    reference_file, reference_path = prior_reference.read_reference_argument(args.reference)
    args.model = prior_reference.chosen_model_path(args.reference, args.model)
    reference = reference_file.reference
    model = model_cache.load_cached(args.model) if args.model else None
    colour_model = model_texture.texture_model_beside(args.model) if args.model else None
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
    """One option per registration knob (:data:`KNOBS`) and ``--tsize``; the numbers default to
    None, so that :func:`finish_arguments` sees which were given, and get their defaults there."""
    for knob in KNOBS:
        dest = knob.name
        if knob.kind is bool:
            parser.add_argument(knob.flag, dest=dest, action="store_true", help=knob.help)
        else:
            parser.add_argument(knob.flag, dest=dest, type=knob_type(knob), metavar=knob.metavar,
                                help=f"{knob.help} (thesis {knob.section}; default {knob.default:g})")
    parser.add_argument(TEXTURE_SIZE.flag, dest="tsize", type=knob_type(TEXTURE_SIZE), metavar=TEXTURE_SIZE.metavar,
                        help=f"{TEXTURE_SIZE.help} (default {TEXTURE_SIZE.default})")


EXPRESSION_KNOBS = ("expression_sigma", "expression_min_gain", "expression_min_landmark_gain",
                    "fill_with_expression")
"""Knobs of the model fit's expression part."""
FALLBACK_KNOBS = ("expression_min_gain", "expression_min_landmark_gain")
"""Knobs of the expression fallback."""


def ignored_combinations(args):
    """``(options, why)`` for each group of given options that the other options given make
    ``register`` ignore (options not given are None or False)."""
    flags = {knob.name: knob.flag for knob in KNOBS} | {"tsize": TEXTURE_SIZE.flag,
                                                         "bootstrap_passes": "--bootstrap-passes"}

    def given(*names):
        return [flags[name] for name in names if getattr(args, name) not in (None, False)]

    rules = ((args.bootstrap is None, given("bootstrap_passes"),
              "only with --bootstrap (without it every scan is registered once)"),
             (not args.texture, given("tsize"), "not with --no-texture (no texture is registered)"),
             (args.no_rec, given(*EXPRESSION_KNOBS), "not with --no-rec (no model is fitted)"),
             (args.expression_sigma == 0, given(*FALLBACK_KNOBS),
              "not with --expression-sigma 0 (the identity part alone is fitted)"),
             (args.expression_min_gain == 0, given("expression_min_landmark_gain"),
              "not with --expression-fallback 0 (it never falls back)"))
    return [(ignored, why) for applies, ignored, why in rules if applies and ignored]


def fill_defaults(args):
    """The defaults of the options :func:`add_knob_arguments` left None."""
    for knob in KNOBS:
        if getattr(args, knob.name) is None:
            setattr(args, knob.name, knob.default)
    args.tsize = TEXTURE_SIZE.default if args.tsize is None else args.tsize
    args.bootstrap_passes = args.bootstrap_passes or 1


def add_command(subparsers):
    parser = subparsers.add_parser(
        "register", help="register scans onto a reference (batch, resumable)",
        description="Register scans onto the reference: one registered mesh, measures and summary "
                    "per scan in OUTDIR. Done scans are skipped; bad scans are reported and the batch "
                    "goes on; the exit code is 1 if any scan failed.")
    parser.add_argument("scans", nargs="+", type=Path, help="scan files or folders of them")
    add_reference_arguments(parser, "which the scans are registered with; a texture model beside it "
                                    "(<model>.texture.npz) fills the textures")
    parser.add_argument("--landmarks", type=existing_path("landmark folder"), metavar="DIR",
                        help="folder of <scan>.landmarks.json (default: beside each scan)")
    parser.add_argument("--auto-landmarks", action="store_true",
                        help="detect the landmarks of scans that have no landmark file")
    parser.add_argument("-o", "--output", type=output_folder, required=True, metavar="OUTDIR", help="output folder")
    add_knob_arguments(parser)
    parser.add_argument("--debug", action="store_true", help="save the intermediate images into OUTDIR/debug")
    parser.add_argument("--no-texture", dest="texture", action="store_false",
                        help="do not register the scans' textures or vertex colours")
    parser.add_argument("--bootstrap", choices=("expressions", "both"),
                        help="grow the model from each registered scan before the next (thesis 4.2): "
                             "<person>_<expression> names, neutral faces first; 'expressions' grows "
                             "the expression model, 'both' the identity model too")
    parser.add_argument("--bootstrap-passes", type=positive_count, metavar="N",
                        help="with --bootstrap, register all scans N times: every pass after the first "
                             "registers each scan with the model of the other persons' results "
                             "(default 1)")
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
    """After parsing: options that would be ignored refused, the defaults, the registration
    options from the knobs."""
    refused = ignored_combinations(args)
    if refused:
        ignored, why = refused[0]
        parser.error(f"{', '.join(ignored)}: {why}")
    fill_defaults(args)
    args.options = options_from_knobs(args, debug=args.debug)
