"""The Dask worker side of ``register --jobs`` / ``--scheduler``: Blender and facemorph once
per worker process, a pass's shared work once per worker, and the task every scan runs.

A Dask worker is a plain ``dask worker`` process in a Python environment with the bpy wheel
(``requirements/cluster.txt``). It knows nothing of facemorph until the coordinator registers
:class:`LoadFacemorph` with the scheduler: every worker, present or joining later, then
imports bpy with the Blender user folder that holds the installed extension and enables the
extension, once, before it runs any scan. The coordinator sends this module by value
(``cloudpickle.register_pickle_by_value``), since the extension's own modules can only be
imported after this plugin has run; so it uses nothing but the standard library and
``distributed``. For the same reason what a task carries crosses the scheduler pickled, as
bytes: the scheduler deserializes task graphs and knows nothing of facemorph either.

A pass's function (the reference, the registration setup, the options, the results folder
that the worker writes each scan's outputs into, with ``--auto-landmarks`` the detection
template: megabytes) travels once to every worker as a
worker plugin (:class:`SharedFunction`, which Dask also gives to workers that join
later); each scan's task (:class:`SharedCall`) carries only the scan's
job (its file names and fingerprints: about 2 kB) and names the plugin.
"""

import importlib
import os
import pickle
import sys

from distributed import WorkerPlugin, get_worker

USER_FOLDER_VARIABLE = "FACEMORPH_BLENDER_USER"
"""A worker's own Blender user folder (with the extension installed), if it sets one."""


class LoadFacemorph(WorkerPlugin):
    """Import bpy and enable the facemorph extension in a Dask worker process.

    Both happen in the thread of the worker's event loop (its main thread). Blender's
    operators (the mesh importers and exporters) work only there, so the extension's
    :mod:`~operators.cli.main_thread` is pointed at that loop: a task, which runs in the
    worker's thread pool, reads its scan file there (seconds), registers it in its own
    thread, while the event loop goes on answering the scheduler, and exports the scan's
    registered mesh there again (the other outputs it writes in its own thread). So however long a scan
    takes, the worker keeps sending its heartbeats, and the scheduler's
    ``distributed.scheduler.worker-ttl`` (5 minutes by default) still tells a hung or lost
    worker from a busy one.

    Parameters
    ----------
    module : str
        The extension's module name on the coordinator, e.g. ``bl_ext.user_default.facemorph``.
    user_folder : str
        The Blender user folder where the coordinator's extension is installed; a worker
        that sets ``$FACEMORPH_BLENDER_USER`` uses its own instead (a node-local install).
    version : str
        The coordinator's extension version; a worker with another one refuses to start.
    """

    name = "facemorph"

    def __init__(self, module, user_folder, version):
        self.module, self.user_folder, self.version = module, user_folder, version

    def setup(self, worker):
        """Load Blender and the extension (once per process), in the event loop's thread."""
        if self.module not in sys.modules:
            folder = os.environ.get(USER_FOLDER_VARIABLE, self.user_folder)
            os.environ["BLENDER_USER_RESOURCES"] = folder
            sys.path[:] = without_blender_modules(sys.path)
            import bpy  # noqa: F401  (reads BLENDER_USER_RESOURCES on import)
            import addon_utils

            addon_utils.enable(self.module, default_set=True, handle_error=None)
            if self.module not in sys.modules:
                raise RuntimeError(f"Dask worker {worker.address}: the facemorph extension "
                                   f"{self.module} is not installed in the Blender user folder {folder}")
        importlib.import_module(f"{self.module}.operators.cli.main_thread").use_loop(worker.loop.asyncio_loop)
        found = importlib.import_module(f"{self.module}.operators.cli.cluster").extension_version()
        if found != self.version:
            raise RuntimeError(f"Dask worker {worker.address} has facemorph {found}, "
                               f"the coordinator {self.version}: install the same version on both")


def without_blender_modules(paths):
    """``paths`` (``sys.path``) without Blender's own module folder.

    A worker process that ``--jobs`` spawns inherits the ``sys.path`` of the coordinator,
    where bpy had added the folder of Blender's Python modules (the one with
    ``addon_utils.py``); its ``bpy`` package would shadow the bpy wheel, which adds the
    folder again when it is imported.
    """
    return [path for path in paths if not os.path.isfile(os.path.join(path, "addon_utils.py"))]


class SharedFunction(WorkerPlugin):
    """A function every task of one map shares, kept on each worker (present or joining).

    The scheduler keeps a worker plugin as bytes and hands it to every worker once; the
    function inside stays pickled until the worker's first task needs it (the plugin
    itself can then be unpickled before the extension is loaded).

    Parameters
    ----------
    name : str
        The plugin's name, which the tasks give (:func:`run_shared`).
    function : bytes
        ``function(item)``, pickled.
    """

    def __init__(self, name, function):
        self.name, self.function, self.loaded = name, function, None

    def __call__(self, item):
        """``function(item)``; the function is unpickled at the first call."""
        if self.loaded is None:
            self.loaded = pickle.loads(self.function)
        return self.loaded(item)


class SharedCall:
    """One item's task in an envelope the scheduler can carry without importing facemorph.

    Dask's scheduler unpickles every task graph it is given, with the standard pickle, and
    it knows nothing of facemorph. So the task Dask sees is ``pickle.loads(envelope)``, with
    ``envelope`` the bytes of this object: unpickling it on the worker runs
    :func:`run_shared`, which returns the result pickled again (the scheduler only ever
    handles bytes).

    Parameters
    ----------
    name : str
        The :class:`SharedFunction` to call.
    item : bytes
        Its argument, pickled.
    """

    def __init__(self, name, item):
        self.name, self.item = name, item

    def __reduce__(self):
        return run_shared, (self.name, self.item)


def run_shared(name, item):
    """This worker's :class:`SharedFunction` ``name`` on the pickled ``item``, its result pickled."""
    return pickle.dumps(get_worker().plugins[name](pickle.loads(item)), protocol=pickle.HIGHEST_PROTOCOL)
