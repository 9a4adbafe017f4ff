"""A write that fails names the file asked for, never its temporary, and says why in words."""

import errno

import pytest

from facemorph_addon.files.atomic import WriteError, atomic_path, write_text_atomic


def test_a_failing_writer_is_reported_for_the_target_file(tmp_path):
    with pytest.raises(WriteError) as raised:
        with atomic_path(tmp_path / "m.npz") as temporary:
            raise OSError(errno.EROFS, "Read-only file system", str(temporary))
    assert str(raised.value) == f"cannot write '{tmp_path / 'm.npz'}': read-only file system"
    assert raised.value.errno == errno.EROFS
    assert list(tmp_path.iterdir()) == []


def test_a_folder_that_cannot_be_made_is_reported_for_the_target_file():
    with pytest.raises(WriteError, match=r"^cannot write '/proc/facemorph/m.json': no such file or directory$"):
        write_text_atomic("/proc/facemorph/m.json", "{}")


def test_a_target_that_is_a_folder_is_reported_by_its_name(tmp_path):
    (tmp_path / "m.json").mkdir()
    with pytest.raises(WriteError, match=r"cannot write '.*/m\.json': is a directory"):
        write_text_atomic(tmp_path / "m.json", "{}")
    assert [path.name for path in tmp_path.iterdir()] == ["m.json"]
