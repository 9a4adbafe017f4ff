"""Landmark detection benchmark: virtual ICT-FaceKit scans in any pose and units, real scans.

Run ``.venv/bin/python benchmarks/landmarks.py [--quick]``.

Template: the ICT-FaceKit neutral face region (vertices 0..9408, cm) with its
68 Multi-PIE landmark vertices, its first :data:`IDENTITY_MODES` identity
modes and its 57 expression blendshapes as the shape model
(:func:`facemorph_addon.landmark_detection.ict_template`), from
``../shared/data/ict-facekit`` as the registration benchmark builds its
reference.

Virtual part: ICT heads of random identities (all 100 modes) with neutral
and strong expressions (open mouth, one eye shut, puffed cheeks, the
registration benchmark's basic expressions) scanned by the virtual range
scanner (three views, occlusion holes, noise, hair-like outlier blobs,
random units; every third scan keeps the whole neck), then turned by a
random pose: any angle about the vertical axis and up to +-60 degrees about
the other two. Ground truth: the scanner's exact positions of ICT's 68
landmark vertices. Errors (mm) per landmark group and for the thesis's five;
a scan succeeds when all five are within 10 mm (a refused scan fails).

Real part: menpo3d ``james`` (68 annotated points; its 51 inner points
18-68 and the 17 jaw-contour points apart; mm from the similarity of the
template's landmarks onto the annotation, since the scan's units are
unknown) and MeshMonk ``DemoFace_10K`` (5 points, mm), and the Lee Perry-Smith head
(the reference's five required landmarks, placed once by hand in the test fixture
``tests/fixtures/lee_perry_smith.landmarks.json``; mm like james).

Registration: the registration benchmark's first scans (its reference,
scanner and 20-mode identity model, no bootstrapping) registered with the
detected five landmarks and with the scanner's exact ones; mean
correspondence error over the face region (mm).

The last line printed is one JSON object with the summary.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from facemorph_addon.geometry.alignment import fit_similarity  # noqa: E402
from facemorph_addon.models.ict import FACE_VERTEX_COUNT, load_ict_facekit  # noqa: E402
from facemorph_addon.landmark_detection import (LandmarkDetectionError,  # noqa: E402
                                                detect_landmarks, ict_template)
from facemorph_addon.registration.pipeline import (Reference, RegistrationError,  # noqa: E402
                                                   prepare, register)
from facemorph_addon.models.shape_import import model_from_ict  # noqa: E402
from facemorph_addon.synthetic.scanner import ScannerOptions, virtual_scan  # noqa: E402
from registration import (DATA, EXPRESSIONS, JAMES_TO_IBUG, MM_PER_CM,  # noqa: E402
                          THESIS_LANDMARKS, make_scans, scan_errors, scan_plan, summary)
from texture import read_obj  # noqa: E402

IDENTITY_MODES = 20
"""Identity modes of the template's shape model (the scans use all 100)."""

STRONG_EXPRESSIONS = {
    "open_mouth": {"jawOpen": 0.8},
    "eye_shut": {"eyeBlink_L": 1.0},
    "cheeks_puffed": {"cheekPuff_L": 1.0, "cheekPuff_R": 1.0},
}

GROUPS = {"jaw": range(0, 17), "brows": range(17, 27), "nose": range(27, 36),
          "eyes": range(36, 48), "mouth": range(48, 68)}
"""Multi-PIE 68 landmark groups (0-based)."""

FIVE = list(THESIS_LANDMARKS.values())
SUCCESS_MM = 10.0


def landmark_name(index):
    """Template name of Multi-PIE landmark ``index`` (0-based), as model_from_ict names it."""
    return f"multipie_{index:02d}"


def random_pose(rng):
    """A rotation: any angle about the vertical (Y), up to +-60 degrees about X and Z."""
    yaw, pitch, roll = rng.uniform(-180, 180), rng.uniform(-60, 60), rng.uniform(-60, 60)
    return Rotation.from_euler("YXZ", [yaw, pitch, roll], degrees=True).as_matrix()


def virtual_scans(ict, count, seed):
    """(label, vertices, faces, truth 68 (68, 3), mm per scan unit) of posed virtual scans."""
    rng = np.random.default_rng(seed)
    recipes = {**{"neutral": {}}, **STRONG_EXPRESSIONS,
               **{name: recipe for name, recipe in EXPRESSIONS.items() if name != "neutral"}}
    names = list(recipes)
    scans = []
    for number in range(count):
        expression = names[number % len(names)]
        head = ict.head(rng.standard_normal(100), recipes[expression])
        crop = (0.0, 0.85) if number % 3 == 2 else (0.15, 0.85)
        settings = ScannerOptions(max_rotation=0.0, crop=crop,
                                   n_outliers=int(rng.integers(2, 8)),
                                   noise_sigma=float(rng.uniform(0.1, 0.3)))
        scan = virtual_scan(head, ict.scanned_faces(), None, settings, seed=seed + number,
                            source_units="cm")
        turn = random_pose(rng)
        truth = scan.truth[ict.landmarks_multipie68] @ turn.T
        scans.append((f"{number:02d}-{expression}-{scan.units}", scan.vertices @ turn.T,
                      scan.faces, truth, MM_PER_CM / scan.scale))
    return scans


def detected_68(result):
    """(68, 3) detected Multi-PIE landmarks in scan coordinates."""
    return np.stack([result.positions[landmark_name(i)] for i in range(68)])


def run_virtual(template, scans):
    """Per-scan errors (68,) in mm (NaN when refused), wall and CPU seconds, vertex counts of the
    detected scans; prints a row each."""
    print(f"{'scan':<28} {'verts':>6} {'five':>6} {'all':>6} {'max5':>6} {'fit':>5} {'s':>5} "
          f"{'cpu':>5}")
    errors, seconds, cpu, sizes = [], [], [], []
    for label, vertices, faces, truth, mm in scans:
        start, cpu_start = time.perf_counter(), time.process_time()
        try:
            result = detect_landmarks(vertices, faces, template, name=label)
        except LandmarkDetectionError as error:
            result = error
        seconds.append(time.perf_counter() - start)
        cpu.append(time.process_time() - cpu_start)
        if isinstance(result, LandmarkDetectionError):
            errors.append(np.full(68, np.nan))
            print(f"{label:<28} refused: {result}", flush=True)
            continue
        sizes.append(len(vertices))
        error = np.linalg.norm(detected_68(result) - truth, axis=1) * mm
        errors.append(error)
        print(f"{label:<28} {len(vertices):>6} {error[FIVE].mean():6.2f} {error.mean():6.2f} "
              f"{error[FIVE].max():6.2f} {result.fit_fraction:5.2f} {seconds[-1]:5.2f} "
              f"{cpu[-1]:5.2f}", flush=True)
    return np.array(errors), np.array(seconds), np.array(cpu), np.array(sizes)


def refused_as_nan(count):
    """Decorate a real-scan measurement: a refused detection is reported and gives ``count``
    NaN errors instead of stopping the benchmark."""
    def decorate(measure):
        def measured(template):
            try:
                return measure(template)
            except LandmarkDetectionError as error:
                print(f"refused: {error}", flush=True)
                return np.full(count, np.nan)
        return measured
    return decorate


REFERENCE_FIVE = {"eye_outer_right": 36, "eye_outer_left": 45, "nose_tip": 30,
                  "mouth_corner_right": 48, "mouth_corner_left": 54}
"""The reference's five required landmarks (Multi-PIE 68 indices, 0-based)."""

LEE_PERRY_SMITH_LANDMARKS = ROOT / "tests" / "fixtures" / "lee_perry_smith.landmarks.json"


def millimetres_per_unit(template, indices, truth):
    """Millimetres per scan unit of a scan of unknown units: from the similarity of the
    template's landmarks (Multi-PIE ``indices``) onto their annotated positions ``truth``
    (k, 3)."""
    reference = template.prepared.vertices[[template.landmarks[landmark_name(i)]
                                            for i in indices]]
    return 1.0 / fit_similarity(reference, truth).transform.scale


@refused_as_nan(68)
def james(template):
    """menpo3d james: errors (mm) of the 68 landmarks (refused: NaN)."""
    vertices, faces = read_obj(DATA / "menpo3d-james" / "james.obj")
    ljson = json.loads((DATA / "menpo3d-james" / "james.ljson").read_text())
    truth = np.asarray(ljson["groups"]["LJSON"]["landmarks"]["points"],
                       dtype=np.float64)[JAMES_TO_IBUG]
    result = detect_landmarks(vertices, faces, template, name="james")
    mm = millimetres_per_unit(template, range(68), truth)
    return np.linalg.norm(detected_68(result) - truth, axis=1) * mm


@refused_as_nan(5)
def demoface(template):
    """MeshMonk DemoFace_10K: errors (mm) of its five annotated landmarks (refused: NaN)."""
    vertices, faces = read_obj(DATA / "meshmonk" / "DemoFace_10K.obj")
    truth = np.loadtxt(DATA / "meshmonk" / "DemoFaceLandmarks.csv", delimiter=",")
    result = detect_landmarks(vertices, faces, template, name="DemoFace_10K")
    detected = np.stack([result.positions[landmark_name(i)] for i in FIVE])
    return np.linalg.norm(detected - truth, axis=1)


@refused_as_nan(5)
def lee_perry_smith(template):
    """Lee Perry-Smith head: errors (mm) of the reference's five landmarks against the
    hand-placed fixture (refused: NaN)."""
    vertices, faces = read_obj(DATA / "lee-perry-smith" / "head_mcguire.obj")
    marks = json.loads(LEE_PERRY_SMITH_LANDMARKS.read_text())["landmarks"]
    truth = np.array([marks[name] for name in REFERENCE_FIVE])
    result = detect_landmarks(vertices, faces, template, name="Lee Perry-Smith")
    detected = np.stack([result.positions[landmark_name(i)] for i in REFERENCE_FIVE.values()])
    mm = millimetres_per_unit(template, REFERENCE_FIVE.values(), truth)
    return np.linalg.norm(detected - truth, axis=1) * mm


def registrations(ict, template, count, seed):
    """Mean correspondence errors (mm) registering with detected vs exact five landmarks."""
    landmarks = {name: int(ict.landmarks_multipie68[i]) for name, i in THESIS_LANDMARKS.items()}
    reference = Reference.from_mesh(ict.neutral[:FACE_VERTEX_COUNT], ict.face_faces(), landmarks,
                                    name="ICT neutral face")
    model = model_from_ict(ict, n_identity=20, units="cm")
    model.expression = None
    setup = prepare(reference, model)
    detected_errors, exact_errors = [], []
    for label, _, scan, _ in make_scans(ict, scan_plan(count, count), seed):
        try:
            found = detect_landmarks(scan.vertices, scan.faces, template, name=label).positions
        except LandmarkDetectionError as error:
            print(f"{label}: detection refused: {error}", flush=True)
            found = None
        row = []
        for marks, store in ((found, detected_errors), (scan.landmarks, exact_errors)):
            try:
                if marks is None:
                    raise RegistrationError("no landmarks")
                if marks is found:
                    marks = {name: found[landmark_name(i)] for name, i in THESIS_LANDMARKS.items()}
                result = register(scan.vertices, scan.faces, marks, reference, setup=setup)
                store.append(scan_errors(result.vertices, scan, ict)[0])
            except RegistrationError as error:
                print(f"{label}: registration refused: {error}", flush=True)
                store.append(np.full(FACE_VERTEX_COUNT, np.nan))
            row.append(f"mean {np.nanmean(store[-1]):.3f} p95 {np.nanpercentile(store[-1], 95):.3f}"
                       if np.isfinite(store[-1]).any() else "refused")
        print(f"register {label:<18} detected {row[0]} | exact {row[1]}", flush=True)
    return np.array(detected_errors), np.array(exact_errors)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="8 virtual scans, 1 registration")
    parser.add_argument("--scans", type=int, default=60)
    parser.add_argument("--registrations", type=int, default=4)
    parser.add_argument("--seed", type=int, default=2022)
    args = parser.parse_args()
    count, registered = (8, 1) if args.quick else (args.scans, args.registrations)
    ict = load_ict_facekit(DATA / "ict-facekit")
    template = ict_template(ict, IDENTITY_MODES)
    errors, seconds, cpu, sizes = run_virtual(template, virtual_scans(ict, count, args.seed))
    refused = np.isnan(errors).all(axis=1)
    found = errors[~refused]
    for group, indices in GROUPS.items():
        values = summary(found[:, list(indices)].ravel())
        print(f"{group:<6} mean {values['mean']:6.2f} median {values['median']:6.2f} "
              f"p95 {values['p95']:6.2f} mm")
    five = summary(found[:, FIVE].ravel())
    print(f"five   mean {five['mean']:6.2f} median {five['median']:6.2f} p95 {five['p95']:6.2f} mm")
    success = (~refused) & np.all(np.nan_to_num(errors[:, FIVE], nan=np.inf) <= SUCCESS_MM, axis=1)
    print(f"success {success.sum()} of {len(errors)} ({refused.sum()} refused); "
          f"{seconds.mean():.2f} s ({cpu.mean():.2f} s CPU) per scan of {sizes.mean():.0f} "
          f"vertices on average")
    james_errors = james(template)
    inner, jaw = james_errors[17:], james_errors[:17]
    demo = demoface(template)
    lee = lee_perry_smith(template)
    print(f"james: 51 inner mean {inner.mean():.2f} mm, 17 jaw mean {jaw.mean():.2f} mm; "
          f"DemoFace 5 mean {demo.mean():.2f} mm ({np.round(demo, 1).tolist()}); "
          f"Lee Perry-Smith 5 mean {lee.mean():.2f} mm ({np.round(lee, 1).tolist()})")
    with_detected, with_exact = registrations(ict, template, registered, args.seed)
    print(json.dumps({
        "five_mean_mm": five["mean"], "five_p95_mm": five["p95"],
        "all68_mean_mm": float(found.mean()), "success_rate": float(success.mean()),
        "seconds_per_scan": float(seconds.mean()), "james51_mean_mm": float(inner.mean()),
        "james_jaw_mean_mm": float(jaw.mean()), "demoface5_mean_mm": float(demo.mean()),
        "leeperry5_mean_mm": float(lee.mean()),
        "register_detected_mean_mm": float(np.nanmean(with_detected)),
        "register_exact_mean_mm": float(np.nanmean(with_exact)),
    }))


if __name__ == "__main__":
    main()
