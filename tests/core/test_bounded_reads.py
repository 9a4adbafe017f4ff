"""Reads are bounded: landmark files are regular UTF-8 files of limited size, npz arrays
are sized from their headers before loading (a zip bomb is refused), messages stay short."""

import os
import threading
import zipfile

import numpy as np
import pytest

from facemorph_addon.files.npz import loaded_bytes, read_arrays
from facemorph_addon.files.reads import error_text, read_json
from facemorph_addon.files.vertex_indices import vertex_index_array
from facemorph_addon.geometry.alignment import LandmarkError, match_landmarks
from facemorph_addon.models.model_file import ModelFileError, load_model
from facemorph_addon.registration.landmarks import MAX_LANDMARK_FILE_BYTES, LandmarkFileError, read_landmarks

LANDMARKS = '{"nose_tip": [1.5, -80.2, 20.0], "chin": [0, -120, 5]}'


def refused_within_seconds(function, seconds=10):
    """The exception ``function()`` raises, failing the test if it takes longer than ``seconds``."""
    outcome = []

    def call():
        try:
            function()
        except Exception as error:  # the test inspects it
            outcome.append(error)

    thread = threading.Thread(target=call, daemon=True)
    thread.start()
    thread.join(seconds)
    assert not thread.is_alive(), f"still reading after {seconds} s"
    return outcome[0]


def test_a_fifo_and_dev_zero_are_refused_at_once(tmp_path):
    fifo = tmp_path / "pipe.landmarks.json"
    os.mkfifo(fifo)
    zero = tmp_path / "zero.landmarks.json"
    zero.symlink_to("/dev/zero")
    for path in (fifo, zero):
        error = refused_within_seconds(lambda: read_landmarks(path))
        assert isinstance(error, LandmarkFileError) and f"'{path}' is not a regular file" in str(error)


def test_large_files_are_refused_by_their_size(tmp_path):
    path = tmp_path / "big.landmarks.json"
    path.write_text("{" + " " * MAX_LANDMARK_FILE_BYTES + "}")
    with pytest.raises(LandmarkFileError, match="big.landmarks.json' is .* bytes, more than"):
        read_landmarks(path)


def test_a_utf8_bom_is_accepted_and_utf16_is_named(tmp_path):
    bom = tmp_path / "bom.landmarks.json"
    bom.write_bytes(b"\xef\xbb\xbf" + LANDMARKS.encode())
    assert list(read_landmarks(bom)) == ["nose_tip", "chin"]
    utf16 = tmp_path / "utf16.landmarks.json"
    utf16.write_text(LANDMARKS, encoding="utf-16")
    with pytest.raises(LandmarkFileError, match=f"landmark file '{utf16}' is not UTF-8 text"):
        read_landmarks(utf16)


def test_the_message_for_many_unknown_names_stays_short():
    many = {f"name_{i:06d}": np.zeros(3) for i in range(300_000)}
    with pytest.raises(LandmarkError) as refused:
        match_landmarks(many, {"a": np.zeros(3), "b": np.ones(3), "c": np.full(3, 2.0)})
    assert len(str(refused.value)) < 1000 and "and 299990 more" in str(refused.value)


def test_a_zip_bomb_is_refused_before_it_is_decompressed(tmp_path):
    bomb = tmp_path / "bomb.npz"
    np.savez_compressed(bomb, format_version=np.array(1), zeros=np.zeros(4_000_000))
    assert bomb.stat().st_size < 100_000 and loaded_bytes(bomb, ValueError, "npz") == 32_000_008
    with pytest.raises(ValueError, match="bomb.npz: its arrays would take 32000008 bytes"):
        read_arrays(bomb, ValueError, "npz", limit=10_000_000)
    lying = tmp_path / "model.npz"
    with zipfile.ZipFile(lying, "w", zipfile.ZIP_DEFLATED) as archive:
        header = b"{'descr': '<f8', 'fortran_order': False, 'shape': (300000000,), }"
        header += b" " * (117 - len(header)) + b"\n"
        archive.writestr("identity_components.npy", b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little")
                         + header + b"\0" * 64)
    with pytest.raises(ModelFileError, match="2400000000 bytes"):
        load_model(lying)


@pytest.mark.parametrize("value, message", [
    ({}, "must be a list of vertex indices, got dict"),
    ([1, 2.5], "whole numbers, got 2.5"),
    ([True, 3], "whole numbers, got True"),
    ([0, -1], "index -1 is out of range for 10"),
    ([10], "index 10 is out of range"),
])
def test_vertex_index_lists_refuse_what_would_be_coerced(value, message):
    with pytest.raises(ValueError, match=message):
        vertex_index_array(value, 10, "region 'face'")
    assert vertex_index_array([0, 9, 3], 10, "region").tolist() == [0, 9, 3]


def test_labelled_vertex_indices_name_only_the_wrong_ones():
    labels = ["nose_tip", "nasion", "chin", "ear"]
    with pytest.raises(ValueError, match=r"^landmarks nasion, ear: vertex index 10 is out of range for 10 "
                                         r"vertices \(2 such\)$"):
        vertex_index_array([0, 10, 3, -2], 10, "landmarks", labels=labels)
    with pytest.raises(ValueError, match=r"^landmarks chin: vertex indices must be whole numbers, got 2.5$"):
        vertex_index_array([0, 1, 2.5, 3], 10, "landmarks", labels=labels)


def test_an_os_error_is_told_with_its_file_and_reason_but_no_errno(tmp_path):
    try:
        open(tmp_path / "gone.json")
    except OSError as error:
        text = error_text(error)
    assert text == f"'{tmp_path / 'gone.json'}': no such file or directory"
    assert error_text(ValueError("reference file 'r.json' is not usable")) == "reference file 'r.json' is not usable"
    assert error_text(KeyError()) == "KeyError"


@pytest.mark.parametrize("data, message", [
    (b"\xff{}", "is not UTF-8 text (byte 0; save it as UTF-8)"),
    (b'{"a" 1}', "is not valid JSON: expecting ':' delimiter at line 1, column 6"),
])
def test_a_json_file_that_is_not_utf8_json_is_refused_in_words(tmp_path, data, message):
    path = tmp_path / "a.json"
    path.write_bytes(data)
    with pytest.raises(ValueError) as raised:
        read_json(path, 100, "index file", ValueError)
    assert str(raised.value) == f"index file '{path}' {message}"
