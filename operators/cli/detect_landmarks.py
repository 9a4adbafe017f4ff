"""``blender -c facemorph detect-landmarks SCAN... -o DIR``: landmark files with no clicks.

For every scan writes ``<stem>.landmarks.json`` (the landmark file format,
name -> xyz in the scan's units and frame) and ``<stem>.landmark_confidence.json``
(name -> confidence in 0..1) into DIR. The template is the reference (a file or the
``ict`` preset) and its model, which ``register``'s default is here too (the reference's
prior, :func:`~..ops.prior_reference.chosen_model_path`). A scan that cannot be read or is not a face is
reported and the others go on; the exit code is 1 when any failed. A landmark file already
in DIR that detect-landmarks did not write (no confidence file beside it: placed by hand) is
kept, and its scan is not detected.
"""

import json
from pathlib import Path

from ...facemorph_addon.files.atomic import write_text_atomic
from ...facemorph_addon.landmark_detection import detect_landmarks, template_from_reference
from ...facemorph_addon.registration.landmarks import LandmarkFileError, read_landmarks, write_landmarks
from ..data import model_cache
from ..data.mesh_files import read_scan_file, scan_files
from ..ops import prior_reference
from ..ops.detect_landmarks_tool import LOW_CONFIDENCE
from .arguments import existing_path, output_folder

LANDMARK_SUFFIX = ".landmarks.json"
CONFIDENCE_SUFFIX = ".landmark_confidence.json"


def file_template(reference_file, model=None):
    """The detection template of a read reference file (and its face model) in its units."""
    return template_from_reference(reference_file.reference, model, reference_file.units)


def scan_landmarks(landmark_file, source, template, name):
    """The landmarks ``register`` uses for a read scan, the names it detected and where they came from.

    The scan's landmark file; with a ``template`` (``--auto-landmarks``) and no
    such file, the landmarks detected on ``source``.

    Raises
    ------
    LandmarkFileError
        If the landmark file cannot be read; when it does not exist and there is no
        ``template``, the message offers ``--auto-landmarks`` and ``detect-landmarks``.

    Returns
    -------
    landmarks : dict of str to ndarray (3,)
    detected : tuple of str
        Names of the detected landmarks: all of them when detected here or read from a file
        detect-landmarks wrote (its confidence file beside it), else empty.
    landmark_source : str
        ``"landmarks from '<file>'"`` or ``"landmarks detected on it"``, for messages.
    """
    if Path(landmark_file).exists():
        landmarks = read_landmarks(landmark_file)
        return (landmarks, tuple(sorted(landmarks)) if written_by_detection(landmark_file) else (),
                f"landmarks from '{landmark_file}'")
    if template is None:
        raise LandmarkFileError(f"landmark file '{landmark_file}' does not exist: pass --auto-landmarks to "
                                "detect the landmarks of scans without one, or write them first with "
                                "detect-landmarks (or place them in Blender)")
    found = detect_landmarks(source.vertices, source.faces, template, name=name)
    return found.positions, tuple(sorted(found.positions)), "landmarks detected on it"


def output_files(out_dir, stem):
    """``(landmark file, confidence file)`` of scan ``stem`` in ``out_dir``."""
    return Path(out_dir) / f"{stem}{LANDMARK_SUFFIX}", Path(out_dir) / f"{stem}{CONFIDENCE_SUFFIX}"


def confidence_path(landmark_file):
    """The confidence file detect-landmarks writes beside ``landmark_file``
    (``<stem>.landmarks.json``); while it exists, the landmarks count as detected (delete it
    to count them as placed by hand)."""
    landmark_file = Path(landmark_file)
    return output_files(landmark_file.parent, landmark_file.name.removesuffix(LANDMARK_SUFFIX))[1]


def written_by_detection(landmark_file):
    """Whether detect-landmarks wrote ``landmark_file`` (:func:`confidence_path` exists)."""
    return confidence_path(landmark_file).exists()


def placed_by_hand(out_dir, stem):
    """Whether ``out_dir`` holds a landmark file of ``stem`` that detect-landmarks did not write."""
    landmark_file, confidence_file = output_files(out_dir, stem)
    return landmark_file.exists() and not confidence_file.exists()


def write_detected(out_dir, stem, detected):
    """Write the landmark file and the confidence file of one scan; returns the landmark path."""
    landmark_file, confidence_file = output_files(out_dir, stem)
    write_landmarks(landmark_file, detected.positions)
    write_text_atomic(confidence_file, json.dumps(detected.confidence, indent=1) + "\n")
    return landmark_file


def run(args):
    paths = scan_files(args.scans)
    reference_file, _ = prior_reference.read_reference_argument(args.reference)
    model_path = prior_reference.chosen_model_path(args.reference, args.model)
    template = file_template(reference_file, model_cache.load_cached(model_path) if model_path else None)
    out_dir = Path(args.output)
    out_dir.mkdir(parents=True, exist_ok=True)
    failed = kept = 0
    for path in paths:
        if placed_by_hand(out_dir, path.stem):
            kept += 1
            print(f"{path.name}: kept {output_files(out_dir, path.stem)[0]} (not written by "
                  "detect-landmarks; remove it to detect this scan's landmarks)", flush=True)
            continue
        try:
            source = read_scan_file(path)
            detected = detect_landmarks(source.vertices, source.faces, template,
                                        name=f"scan '{path}'")
        except (ValueError, OSError, RuntimeError) as error:
            failed += 1
            print(f"{path.name}: failed: {error}", flush=True)
            continue
        written = write_detected(out_dir, path.stem, detected)
        low = sorted(name for name, value in detected.confidence.items() if value < LOW_CONFIDENCE)
        print(f"{path.name}: {len(detected.positions)} landmarks -> {written}"
              + (f" (low confidence: {', '.join(low)})" if low else ""), flush=True)
    print(f"{len(paths)} scans: {len(paths) - failed - kept} detected, {kept} kept, {failed} failed",
          flush=True)
    return 1 if failed else 0


def add_command(subparsers):
    parser = subparsers.add_parser(
        "detect-landmarks", help="find the reference's landmarks on raw scans (no clicks)",
        description="Detect the reference's landmarks on scans in any pose and units; writes "
                    "<stem>.landmarks.json and <stem>.landmark_confidence.json per scan.")
    parser.add_argument("scans", nargs="+", type=Path, help="scan files or folders of them")
    add_reference_arguments(parser, "fitted while detecting")
    parser.add_argument("-o", "--output", type=output_folder, required=True, metavar="DIR",
                        help="output folder (may be the scans' own)")
    parser.set_defaults(run=run)


def add_reference_arguments(parser, model_use):
    """``--reference`` (a file or the ``ict`` preset) and ``--model`` (default the reference's
    prior, :func:`~..ops.prior_reference.chosen_model_path`) of ``detect-landmarks`` and
    ``register``; ``model_use`` says what the command does with the model."""
    preset = prior_reference.PRESET_NAME
    parser.add_argument("--reference", type=existing_path("reference file", (preset,)), required=True,
                        metavar="REFERENCE",
                        help="reference JSON (mesh, landmarks, regions), e.g. samples/reference/reference.json, "
                             f"or '{preset}' for the bundled ICT face")
    parser.add_argument("--model", type=existing_path("model file"), metavar="MODEL",
                        help=f"face model (.npz) in the reference's topology, {model_use} (default: the "
                             "reference's prior, <reference>.prior.npz beside it, which transfer-model "
                             f"writes, if there is one; the bundled prior with --reference {preset})")
