"""Fetch the bundled wheels, build and validate the facemorph extension zips.

Run with the project's venv: ``.venv/bin/python tools/extension.py build``.

- ``fetch-wheels``: download exactly the wheels that ``blender_manifest.toml`` lists
  into ``wheels/`` (kept out of git), for every platform.
- ``build``: fetch the wheels, build one zip per platform with Blender's own
  extension tool (``blender_ext.py build --split-platforms``, shipped inside the
  bpy wheel) into ``dist/`` (or ``--output-dir``) and validate every zip.
"""

import argparse
import importlib.util
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MANIFEST = ROOT / "blender_manifest.toml"
PYTHON_VERSION = "3.11"


def manifest_wheels():
    """Wheel paths listed in the manifest, relative to the project root."""
    with MANIFEST.open("rb") as handle:
        return [Path(entry) for entry in tomllib.load(handle)["wheels"]]


def wheel_requirement(filename):
    """``(requirement, platform tags)`` for a wheel file name (PEP 427)."""
    parts = filename[:-len(".whl")].split("-")
    distribution, version, platform = parts[0], parts[1], parts[-1]
    return f"{distribution}=={version}", platform.split(".")


def fetch_wheels():
    """Download every manifest wheel missing from ``wheels/``; return their paths."""
    paths = [ROOT / wheel for wheel in manifest_wheels()]
    for path in paths:
        if path.is_file():
            continue
        requirement, platforms = wheel_requirement(path.name)
        command = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps",
                   "--only-binary=:all:", "--python-version", PYTHON_VERSION,
                   "--dest", str(path.parent), requirement]
        if platforms != ["any"]:
            command += [arg for tag in platforms for arg in ("--platform", tag)]
        print(f"fetching {path.name}", flush=True)
        subprocess.run(command, check=True)
        if not path.is_file():
            raise SystemExit(f"pip did not produce {path.name}: check the version in {MANIFEST.name}")
    return paths


def blender_ext_tool():
    """Path of Blender's ``blender_ext.py``, found inside the installed bpy wheel."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        raise SystemExit("bpy is not installed in this Python: run the setup first (bash dev setup)")
    tools = sorted(Path(spec.origin).parent.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not tools:
        raise SystemExit(f"no blender_ext.py found under {Path(spec.origin).parent}")
    return tools[-1]


def run_tool(*args):
    """Run ``blender_ext.py`` under this Python; exit with its message on failure."""
    result = subprocess.run([sys.executable, str(blender_ext_tool()), *args])
    if result.returncode != 0:
        raise SystemExit(f"blender_ext.py {args[0]} failed (exit code {result.returncode})")


def validate(zip_path):
    """Validate one built zip with Blender's tool (strict manifest checks)."""
    run_tool("validate", str(zip_path))


def build(output_dir):
    """Build and validate one zip per platform into ``output_dir``; return their paths."""
    fetch_wheels()
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    for stale in output_dir.glob("facemorph-*.zip"):
        stale.unlink()
    run_tool("build", "--source-dir", str(ROOT), "--output-dir", str(output_dir), "--split-platforms")
    zips = sorted(output_dir.glob("facemorph-*.zip"))
    for zip_path in zips:
        validate(zip_path)
    return zips


def platform_zip(zips, platform):
    """The zip built for ``platform`` (e.g. ``linux_x64``) among ``zips``."""
    suffix = platform.replace("-", "_") + ".zip"
    matches = [path for path in zips if path.name.endswith(suffix)]
    if len(matches) != 1:
        raise SystemExit(f"expected one zip for {platform}, found {[p.name for p in zips]}")
    return matches[0]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    commands.add_parser("fetch-wheels", help="download the manifest's wheels into wheels/")
    build_parser = commands.add_parser("build", help="build and validate the platform zips")
    build_parser.add_argument("--output-dir", default=str(ROOT / "dist"))
    args = parser.parse_args(argv)
    if args.command == "fetch-wheels":
        fetch_wheels()
    else:
        for zip_path in build(args.output_dir):
            print(f"built and validated {zip_path} ({zip_path.stat().st_size / 1e6:.1f} MB)")


if __name__ == "__main__":
    main()
