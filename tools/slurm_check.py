"""The README's SLURM example run for real: ``register`` on worker jobs that SLURM starts.

Run ``PYTHONPATH=DIR_WITH_DASK_JOBQUEUE .venv/bin/python tools/slurm_check.py [--jobs N]``
on a machine where ``sinfo`` finds an idle partition (a one-node ``slurm-wlm`` will do). It
starts ``dask_jobqueue.SLURMCluster`` as the README does (``--jobs`` single-core worker
jobs, the workers this checkout's ``.venv`` Python), registers the samples' scans with
``register --scheduler`` into one temporary folder and serially into another, and compares
the registered meshes (vertices within 1e-9 of the reference's size, face counts equal).
The last line printed is one JSON object; the exit code is 1 when anything differs.

What it cannot show: the workers and the coordinator share this machine and its file
system; a cluster's shared file system and its latencies are not in it.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from facemorph_addon.files.meshes import written_obj_contents  # noqa: E402

PYTHON = ROOT / ".venv" / "bin" / "python"
REFERENCE = ROOT / "samples" / "reference" / "reference.json"
SCANS = ROOT / "samples" / "scans"
RELATIVE_TOLERANCE = 1e-9


def register(output, environment, *options):
    """``register`` the samples' scans into ``output``; (exit code, seconds)."""
    started = time.perf_counter()
    done = subprocess.run([str(PYTHON), "-m", "facemorph_cli", "register", *options,
                           "--reference", str(REFERENCE), "-o", str(output), str(SCANS)],
                          cwd=ROOT, env=environment)
    return done.returncode, time.perf_counter() - started


def slurm_register(output, environment, jobs, logs):
    """``register --scheduler`` on ``jobs`` SLURM worker jobs (the README's example)."""
    from dask_jobqueue import SLURMCluster

    prologue = ["export OPENBLAS_NUM_THREADS=1 DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False",
                "export DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON='{\"MALLOC_TRIM_THRESHOLD_\": None}'"]
    with SLURMCluster(cores=1, processes=1, memory="4GB", walltime="01:00:00", python=str(PYTHON),
                      log_directory=str(logs), job_script_prologue=prologue) as cluster:
        cluster.scale(jobs=jobs)
        return register(output, environment, "--scheduler", cluster.scheduler_address)


def differences(first, second):
    """Names of the registered meshes of ``first`` that ``second`` lacks or holds otherwise,
    and how many were compared."""
    meshes = sorted(Path(first).glob("*_registered.obj"))
    differing = []
    for mesh in meshes:
        other = Path(second) / mesh.name
        if not other.exists():
            differing.append(mesh.name)
            continue
        (vertices, faces), (other_vertices, other_faces) = (written_obj_contents(mesh),
                                                            written_obj_contents(other))
        size = float(np.ptp(vertices, axis=0).max())
        if faces != other_faces or not np.allclose(vertices, other_vertices, rtol=0.0,
                                                   atol=RELATIVE_TOLERANCE * size):
            differing.append(mesh.name)
    return differing, len(meshes)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2, help="SLURM worker jobs (default 2)")
    args = parser.parse_args()
    partitions = subprocess.run(["sinfo", "--noheader", "--format=%P %a %t"], capture_output=True, text=True)
    print(partitions.stdout.strip(), flush=True)
    with tempfile.TemporaryDirectory(prefix="facemorph-slurm-") as folder:
        folder = Path(folder)
        environment = {**os.environ, "FACEMORPH_BLENDER_USER": str(folder / "blender-user"),
                       "OPENBLAS_NUM_THREADS": "1"}
        subprocess.run([str(PYTHON), "-m", "facemorph_cli", "--help"], cwd=ROOT, env=environment,
                       stdout=subprocess.DEVNULL, check=True)  # builds and installs the extension
        serial_code, serial_seconds = register(folder / "serial", environment)
        slurm_code, slurm_seconds = slurm_register(folder / "slurm", environment, args.jobs, folder / "logs")
        differing, compared = differences(folder / "serial", folder / "slurm")
    print(f"{'run':<26} {'exit':>5} {'seconds':>8}")
    print(f"{'1 process':<26} {serial_code:>5} {serial_seconds:8.1f}")
    print(f"{f'SLURM, {args.jobs} worker jobs':<26} {slurm_code:>5} {slurm_seconds:8.1f}")
    print(f"{compared} registered meshes compared; differing: {differing or 'none'}")
    print(json.dumps({"jobs": args.jobs, "serial_exit": serial_code, "slurm_exit": slurm_code,
                      "serial_s": serial_seconds, "slurm_s": slurm_seconds, "compared": compared,
                      "differing": differing}))
    return int(bool(serial_code or slurm_code or differing or not compared))


if __name__ == "__main__":
    sys.exit(main())
