"""Dask for ``register --jobs N`` and ``register --scheduler tcp://HOST:PORT``.

The coordinator submits one task per scan of a pass to Dask workers: ``--jobs N`` starts
a local cluster of N single-threaded worker processes on 127.0.0.1, ``--scheduler``
connects to a running scheduler (its workers plain ``dask worker`` processes in an
environment with the bpy wheel, ``requirements/cluster.txt``). Every worker loads Blender
and the extension once (:class:`~operators.cli.dask_worker.LoadFacemorph`) and each pass's
shared work once (:class:`~operators.cli.dask_worker.SharedFunction`). Dask reruns the task
of a worker that dies on another worker.

Dask is imported only here and only when a batch asks for it: the extension works in a
Blender without Dask.
"""

import hashlib
import os
import pickle
import tomllib
from contextlib import contextmanager
from pathlib import Path

from ..ui.progress import progress

PACKAGE = Path(__file__).resolve().parents[2]
"""The installed extension's folder."""

LOCAL_WORKER_ENVIRONMENT = {"OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1, "OPENBLAS_NUM_THREADS": 1,
                            "MALLOC_TRIM_THRESHOLD_": None}
"""The environment a ``--jobs`` worker process starts with (Dask's
``distributed.nanny.pre-spawn-environ``; a variable the coordinator's environment sets wins,
None leaves it unset). One BLAS / OpenMP thread: a worker registers one scan at a time, on
one of N workers for N cores. And glibc's own ``malloc`` tuning: Dask's default
``MALLOC_TRIM_THRESHOLD_=65536`` turns glibc's adaptive mmap threshold off, so every array
above 128 kB the registration allocates is mapped and page-faulted anew: 12 times the page
faults and 35% more CPU time per scan, measured on a serial batch of the sample scans."""

LOCAL_WORKER_CONFIG = {"distributed.nanny.pre-spawn-environ": LOCAL_WORKER_ENVIRONMENT,
                       "distributed.worker.profile.enabled": False}
"""The Dask configuration of ``--jobs`` workers: :data:`LOCAL_WORKER_ENVIRONMENT`, and no
statistical profiler (it samples every thread's stack every 10 ms for the dashboard's
profile plots, which ``--jobs`` does not serve: 10-17% of a scan's CPU time, measured)."""

DASK_MISSING = ("--jobs above 1 and --scheduler need Dask: run facemorph in a Python environment "
                "with the bpy wheel and requirements/cluster.txt (see the README, Batches on many "
                "cores and machines)")


def extension_version():
    """The extension's manifest version and a hash of its Python sources, e.g.
    ``0.1.0+3f2a...``: equal on coordinator and workers that run the same code."""
    digest = hashlib.sha256()
    for path in sorted(PACKAGE.rglob("*.py")):
        digest.update(str(path.relative_to(PACKAGE)).encode())
        digest.update(path.read_bytes())
    with (PACKAGE / "blender_manifest.toml").open("rb") as manifest:
        version = tomllib.load(manifest)["version"]
    return f"{version}+{digest.hexdigest()[:12]}"


class DaskExecutor:
    """A map-like callable that runs each call on a Dask worker.

    ``executor(function, items)`` sends ``function`` once to every worker (a
    :class:`~operators.cli.dask_worker.SharedFunction` plugin, removed when the map ends) and
    submits one task per item carrying only the item, and yields the results in the order
    of ``items``, each as soon as it and those before it are done, printing a progress line
    (done, busy workers) as each task finishes. :attr:`traffic` counts the pickled bytes.

    Parameters
    ----------
    client : distributed.Client
    """

    def __init__(self, client):
        self.client = client
        self.traffic = {"tasks": 0, "out": 0, "back": 0, "maps": 0, "once_per_worker": 0}
        """Tasks, and bytes: sent with them (``out``), their results (``back``), and each
        map's function (``once_per_worker``, summed over the maps)."""

    def __call__(self, function, items):
        import cloudpickle

        from .dask_worker import SharedCall, SharedFunction

        pickled = [cloudpickle.dumps(item) for item in items]
        if not pickled:
            return
        shared = cloudpickle.dumps(function)
        name = f"facemorph-{hashlib.sha256(shared).hexdigest()[:16]}"
        envelopes = [cloudpickle.dumps(SharedCall(name, item)) for item in pickled]
        self.client.register_plugin(SharedFunction(name, shared), name=name)
        try:
            self.traffic.update(maps=self.traffic["maps"] + 1, tasks=self.traffic["tasks"] + len(envelopes),
                                out=self.traffic["out"] + sum(map(len, envelopes)),
                                once_per_worker=self.traffic["once_per_worker"] + len(shared))
            futures = self.client.map(pickle.loads, envelopes, pure=False)
            yield from self._in_order(futures)
        finally:
            self.client.unregister_worker_plugin(name)

    def _in_order(self, futures):
        from distributed import as_completed

        position = {future.key: index for index, future in enumerate(futures)}
        finished, next_index = {}, 0
        for done, future in enumerate(as_completed(futures), start=1):
            finished[position[future.key]] = future
            progress(f"[dask {done}/{len(futures)} done] {self.busy_workers()} of "
                     f"{len(self.client.scheduler_info()['workers'])} workers busy")
            while next_index in finished:
                yield self.result(finished.pop(next_index))
                next_index += 1

    def result(self, future):
        """The result of a finished task, unpickled (its bytes counted in :attr:`traffic`).

        Raises
        ------
        ValueError
            If the task killed the workers Dask allows (``distributed.scheduler.allowed-failures``).
        """
        from distributed.scheduler import KilledWorker

        try:
            pickled = future.result()
        except KilledWorker as error:
            raise ValueError(f"a scan's task ended every Dask worker that ran it ({error})") from error
        self.traffic["back"] += len(pickled)
        return pickle.loads(pickled)

    def busy_workers(self):
        """How many workers are running (or holding) a task now."""
        return sum(1 for keys in self.client.processing().values() if keys)

    def traffic_line(self):
        """The bytes per task, as the progress line at the end of a batch."""
        tasks = max(self.traffic["tasks"], 1)
        return (f"Dask: {self.traffic['tasks']} tasks in {self.traffic['maps']} passes; per task "
                f"{self.traffic['out'] // tasks} bytes out, {self.traffic['back'] // tasks} bytes back; "
                f"{self.traffic['once_per_worker']} bytes to each worker once")


@contextmanager
def scan_executor(jobs=1, scheduler=None):
    """The map-like callable of a batch: the built-in ``map`` (serial, this process) for one
    job and no scheduler, else a :func:`dask_executor`."""
    if jobs == 1 and not scheduler:
        yield map
    else:
        with dask_executor(jobs, scheduler) as executor:
            yield executor


@contextmanager
def dask_executor(jobs=1, scheduler=None):
    """A :class:`DaskExecutor` on a local cluster of ``jobs`` worker processes (127.0.0.1)
    or on the running scheduler at ``scheduler`` (``tcp://HOST:PORT``), with every worker
    loading facemorph (:class:`~operators.cli.dask_worker.LoadFacemorph`).

    Raises
    ------
    ValueError
        Without Dask, or when the scheduler cannot be reached.
    """
    try:
        import cloudpickle
        import dask
        from distributed import Client, LocalCluster
    except ImportError as error:
        raise ValueError(DASK_MISSING) from error
    from . import dask_worker

    cluster = None
    if not scheduler:
        with dask.config.set(LOCAL_WORKER_CONFIG):
            cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=None, silence_logs=40)
    try:
        try:
            client = Client(scheduler or cluster, timeout="30s")
        except OSError as error:
            raise ValueError(f"the Dask scheduler {scheduler} cannot be reached: {error}") from error
        with client:
            cloudpickle.register_pickle_by_value(dask_worker)
            client.register_plugin(dask_worker.LoadFacemorph(__package__.rsplit(".", 2)[0],
                                                               user_folder(), extension_version()))
            progress(f"Dask: {len(client.scheduler_info()['workers'])} workers at "
                     f"{client.scheduler.address}")
            executor = DaskExecutor(client)
            yield executor
            progress(executor.traffic_line())
    finally:
        if cluster is not None:
            cluster.close()


def user_folder():
    """The Blender user folder this process runs with (where the extension is installed)."""
    import bpy

    return os.environ.get("BLENDER_USER_RESOURCES") or bpy.utils.resource_path("USER")
