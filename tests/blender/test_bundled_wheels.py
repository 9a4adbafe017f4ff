"""The zip installs and enables on Blender 5.0 and on the manifest's minimum version,
and its scipy / scikit-image are the bundled wheels (the venvs have neither)."""

import json
import subprocess
import tomllib
from pathlib import Path

import pytest

import facemorph_cli

PROBE = Path(__file__).parent / "scripts" / "install_and_probe.py"
MANIFEST = tomllib.loads((facemorph_cli.ROOT / "blender_manifest.toml").read_text())


def probe(venv, zip_path, user_folder):
    python = facemorph_cli.ROOT / venv / "bin" / "python"
    assert python.is_file(), f"{venv} is missing: run `bash dev setup`"
    result = subprocess.run([str(python), str(PROBE), str(zip_path), str(user_folder)],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(result.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("venv, version_prefix", [
    (".venv-minimal", "5.0"),
    (".venv-blender-min", MANIFEST["blender_version_min"].rsplit(".", 1)[0]),
])
def test_install_enable_and_use_bundled_wheels(venv, version_prefix, platform_zip, tmp_path):
    report = probe(venv, platform_zip, tmp_path / "user")
    assert report["blender"].startswith(version_prefix)
    assert report["install"] == ["FINISHED"] and report["enabled"]
    extensions = str(tmp_path / "user" / "extensions")
    assert report["extension_dir"].startswith(extensions)
    for module in ("scipy_file", "skimage_file"):
        assert report[module].startswith(extensions), f"{module} not bundled: {report[module]}"
    assert report["numpy"] == "1.26.4"
    assert report["solution"] == [0.5, 0.5, 0.5] and report["pyramid_levels"] == 3
    assert report["help_exit"] == 0
