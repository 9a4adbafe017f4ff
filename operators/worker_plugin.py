"""The Dask worker plugin of ``register --jobs`` / ``--scheduler``: Blender and facemorph once
per worker process.

A Dask worker is a plain ``dask worker`` process in a Python environment with the bpy wheel
(``requirements/cluster.txt``). It knows nothing of facemorph until the coordinator registers
:class:`LoadFacemorph` with the scheduler: every worker, present or joining later, then
imports bpy with the Blender user folder that holds the installed extension and enables the
extension, once, before it runs any scan. The coordinator sends this module by value
(``cloudpickle.register_pickle_by_value``), since the extension's own modules can only be
imported after this plugin has run; so it uses nothing but the standard library and
``distributed``.
"""

import importlib
import os
import sys

from distributed import WorkerPlugin

USER_FOLDER_VARIABLE = "FACEMORPH_BLENDER_USER"
"""A worker's own Blender user folder (with the extension installed), if it sets one."""


class LoadFacemorph(WorkerPlugin):
    """Import bpy and enable the facemorph extension in a Dask worker process.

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
        """Load Blender and the extension (a no-op when this process has them already)."""
        if self.module not in sys.modules:
            folder = os.environ.get(USER_FOLDER_VARIABLE, self.user_folder)
            os.environ["BLENDER_USER_RESOURCES"] = folder
            import bpy  # noqa: F401  (reads BLENDER_USER_RESOURCES on import)
            import addon_utils

            addon_utils.enable(self.module, default_set=True, handle_error=None)
            if self.module not in sys.modules:
                raise RuntimeError(f"Dask worker {worker.address}: the facemorph extension "
                                   f"{self.module} is not installed in the Blender user folder {folder}")
        found = importlib.import_module(f"{self.module}.operators.cluster").extension_version()
        if found != self.version:
            raise RuntimeError(f"Dask worker {worker.address} has facemorph {found}, "
                               f"the coordinator {self.version}: install the same version on both")
