"""Batch registration on 1 process, ``--jobs 2`` and a 2-worker Dask cluster (one machine).

Run with the project's venv: ``.venv/bin/python benchmarks/scale_out.py [--quick] [--repeats N]``.

The same batch (the sample scans, each twice under two names: 12 scans; ``--quick``: 2
scans twice, one round) is registered with ``register``, each a coordinator process of its
own (``python -m facemorph_cli``): in one process; with ``--jobs 2`` (a local Dask cluster
the command starts); with ``--scheduler`` on a ``dask scheduler`` and two ``dask worker``
processes on 127.0.0.1 started before (``tools/dask_processes.py``), as on a cluster. And,
as the machine's own ceiling for two workers, two serial commands side by side, each on
half of the scans (no Dask, no shared coordinator): what two cores give two independent
processes here. The extension is built and installed into the benchmark's Blender user
folder before, untimed.

Each configuration runs ``--repeats`` times (default 3), in rounds whose order rotates, so
a slow minute of the machine falls on every configuration alike; the speed-ups are the
medians of each round's ratios to that round's serial batch, the times medians too. One
12-scan batch takes 15-35 s, and on this shared virtual machine the rounds of one
configuration differ by up to 30% (measured): one round decides nothing.

A batch's time is the one ``register`` prints (``batch X s``: from its workers being ready
to its last result written, so the pass's preparation and every write are in it); the
process's wall time minus it is its start-up (Python, bpy, the extension, with ``--jobs``
the workers starting), reported apart. ``overhead_s_per_scan`` is Dask's dispatch and
result transfer per scan: the mean round trip of tasks through the same two workers that
carry a scan's bytes out and back but register nothing, one at a time.
``bytes_out_per_scan`` and ``bytes_back_per_scan`` are what a scan's task carries,
pickled, as the coordinator of the Dask run counts them; ``bytes_once_per_worker`` what
every worker gets once per pass (the reference, the registration setup, the options).
``identical`` is true when every batch gives the same registered vertices within 1e-9 of
the heads' size. ``scan_cpu_s`` is the median processor time of a scan's registration in
each configuration (its worker's, for the parallel ones) and ``workers_busy`` the fraction
of a parallel batch's time its two workers spent registering: a scan that costs more
processor time with two at once than alone is the machine (shared caches, memory, the
host's other guests: the side-by-side halves show it without Dask), a worker that waits is
the software. ``coordinator_s_per_scan`` is the serial batch's time per scan outside the
registrations: writing the results (and the pass's one preparation), what a coordinator
does for every scan, one after the other, however many workers register.

What it cannot show: a real cluster's network and shared file system (here both are this
machine's loopback and disk), and on a loaded machine the speed-ups (two workers compete
with everything else for the two cores).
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


BATCH_TIME = re.compile(r"failed; batch ([\d.]+) s")
"""The batch time ``register`` prints in its last line."""
CONFIGURATIONS = ("serial", "jobs2", "dask2", "halves2")
LABELS = {"serial": "1 process", "jobs2": "--jobs 2", "dask2": "Dask, 2 workers",
          "halves2": "2 processes, halves"}
COPIES = ("", "_copy")


def batch_folder(folder, scans, copies=COPIES):
    """``folder`` filled with ``scans`` (paths) under each of ``copies``' name suffixes, with
    their landmark files; returns ``folder``."""
    folder.mkdir(parents=True)
    for copy in copies:
        for scan in scans:
            shutil.copy(scan, folder / f"{scan.stem}{copy}.ply")
            shutil.copy(scan.with_suffix(".landmarks.json"), folder / f"{scan.stem}{copy}.landmarks.json")
    return folder


def install_extension(environment):
    """Build and install the extension into the benchmark's Blender user folder, untimed
    (the first ``facemorph_cli`` command does it, which would otherwise count as batch time)."""
    command = [sys.executable, "-m", "facemorph_cli", "--help"]
    result = subprocess.run(command, cwd=ROOT, env=environment, capture_output=True, text=True)
    if result.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}")


def register_command(scans, out, extra=()):
    return [sys.executable, "-m", "facemorph_cli", "register", str(scans), "--reference",
            str(REFERENCE), "-o", str(out), "--no-texture", *extra]


def finished(process, command, started):
    """``(batch seconds, start-up seconds, stdout)`` of a ``register`` process started at
    ``started`` (``time.perf_counter()``)."""
    stdout, stderr = process.communicate()
    wall = time.perf_counter() - started
    found = BATCH_TIME.search(stdout)
    if process.returncode != 0 or found is None:
        raise SystemExit(f"{' '.join(command)} failed:\n{stdout[-3000:]}\n{stderr[-3000:]}")
    batch = float(found.group(1))
    return batch, wall - batch, stdout


def timed_register(commands, environment):
    """``(batch seconds, start-up seconds, stdouts)`` of ``register`` ``commands`` started at
    once: the slowest batch, and its process's start-up."""
    started = time.perf_counter()
    processes = [subprocess.Popen(command, cwd=ROOT, env=environment, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True) for command in commands]
    runs = [finished(process, command, started) for process, command in zip(processes, commands)]
    batch, start, _ = max(runs)
    return batch, start, [stdout for _, _, stdout in runs]


def task_bytes(stdout):
    """``{"out", "back", "once"}``: bytes per task out and back, and to each worker once."""
    found = TRAFFIC.search(stdout)
    if found is None:
        raise SystemExit(f"no Dask traffic line in the output of register:\n{stdout[-3000:]}")
    return dict(zip(("out", "back", "once"), map(int, found.groups())))


def registered_shapes(folders):
    """``{scan: model_vertices}`` of output folders."""
    shapes = {}
    for folder in folders:
        for summary in sorted(folder.glob("*_registered.json")):
            with np.load(summary.with_suffix(".npz")) as data:
                shapes[summary.stem] = data["model_vertices"]
    return shapes


def scan_seconds(folders, key="seconds"):
    """The registration seconds (``key="cpu_seconds"``: processor seconds of the process
    that registered it) every summary of output folders records."""
    return [json.loads(p.read_text())[key] for folder in folders for p in folder.glob("*_registered.json")]


def identical(runs):
    """Whether all runs (each a list of output folders) hold the same scans with the same
    vertices (within 1e-9 of the heads' size)."""
    shapes = [registered_shapes(folders) for folders in runs]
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


class Rounds:
    """The benchmark's batches: every configuration once per round, in rotating order.

    Parameters
    ----------
    work : Path
        Where the scans and the output folders go.
    scans : list of Path
        The sample scans, each registered under every name of :data:`COPIES`.
    environment : dict
    address : str
        The ``dask scheduler`` of the ``dask2`` configuration.
    """

    def __init__(self, work, scans, environment, address):
        self.work, self.environment, self.address = work, environment, address
        self.whole = batch_folder(work / "scans", scans)
        self.halves = [batch_folder(work / f"half{copy or '_'}", scans, (copy,)) for copy in COPIES]
        self.count = len(scans) * len(COPIES)
        self.runs = {name: [] for name in CONFIGURATIONS}
        """Per configuration, one dict per round: ``batch``, ``start``, ``folders``, ``stdout``."""

    def run_round(self, number):
        for name in CONFIGURATIONS[number % 4:] + CONFIGURATIONS[:number % 4]:
            self.runs[name].append(self.run(name, number))

    def run(self, name, number):
        """One batch of configuration ``name`` in round ``number``."""
        if name == "halves2":
            folders = [self.work / f"{name}-{number}-{i}" for i in range(2)]
            commands = [register_command(half, out) for half, out in zip(self.halves, folders)]
        else:
            folders = [self.work / f"{name}-{number}"]
            extra = {"serial": [], "jobs2": ["--jobs", "2"], "dask2": ["--scheduler", self.address]}[name]
            commands = [register_command(self.whole, folders[0], extra)]
        batch, start, stdouts = timed_register(commands, self.environment)
        return {"batch": batch, "start": start, "folders": folders, "stdout": stdouts[0]}

    def batch_seconds(self, name):
        return [run["batch"] for run in self.runs[name]]

    def speedups(self, name):
        """Each round's serial batch time over ``name``'s."""
        return [serial / other for serial, other in zip(self.batch_seconds("serial"), self.batch_seconds(name))]

    def median(self, name, key="batch"):
        return float(np.median([run[key] for run in self.runs[name]]))

    def cpu_per_scan(self, name):
        """Median processor seconds of a scan's registration."""
        return float(np.median(scan_seconds([f for run in self.runs[name] for f in run["folders"]], "cpu_seconds")))

    def busy(self, name, workers=2):
        """Median over rounds of the fraction of the batch time ``workers`` spent registering."""
        return float(np.median([sum(scan_seconds(run["folders"])) / (workers * run["batch"])
                                for run in self.runs[name]]))

    def coordinator_per_scan(self):
        """The serial batch's median time per scan outside the scans' registrations."""
        return float(np.median([run["batch"] / self.count - np.mean(scan_seconds(run["folders"]))
                                for run in self.runs["serial"]]))

    def all_identical(self):
        return identical([run["folders"] for name in CONFIGURATIONS for run in self.runs[name]])


def print_table(rounds):
    print(f"{'':<22} " + " ".join(f"{'round ' + str(i + 1):>9}" for i in range(len(rounds.runs['serial'])))
          + f" {'median':>9} {'start-up':>9} {'speed-up':>9}")
    for name in CONFIGURATIONS:
        times = " ".join(f"{seconds:>9.1f}" for seconds in rounds.batch_seconds(name))
        print(f"{LABELS[name]:<22} {times} {rounds.median(name):>9.1f} {rounds.median(name, 'start'):>9.1f} "
              f"{np.median(rounds.speedups(name)):>9.2f}")
    for name in CONFIGURATIONS[1:]:
        print(f"speed-up of {LABELS[name]} per round: " + ", ".join(f"{s:.2f}" for s in rounds.speedups(name)))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="4 scans instead of 12, one round")
    parser.add_argument("--repeats", type=int, default=None, help="rounds (default 3; --quick: 1)")
    args = parser.parse_args()
    repeats = args.repeats or (1 if args.quick else 3)
    work = Path(tempfile.mkdtemp(prefix="facemorph-scale-out-"))
    environment = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
                       DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED="False")  # as the README's clusters
    environment.setdefault("FACEMORPH_BLENDER_USER", str(work / "blender-user"))
    scans = sorted((SAMPLES / "scans").glob("*.ply"))[:2 if args.quick else None]
    try:
        install_extension(environment)
        with DaskProcesses(workers=2, log_dir=work / "dask", environment=environment) as cluster:
            rounds = Rounds(work, scans, environment, cluster.address)
            for number in range(repeats):
                rounds.run_round(number)
            sizes = task_bytes(rounds.runs["dask2"][-1]["stdout"])
            overhead = round_trip_seconds(cluster.address, sizes["out"], sizes["back"])
        same = rounds.all_identical()
        per_scan = float(np.median(scan_seconds([f for run in rounds.runs["serial"] for f in run["folders"]])))
        cpu = {name: round(rounds.cpu_per_scan(name), 2) for name in CONFIGURATIONS}
        busy = {name: round(rounds.busy(name), 3) for name in CONFIGURATIONS[1:]}
        coordinator = rounds.coordinator_per_scan()
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f"{rounds.count} scans, {os.cpu_count()} cores, {repeats} rounds; registration {per_scan:.2f} s per "
          f"scan (serial), and {coordinator:.2f} s writing it")
    print_table(rounds)
    print(f"processor seconds per scan: {cpu}; workers busy (fraction of the batch): {busy}; "
          f"load average {os.getloadavg()[0]:.1f}")
    print(f"per scan: {sizes['out']} bytes out, {sizes['back']} bytes back ({sizes['once']} bytes to each "
          f"worker once); dispatch and result transfer: {overhead * 1000:.1f} ms per scan; identical: {same}")
    speedup = {name: float(np.median(rounds.speedups(name))) for name in CONFIGURATIONS[1:]}
    print(json.dumps({"scans": rounds.count, "repeats": repeats,
                      **{f"{name}_s": round(rounds.median(name), 2) for name in CONFIGURATIONS},
                      **{f"speedup_{name}": round(value, 3) for name, value in speedup.items()},
                      **{f"speedup_{name}_rounds": [round(s, 3) for s in rounds.speedups(name)]
                         for name in CONFIGURATIONS[1:]},
                      "overhead_s_per_scan": round(overhead, 4), "identical": bool(same),
                      "bytes_out_per_scan": sizes["out"], "bytes_back_per_scan": sizes["back"],
                      "bytes_once_per_worker": sizes["once"],
                      "scan_s": round(per_scan, 2), "coordinator_s_per_scan": round(coordinator, 3),
                      "scan_cpu_s": cpu, "workers_busy": busy, "load_average": round(os.getloadavg()[0], 2),
                      "startup_s": {name: round(rounds.median(name, "start"), 1) for name in CONFIGURATIONS}}))


if __name__ == "__main__":
    main()
