"""Batch registration on 1 process, ``--jobs 2`` and a 2-worker Dask cluster (one machine).

Run with the project's venv: ``.venv/bin/python benchmarks/scale_out.py [--quick]``.

The same batch (the sample scans, each twice under two names: 12 scans; ``--quick``: 2
scans twice) is registered three times with ``register``, each a coordinator process of
its own (``python -m facemorph_cli``): in one process; with ``--jobs 2`` (a local Dask
cluster the command starts); with ``--scheduler`` on a ``dask scheduler`` and two ``dask
worker`` processes on 127.0.0.1 started before (``tools/dask_processes.py``), as on a
cluster. The extension is built and installed into the benchmark's Blender user folder
before, untimed: until commit 6d7beaf the serial batch's time included it (82 s against
14 s for a command on the installed extension, measured on this machine under load), which
made every speed-up look larger. Each command is run a second time on its finished folder
(every scan skipped): that time, Python, bpy, the extension and (``--jobs``) the workers
starting, is the fixed start-up cost, reported apart and subtracted, so ``*_s`` are the
batch's own wall times.

``bytes_out_per_scan`` and ``bytes_back_per_scan`` are what a scan's task carries to its
worker and back, pickled, as the coordinator of the Dask run counts them (its last
``Dask:`` line); ``bytes_once_per_worker`` is what every worker gets once per pass (the
reference, the registration setup, the options). ``overhead_s_per_scan`` is Dask's
dispatch and result transfer per scan: the mean round trip of tasks through the same two
workers that carry those bytes out and back but register nothing, submitted one at a
time. ``identical`` is true when the three batches give the same registered vertices
within 1e-9 of the heads' size. ``scan_cpu_s`` is the mean processor time of a scan's
registration in each run (its worker's, for the parallel ones) and ``workers_busy`` the
fraction of a parallel batch's wall time its two workers spent registering: unlike the
speed-ups, a machine that other jobs load changes these little, so they tell a worker
that does more work per scan, or waits, from one that only got less of the cores.
``load_average`` is the machine's 1-minute load at the end. ``coordinator_s_per_scan`` is
the serial batch's time per scan outside the scans' registrations: writing the results
(and the pass's one preparation, shared by the scans), what a coordinator does for every
scan, one after the other, however many workers register.

What it cannot show: a real cluster's network and shared file system (here both are
this machine's loopback and disk), and on a loaded machine the speed-ups (two workers
compete with everything else for the two cores).
"""

import argparse
import json
import os
import re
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
TRAFFIC = re.compile(r"per task (\d+) bytes out, (\d+) bytes back; (\d+) bytes to each worker once")
"""The coordinator's count of the bytes its Dask tasks carried."""


def batch_folder(folder, quick):
    """A folder of scans: the sample scans (``quick``: two of them), each twice."""
    scans = sorted((SAMPLES / "scans").glob("*.ply"))[:2 if quick else None]
    for copy in ("", "_copy"):
        for scan in scans:
            shutil.copy(scan, folder / f"{scan.stem}{copy}.ply")
            shutil.copy(scan.with_suffix(".landmarks.json"), folder / f"{scan.stem}{copy}.landmarks.json")
    return len(scans) * 2


def install_extension(environment):
    """Build and install the extension into the benchmark's Blender user folder, untimed
    (the first ``facemorph_cli`` command does it, which would otherwise count as batch time)."""
    command = [sys.executable, "-m", "facemorph_cli", "--help"]
    result = subprocess.run(command, cwd=ROOT, env=environment, capture_output=True, text=True)
    if result.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}")


def timed_register(scans, out, environment, extra=()):
    """``(batch seconds, start-up seconds, output of the batch)`` of ``register`` on ``scans``
    into ``out``."""
    command = [sys.executable, "-m", "facemorph_cli", "register", str(scans), "--reference",
               str(REFERENCE), "-o", str(out), "--no-texture", *extra]
    times, outputs = [], []
    for _ in range(2):
        started = time.perf_counter()
        result = subprocess.run(command, cwd=ROOT, env=environment, capture_output=True, text=True)
        times.append(time.perf_counter() - started)
        outputs.append(result.stdout)
        if result.returncode != 0:
            raise SystemExit(f"{' '.join(command)} failed:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}")
    return times[0] - times[1], times[1], outputs[0]


def task_bytes(stdout):
    """``{"out", "back", "once"}``: bytes per task out and back, and to each worker once."""
    found = TRAFFIC.search(stdout)
    if found is None:
        raise SystemExit(f"no Dask traffic line in the output of register:\n{stdout[-3000:]}")
    return dict(zip(("out", "back", "once"), map(int, found.groups())))


def registered_shapes(out):
    """``{scan: model_vertices}`` of an output folder."""
    shapes = {}
    for summary in sorted(out.glob("*_registered.json")):
        with np.load(summary.with_suffix(".npz")) as data:
            shapes[summary.stem] = data["model_vertices"]
    return shapes


def scan_seconds(out, key="seconds"):
    """The registration seconds (``key="cpu_seconds"``: processor seconds of the process
    that registered it) every summary of an output folder records."""
    return [json.loads(p.read_text())[key] for p in out.glob("*_registered.json")]


def load_robust(folders, batch_seconds, workers=2):
    """``(cpu, busy)``: the mean processor seconds of a scan's registration in each output
    folder, and for the parallel ones the fraction of the batch's wall time its ``workers``
    spent registering (1: never idle); figures that a loaded machine changes little."""
    cpu = {name: round(float(np.mean(scan_seconds(folder, "cpu_seconds"))), 2) for name, folder in folders.items()}
    busy = {name: round(sum(scan_seconds(folder)) / (workers * batch_seconds[name]), 3)
            for name, folder in folders.items() if name != "serial"}
    return cpu, busy


def identical(folders):
    """Whether all folders hold the same scans with the same vertices (within 1e-9 of the size)."""
    shapes = [registered_shapes(folder) for folder in folders]
    first = shapes[0]
    size = np.ptp(np.concatenate(list(first.values())), axis=0).max()
    return all(sorted(other) == sorted(first)
               and all(np.abs(other[name] - first[name]).max() <= 1e-9 * size for name in first)
               for other in shapes[1:])


def round_trip_seconds(address, out_bytes, back_bytes):
    """Mean seconds of one task through the scheduler that carries ``out_bytes`` to its worker
    and returns ``back_bytes``, as ``register``'s tasks do (pickled bytes both ways), one task
    at a time."""
    from distributed import Client

    payload = bytes(out_bytes)
    with Client(address, timeout="30s") as client:
        client.submit(lambda sent, size: bytes(size), payload, back_bytes, pure=False).result()
        started = time.perf_counter()
        for _ in range(ROUND_TRIPS):
            client.submit(lambda sent, size: bytes(size), payload, back_bytes, pure=False).result()
        return (time.perf_counter() - started) / ROUND_TRIPS


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="4 scans instead of 12")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="facemorph-scale-out-"))
    environment = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
                       DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED="False")  # as the README's clusters
    environment.setdefault("FACEMORPH_BLENDER_USER", str(work / "blender-user"))
    try:
        scans = work / "scans"
        scans.mkdir()
        count = batch_folder(scans, args.quick)
        install_extension(environment)
        serial_s, serial_start, _ = timed_register(scans, work / "serial", environment)
        jobs2_s, jobs2_start, _ = timed_register(scans, work / "jobs2", environment, ["--jobs", "2"])
        with DaskProcesses(workers=2, log_dir=work / "dask", environment=environment) as cluster:
            dask2_s, dask2_start, stdout = timed_register(scans, work / "dask2", environment,
                                                          ["--scheduler", cluster.address])
            sizes = task_bytes(stdout)
            overhead = round_trip_seconds(cluster.address, sizes["out"], sizes["back"])
        same = identical([work / "serial", work / "jobs2", work / "dask2"])
        per_scan = float(np.mean(scan_seconds(work / "serial")))
        coordinator = serial_s / count - per_scan
        cpu, busy = load_robust({name: work / name for name in ("serial", "jobs2", "dask2")},
                                {"jobs2": jobs2_s, "dask2": dask2_s})
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f"{count} scans, {os.cpu_count()} cores; registration {per_scan:.2f} s per scan (serial), "
          f"and {coordinator:.2f} s writing it")
    print(f"{'':<22} {'batch s':>9} {'start-up s':>11} {'speed-up':>9}")
    for name, seconds, start in (("1 process", serial_s, serial_start), ("--jobs 2", jobs2_s, jobs2_start),
                                 ("Dask, 2 workers", dask2_s, dask2_start)):
        print(f"{name:<22} {seconds:>9.1f} {start:>11.1f} {serial_s / seconds:>9.2f}")
    print(f"processor seconds per scan: {cpu}; workers busy (fraction of the batch): {busy}; "
          f"load average {os.getloadavg()[0]:.1f}")
    print(f"per scan: {sizes['out']} bytes out, {sizes['back']} bytes back ({sizes['once']} bytes to each "
          f"worker once); dispatch and result transfer: {overhead * 1000:.1f} ms per scan; identical: {same}")
    print(json.dumps({"scans": count, "serial_s": round(serial_s, 2), "jobs2_s": round(jobs2_s, 2),
                      "dask2_s": round(dask2_s, 2), "speedup_jobs2": round(serial_s / jobs2_s, 3),
                      "speedup_dask2": round(serial_s / dask2_s, 3),
                      "overhead_s_per_scan": round(overhead, 4), "identical": bool(same),
                      "bytes_out_per_scan": sizes["out"], "bytes_back_per_scan": sizes["back"],
                      "bytes_once_per_worker": sizes["once"],
                      "scan_s": round(per_scan, 2), "coordinator_s_per_scan": round(coordinator, 3),
                      "scan_cpu_s": cpu, "workers_busy": busy,
                      "load_average": round(os.getloadavg()[0], 2), "startup_s": {"serial": round(serial_start, 1),
                                                                  "jobs2": round(jobs2_start, 1),
                                                                  "dask2": round(dask2_start, 1)}}))


if __name__ == "__main__":
    main()
