"""A real Dask cluster on this machine: one ``dask scheduler`` and N ``dask worker`` processes.

For the tests and ``benchmarks/scale_out.py``: the same processes a cluster runs (no
nanny, one thread each, so a worker's PID is the process that registers scans),
listening on 127.0.0.1 only, started and stopped within bounded times::

    with DaskProcesses(workers=2) as cluster:
        run(["register", ..., "--scheduler", cluster.address])
        cluster.kill_worker(0)
"""

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

START_SECONDS = 180
"""How long the scheduler and the workers may take to come up (workers import bpy)."""

STOP_SECONDS = 20


class DaskProcesses:
    """A ``dask scheduler`` and ``workers`` ``dask worker`` processes on 127.0.0.1.

    Parameters
    ----------
    workers : int
    log_dir : path-like, optional
        Where their logs go (a temporary folder by default).
    environment : dict, optional
        Extra environment variables of the workers (e.g. ``OPENBLAS_NUM_THREADS``).
    """

    def __init__(self, workers=2, log_dir=None, environment=None):
        self.count = workers
        self.log_dir = Path(log_dir or tempfile.mkdtemp(prefix="facemorph-dask-"))
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.environment = dict(os.environ, **(environment or {}))
        self.scheduler, self.workers, self.address = None, [], None

    def __enter__(self):
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc):
        self.stop()

    def start(self):
        """Start the scheduler, then the workers; return once all workers are registered.

        Raises
        ------
        TimeoutError
            If they are not up within :data:`START_SECONDS`.
        """
        scheduler_file = self.log_dir / "scheduler.json"
        scheduler_file.unlink(missing_ok=True)
        self.scheduler = self._spawn("scheduler", ["scheduler", "--host", "127.0.0.1", "--port", "0",
                                                   "--no-dashboard", "--scheduler-file", str(scheduler_file)])
        deadline = time.monotonic() + START_SECONDS
        while not scheduler_file.is_file():
            self._check_alive(self.scheduler, "scheduler", deadline)
        time.sleep(0.2)
        self.address = json.loads(scheduler_file.read_text())["address"]
        for _ in range(self.count):
            self.add_worker()
        self.wait_for_workers(self.count, deadline - time.monotonic())

    def add_worker(self):
        """Start one more worker process; return its PID."""
        number = len(self.workers)
        self.workers.append(self._spawn(f"worker{number}", [
            "worker", self.address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
            "--host", "127.0.0.1", "--name", f"worker{number}"]))
        return self.workers[-1].pid

    def wait_for_workers(self, count, seconds):
        """Wait until ``count`` workers are registered with the scheduler."""
        from distributed import Client

        with Client(self.address, timeout="30s") as client:
            client.wait_for_workers(count, timeout=max(seconds, 1))

    @property
    def worker_pids(self):
        """PIDs of the worker processes still running."""
        return [worker.pid for worker in self.workers if worker.poll() is None]

    def kill_worker(self, pid):
        """SIGKILL one worker process (no goodbye to the scheduler), and reap it."""
        worker = next(w for w in self.workers if w.pid == pid)
        worker.send_signal(signal.SIGKILL)
        worker.wait(STOP_SECONDS)

    def stop(self):
        """Stop the workers, then the scheduler (SIGKILL after :data:`STOP_SECONDS`)."""
        for process in self.workers + [self.scheduler]:
            if process is not None and process.poll() is None:
                process.terminate()
        for process in self.workers + [self.scheduler]:
            if process is None:
                continue
            try:
                process.wait(STOP_SECONDS)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(STOP_SECONDS)

    def _spawn(self, name, arguments):
        log = (self.log_dir / f"{name}.log").open("w")
        dask = Path(sys.executable).with_name("dask")
        return subprocess.Popen([str(dask), *arguments], stdout=log, stderr=subprocess.STDOUT,
                                env=self.environment, cwd=self.log_dir)

    def _check_alive(self, process, name, deadline):
        if process.poll() is not None:
            raise RuntimeError(f"the Dask {name} exited with {process.returncode}: see {self.log_dir}")
        if time.monotonic() > deadline:
            raise TimeoutError(f"the Dask {name} did not start within {START_SECONDS} s: see {self.log_dir}")
        time.sleep(0.1)
