"""The expression fallback's thresholds replayed on held-out persons (how its defaults were chosen).

Run ``.venv/bin/python tools/fallback_calibration.py REGIME SEEDS [--detected]``, e.g.
``tools/fallback_calibration.py inverse 51,52,53 --detected``. Regimes:

- ``forward``: the samples' procedural head as reference with the bundled ICT prior
  transferred onto it; virtual scans of the samples' persons (one per seed: neutral and
  the six expressions, ``benchmarks/prior_transfer.py``'s ``sample_scans``); ground truth
  the generator's correspondence over the head's ``face`` region.
- ``inverse``: the ICT face as reference with the bundled prior, the same sample scans
  (another face model's identities and expressions); ground truth the transfer's
  correspondence carried by the generator (``prior_transfer.py``'s part 4).
- ``ict``: the ICT face and prior, ICT virtual scans (``benchmarks/registration.py``'s
  ``make_scans``, seven scans of one person per seed, ICT's own expressions).

Every scan is registered twice with the landmarks of the scanner (simulated clicks) or,
with ``--detected``, the landmarks detected with the reference and its prior as template:
with the whole prior (no fallback) and with the fallback forced (its thresholds at 1: the
identity part alone, the shares of the fallback's test recorded, ``PriorUse``). Each pair
of thresholds is then replayed: the mean error (mm over the face) of the registrations the
rule would have kept, beside the identity part alone, the whole prior and the better of the
two per scan (the oracle). The defaults (``RegistrationOptions.expression_min_gain`` and
``expression_min_landmark_gain``) were chosen this way on seeds never used by a benchmark
(docs/registration-notes.md). The last line printed is one JSON object.

What it cannot show: its scans are virtual; the choice depends on which regimes one weighs.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from facemorph_addon.landmark_detection import (LandmarkDetectionError, detect_landmarks,  # noqa: E402
                                                template_from_reference)
from facemorph_addon.models.ict import FACE_VERTEX_COUNT, load_ict_facekit  # noqa: E402
from facemorph_addon.prior import load_prior, prior_reference, transfer_prior  # noqa: E402
from facemorph_addon.registration import RegistrationError, register  # noqa: E402
from facemorph_addon.registration.options import RegistrationOptions  # noqa: E402
from facemorph_addon.synthetic import EXPRESSIONS  # noqa: E402
from prior_transfer import (DATA, MM_PER_CM, carried_truth, ict_vertices_on_head,  # noqa: E402
                            registration_error, sample_scans, samples_head_reference)
from registration import make_scans, scan_plan  # noqa: E402

WHOLE_PRIOR = RegistrationOptions(expression_min_gain=0.0)
FORCED_FALLBACK = RegistrationOptions(expression_min_gain=1.0, expression_min_landmark_gain=1.0)
SURFACE_THRESHOLDS = (0.3, 0.35, 0.4, 0.45, 0.5)
LANDMARK_THRESHOLDS = (0.4, 0.5, 0.6, 1.01)
"""Replayed thresholds; a landmark threshold above 1 leaves the surface alone to decide."""
ICT_SCANS_PER_SEED = 7


def setting(regime):
    """``(reference, model, scans(seed), truth_error(result, scan))`` of a regime: ``scans``
    yields (expression, VirtualScan), ``truth_error`` the mean error in mm."""
    prior = load_prior("ict")
    if regime == "ict":
        ict = load_ict_facekit(DATA / "ict-facekit")

        def ict_scans(seed):
            for _, expression, scan, _ in make_scans(ict, scan_plan(ICT_SCANS_PER_SEED, 1), seed):
                yield expression, scan

        def ict_error(result, scan):
            return registration_error(result, scan.truth[:FACE_VERTEX_COUNT], MM_PER_CM / scan.scale,
                                      slice(FACE_VERTEX_COUNT))
        return prior_reference(prior), prior, ict_scans, ict_error
    head, _ = sample_scans(0, (), 0)

    def samples(seed):
        yield from sample_scans(1, tuple(EXPRESSIONS), seed)[1]
    if regime == "forward":
        reference = samples_head_reference(head)
        model = transfer_prior(prior, reference, units="mm", regions=head.regions).model
        face = head.regions["face"]

        def head_error(result, scan):
            return registration_error(result, scan.truth[face], 1.0 / scan.scale, face)
        return reference, model, samples, head_error
    known, corners, barycentric = ict_vertices_on_head(prior, head)

    def foreign_error(result, scan):
        truth = carried_truth(scan.truth, corners, barycentric)
        return registration_error(result, truth, 1.0 / scan.scale, known)
    return prior_reference(prior), prior, samples, foreign_error


def measured_scans(regime, seeds, detected):
    """One row per scan: expression, both paths' errors (mm) and the fallback test's shares."""
    reference, model, scans, error = setting(regime)
    template = template_from_reference(reference, model, units="mm") if detected else None
    rows = []
    for seed in seeds:
        for expression, scan in scans(seed):
            landmarks, names = scan.landmarks, ()
            try:
                if template is not None:
                    landmarks = detect_landmarks(scan.vertices, scan.faces, template).positions
                    names = tuple(landmarks)
                full, forced = (register(scan.vertices, scan.faces, landmarks, reference, model,
                                         options=options, detected_landmarks=names)
                                for options in (WHOLE_PRIOR, FORCED_FALLBACK))
            except (LandmarkDetectionError, RegistrationError) as failure:
                print(f"# {seed} {expression}: {failure}", flush=True)
                continue
            rows.append({"seed": seed, "expression": expression, "full": error(full, scan),
                         "identity": error(forced, scan), "surface": forced.prior.surface_share,
                         "landmarks": forced.prior.landmark_share})
            print(json.dumps(rows[-1]), flush=True)
    return rows


def kept(row, surface, landmarks):
    """Whether the rule with these thresholds keeps the expression part of ``row``."""
    return ((row["surface"] is not None and row["surface"] >= surface)
            or (row["landmarks"] is not None and row["landmarks"] >= landmarks))


def replayed(rows):
    """Mean error (mm) per way of deciding: ``{name: mean}``."""
    means = {"identity": np.mean([row["identity"] for row in rows]),
             "full": np.mean([row["full"] for row in rows]),
             "oracle": np.mean([min(row["identity"], row["full"]) for row in rows])}
    for surface in SURFACE_THRESHOLDS:
        for landmarks in LANDMARK_THRESHOLDS:
            means[f"{surface:g}/{landmarks:g}"] = np.mean(
                [row["full"] if kept(row, surface, landmarks) else row["identity"] for row in rows])
    return {name: float(mean) for name, mean in means.items()}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("regime", choices=("forward", "inverse", "ict"))
    parser.add_argument("seeds", type=lambda text: [int(seed) for seed in text.split(",")])
    parser.add_argument("--detected", action="store_true",
                        help="detect the landmarks (the reference and its prior as template)")
    args = parser.parse_args()
    rows = measured_scans(args.regime, args.seeds, args.detected)
    if not rows:
        sys.exit("no scan was registered")
    means = replayed(rows)
    print(f"{len(rows)} scans; mean error (mm) per rule, surface/landmark thresholds:")
    for name, mean in means.items():
        print(f"  {name:<12} {mean:.3f}")
    default = RegistrationOptions()
    print(json.dumps({"regime": args.regime, "seeds": args.seeds, "detected": args.detected,
                      "scans": len(rows), "default": f"{default.expression_min_gain:g}/"
                                                    f"{default.expression_min_landmark_gain:g}",
                      "means_mm": means}))


if __name__ == "__main__":
    main()
