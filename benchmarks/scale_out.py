"""Batch registration on 1 process, ``--jobs 2`` and a 2-worker Dask cluster (one machine).

Run with the project's venv: ``.venv/bin/python benchmarks/scale_out.py [--quick]``.

The same batch (the sample scans, each twice under two names: 12 scans; ``--quick``: 2
scans twice) is registered three times with ``register``, each a coordinator process of
its own (``python -m facemorph_cli``): in one process; with ``--jobs 2`` (a local Dask
cluster the command starts); with ``--scheduler`` on a ``dask scheduler`` and two ``dask
worker`` processes on 127.0.0.1 started before (``tools/dask_processes.py``), as on a
cluster. Each command is run a second time on its finished folder (every scan skipped):
that time, Python, bpy, the extension and (``--jobs``) the workers starting, is the fixed
start-up cost, reported apart and subtracted, so ``*_s`` are the batch's own wall times.

``overhead_s_per_scan`` is Dask's dispatch and result transfer per scan: the mean round
trip of tasks through the same two workers that carry as many bytes as a sample scan's
job and result (:data:`TASK_BYTES` each way) but register nothing, submitted one at a
time. ``identical`` is true when the three batches give the same
registered vertices within 1e-9 of the heads' size.

What it cannot show: a real cluster's network and shared file system (here both are
this machine's loopback and disk), and on a loaded machine the speed-ups (two workers
compete with everything else for the two cores).
"""

import argparse
import json
import os
import pickle
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tools.dask_processes import DaskProcesses  # noqa: E402

SAMPLES = ROOT / "samples"
REFERENCE = SAMPLES / "reference" / "reference.json"
ROUND_TRIPS = 20
TASK_BYTES = 4_900_000
"""What a sample scan's task carries each way (pickled: its job 4.3 MB, the reference and
the registration setup; its result 5.0 MB, the registration and the scan's arrays)."""


def batch_folder(folder, quick):
    """A folder of scans: the sample scans (``quick``: two of them), each twice."""
    scans = sorted((SAMPLES / "scans").glob("*.ply"))[:2 if quick else None]
    for copy in ("", "_copy"):
        for scan in scans:
            shutil.copy(scan, folder / f"{scan.stem}{copy}.ply")
            shutil.copy(scan.with_suffix(".landmarks.json"), folder / f"{scan.stem}{copy}.landmarks.json")
    return len(scans) * 2


def timed_register(scans, out, environment, extra=()):
    """``(batch seconds, start-up seconds)`` of ``register`` on ``scans`` into ``out``."""
    command = [sys.executable, "-m", "facemorph_cli", "register", str(scans), "--reference",
               str(REFERENCE), "-o", str(out), "--no-texture", *extra]
    times = []
    for _ in range(2):
        started = time.perf_counter()
        result = subprocess.run(command, cwd=ROOT, env=environment, capture_output=True, text=True)
        times.append(time.perf_counter() - started)
        if result.returncode != 0:
            raise SystemExit(f"{' '.join(command)} failed:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}")
    return times[0] - times[1], times[1]


def registered_shapes(out):
    """``{scan: model_vertices}`` of an output folder."""
    shapes = {}
    for summary in sorted(out.glob("*_registered.json")):
        with np.load(summary.with_suffix(".npz")) as data:
            shapes[summary.stem] = data["model_vertices"]
    return shapes


def scan_seconds(out):
    """The registration seconds every summary of an output folder records."""
    return [json.loads(p.read_text())["seconds"] for p in out.glob("*_registered.json")]


def identical(folders):
    """Whether all folders hold the same scans with the same vertices (within 1e-9 of the size)."""
    shapes = [registered_shapes(folder) for folder in folders]
    first = shapes[0]
    size = np.ptp(np.concatenate(list(first.values())), axis=0).max()
    return all(sorted(other) == sorted(first)
               and all(np.abs(other[name] - first[name]).max() <= 1e-9 * size for name in first)
               for other in shapes[1:])


def round_trip_seconds(address, payload):
    """Mean seconds of one task through the scheduler that carries ``payload`` pickled both
    ways, as ``register``'s tasks do (their envelope is ``pickle.loads`` of bytes; here the
    unpickled envelope is the payload's bytes themselves), one task at a time."""
    from distributed import Client

    envelope = pickle.dumps(pickle.dumps(payload))
    with Client(address, timeout="30s") as client:
        client.submit(pickle.loads, envelope, pure=False).result()
        started = time.perf_counter()
        for _ in range(ROUND_TRIPS):
            client.submit(pickle.loads, envelope, pure=False).result()
        return (time.perf_counter() - started) / ROUND_TRIPS


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="4 scans instead of 12")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="facemorph-scale-out-"))
    environment = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    environment.setdefault("FACEMORPH_BLENDER_USER", str(work / "blender-user"))
    try:
        scans = work / "scans"
        scans.mkdir()
        count = batch_folder(scans, args.quick)
        serial_s, serial_start = timed_register(scans, work / "serial", environment)
        jobs2_s, jobs2_start = timed_register(scans, work / "jobs2", environment, ["--jobs", "2"])
        with DaskProcesses(workers=2, log_dir=work / "dask", environment=environment) as cluster:
            dask2_s, dask2_start = timed_register(scans, work / "dask2", environment,
                                                  ["--scheduler", cluster.address])
            overhead = round_trip_seconds(cluster.address, np.zeros(TASK_BYTES // 8))
        same = identical([work / "serial", work / "jobs2", work / "dask2"])
        per_scan = float(np.mean(scan_seconds(work / "serial")))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f"{count} scans, {os.cpu_count()} cores; registration {per_scan:.2f} s per scan (serial)")
    print(f"{'':<22} {'batch s':>9} {'start-up s':>11} {'speed-up':>9}")
    for name, seconds, start in (("1 process", serial_s, serial_start), ("--jobs 2", jobs2_s, jobs2_start),
                                 ("Dask, 2 workers", dask2_s, dask2_start)):
        print(f"{name:<22} {seconds:>9.1f} {start:>11.1f} {serial_s / seconds:>9.2f}")
    print(f"dispatch and result transfer: {overhead * 1000:.1f} ms per scan; identical: {same}")
    print(json.dumps({"scans": count, "serial_s": round(serial_s, 2), "jobs2_s": round(jobs2_s, 2),
                      "dask2_s": round(dask2_s, 2), "speedup_jobs2": round(serial_s / jobs2_s, 3),
                      "speedup_dask2": round(serial_s / dask2_s, 3),
                      "overhead_s_per_scan": round(overhead, 4), "identical": bool(same),
                      "scan_s": round(per_scan, 2), "startup_s": {"serial": round(serial_start, 1),
                                                                  "jobs2": round(jobs2_start, 1),
                                                                  "dask2": round(dask2_start, 1)}}))


if __name__ == "__main__":
    main()
