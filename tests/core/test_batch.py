"""The batch driver and its results folder: failures collected, resume by source and options,
the folder lock, only dead processes' temporaries deleted, stable output names, options
checked before any work."""

import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

from functools import partial

import numpy as np
import pytest
from skimage.io import imread

from facemorph_addon.files.atomic import atomic_path, this_host
from facemorph_addon.files.folder_lock import FolderLockedError, folder_lock, remove_stale_temporaries
from facemorph_addon.registration import batch
from facemorph_addon.registration.batch import BatchScan, register_batch
from facemorph_addon.registration.energy import EnergyOptions
from facemorph_addon.registration.options import RegistrationOptions, options_record
from facemorph_addon.registration.pipeline import Reference, register
from facemorph_addon.registration.results_folder import ResultsFolder, ResultsFolderError, output_names
from facemorph_addon.synthetic.reference_head import reference_head

FAST = RegistrationOptions(no_rec=True, color_rounds=0)


@pytest.fixture(scope="module")
def reference():
    head = reference_head()
    return Reference.from_mesh(head.vertices, head.faces, head.landmarks, head.regions["face"])


@pytest.fixture(scope="module")
def registered(reference):
    """One real registration (the reference onto itself, moved), reused by a stub ``register``."""
    moved = reference.vertices + np.array([1.0, 2.0, 3.0])
    landmarks = {key: moved[index] for key, index in reference.landmarks.items()}
    return register(moved, reference.faces, landmarks, reference, options=FAST)


@pytest.fixture
def stub_register(monkeypatch, registered):
    """``register`` replaced by one that returns the real result above and counts its calls."""
    calls = []

    def stub(*args, name, **kwargs):
        calls.append(name)
        return registered

    monkeypatch.setattr(batch, "register", stub)
    return calls


def scan(reference, name, fingerprint=None, load=None):
    landmarks = {key: reference.vertices[index] for key, index in reference.landmarks.items()}
    made = BatchScan.from_arrays(reference.vertices, reference.faces, landmarks, name=name)
    return BatchScan(name, load or made.load, fingerprint={"scan": fingerprint or name})


def failing(error):
    def load():
        raise error
    return load


def write_mesh(path, vertices, faces, uv, uv_faces):
    np.savetxt(path, vertices)


def folder_store(folder, reference, options=FAST, redo=False, write_texture=None):
    """A results folder writing meshes as plain text (the Blender layer writes OBJ)."""
    return ResultsFolder(folder, reference, {"registration": options_record(options)}, write_mesh,
                         write_texture, redo=redo)


IN_MAP = {"now": False}
"""Whether a :func:`pickling_map` is running its function (what a worker runs)."""

TEXTURE_CALLS = []
"""Where :func:`gradient_texture` was called: True inside a map's function."""


def gradient_texture(data, result):
    """A ``write_texture`` stub: a float texture from the scan's source, noting where it ran."""
    TEXTURE_CALLS.append(IN_MAP["now"])
    if data.source == "broken":
        raise RuntimeError("no texture")
    return np.linspace(0.0, 1.0, 16 * 16 * 3).reshape(16, 16, 3) * data.source["brightness"]


def scan_with_source(reference, name, source):
    """A scan whose data has ``source`` (what a texture is registered from)."""
    landmarks = {key: reference.vertices[index] for key, index in reference.landmarks.items()}
    return BatchScan(name, partial(batch.ScanData, reference.vertices, reference.faces, landmarks,
                                   source=source), fingerprint={"scan": name})


def loaded_with(template, scan):
    """A ``loader``: the scan's data, its landmarks from ``template`` (as detection would)."""
    data = scan.load()
    return batch.ScanData(data.vertices, data.faces, template["landmarks"], detected_landmarks=("all",))


def test_any_exception_of_one_scan_fails_that_scan_only(reference, stub_register):
    scans = [scan(reference, "boom", load=failing(RuntimeError("boom"))),
             scan(reference, "memory", load=failing(MemoryError())),
             scan(reference, "good")]
    seen = []
    done = register_batch(scans, reference, options=FAST, progress=lambda o, i, n: seen.append((o.name, i, n)))
    assert [o.status for o in done.outcomes] == ["failed", "failed", "ok"]
    assert done.outcomes[0].message == "RuntimeError: boom"
    assert done.outcomes[1].message.startswith("MemoryError")
    assert seen == [("boom", 0, 3), ("memory", 1, 3), ("good", 2, 3)]
    assert stub_register == ["good"]
    assert done.outcomes[2].shape.shape == reference.vertices.shape


def test_options_are_checked_before_any_scan_is_loaded(reference):
    loaded = []
    scans = [scan(reference, "never", load=lambda: loaded.append(1))]
    bad = [RegistrationOptions(energy=EnergyOptions(wsmooth=-1.0)), RegistrationOptions(norm_cos=5.0),
           RegistrationOptions(energy=EnergyOptions(fsm_low=float("nan"))),
           RegistrationOptions(energy=EnergyOptions(wsmooth=float("inf")))]
    for options in bad:
        with pytest.raises(ValueError, match="must be"):
            register_batch(scans, reference, options=options)
    assert loaded == []


def test_independent_scans_go_through_the_given_map(reference, stub_register):
    calls = []

    def recording_map(function, items):
        items = list(items)
        calls.append(len(items))
        return map(function, items)

    done = register_batch([scan(reference, "a"), scan(reference, "b")], reference, options=FAST,
                          map_scans=recording_map)
    assert calls == [2] and not done.failed


def pickling_map(sizes):
    """A ``map_scans`` that passes what a Dask executor sends through pickle: the function
    once, then each item and each result; ``sizes`` collects the results' byte counts."""
    def map_scans(function, items):
        function = pickle.loads(pickle.dumps(function))
        for item in items:
            IN_MAP["now"] = True
            try:
                pickled = pickle.dumps(function(pickle.loads(pickle.dumps(item))))
            finally:
                IN_MAP["now"] = False
            sizes.append(len(pickled))
            yield pickle.loads(pickled)
    return map_scans


def sent_sizes(sizes):
    """A ``map_scans`` like :func:`pickling_map` that records the pickled bytes sent: the
    function's (``sizes["function"]``) and each item's (``sizes["items"]``)."""
    def map_scans(function, items):
        sizes["function"] = len(pickle.dumps(function))
        items = list(items)
        sizes["items"] = [len(pickle.dumps(item)) for item in items]
        return pickling_map([])(function, items)
    return map_scans


def test_only_what_the_folder_writes_comes_back_and_it_writes_the_same(reference, stub_register, tmp_path):
    sizes, written = {}, {}
    for name, returned in (("everything", None), ("written_parts", True)):
        sizes[name] = []
        with folder_store(tmp_path / name, reference).open() as store:
            done = register_batch([scan(reference, "s")], reference, options=FAST, store=store, keep_results=True,
                                  map_scans=pickling_map(sizes[name]),
                                  returned=store.written_parts if returned else None)
        assert done.outcomes[0].status == "ok"
        written[name] = done.outcomes[0].result
        with np.load(tmp_path / name / "s_registered.npz") as arrays:
            written[name + ".npz"] = dict(arrays)
        summary = json.loads((tmp_path / name / "s_registered.json").read_text())
        written[name + ".json"] = {key: value for key, value in summary.items()
                                   if key not in ("seconds", "cpu_seconds")}
        written[name + ".obj"] = np.loadtxt(tmp_path / name / "s_registered.obj")
    assert written["everything.json"] == written["written_parts.json"]
    np.testing.assert_array_equal(written["everything.obj"], written["written_parts.obj"])
    assert sorted(written["everything.npz"]) == sorted(written["written_parts.npz"])
    for key, array in written["everything.npz"].items():
        np.testing.assert_array_equal(written["written_parts.npz"][key], array, err_msg=key)
    assert written["written_parts"].approximation is None and written["written_parts"].vertices is None
    assert written["everything"].approximation is not None
    assert sizes["written_parts"][0] < 0.5 * sizes["everything"][0]


TEXTURE_SOURCE = {"brightness": 0.5, "image": np.zeros((512, 512, 3))}
"""A scan's texture source of 512 x 512 x 3 doubles (what a task would carry)."""


def textured_batch(reference, folder, sizes, written_parts, write_where_registered=False):
    """The outcome of one scan with :data:`TEXTURE_SOURCE` registered into ``folder`` through
    a pickling map that appends the bytes of each task's result to ``sizes``."""
    TEXTURE_CALLS.clear()
    with folder_store(folder, reference, write_texture=gradient_texture).open() as store:
        done = register_batch([scan_with_source(reference, "s", TEXTURE_SOURCE)], reference, options=FAST,
                              store=store, map_scans=pickling_map(sizes),
                              returned=store.written_parts if written_parts else None,
                              write_where_registered=write_where_registered)
    return done.outcomes[0]


def test_textures_are_registered_where_the_scan_is_and_only_the_picture_comes_back(reference, stub_register,
                                                                                 tmp_path):
    sizes, pictures = {}, {}
    for name, returned in (("here", False), ("there", True)):
        sizes[name] = []
        assert textured_batch(reference, tmp_path / name, sizes[name], returned).status == "ok"
        assert TEXTURE_CALLS == [returned]
        pictures[name] = imread(tmp_path / name / "s_registered.png")
    np.testing.assert_array_equal(pictures["there"], pictures["here"])
    assert pictures["there"].max() == 128
    assert sizes["there"][0] < 0.25 * TEXTURE_SOURCE["image"].nbytes < sizes["here"][0]


def test_a_texture_that_fails_where_the_scan_is_fails_that_scan_only(reference, stub_register, tmp_path):
    scans = [scan_with_source(reference, "broken", "broken"),
             scan_with_source(reference, "fine", {"brightness": 1.0})]
    with folder_store(tmp_path / "out", reference, write_texture=gradient_texture).open() as store:
        done = register_batch(scans, reference, options=FAST, store=store, map_scans=pickling_map([]),
                              returned=store.written_parts)
    assert [o.status for o in done.outcomes] == ["failed", "ok"]
    assert done.outcomes[0].message == "after registering: RuntimeError: no texture"
    assert sorted(p.name for p in (tmp_path / "out").glob("*.png")) == ["fine_registered.png"]


def test_results_written_where_registered_equal_those_written_here_and_only_the_outcome_comes_back(
        reference, stub_register, tmp_path):
    sizes, written = {}, {}
    for name, where in (("here", False), ("there", True)):
        sizes[name] = []
        outcome = textured_batch(reference, tmp_path / name, sizes[name], True, write_where_registered=where)
        assert outcome.status == "ok" and TEXTURE_CALLS == [True]
        written[name] = {suffix: (tmp_path / name / f"s_registered{suffix}").read_bytes()
                         for suffix in (".obj", ".png")}
        with np.load(tmp_path / name / "s_registered.npz") as arrays:
            written[name][".npz"] = dict(arrays)
        summary = json.loads((tmp_path / name / "s_registered.json").read_text())
        written[name][".json"] = {key: value for key, value in summary.items() if key not in ("seconds", "cpu_seconds")}
        written[name]["shape"], written[name]["figures"] = outcome.shape, (outcome.median_distance,
                                                                           outcome.no_data_percent)
    assert written["there"][".obj"] == written["here"][".obj"] and written["there"][".png"] == written["here"][".png"]
    assert written["there"][".json"] == written["here"][".json"]
    for key, array in written["here"][".npz"].items():
        np.testing.assert_array_equal(written["there"][".npz"][key], array, err_msg=key)
    assert written["there"]["figures"] == written["here"]["figures"]
    assert written["there"]["shape"] is None and written["here"]["shape"].shape == reference.vertices.shape
    assert sizes["there"][0] < 2_000 < 100_000 < sizes["here"][0]


def test_a_write_failure_where_registered_fails_that_scan_only_and_bootstrapping_gets_the_shapes(
        reference, stub_register, tmp_path):
    out = tmp_path / "out"
    (out / "a_registered.obj").mkdir(parents=True)
    scans = [BatchScan(name, scan(reference, name).load, person=name, fingerprint={"scan": name})
             for name in ("a", "b")]
    with folder_store(out, reference).open() as store:
        done = register_batch(scans, reference, options=FAST, store=store, map_scans=pickling_map([]),
                              bootstrap=True, passes=2, grow_first_pass=False, write_where_registered=True)
    assert [(o.status, o.bootstrap_pass) for o in done.outcomes] == [("failed", 1), ("ok", 2)]
    assert done.outcomes[0].message.startswith("writing its results: ") and "a_registered" in done.outcomes[0].message
    assert done.outcomes[1].shape.shape == reference.vertices.shape
    assert stub_register == ["a", "b", "b"]
    assert sorted(p.name for p in out.iterdir()) == ["a_registered.obj"] + [f"b_registered{suffix}"
                                                                         for suffix in (".json", ".npz", ".obj")]


def test_the_loader_goes_with_the_pass_not_with_every_scan(reference, stub_register, tmp_path):
    landmarks = {key: reference.vertices[index] for key, index in reference.landmarks.items()}
    sizes = {}
    for weights in (10, 100_000):
        template = {"landmarks": landmarks, "weights": np.zeros(weights)}
        sizes[weights] = {}
        with folder_store(tmp_path / str(weights), reference).open() as store:
            done = register_batch([scan(reference, "a"), scan(reference, "b")], reference, options=FAST,
                                  store=store, map_scans=sent_sizes(sizes[weights]), returned=store.written_parts,
                                  loader=partial(loaded_with, template))
        assert [o.status for o in done.outcomes] == ["ok", "ok"]
        summary = json.loads((tmp_path / str(weights) / "a_registered.json").read_text())
        assert summary["detected_landmarks"] == ["all"]
    assert sizes[100_000]["items"] == sizes[10]["items"]
    assert sizes[100_000]["function"] - sizes[10]["function"] > 8 * 99_990


def test_a_folder_resumes_only_the_same_source_with_the_same_options(reference, stub_register, tmp_path):
    out = tmp_path / "out"
    with folder_store(out, reference).open() as store:
        first = register_batch([scan(reference, "s")], reference, options=FAST, store=store)
    assert first.outcomes[0].status == "ok"
    summary = json.loads((out / "s_registered.json").read_text())
    assert summary["source"] == {"scan": "s"} and summary["options"]["registration"]["no_rec"] is True
    assert np.loadtxt(out / "s_registered.obj").shape == reference.vertices.shape
    with folder_store(out, reference).open() as store:
        again = register_batch([scan(reference, "s")], reference, options=FAST, store=store)
        changed = register_batch([scan(reference, "s", fingerprint="another file")], reference,
                                 options=FAST, store=store)
    assert again.outcomes[0].status == "skipped"
    assert changed.outcomes[0].status == "ok"
    assert stub_register == ["s", "s"]
    other = RegistrationOptions(no_rec=True, color_rounds=0, energy=EnergyOptions(wsmooth=0.3))
    with pytest.raises(ResultsFolderError, match=r"other options \(s_registered.json: "
                                                  r"registration.energy.wsmooth: 0.5 -> 0.3\); pass --redo"):
        with folder_store(out, reference, other).open():
            pass
    with folder_store(out, reference, other, redo=True).open() as store:
        redone = register_batch([scan(reference, "s", fingerprint="another file")], reference,
                                options=other, store=store)
    assert redone.outcomes[0].status == "ok"
    assert sorted(p.name for p in out.iterdir()) == [f"s_registered{suffix}" for suffix in (".json", ".npz", ".obj")]


def test_a_store_that_cannot_write_fails_the_scan(reference, stub_register):
    class FullDisk:
        def finished(self, scan):
            return None

        def save(self, scan, data, result, outcome):
            raise OSError("No space left on device")

    done = register_batch([scan(reference, "s")], reference, options=FAST, store=FullDisk())
    assert done.outcomes[0].status == "failed"
    assert "No space left on device" in done.outcomes[0].message


LOCK_IN_CHILD = """
import sys
from facemorph_addon.files.folder_lock import FolderLockedError, folder_lock
try:
    with folder_lock(sys.argv[1]):
        print("locked")
except FolderLockedError as error:
    print(error)
"""


def test_a_locked_folder_names_the_process_that_holds_it(tmp_path):
    with folder_lock(tmp_path):
        child = subprocess.run([sys.executable, "-c", LOCK_IN_CHILD, str(tmp_path)], capture_output=True,
                               text=True, cwd=Path(batch.__file__).parents[2])
    assert f"in use by another facemorph batch (process {os.getpid()})" in child.stdout, child.stderr
    assert not (tmp_path / ".facemorph.lock").exists()


def dead_pid():
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_a_stale_lock_is_taken_over_and_reported(tmp_path):
    (tmp_path / ".facemorph.lock").write_text(f"{dead_pid()}\n")
    told = []
    with folder_lock(tmp_path, told.append):
        assert (tmp_path / ".facemorph.lock").read_text() == f"{os.getpid()}\n"
    assert len(told) == 1 and "ended" in told[0]


def test_only_dead_processes_temporaries_of_this_machine_are_deleted(tmp_path):
    dead, alive, host = dead_pid(), os.getppid(), this_host()
    with atomic_path(tmp_path / "x.obj") as temporary:
        assert f".pid{os.getpid()}@{host}." in temporary.name
    kept = [f".b.pid{alive}@{host}.x1y2z3.partial.obj", ".c.x1y2z3.partial.obj",
            f".d.pid{dead}@another-machine.x1y2z3.partial.obj"]  # a Dask worker's, elsewhere
    removed = [f".a.pid{dead}@{host}.x1y2z3.partial.obj", f".e.pid{dead}.x1y2z3.partial.npz"]
    for name in kept + removed:
        (tmp_path / name).write_text("")
    assert sorted(remove_stale_temporaries(tmp_path)) == removed
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(kept + ["x.obj"])


def test_output_names_are_stable_and_never_shared(tmp_path):
    first, _ = output_names([tmp_path / "a_b.ply"])
    names, notes = output_names([tmp_path / "a b.ply", tmp_path / "a_b.ply"])
    reordered, _ = output_names([tmp_path / "a_b.ply", tmp_path / "a b.ply"])
    assert first == ["a_b"] and names[1] == "a_b" and reordered == names[::-1]
    assert names[0].startswith("a_b-") and len(set(names)) == 2 and len(notes) == 1
    same_stem, notes = output_names([tmp_path / "x" / "s.ply", tmp_path / "y" / "s.ply"])
    assert len(set(same_stem)) == 2 and all(name.startswith("s-") for name in same_stem) and len(notes) == 2
    assert output_names([tmp_path / "...ply"])[0][0].startswith("scan")
    assert "/" not in output_names([tmp_path / "..%2f..%2fx.ply"])[0][0]
