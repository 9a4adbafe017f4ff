"""The Dask worker side of ``register --jobs`` / ``--scheduler``: Blender and facemorph once
per worker process, and the envelope every scan's task travels in.

A Dask worker is a plain ``dask worker`` process in a Python environment with the bpy wheel
(``requirements/cluster.txt``). It knows nothing of facemorph until the coordinator registers
:class:`LoadFacemorph` with the scheduler: every worker, present or joining later, then
imports bpy with the Blender user folder that holds the installed extension and enables the
extension, once, before it runs any scan. The coordinator sends this module by value
(``cloudpickle.register_pickle_by_value``), since the extension's own modules can only be
imported after this plugin has run; so it uses nothing but the standard library and
``distributed``. For the same reason a task's function, argument and result cross the
scheduler pickled (:class:`PickledCall`): the scheduler deserializes task graphs and
knows nothing of facemorph either.
"""

import importlib
import os
import pickle
import sys

from dask.local import SynchronousExecutor
from distributed import WorkerPlugin

USER_FOLDER_VARIABLE = "FACEMORPH_BLENDER_USER"
"""A worker's own Blender user folder (with the extension installed), if it sets one."""


class LoadFacemorph(WorkerPlugin):
    """Import bpy and enable the facemorph extension in a Dask worker process, and run its
    tasks in the process's main thread.

    Blender's operators (the mesh importers and exporters) work only in the thread that
    imported bpy, the worker's main thread, where its event loop runs; so the worker's
    tasks run there one after the other (:class:`dask.local.SynchronousExecutor`), not in
    its thread pool. The worker does not answer the scheduler while it registers a scan,
    which Dask tolerates for ``distributed.scheduler.worker-ttl`` (5 minutes by default).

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
        """Load Blender and the extension (once per process), and take over the task executor."""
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
        worker.executors["default"] = SynchronousExecutor()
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


class PickledCall:
    """A task in an envelope the scheduler can carry without importing facemorph.

    Dask's scheduler unpickles every task it is given, and it knows nothing of facemorph.
    So the task Dask sees is ``pickle.loads(envelope)``, with ``envelope`` the bytes of
    this object: unpickling it on the worker runs :func:`run_pickled` on the pickled
    ``(function, argument)``, which returns the result pickled again (the scheduler only
    ever handles bytes).

    Parameters
    ----------
    call : bytes
        ``(function, argument)``, pickled.
    """

    def __init__(self, call):
        self.call = call

    def __reduce__(self):
        return run_pickled, (self.call,)


def run_pickled(call):
    """``function(argument)`` of the pickled pair ``call``, pickled."""
    function, argument = pickle.loads(call)
    return pickle.dumps(function(argument), protocol=pickle.HIGHEST_PROTOCOL)
