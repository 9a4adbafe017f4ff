"""Cancellation benchmark: how soon a registration stops after its caller asks (Esc in Blender).

Run ``.venv/bin/python benchmarks/cancellation.py [--quick]``.

A registration checks its ``cancelled`` callable at every safe point
(:mod:`facemorph_addon.registration.cancellation`); Esc in Register Scan stops at the
next one. On virtual scans of about 50,000 vertices this measures, per stage, the
number of safe points and the longest gap between two (wall-clock and CPU seconds of
the process), then asks for a cancel at evenly spaced moments of a registration and
measures how long after each the registration stopped.

Cases: the procedural reference head (11,352 vertices, no model) on a scan of a
synthetic head with an expression; and (not with ``--quick``) the bundled ICT prior as
Register Scan's ICT Face Reference uses it (9,409 vertices, 40 identity modes and 57
expressions) on a scan of the prior's mean face with two of its expressions.

What it cannot show: Blender's own delay between Esc and the operator's next timer
event (0.2 s) and the load of a shared machine: wall-clock gaps grow with the load,
CPU seconds do not (the figures are from whatever machine runs it; the gaps between
safe points scale with the scan and reference sizes).
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from facemorph_addon.prior import load_prior, prior_reference  # noqa: E402
from facemorph_addon.registration import BatchScan, RegistrationCancelled, prepare, register_batch  # noqa: E402
from facemorph_addon.registration.pipeline import Reference  # noqa: E402
from facemorph_addon.synthetic import reference_head, synthetic_head, virtual_scan  # noqa: E402

STAGES = ("alignment", "model_fit", "correspondence_energy", "surface_fit", "measures")
ICT_EXPRESSIONS = {"jawOpen": 0.6, "mouthSmile_L": 0.8}
"""The ICT prior scan's expression: blendshape weights."""


class SafePoints:
    """A ``cancelled`` callable recording the wall and CPU time of each safe point and the
    stage it fell in; it answers True once the wall clock passes ``cancel_at``."""

    def __init__(self, cancel_at=np.inf):
        self.wall, self.cpu, self.stage = [time.perf_counter()], [time.process_time()], [0]
        self.cancel_at, self.running = cancel_at, 0

    def __call__(self):
        self.wall.append(time.perf_counter())
        self.cpu.append(time.process_time())
        self.stage.append(self.running)
        return self.wall[-1] >= self.cancel_at

    def stage_finished(self, stage):
        self.running = STAGES.index(stage) + 1

    def end(self):
        """Record the registration's end as the last point (in the measures)."""
        self.wall.append(time.perf_counter())
        self.cpu.append(time.process_time())
        self.stage.append(self.running)


def synthetic_case():
    head = reference_head()
    scan = virtual_scan(synthetic_head(expression={"smile": 1.0}), head.faces, landmarks=head.landmarks, seed=3)
    return "procedural head", Reference.from_mesh(head.vertices, head.faces, head.landmarks,
                                                  head.regions["face"]), None, scan


def ict_case():
    model = load_prior("ict")
    reference = prior_reference(model)
    shape = reference.vertices.ravel() + sum(weight * model.named_expressions[name]
                                             for name, weight in ICT_EXPRESSIONS.items())
    scan = virtual_scan(shape.reshape(-1, 3), reference.faces, landmarks=reference.landmarks,
                        seed=5)
    return "ICT prior", reference, model, scan


def registration(case, setup, points):
    """Register the case's scan through the batch driver, as Register Scan does."""
    _, reference, model, scan = case
    register_batch([BatchScan.from_arrays(scan.vertices, scan.faces, scan.landmarks)], reference, model,
                   setup=setup, cancelled=points, stage_finished=points.stage_finished)


def gaps_by_stage(points):
    """Per stage: (safe points, longest wall gap s, longest CPU gap s) of the gaps ending in it."""
    wall, cpu, stage = np.diff(points.wall), np.diff(points.cpu), np.array(points.stage[1:])
    return {name: (int((stage == index).sum()), float(wall[stage == index].max()),
                   float(cpu[stage == index].max()))
            for index, name in enumerate(STAGES) if (stage == index).any()}


def cancel_latencies(case, setup, seconds, count):
    """Seconds from each cancel request to the registration's stop (wall, CPU)."""
    latencies = []
    for fraction in (np.arange(count) + 0.5) / count:
        points = SafePoints(time.perf_counter() + fraction * seconds)
        try:
            registration(case, setup, points)
        except RegistrationCancelled:
            cpu_at_request = np.interp(points.cancel_at, points.wall, points.cpu)
            latencies.append((time.perf_counter() - points.cancel_at, time.process_time() - cpu_at_request))
    return latencies


def measure(case, count):
    name, reference, model, scan = case
    setup = prepare(reference, model)
    points = SafePoints()
    registration(case, setup, points)
    points.end()
    seconds = points.wall[-1] - points.wall[0]
    latencies = cancel_latencies(case, setup, seconds, count)
    return {"case": name, "scan_vertices": len(scan.vertices), "reference_vertices": len(reference.vertices),
            "seconds": seconds, "cpu_seconds": points.cpu[-1] - points.cpu[0], "safe_points": len(points.wall) - 2,
            "stages": gaps_by_stage(points), "latencies": latencies}


def print_case(row):
    print(f"{row['case']}: scan {row['scan_vertices']} vertices, reference {row['reference_vertices']}; "
          f"registration {row['seconds']:.1f} s ({row['cpu_seconds']:.1f} CPU s), {row['safe_points']} safe points")
    print(f"  {'stage':<24} {'points':>7} {'gap s':>8} {'gap CPU s':>10}")
    for stage, (count, wall, cpu) in row["stages"].items():
        print(f"  {stage:<24} {count:>7} {wall:>8.3f} {cpu:>10.3f}")
    stops = ", ".join(f"{wall:.3f} ({cpu:.3f})" for wall, cpu in row["latencies"])
    print(f"  stop after a cancel request, s (CPU s): {stops}")


def summary(rows):
    key = {"procedural head": "procedural", "ICT prior": "ict"}
    out = {}
    for row in rows:
        prefix = key[row["case"]]
        stages = row["stages"].values()
        out[f"{prefix}_scan_vertices"] = row["scan_vertices"]
        out[f"{prefix}_max_gap_s"] = round(max(wall for _, wall, _ in stages), 3)
        out[f"{prefix}_max_gap_cpu_s"] = round(max(cpu for _, _, cpu in stages), 3)
        out[f"{prefix}_max_stop_s"] = round(max(wall for wall, _ in row["latencies"]), 3)
        out[f"{prefix}_max_stop_cpu_s"] = round(max(cpu for _, cpu in row["latencies"]), 3)
        out[f"{prefix}_registration_s"] = round(row["seconds"], 2)
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the procedural case only, 3 cancel requests")
    args = parser.parse_args()
    cases = [synthetic_case()] if args.quick else [synthetic_case(), ict_case()]
    rows = [measure(case, 3 if args.quick else 8) for case in cases]
    for row in rows:
        print_case(row)
    print(json.dumps(summary(rows)))


if __name__ == "__main__":
    main()
