"""Run ``blender -c facemorph ...`` through the bpy wheel, where no Blender binary exists.

``.venv/bin/python -m facemorph_cli demo -o out/demo`` is the same as
``blender -b -c facemorph demo -o out/demo``: it imports bpy, makes sure the extension
built from this checkout is installed (rebuilding and reinstalling it when the sources
changed), enables it and calls the very function that ``blender -c facemorph`` runs,
with the same arguments and exit code.

The Blender user folder is ``.venv/blender-user`` (or ``$FACEMORPH_BLENDER_USER``), so
nothing touches the real Blender preferences.
"""

import hashlib
import os
import platform
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent
EXTENSION_ID = "facemorph"
REPOSITORY = "user_default"
MODULE = f"bl_ext.{REPOSITORY}.{EXTENSION_ID}"
SOURCES = ("blender_manifest.toml", "__init__.py", "facemorph_addon", "operators", "samples")
FINGERPRINT_FILE = "facemorph.fingerprint"


def extension_fingerprint():
    """A hash of every file that goes into the extension zip."""
    digest = hashlib.sha256()
    for source in SOURCES:
        path = ROOT / source
        files = [path] if path.is_file() else sorted(p for p in path.rglob("*")
                                                     if p.is_file() and "__pycache__" not in p.parts)
        for file in files:
            digest.update(str(file.relative_to(ROOT)).encode())
            digest.update(file.read_bytes())
    return digest.hexdigest()


def blender_platform():
    """This machine's platform in Blender's spelling, e.g. ``linux_x64``."""
    system = {"darwin": "macos"}.get(platform.system().lower(), platform.system().lower())
    machine = {"x86_64": "x64", "amd64": "x64", "aarch64": "arm64"}.get(platform.machine().lower(),
                                                                         platform.machine().lower())
    return f"{system}_{machine}"


def build_platform_zip(output_dir):
    """Build (and validate) the zips into ``output_dir``; return this platform's."""
    from tools import extension

    return extension.platform_zip(extension.build(output_dir), blender_platform())


def install_zip(zip_path):
    """Install and enable a built extension zip in the running Blender; return its module."""
    import bpy

    result = bpy.ops.extensions.package_install_files(filepath=str(zip_path), repo=REPOSITORY,
                                                      enable_on_install=True)
    if result != {"FINISHED"}:
        raise RuntimeError(f"installing {zip_path} failed: {result}")
    return enabled_module()


def enabled_module():
    """Enable the installed extension (if it is not yet) and return its Python module."""
    import addon_utils
    import bpy

    if MODULE not in bpy.context.preferences.addons:
        addon_utils.enable(MODULE, default_set=True, handle_error=None)
    if MODULE not in sys.modules:
        raise RuntimeError(f"the extension {MODULE} is not installed")
    return sys.modules[MODULE]


def user_folder():
    """The Blender user folder used by the launcher."""
    return Path(os.environ.get("FACEMORPH_BLENDER_USER", ROOT / ".venv" / "blender-user"))


def ensure_extension():
    """Install the extension built from this checkout when it changed; enable it; return it.

    Must run after ``BLENDER_USER_RESOURCES`` is set and bpy is imported.
    """
    stamp = Path(os.environ["BLENDER_USER_RESOURCES"]) / FINGERPRINT_FILE
    fingerprint = extension_fingerprint()
    if stamp.is_file() and stamp.read_text() == fingerprint:
        try:
            return enabled_module()
        except (RuntimeError, ModuleNotFoundError):
            pass
    with tempfile.TemporaryDirectory(prefix="facemorph-build-") as build_dir:
        module = install_zip(build_platform_zip(build_dir))
    stamp.write_text(fingerprint)
    return module


def main(argv=None):
    """Install if needed, then run ``blender -c facemorph`` with ``argv``; return its exit code."""
    argv = sys.argv[1:] if argv is None else argv
    folder = user_folder()
    folder.mkdir(parents=True, exist_ok=True)
    os.environ["BLENDER_USER_RESOURCES"] = str(folder)
    import bpy  # noqa: F401  (Blender reads BLENDER_USER_RESOURCES when bpy is imported)

    return ensure_extension().operators.cli.main.main(argv)


if __name__ == "__main__":
    sys.exit(main())
