"""Mesh files are checked before Blender's importer sees them: crafted PLY headers and
OBJ face indices that would crash or silently mislead the importer are refused."""

import os
import struct

import pytest

import numpy as np

from facemorph_addon.files.meshes import (MeshFileError, check_mesh_file, mesh_paths, ply_header,
                                          ply_minimum_data_bytes, without_registered_suffix, written_obj_contents)

TRIANGLE = struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0)
FACE = b"\x03" + struct.pack("<3I", 0, 1, 2)


def ply(form, vertices, faces, body, list_type="uchar uint"):
    header = (f"ply\nformat {form} 1.0\ncomment crafted\nelement vertex {vertices}\nproperty float x\n"
              f"property float y\nproperty float z\nelement face {faces}\n"
              f"property list {list_type} vertex_indices\nend_header\n")
    return header.encode() + body


def write(tmp_path, name, data):
    path = tmp_path / name
    path.write_bytes(data)
    return path


def test_a_consistent_binary_and_ascii_ply_and_obj_pass(tmp_path):
    check_mesh_file(write(tmp_path, "binary.ply", ply("binary_little_endian", 3, 1, TRIANGLE + FACE)))
    check_mesh_file(write(tmp_path, "ascii.ply", ply("ascii", 3, 1, b"0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")))
    check_mesh_file(write(tmp_path, "mesh.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 -1/1\n"))


@pytest.mark.parametrize("name, data, message", [
    ("huge_vertex_count.ply", ply("binary_little_endian", 2147483647, 1, TRIANGLE + FACE), "2147483647 vertex"),
    ("count_1e10.ply", ply("binary_little_endian", 10 ** 10, 1, TRIANGLE + FACE), "only 49 bytes follow"),
    ("huge_face_count.ply", ply("binary_little_endian", 3, 2 ** 31, TRIANGLE + FACE), "truncated"),
    ("ascii_huge.ply", ply("ascii", 2147483647, 1, b"0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"), "truncated"),
    ("truncated.ply", ply("binary_little_endian", 3, 1, TRIANGLE[:20]), "only 20 bytes"),
    ("other_element.ply", ply("binary_little_endian", 3, 1, TRIANGLE + FACE).replace(
        b"end_header", b"element junk 4000000000\nproperty double a\nend_header"), "4000000000 junk"),
    ("no_end.ply", b"ply\nformat ascii 1.0\nelement vertex 3\n", "no 'end_header'"),
    ("bad_type.ply", ply("ascii", 3, 1, b"", list_type="uchar quad"), "not a known property"),
    ("bad_format.ply", ply("ascii", 3, 1, b"").replace(b"ascii", b"ebcdic"), "is not understood"),
    ("negative.ply", ply("ascii", -3, 1, b""), "is not understood"),
    ("not_ply.ply", b"solid stl\n" * 10, "does not start with 'ply'"),
    ("no_vertex.ply", b"ply\nformat ascii 1.0\nelement face 0\nend_header\n", "no 'vertex'"),
    ("face_out_of_range.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 2000000000\n", "v 2000000000"),
    ("relative_out_of_range.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -4\n", "v -4"),
    ("zero_index.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "v 0"),
    ("uv_out_of_range.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/9 3/1\n", "vt 9"),
    ("word_corner.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 three\n", "not a face corner"),
    ("binary.obj", bytes(range(256)) * 4, "binary data"),
    ("empty.obj", b"", "is empty"),
])
def test_inconsistent_files_are_refused_naming_the_file(tmp_path, name, data, message):
    path = write(tmp_path, name, data)
    with pytest.raises(MeshFileError, match=message) as refused:
        check_mesh_file(path, "scan file")
    assert f"scan file '{path}'" in str(refused.value)


def test_a_fifo_a_folder_and_a_device_are_refused_at_once(tmp_path):
    fifo = tmp_path / "pipe.ply"
    os.mkfifo(fifo)
    folder = tmp_path / "folder.obj"
    folder.mkdir()
    for path in (fifo, folder):
        with pytest.raises(MeshFileError, match="not a regular file"):
            check_mesh_file(path)
    with pytest.raises(MeshFileError, match="unsupported mesh format '.stl'"):
        check_mesh_file(write(tmp_path, "mesh.stl", b"solid"))
    with pytest.raises(MeshFileError, match="does not exist"):
        check_mesh_file(tmp_path / "missing.ply")


def test_minimum_sizes_count_binary_rows_and_ascii_values():
    form, elements, header_bytes = ply_header(ply("binary_big_endian", 5, 2, b"", list_type="int int"))
    assert form == "binary_big_endian" and [(n, c) for n, c, _ in elements] == [("vertex", 5), ("face", 2)]
    assert header_bytes == len(ply("binary_big_endian", 5, 2, b"", list_type="int int"))
    assert ply_minimum_data_bytes(form, elements) == 5 * 12 + 2 * 4
    assert ply_minimum_data_bytes("ascii", elements) == 5 * 6 + 2 * 2 - 1


def test_non_finite_vertices_are_found_in_every_format(tmp_path):
    rows = struct.pack("<9f", 0, 0, 0, float("nan"), 0, 0, 0, float("inf"), 0)
    binary = write(tmp_path, "binary.ply", ply("binary_little_endian", 3, 1, rows + FACE))
    big = write(tmp_path, "big.ply", ply("binary_big_endian", 3, 1, struct.pack(">9f", 0, 0, 0, 1, 0, 0, 0, 0,
                                                                                  float("nan")) + FACE))
    ascii_file = write(tmp_path, "ascii.ply", ply("ascii", 3, 1, b"0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n"))
    obj = write(tmp_path, "mesh.obj", b"v 0 0 0 1 1 1\nv 1e400 0 0\nv 0 nan 0\nf 1 2 3\n")
    assert check_mesh_file(binary).tolist() == [1, 2]
    assert check_mesh_file(big).tolist() == [2]
    assert check_mesh_file(ascii_file).tolist() == [1]
    assert check_mesh_file(obj).tolist() == [1, 2]


def test_a_written_obj_is_read_back_and_a_truncated_one_refused(tmp_path):
    text = b"# exporter\no head\nv 0 0 0\nv 1.5 -2 3e-1 0.2 0.2 0.2\nv 0 nan 0\nvt 0 0\nf 1/1 2/1 3/1\nf 3 2 1\n"
    vertices, faces = written_obj_contents(write(tmp_path, "mesh.obj", text))
    np.testing.assert_array_equal(vertices[:2], [[0, 0, 0], [1.5, -2, 0.3]])
    assert np.isnan(vertices[2, 1]) and faces == 2
    for cut in (len(text) - 3, text.index(b"v 1.5") + 9):
        with pytest.raises(ValueError, match="incomplete"):
            written_obj_contents(write(tmp_path, "cut.obj", text[:cut]))
    vertices, faces = written_obj_contents(write(tmp_path, "cut.obj", text[:text.index(b"v 0 nan")]))
    assert (len(vertices), faces) == (2, 0)
    with pytest.raises(ValueError, match="not three numbers"):
        written_obj_contents(write(tmp_path, "bad.obj", b"v 1 x 2\n"))


def test_a_scan_folder_skips_register_s_outputs_and_a_registered_folder_takes_them(tmp_path):
    for name in ("b_smile.ply", "a_neutral.OBJ", "a_neutral_registered.obj", "a_neutral_registered.json",
                 "notes.txt"):
        (tmp_path / name).write_text("")
    (tmp_path / "sub.ply").mkdir()
    scans = mesh_paths([tmp_path], registered=False)
    registered = mesh_paths([tmp_path], registered=True)
    assert [path.name for path in scans] == ["a_neutral.OBJ", "b_smile.ply"]
    assert [path.name for path in registered] == ["a_neutral.OBJ", "a_neutral_registered.obj", "b_smile.ply"]


def test_a_file_given_by_name_is_taken_either_way_as_an_absolute_path(tmp_path, monkeypatch):
    (tmp_path / "a_registered.obj").write_text("")
    monkeypatch.chdir(tmp_path)
    for registered in (False, True):
        assert mesh_paths(["a_registered.obj"], registered=registered) == [tmp_path / "a_registered.obj"]


def test_a_name_loses_register_s_suffix_only_at_its_end():
    assert without_registered_suffix("anna_smile_registered") == "anna_smile"
    assert without_registered_suffix("anna_registered_smile") == "anna_registered_smile"
