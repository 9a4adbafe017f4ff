"""The bad-input battery: every case one run of the command line, each outcome classified.

``.venv/bin/python benchmarks/robustness.py [--quick]`` makes its inputs in a temporary
folder (crafted PLY / OBJ headers, FIFOs and ``/dev/zero`` as landmark files, hostile
reference, model, config and index files, bad options, a full disk on a small
loop-mounted file system when this machine allows one), runs
``.venv/bin/python -m facemorph_cli ...`` once per case (with ``$FACEMORPH_BLENDER_USER``)
and classifies what happened:

``clear_errors``    an expected failure: exit 1 (2 for a usage error) and a message naming
                    what was wrong (the file, the option; for a scan its name in the
                    batch's table), no traceback
``tracebacks``      a Python traceback reached the user
``crashes``         the process died of a signal
``hangs``           it ran longer than the case's time limit
``partial_files``   a temporary ``.*.partial.*`` file, an empty or unreadable mesh under a
                    final name, or a registered mesh without its summary was left behind
``silent_wrong``    exit 0 for bad input, a wrong exit code or message, or a run that
                    should succeed and did not do what it should
``inputs_modified`` an input file changed
``data_loss``       an output that existed before a failing run changed or disappeared

The option cases give a scan without landmarks: a batch that checks its options before
the first scan exits 2; one that does not fails the scan and exits 1 (counted wrong)
without spending a registration on it. Prints a table (one row per case that is not a
clear error or a success, then counts per group) and, last, one JSON line. What it cannot show: only the listed inputs are tried
(no fuzzing), one at a time (concurrent batches only as the two cases listed), and the
disk-full cases only where loop mounts work (root).
"""

import argparse
import hashlib
import json
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "samples"
SCANS = SAMPLES / "scans"
REFERENCE = SAMPLES / "reference" / "reference.json"
HEAD = SAMPLES / "reference" / "head_closed.obj"
OPEN_HEAD = SAMPLES / "reference" / "head_open.obj"
TIME_LIMIT = 300.0
"""Seconds a case may run before it counts as a hang (a registration takes 10-60 s)."""

COUNTS = ("cases", "clear_errors", "tracebacks", "crashes", "hangs", "partial_files", "silent_wrong",
          "inputs_modified", "data_loss")


@dataclass
class Case:
    """One run of the command line and what it must do.

    ``expect`` is ``"fail"`` (exit 1), ``"usage"`` (exit 2) or ``"ok"`` (exit 0);
    ``mention`` must appear in the output of a failure; ``check`` (for an ``"ok"`` case)
    returns what went wrong, or ``""``; ``keep`` are files that must survive unchanged.
    """

    group: str
    name: str
    args: list
    expect: str = "fail"
    mention: str = ""
    check: object = None
    keep: list = field(default_factory=list)
    quick: bool = False


def ply_bytes(form, vertices, faces, body=b"", list_type="uchar int", extra=""):
    header = (f"ply\nformat {form} 1.0\nelement vertex {vertices}\nproperty float x\nproperty float y\n"
              f"property float z\n{extra}element face {faces}\nproperty list {list_type} vertex_indices\n"
              "end_header\n")
    return header.encode() + body


TRIANGLE = struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0)
FACE = b"\x03" + struct.pack("<3i", 0, 1, 2)
ASCII_BODY = b"0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"

CRAFTED_SCANS = {
    "vertex_2e31.ply": ply_bytes("binary_little_endian", 2 ** 31 - 1, 1, TRIANGLE + FACE),
    "vertex_1e10.ply": ply_bytes("binary_little_endian", 10 ** 10, 1, TRIANGLE + FACE),
    "vertex_2e32.ply": ply_bytes("binary_little_endian", 2 ** 32, 1, TRIANGLE + FACE),
    "vertex_2e63.ply": ply_bytes("binary_little_endian", 2 ** 63, 1, TRIANGLE + FACE),
    "face_2e31.ply": ply_bytes("binary_little_endian", 3, 2 ** 31, TRIANGLE + FACE),
    "big_endian_huge.ply": ply_bytes("binary_big_endian", 2 ** 31 - 1, 1, TRIANGLE + FACE),
    "other_element.ply": ply_bytes("binary_little_endian", 3, 1, TRIANGLE + FACE,
                                   extra="element junk 4000000000\nproperty double a\n"),
    "ascii_vertex_2e31.ply": ply_bytes("ascii", 2 ** 31 - 1, 1, ASCII_BODY),
    "ascii_face_2e31.ply": ply_bytes("ascii", 3, 2 ** 31 - 1, ASCII_BODY),
    "truncated.ply": ply_bytes("binary_little_endian", 3, 1, TRIANGLE[:20]),
    "no_end_header.ply": b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n",
    "unknown_format.ply": ply_bytes("ebcdic", 3, 1, ASCII_BODY),
    "unknown_type.ply": ply_bytes("ascii", 3, 1, ASCII_BODY, list_type="uchar quad"),
    "negative_count.ply": ply_bytes("ascii", -3, 1, ASCII_BODY),
    "not_ply.ply": b"solid stl\n" * 20,
    "empty.ply": b"",
    "random.ply": np.random.default_rng(0).bytes(4096),
    "long_header.ply": b"ply\nformat ascii 1.0\n" + b"comment x\n" * 8000 + b"end_header\n",
    "many_properties.ply": b"ply\nformat binary_little_endian 1.0\nelement vertex 3\n"
                           + b"".join(f"property float p{i}\n".encode() for i in range(20000)) + b"end_header\n",
    "face_out_of_range.ply": ply_bytes("binary_little_endian", 3, 1, TRIANGLE + b"\x03"
                                       + struct.pack("<3i", 0, 1, 2_000_000_000)),
    "ascii_face_out_of_range.ply": ply_bytes("ascii", 3, 1, b"0 0 0\n1 0 0\n0 1 0\n3 0 1 99999999\n"),
    "list_count_huge.ply": ply_bytes("binary_little_endian", 3, 1, TRIANGLE + struct.pack("<i", 2_000_000_000)
                                     + struct.pack("<3i", 0, 1, 2), list_type="int int"),
    "ascii_nan.ply": ply_bytes("ascii", 3, 1, b"nan 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"),
    "no_faces.ply": ply_bytes("ascii", 3, 0, b"0 0 0\n1 0 0\n0 1 0\n"),
    "obj_out_of_range.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 2000000000\n",
    "obj_negative.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -2000000000\n",
    "obj_zero_index.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n",
    "obj_uv_out_of_range.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/99999 3/1\n",
    "obj_word.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 three\n",
    "obj_binary.obj": bytes(range(256)) * 20,
    "obj_empty.obj": b"",
    "obj_no_faces.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\n",
    "obj_inf.obj": b"v 1e400 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
}
"""Scan files that must each fail their scan with a message naming the file."""


def landmark_cases():
    """Landmark files for a good scan that must each fail it: ``{name: (maker, mention)}``."""
    good = json.loads((SCANS / "anna_smile.landmarks.json").read_text())
    return {
        "missing": (None, "landmark file"),
        "fifo": (lambda path: os.mkfifo(path), "is not a regular file"),
        "dev_zero": (lambda path: path.symlink_to("/dev/zero"), "is not a regular file"),
        "folder": (lambda path: path.mkdir(), "is not a regular file"),
        "utf16": (lambda path: path.write_text(json.dumps(good), encoding="utf-16"), "is not UTF-8 text"),
        "not_json": (lambda path: path.write_text("{nose: 1"), "is not valid JSON"),
        "array": (lambda path: path.write_text("[1, 2, 3]"), "must hold a JSON object"),
        "two_values": (lambda path: path.write_text(json.dumps({k: v[:2] for k, v in good.items()})),
                       "three finite numbers"),
        "nan": (lambda path: path.write_text(json.dumps({k: [float("nan"), *v[1:]] for k, v in good.items()})),
                "three finite numbers"),
        "strings": (lambda path: path.write_text(json.dumps({k: ["1", "2", "3"] for k in good})),
                    "three finite numbers"),
        "duplicate": (lambda path: path.write_text('{"nose_tip": [0, 0, 0], "nose_tip": [1, 1, 1]}'), "twice"),
        "huge": (lambda path: path.write_text("{" + " " * (2 << 20) + "}"), "more than"),
        "many_names": (lambda path: path.write_text(json.dumps({f"n{i}": [0, 0, i] for i in range(30000)})),
                       "more"),
        "empty": (lambda path: path.write_text(""), "is not valid JSON"),
        "binary": (lambda path: path.write_bytes(bytes(range(256))), "landmark file"),
        "two_landmarks": (lambda path: path.write_text(json.dumps(dict(list(good.items())[:2]))), "at least 3"),
        "unknown_names": (lambda path: path.write_text(json.dumps({f"x{k}": v for k, v in good.items()})),
                          "at least 3"),
        "far_away": (lambda path: path.write_text(json.dumps({k: [c + 5000.0 for c in v] for k, v in good.items()})),
                     "scan"),
    }


def reference_cases():
    """Changes to the sample reference file that must each be refused: ``{name: (change, mention)}``."""
    def setting(*keys_value):
        *keys, value = keys_value

        def change(info):
            target = info
            for key in keys[:-1]:
                target = target[key]
            target[keys[-1]] = value
        return change

    def removing(key):
        return lambda info: info.pop(key)

    return {
        "region_index_huge": (setting("regions", "face", [0, 10 ** 9]), "out of range"),
        "region_index_negative": (setting("regions", "face", [0, -1]), "out of range"),
        "region_index_float": (setting("regions", "face", [0, 1.5]), "whole numbers"),
        "region_index_bool": (setting("regions", "face", [True]), "whole numbers"),
        "region_not_list": (setting("regions", "face", {"a": 1}), "list of vertex indices"),
        "regions_list": (setting("regions", [1, 2]), "'regions' must be an object"),
        "regions_string": (setting("regions", "face"), "'regions' must be an object"),
        "landmark_true": (setting("landmarks", "nose_tip", True), "must be an integer"),
        "landmark_float": (setting("landmarks", "nose_tip", 2.5), "must be an integer"),
        "landmark_huge": (setting("landmarks", "nose_tip", 10 ** 9), "out of range"),
        "landmark_negative": (setting("landmarks", "nose_tip", -1), "out of range"),
        "landmarks_list": (setting("landmarks", [1, 2]), "needs 'landmarks' to be an object"),
        "no_landmarks": (removing("landmarks"), "has no 'landmarks' entry"),
        "no_mesh": (removing("mesh"), "has no 'mesh' entry"),
        "mesh_missing": (setting("mesh", "missing.obj"), "names the mesh"),
        "mesh_crafted": (setting("mesh", "crafted.ply"), "reference mesh"),
        "eyes_index_huge": (setting("regions", "eyes", [10 ** 9]), "out of range"),
    }


class Battery:
    """The inputs of every case, made in ``work``, and the cases."""

    def __init__(self, work, quick):
        self.work, self.quick = Path(work), quick
        self.scans = self.folder("scans")
        self.mount = None

    def folder(self, name):
        path = self.work / name
        path.mkdir(parents=True, exist_ok=True)
        return path

    def out(self, name):
        return self.work / "out" / name

    def register(self, scans, name, *extra, reference=REFERENCE):
        return ["register", *map(str, scans), "--reference", str(reference), "-o", str(self.out(name)),
                "--no-texture", *map(str, extra)]

    def good_scan(self, name, source="anna_smile", landmarks=True):
        path = self.scans / f"{name}.ply"
        shutil.copy(SCANS / f"{source}.ply", path)
        if landmarks:
            shutil.copy(SCANS / f"{source}.landmarks.json", self.scans / f"{name}.landmarks.json")
        return path

    def cases(self):
        groups = (self.scan_file_cases, self.landmark_file_cases, self.reference_file_cases, self.model_cases,
                  self.option_cases, self.fill_holes_cases, self.build_model_cases, self.disk_full_cases,
                  self.success_cases)
        cases = [case for group in groups for case in group()]
        return [case for case in cases if case.quick] if self.quick else cases

    def scan_file_cases(self):
        for index, (name, data) in enumerate(CRAFTED_SCANS.items()):
            path = self.scans / f"crafted_{name}"
            path.write_bytes(data)
            shutil.copy(SCANS / "anna_smile.landmarks.json", path.with_suffix(".landmarks.json"))
            yield Case("scan file", name, self.register([path], f"scan_{name}"), mention=path.stem,
                       quick=index % 4 == 0)

    def landmark_file_cases(self):
        for index, (name, (make, mention)) in enumerate(landmark_cases().items()):
            scan = self.good_scan(f"marks_{name}", landmarks=False)
            folder = self.folder(f"landmarks/{name}")
            if make is not None:
                make(folder / f"{scan.stem}.landmarks.json")
            yield Case("landmark file", name, self.register([scan], f"marks_{name}", "--landmarks", folder),
                       mention=mention, quick=index % 4 == 0)

    def reference_file_cases(self):
        (self.scans / "crafted.ply").write_bytes(CRAFTED_SCANS["vertex_2e31.ply"])
        scan = self.good_scan("for_reference")
        for index, (name, (change, mention)) in enumerate(reference_cases().items()):
            info = json.loads(REFERENCE.read_text())
            info["mesh"] = str(REFERENCE.parent / info["mesh"])
            change(info)
            if isinstance(info, dict) and info.get("mesh") in ("missing.obj", "crafted.ply"):
                info["mesh"] = str(self.scans / info["mesh"])
            path = self.folder("references") / f"{name}.json"
            path.write_text(json.dumps(info))
            yield Case("reference file", name, self.register([scan], f"ref_{name}", reference=path),
                       mention=mention, quick=index % 4 == 0)
        for name, text in (("not_json", "{"), ("array", "[]"), ("empty", "")):
            path = self.folder("references") / f"{name}.json"
            path.write_text(text)
            yield Case("reference file", name, self.register([scan], f"ref_{name}", reference=path),
                       mention=str(path))
        fifo = self.folder("references") / "fifo.json"
        os.mkfifo(fifo)
        yield Case("reference file", "fifo", self.register([scan], "ref_fifo", reference=fifo), mention=str(fifo))

    def model_cases(self):
        scan = self.good_scan("for_model")
        models = self.folder("models")
        bomb = models / "bomb.npz"
        with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr("format_version.npy", _npy_header("<i8", ()) + struct.pack("<q", 1))
            archive.writestr("identity_components.npy", _npy_header("<f8", (300_000_000,)) + b"\0" * 1_000_000)
        real_bomb = models / "zeros.npz"
        np.savez_compressed(real_bomb, format_version=np.array(1), identity_mean=np.zeros(150_000_000))
        pickled = models / "pickled.npz"
        np.savez(pickled, format_version=np.array(1), identity_mean=np.array([{"a": 1}], dtype=object))
        (models / "text.npz").write_text("not a zip")
        fifo = models / "fifo.npz"
        os.mkfifo(fifo)
        for index, (name, path, mention) in enumerate((
                ("missing", models / "missing.npz", "missing.npz"), ("not_zip", models / "text.npz", "text.npz"),
                ("lying_header_bomb", bomb, "bytes once loaded"), ("zeros_bomb", real_bomb, "bytes once loaded"),
                ("pickled", pickled, "pickled.npz"), ("fifo", fifo, "fifo.npz"))):
            yield Case("model file", name, self.register([scan], f"model_{name}", "--model", path), mention=mention,
                       expect="usage" if name == "missing" else "fail", quick=index == 2)

    def option_cases(self):
        scan = self.good_scan("for_options", landmarks=False)
        empty = self.folder("empty")
        as_file = self.work / "a_file"
        as_file.write_text("x")
        options = [("tsize_0", ["--tsize", "0"]), ("tsize_negative", ["--tsize", "-1"]),
                   ("tsize_huge", ["--tsize", "100000"]), ("wsmooth_negative", ["--wsmooth", "-1"]),
                   ("wsmooth_inf", ["--wsmooth", "inf"]), ("fsm_low_nan", ["--fsm-low", "nan"]),
                   ("norm_cos_5", ["--norm-cos", "5"]), ("passes_0", ["--bootstrap-passes", "0"]),
                   ("unknown_option", ["--frobnicate"]), ("bootstrap_bad", ["--bootstrap", "all"])]
        for name, extra in options:
            yield Case("options", name, self.register([scan], f"opt_{name}", *extra), expect="usage",
                       mention=extra[0])
        yield Case("options", "empty_folder", self.register([empty], "opt_empty"), mention="no .ply or .obj",
                   quick=True)
        yield Case("options", "missing_input", self.register([self.work / "nothing.ply"], "opt_missing"),
                   mention="nothing.ply")
        yield Case("options", "output_is_file",
                   ["register", str(scan), "--reference", str(REFERENCE), "-o", str(as_file)], expect="usage",
                   mention=str(as_file))
        yield Case("options", "no_command", [], expect="usage", quick=True)
        yield Case("options", "unknown_command", ["frobnicate"], expect="usage")

    def fill_holes_cases(self):
        folder = self.folder("fill")
        head = folder / "head.obj"
        shutil.copy(HEAD, head)
        existing = folder / "existing.obj"
        existing.write_text("keep me\n")
        lists = {"dict": "{}", "float": "[1, 2.5]", "bool": "[true]", "negative": "[-1]", "huge": "[1000000000]",
                 "not_json": "[1,", "string": '"abc"', "nested": "[[1, 2]]"}
        for index, (name, text) in enumerate(lists.items()):
            path = folder / f"{name}.json"
            path.write_text(text)
            yield Case("fill-holes", f"missing_{name}", ["fill-holes", str(head), "--missing", str(path), "--method",
                                                         "laplace", "-o", str(existing)],
                       mention=str(path), keep=[existing], quick=index == 0)
        mask = folder / "mask.npy"
        np.save(mask, np.zeros(7, dtype=np.int64))
        fifo = folder / "fifo.json"
        os.mkfifo(fifo)
        good = folder / "good.json"
        good.write_text("[0, 1, 2]")
        for name, args, expect, mention in (
                ("mask_wrong_dtype", ["--missing", str(mask)], "fail", "mask.npy"),
                ("missing_fifo", ["--missing", str(fifo)], "fail", "is not a regular file"),
                ("missing_absent", ["--missing", str(folder / "absent.json")], "usage", "absent.json")):
            yield Case("fill-holes", name, ["fill-holes", str(head), *args, "--method", "laplace", "-o",
                                            str(existing)], expect=expect, mention=mention, keep=[existing])
        yield Case("fill-holes", "stl_output", ["fill-holes", str(head), "--missing", str(good), "--method", "laplace",
                                                "-o", str(folder / "x.stl")], expect="usage", mention="'.stl'",
                   quick=True)
        yield Case("fill-holes", "output_is_input", ["fill-holes", str(head), "--missing", str(good), "--method",
                                                     "laplace", "-o", str(head)], expect="usage",
                   mention="is the input mesh")
        crafted = folder / "crafted.ply"
        crafted.write_bytes(CRAFTED_SCANS["vertex_2e31.ply"])
        yield Case("fill-holes", "crafted_mesh", ["fill-holes", str(crafted), "--missing", str(good), "--method",
                                                  "laplace", "-o", str(folder / "out.obj")], mention=str(crafted))
        yield Case("fill-holes", "no_model", ["fill-holes", str(head), "--missing", str(good), "--method",
                                              "statistical", "-o", str(folder / "out.obj")], expect="usage",
                   mention="model")
        yield Case("fill-holes", "bad_method", ["fill-holes", str(head), "--missing", str(good), "--method", "magic",
                                                "-o", str(folder / "out.obj")], expect="usage")

    def build_model_cases(self):
        folder = self.folder("build")
        a, b = folder / "a.obj", folder / "b.obj"
        shutil.copy(HEAD, a)
        shutil.copy(OPEN_HEAD, b)
        small = folder / "small.obj"
        small.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
        existing = folder / "existing.npz"
        existing.write_bytes(b"keep me")
        out = ["-o", str(existing)]
        configs = {"no_section": "neutral = a.obj\n", "duplicate": "[p]\nneutral = a.obj\nxps = b.obj\n" * 2,
                   "missing_keys": "[p]\nneutral = a.obj\n", "missing_dir": "[p]\nneutral = a.obj\nxps = nowhere/\n",
                   "binary": "\0\1\2"}
        for name, text in configs.items():
            path = folder / f"{name}.ini"
            path.write_text(text)
            yield Case("build-model", f"config_{name}", ["build-model", "--xp", str(path), *out],
                       mention="nowhere" if name == "missing_dir" else name,
                       keep=[existing], quick=name == "no_section")
        for name, args, expect, mention in (
                ("no_inputs", [], "fail", "no example meshes"),
                ("components_0", [str(a), str(b), "--components", "0"], "usage", "--components"),
                ("components_negative", [str(a), str(b), "--components", "-2"], "usage", "--components"),
                ("variance_0", [str(a), str(b), "--variance", "0"], "usage", "--variance"),
                ("variance_1.5", [str(a), str(b), "--variance", "1.5"], "usage", "--variance"),
                ("variance_nan", [str(a), str(b), "--variance", "nan"], "usage", "--variance"),
                ("topology_mismatch", [str(a), str(b), "--topology", str(small)], "fail", "topology mesh"),
                ("different_topologies", [str(a), str(small)], "fail", "topology"),
                ("crafted_mesh", [str(a), str(self.scans / "crafted.ply")], "fail", "crafted.ply")):
            yield Case("build-model", name, ["build-model", *args, *out], expect=expect, mention=mention,
                       keep=[existing])
        not_ict = folder / "not_ict.npz"
        np.savez(not_ict, something=np.zeros(3))
        for name, path, expect, mention in (("not_ict", not_ict, "fail", "not an ICT-FaceKit npz"),
                                            ("ict_missing", folder / "nothing.npz", "usage", "nothing.npz")):
            yield Case("build-model", f"import_{name}", ["import-model", "--ict", str(path), *out], expect=expect,
                       mention=mention, keep=[existing])
        yield Case("build-model", "import_no_inputs", ["import-model", *out], expect="usage", mention="give --ict")
        yield Case("build-model", "fit_missing_model", ["fit", str(a), "--model", str(folder / "none.npz"), "-o",
                                                        str(folder / "fit.json")], expect="usage", mention="none.npz")

    def disk_full_cases(self):
        if not self.quick and self.mount_small_disk():
            good = self.folder("fill") / "good.json"
            for suffix in (".obj", ".ply"):
                output = self.mount / f"filled{suffix}"
                yield Case("disk full", f"fill_holes{suffix}", ["fill-holes", str(HEAD), "--missing", str(good),
                                                                "--method", "laplace", "-o", str(output)],
                           mention=str(output))
            a, b = self.work / "build" / "a.obj", self.work / "build" / "b.obj"
            yield Case("disk full", "blend", ["build-model", str(a), str(b), "-o", str(self.work / "model.npz"),
                                              "--blend", str(self.mount / "model.blend")], mention="model.blend")
            yield Case("disk full", "register", ["register", str(self.good_scan("for_disk")), "--reference",
                                                 str(REFERENCE), "-o", str(self.mount / "out"), "--no-texture"],
                       mention="disk full writing")

    def success_cases(self):
        bom = self.good_scan("bom_landmarks", "chen_neutral", landmarks=False)
        (self.scans / "bom_landmarks.landmarks.json").write_bytes(
            b"\xef\xbb\xbf" + (SCANS / "chen_neutral.landmarks.json").read_bytes())
        yield Case("success", "utf8_bom_landmarks", self.register([bom], "bom"), expect="ok",
                   check=lambda: _registered(self.out("bom"), "bom_landmarks"))
        nan = self.scans / "nan_origin.ply"
        _nan_scan(nan)
        yield Case("success", "nan_origin_vertices", self.register([nan], "nan"), expect="ok",
                   check=lambda: _registered(self.out("nan"), "nan_origin", warning="dropped"))
        folder = self.folder("blend")
        a, b = self.work / "build" / "a.obj", self.work / "build" / "b.obj"
        yield Case("success", "blend_no_backup", ["build-model", str(a), str(b), "-o", str(folder / "m.npz"),
                                                  "--blend", str(folder / "m.blend")], expect="ok",
                   check=lambda: _only(folder, ["m.blend", "m.npz"]))
        ngon = self.folder("ngon") / "ngon.obj"
        ngon.write_text("v 0 0 0\nv 2 0 0\nv 3 1 0\nv 1 3 0\nv -1 1 0\nf 1 2 3 4 5\n")
        (ngon.parent / "missing.json").write_text("[0]")
        missing = ngon.parent / "missing.json"
        yield Case("success", "ngon_fill_holes", ["fill-holes", str(ngon), "--missing", str(missing),
                                                  "--method", "laplace", "-o", str(ngon.parent / "out.obj")],
                   expect="ok", check=lambda: _only(ngon.parent, ["missing.json", "ngon.obj", "out.obj"]))
        same = self.folder("same_folder")
        shutil.copy(SCANS / "anna_smile.ply", same / "a.ply")
        shutil.copy(SCANS / "anna_smile.landmarks.json", same / "a.landmarks.json")
        command = ["register", str(same), "--reference", str(REFERENCE), "-o", str(same), "--no-texture"]
        yield Case("success", "output_is_input_folder", command, expect="ok",
                   check=lambda: _registered(same, "a"))
        yield Case("success", "output_is_input_folder_rerun", command, expect="ok",
                   check=lambda: _registered(same, "a"))
        collide = self.folder("collision")
        for stem in ("a b", "a_b"):
            shutil.copy(SCANS / "ben_neutral.ply", collide / f"{stem}.ply")
            shutil.copy(SCANS / "ben_neutral.landmarks.json", collide / f"{stem}.landmarks.json")
        yield Case("success", "name_collision", ["register", str(collide), "--reference", str(REFERENCE), "-o",
                                                 str(self.out("collision")), "--no-texture"], expect="ok",
                   check=lambda: _count(self.out("collision"), "*_registered.json", 2))

    def mount_small_disk(self):
        """Mount a 3 MB ext4 file system with ~40 kB free on ``work/disk``; False if impossible."""
        image, mount = self.work / "disk.img", self.folder("disk")
        with open(image, "wb") as file:
            file.truncate(3 * 1024 * 1024)
        if os.geteuid() != 0 or subprocess.run(["mkfs.ext4", "-q", str(image)], capture_output=True).returncode \
                or subprocess.run(["mount", "-o", "loop", str(image), str(mount)], capture_output=True).returncode:
            return False
        self.mount = mount
        with open(mount / "filler", "wb") as filler:
            filler.write(b"\0" * max(shutil.disk_usage(mount).free - 40_000, 0))
        return True

    def unmount(self):
        if self.mount is not None:
            subprocess.run(["umount", str(self.mount)], check=False)


def _npy_header(descr, shape):
    header = f"{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape!r}, }}".encode()
    header += b" " * (117 - len(header)) + b"\n"
    return b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header


def _nan_scan(path, fraction=0.002):
    """anna_smile with ``fraction`` of its vertices NaN, by rewriting the binary PLY's rows."""
    data = (SCANS / "anna_smile.ply").read_bytes()
    start = data.index(b"end_header\n") + len(b"end_header\n")
    count = int(data.split(b"element vertex ")[1].split()[0])
    vertices = np.frombuffer(data, dtype="<f4", count=3 * count, offset=start).reshape(-1, 3).copy()
    vertices[np.random.default_rng(1).choice(count, int(fraction * count), replace=False)] = np.nan
    path.write_bytes(data[:start] + vertices.tobytes() + data[start + vertices.nbytes:])
    shutil.copy(SCANS / "anna_smile.landmarks.json", path.with_suffix(".landmarks.json"))


def _registered(out, name, warning=None):
    summary = out / f"{name}_registered.json"
    if not summary.is_file() or not (out / f"{name}_registered.obj").is_file():
        return f"no registration of {name}"
    info = json.loads(summary.read_text())
    if not info["median_distance_reference_units"] < 1.0:
        return f"median distance {info['median_distance_reference_units']}"
    if warning and not any(warning in text for text in info["warnings"]):
        return f"no warning {warning!r} in the summary"
    return ""


def _only(folder, names):
    found = sorted(p.name for p in folder.iterdir())
    return "" if found == names else f"files {found}, expected {names}"


def _count(folder, pattern, count):
    found = len(list(Path(folder).glob(pattern))) if Path(folder).is_dir() else 0
    return "" if found == count else f"{found} {pattern}, expected {count}"


OUTPUT_NAMES = ("_registered.", "out.obj", "m.npz", "m.blend", "model.npz", "fit.json")
"""File names (parts) the cases write: changes to them are not changes to the inputs."""


def snapshot(work):
    """``{path: digest}`` of every input file under ``work`` (FIFOs and devices by their type);
    the outputs (``out/``, the small disk, :data:`OUTPUT_NAMES`) are left out."""
    digests = {}
    for path in sorted(Path(work).rglob("*")):
        relative = path.relative_to(work)
        if relative.parts[0] in ("out", "disk", "disk.img") or any(part in path.name for part in OUTPUT_NAMES):
            continue
        if path.is_symlink() or not (path.is_file() or path.is_dir()):
            digests[str(relative)] = "special"
        elif path.is_file():
            digests[str(relative)] = hashlib.sha256(path.read_bytes()).hexdigest()
    return digests


def leftovers(folders):
    """Temporary files and incomplete outputs left in ``folders``."""
    from facemorph_addon.files.meshes import MeshFileError, check_mesh_file

    problems = []
    for folder in folders:
        if not Path(folder).is_dir():
            continue
        for path in Path(folder).rglob("*"):
            if ".partial." in path.name:
                problems.append(f"temporary file {path.name}")
            elif path.name.endswith("_registered.obj"):
                if not path.with_suffix(".json").is_file():
                    problems.append(f"{path.name} without its summary")
                try:
                    check_mesh_file(path)
                except MeshFileError as error:
                    problems.append(str(error))
    return problems


def run_case(case, env, battery):
    """Run one case; return ``(outcome, detail, seconds)``; outcome is one of COUNTS[1:] or "ok"."""
    before = snapshot(battery.work)
    kept = {str(path): path.read_bytes() for path in case.keep}
    started = time.perf_counter()
    try:
        result = subprocess.run([sys.executable, "-m", "facemorph_cli", *case.args], cwd=ROOT, env=env,
                                capture_output=True, text=True, timeout=TIME_LIMIT, errors="replace")
    except subprocess.TimeoutExpired:
        return "hangs", f"still running after {TIME_LIMIT:.0f} s", time.perf_counter() - started
    seconds = time.perf_counter() - started
    text = result.stdout + result.stderr
    output_dirs = [battery.work / "out", battery.mount] if battery.mount else [battery.work / "out"]
    if result.returncode < 0 or result.returncode >= 128:
        return "crashes", f"exit {result.returncode}", seconds
    if "Traceback (most recent call last)" in text:
        return "tracebacks", _last_line(result.stderr), seconds
    if any(Path(path).read_bytes() != data if Path(path).is_file() else True for path, data in kept.items()):
        return "data_loss", "an existing output changed", seconds
    after = snapshot(battery.work)
    if after != before:
        changed = sorted(path for path in set(before) | set(after) if before.get(path) != after.get(path))
        return "inputs_modified", ", ".join(changed)[:160], seconds
    problems = leftovers([d for d in output_dirs if d is not None])
    if problems:
        return "partial_files", problems[0][:160], seconds
    wanted = {"fail": 1, "usage": 2, "ok": 0}[case.expect]
    if result.returncode != wanted:
        return "silent_wrong", f"exit {result.returncode}, expected {wanted}: {_last_line(text)}", seconds
    if case.expect == "ok":
        problem = case.check() if case.check else ""
        return ("silent_wrong", problem, seconds) if problem else ("ok", "", seconds)
    if case.mention and case.mention not in text:
        return "silent_wrong", f"no {case.mention!r} in: {_last_line(text)}", seconds
    return "clear_errors", _last_line(text), seconds


def _last_line(text):
    lines = [line for line in text.strip().splitlines() if line.strip()]
    return lines[-1][:200] if lines else ""


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a small subset of the cases (no registrations)")
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT))
    env = dict(os.environ, OPENBLAS_NUM_THREADS=os.environ.get("OPENBLAS_NUM_THREADS", "1"))
    with tempfile.TemporaryDirectory(prefix="facemorph-robustness-") as work:
        battery = Battery(work, args.quick)
        try:
            cases = battery.cases()
            results = []
            for number, case in enumerate(cases, start=1):
                outcome, detail, seconds = run_case(case, env, battery)
                results.append((case, outcome, detail, seconds))
                print(f"[{number}/{len(cases)}] {case.group}: {case.name}: {outcome} ({seconds:.1f} s)",
                      file=sys.stderr, flush=True)
        finally:
            battery.unmount()
    report(results)


def report(results):
    """Print the table of cases that went wrong, the counts per group and the JSON line."""
    print(f"{'group':<16} {'case':<30} {'outcome':<16} detail")
    for case, outcome, detail, _ in results:
        if outcome not in ("clear_errors", "ok"):
            print(f"{case.group:<16} {case.name:<30} {outcome:<16} {detail}")
    print()
    groups = sorted({case.group for case, _, _, _ in results})
    print(f"{'group':<16} {'cases':>6} {'clear':>6} {'ok':>4} {'wrong':>6}")
    for group in groups:
        outcomes = [outcome for case, outcome, _, _ in results if case.group == group]
        wrong = sum(outcome not in ("clear_errors", "ok") for outcome in outcomes)
        print(f"{group:<16} {len(outcomes):>6} {outcomes.count('clear_errors'):>6} {outcomes.count('ok'):>4} "
              f"{wrong:>6}")
    counts = {key: sum(outcome == key for _, outcome, _, _ in results) for key in COUNTS[1:]}
    counts = {"cases": len(results), **counts,
              "seconds": round(sum(seconds for _, _, _, seconds in results), 1)}
    print(json.dumps(counts))


if __name__ == "__main__":
    main()
