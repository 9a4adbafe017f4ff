"""Fixtures shared by the core and the Blender test suites."""

from pathlib import Path

import pytest

PROJECT_ROOT = Path(__file__).resolve().parent.parent
SHARED_DATA = PROJECT_ROOT.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data():
    """``../shared/data`` (third-party face data); skips the test when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"third-party data folder {SHARED_DATA} is absent")
    return SHARED_DATA


@pytest.fixture(scope="session")
def ict(shared_data):
    """ICT-FaceKit loaded once per session (centimetres)."""
    from facemorph_addon.models.ict import load_ict_facekit

    return load_ict_facekit(shared_data / "ict-facekit")
