"""Blender-layer tests run against the extension as users get it.

A session fixture builds the platform zips with Blender's own tool, validates them
and installs this platform's zip into a temporary Blender user folder (set before bpy
is imported, so nothing reaches the real user folder), enabled. Tests use the
installed module, never the source tree.
"""

import importlib
import os
import shutil
import tempfile
from pathlib import Path

import pytest

USER_FOLDER = Path(tempfile.mkdtemp(prefix="facemorph-blender-user-"))
os.environ["BLENDER_USER_RESOURCES"] = str(USER_FOLDER)

import bpy  # noqa: E402  (must follow BLENDER_USER_RESOURCES)

import facemorph_cli  # noqa: E402
from tools import extension  # noqa: E402


@pytest.fixture(scope="session")
def built_zips(tmp_path_factory):
    """Every platform zip, built and validated in this session."""
    return extension.build(tmp_path_factory.mktemp("dist"))


@pytest.fixture(scope="session")
def platform_zip(built_zips):
    """The zip for this machine's platform."""
    return extension.platform_zip(built_zips, facemorph_cli.blender_platform())


@pytest.fixture(scope="session")
def facemorph(platform_zip):
    """The installed, enabled extension module (``bl_ext.user_default.facemorph``)."""
    module = facemorph_cli.install_zip(platform_zip)
    yield module
    shutil.rmtree(USER_FOLDER, ignore_errors=True)


@pytest.fixture
def empty_scene(facemorph):
    """A fresh empty scene with the extension still enabled."""
    facemorph.operators.data.scene.empty_scene()
    return bpy.context.scene


@pytest.fixture
def cli(facemorph):
    """Call ``blender -c facemorph ARGS`` in-process; returns the exit code."""
    return lambda *args: facemorph.operators.cli.main.main([str(arg) for arg in args])


@pytest.fixture
def core(facemorph):
    """Import a module of the installed extension's core: ``core("geometry.closest_points")``."""
    return lambda name: importlib.import_module(f"{facemorph.__name__}.facemorph_addon.{name}")


@pytest.fixture
def load_sample(facemorph, empty_scene):
    """``load_sample(name)``: the closed-mouth sample reference (the scene's reference) and
    the sample scan ``name`` with its landmarks, active; returns (reference, scan, sample)."""
    ops = facemorph.operators

    def load(name):
        info = ops.cli.samples.read_reference()
        ref = ops.data.reference.import_reference(info.closed_path, "reference", info)
        bpy.context.scene.facemorph.reference = ref
        sample = next(s for s in ops.cli.samples.read_scans() if s.name == name)
        scan = ops.data.mesh_data.import_mesh_file(sample.mesh_path)
        scan.name = sample.name
        ops.data.landmark_objects.set_scan_landmarks(scan, sample.landmarks())
        bpy.context.view_layer.objects.active = scan
        return ref, scan, sample

    return load
