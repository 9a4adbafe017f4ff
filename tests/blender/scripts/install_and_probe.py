"""Install a built facemorph zip into a fresh Blender user folder and report on it.

Run by the tests in a venv that has only bpy and numpy:
``python install_and_probe.py ZIP USER_FOLDER``. Prints one JSON object: the Blender
version, where scipy and scikit-image were imported from, the extension's folder,
whether its CLI command runs, and a small scipy / scikit-image computation.
"""

import json
import os
import sys

zip_path, user_folder = sys.argv[1], sys.argv[2]
os.environ["BLENDER_USER_RESOURCES"] = user_folder

import bpy  # noqa: E402

result = bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default",
                                                  enable_on_install=True)
module = sys.modules["bl_ext.user_default.facemorph"]

import numpy  # noqa: E402
import scipy  # noqa: E402
import scipy.sparse.linalg  # noqa: E402
import skimage  # noqa: E402
import skimage.transform  # noqa: E402

solution = scipy.sparse.linalg.spsolve(scipy.sparse.identity(3, format="csc") * 2.0, numpy.ones(3))
pyramid = list(skimage.transform.pyramid_gaussian(numpy.ones((16, 16)), max_layer=2))
print(json.dumps({
    "install": sorted(result),
    "blender": bpy.app.version_string,
    "enabled": "bl_ext.user_default.facemorph" in bpy.context.preferences.addons,
    "extension_dir": os.path.dirname(module.__file__),
    "numpy": numpy.__version__,
    "scipy_file": scipy.__file__,
    "skimage_file": skimage.__file__,
    "solution": solution.tolist(),
    "pyramid_levels": len(pyramid),
    "help_exit": module.operators.cli.main.main(["--help"]),
}))
