"""`register --scheduler` and `--jobs`: a real Dask scheduler and two real `dask worker`
processes on 127.0.0.1 register the sample scans as one process does (the same vertices,
the same texture of the scan with colour, registered on its worker), the workers writing
each scan's outputs (only the outcome comes back; a write that fails fails that scan only),
sending each scan's task small and the shared work once, with the workers answering the scheduler while they
register (Dask's worker-ttl does not cap a scan's time); `--jobs` workers run one BLAS
thread, glibc's own malloc tuning and no stack sampler; a worker killed by its PID
mid-batch loses no scan and doubles none; a killed coordinator resumes."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from skimage.io import imread

from distributed.metrics import time as scheduler_time

import facemorph_cli
from tools.dask_processes import DaskProcesses

SAMPLES = facemorph_cli.ROOT / "samples"
REFERENCE = SAMPLES / "reference" / "reference.json"
SCANS = ("anna_neutral", "ben_neutral", "anna_smile")
WAIT_SECONDS = 600
"""Upper bound of one batch of these scans on a loaded machine."""


COLOURED = "anna_smile"
"""The scan given vertex colours (the samples have none), so that its texture is registered."""


def with_vertex_colours(source, target):
    """Copy a binary PLY of float xyz vertices and triangles, adding a smooth RGB pattern."""
    data = source.read_bytes()
    header, body = data.split(b"end_header\n", 1)
    lines = header.decode().splitlines()
    count = {line.split()[1]: int(line.split()[2]) for line in lines if line.startswith("element")}
    vertices = np.frombuffer(body, "<f4", count["vertex"] * 3).reshape(-1, 3)
    faces = np.frombuffer(body, np.dtype([("n", "u1"), ("v", "<u4", 3)]), count["face"], offset=vertices.nbytes)
    assert (faces["n"] == 3).all()
    span = np.ptp(vertices, axis=0).max()
    colours = (255 * (0.5 + 0.4 * np.sin(12 * vertices / span + np.array([0.0, 1.0, 2.0])))).astype(np.uint8)
    vertex = np.empty(len(vertices), np.dtype([("xyz", "<f4", 3), ("rgb", "u1", 3)]))
    vertex["xyz"], vertex["rgb"] = vertices, colours
    new_header = "\n".join(lines[:lines.index("property float z") + 1]
                           + ["property uchar red", "property uchar green", "property uchar blue"]
                           + lines[lines.index("property float z") + 1:]) + "\nend_header\n"
    target.write_bytes(new_header.encode() + vertex.tobytes() + faces.tobytes())


@pytest.fixture(scope="module")
def scans(tmp_path_factory):
    """A folder with three sample scans (one with vertex colours) and their landmarks."""
    folder = tmp_path_factory.mktemp("scans")
    for name in SCANS:
        shutil.copy(SAMPLES / "scans" / f"{name}.landmarks.json", folder / f"{name}.landmarks.json")
        if name == COLOURED:
            with_vertex_colours(SAMPLES / "scans" / f"{name}.ply", folder / f"{name}.ply")
        else:
            shutil.copy(SAMPLES / "scans" / f"{name}.ply", folder / f"{name}.ply")
    return folder


def register_command(scans, out, *extra):
    return ["register", str(scans), "--reference", str(REFERENCE), "-o", str(out), *extra]


def cli_process(args):
    """``(command, environment)`` of a ``facemorph_cli`` process on this session's installed
    extension with single-threaded BLAS, as Dask runs its workers: the registration's last
    bits, and through its thresholds up to 0.2 mm at single vertices, depend on the BLAS
    thread count."""
    user = os.environ["BLENDER_USER_RESOURCES"]
    (facemorph_cli.Path(user) / facemorph_cli.FINGERPRINT_FILE).write_text(facemorph_cli.extension_fingerprint())
    env = dict(os.environ, FACEMORPH_BLENDER_USER=user, OPENBLAS_NUM_THREADS="1")
    return [sys.executable, "-m", "facemorph_cli", *args], env


@pytest.fixture(scope="module")
def serial_outputs(facemorph, scans, tmp_path_factory):
    """The output folder of the batch registered by one process (single-threaded BLAS)."""
    out = tmp_path_factory.mktemp("serial")
    command, env = cli_process(register_command(scans, out))
    result = subprocess.run(command, cwd=facemorph_cli.ROOT, env=env, capture_output=True, text=True,
                            timeout=WAIT_SECONDS)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    return out


@pytest.fixture
def cluster(facemorph, tmp_path):
    """A ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1 (stopped after), on
    this session's installed extension (not on the one a ``$FACEMORPH_BLENDER_USER`` of the
    shell names)."""
    environment = {"OPENBLAS_NUM_THREADS": "1", "FACEMORPH_BLENDER_USER": os.environ["BLENDER_USER_RESOURCES"]}
    with DaskProcesses(workers=2, log_dir=tmp_path / "dask", environment=environment) as processes:
        yield processes


def registered_shapes(out):
    """``{scan: model_vertices (n, 3)}`` of every finished scan in an output folder."""
    shapes = {}
    for summary in out.glob("*_registered.json"):
        name = json.loads(summary.read_text())["scan"]
        with np.load(summary.with_suffix(".npz")) as data:
            shapes[name] = data["model_vertices"]
    return shapes


def assert_same_registrations(out, expected_out):
    """The same scans with the same registered vertices (within 1e-9 of the head's size)."""
    shapes, expected = registered_shapes(out), registered_shapes(expected_out)
    assert sorted(shapes) == sorted(SCANS) == sorted(expected)
    size = np.ptp(np.concatenate(list(expected.values())), axis=0).max()
    for name in SCANS:
        np.testing.assert_allclose(shapes[name], expected[name], rtol=0, atol=1e-9 * size, err_msg=name)


def obj_vertices(path):
    """The ``v`` lines of an OBJ file, (n, 3)."""
    lines = [line.split()[1:4] for line in path.read_text().splitlines() if line.startswith("v ")]
    return np.array(lines, dtype=float)


def assert_same_meshes(out, expected_out):
    """The same registered OBJ files (vertices within 1e-9 of the head's size, the same faces and UVs)."""
    for name in SCANS:
        path, expected = out / f"{name}_registered.obj", expected_out / f"{name}_registered.obj"
        vertices, expected_vertices = obj_vertices(path), obj_vertices(expected)
        size = np.ptp(expected_vertices, axis=0).max()
        np.testing.assert_allclose(vertices, expected_vertices, rtol=0, atol=1e-9 * size, err_msg=name)
        others = [[line for line in p.read_text().splitlines() if not line.startswith(("v ", "#", "o "))]
                  for p in (path, expected)]
        assert others[0] == others[1], name


def assert_same_texture(out, expected_out):
    """The coloured scan's registered texture, pixel for pixel, and no other."""
    pictures = [p.name for p in out.glob("*_registered.png")]
    assert pictures == [p.name for p in expected_out.glob("*_registered.png")] == [f"{COLOURED}_registered.png"]
    np.testing.assert_array_equal(imread(out / pictures[0]), imread(expected_out / pictures[0]))


def assert_each_scan_once(out, stdout):
    """One set of outputs per scan, no temporary file, one summary row per scan."""
    assert [p.name for p in out.iterdir() if ".partial" in p.name] == []
    for suffix in (".obj", ".npz", ".json"):
        assert len(list(out.glob(f"*_registered{suffix}"))) == len(SCANS)
    table = stdout[stdout.rindex("scan "):]
    for name in SCANS:
        assert sum(line.split()[0] == name for line in table.splitlines() if line.split()) == 1


def when_first_scan_is_done(out, action):
    """Run ``action()`` in a thread as soon as the first summary appears in ``out``."""
    def watch():
        deadline = time.monotonic() + WAIT_SECONDS
        while not list(out.glob("*_registered.json")) and time.monotonic() < deadline:
            time.sleep(0.1)
        action()
    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread


def longest_worker_silence(address, action):
    """``(action(), seconds)``: the longest time the scheduler at ``address`` heard nothing
    from a worker that had a task, while ``action`` ran (sampled every 0.2 s).

    A worker that registered its scans in its event loop's thread sends no heartbeat for a
    whole scan, and a scan that outlasts ``distributed.scheduler.worker-ttl`` gets it removed.
    """
    from distributed import Client

    def silence(dask_scheduler):
        now = scheduler_time()
        return max((now - worker.last_seen for worker in dask_scheduler.workers.values() if worker.processing),
                   default=0.0)

    longest, done = [0.0], threading.Event()

    def watch():
        with Client(address, timeout="30s") as client:
            while not done.is_set():
                longest[0] = max(longest[0], client.run_on_scheduler(silence))
                time.sleep(0.2)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    try:
        result = action()
    finally:
        done.set()
        thread.join(60)
    return result, longest[0]


def traffic(stdout):
    """``(bytes out, bytes back)`` per task and the bytes sent to each worker once, from the
    coordinator's last Dask line."""
    found = re.search(r"per task (\d+) bytes out, (\d+) bytes back; (\d+) bytes to each worker once", stdout)
    assert found, stdout[-2000:]
    return tuple(int(number) for number in found.groups())


def test_two_dask_workers_register_as_one_process_does(facemorph, cluster, scans, serial_outputs,
                                                       tmp_path, capsys):
    out = tmp_path / "dask"
    code, silence = longest_worker_silence(cluster.address, lambda: facemorph.operators.cli.main.main(
        register_command(scans, out, "--scheduler", cluster.address)))
    assert code == 0
    stdout = capsys.readouterr().out
    assert_same_registrations(out, serial_outputs)
    assert_same_meshes(out, serial_outputs)
    assert_same_texture(out, serial_outputs)
    assert_each_scan_once(out, stdout)
    assert "of 2 workers busy" in stdout
    scan_seconds = min(json.loads(p.read_text())["seconds"] for p in out.glob("*_registered.json"))
    assert silence < 0.5 * scan_seconds, (silence, scan_seconds)
    out_bytes, back_bytes, once = traffic(stdout)
    assert out_bytes < 10_000 and once > 1_000_000
    # the workers wrote the outputs: neither the texture (3 MB) nor the registered shapes came back
    assert back_bytes < 50_000 < imread(out / f"{COLOURED}_registered.png").nbytes


def test_a_write_that_fails_on_a_worker_fails_that_scan_only(facemorph, cluster, scans, serial_outputs,
                                                            tmp_path, capsys):
    out = tmp_path / "unwritable"
    (out / "ben_neutral_registered.obj").mkdir(parents=True)  # where its mesh goes: a folder
    code = facemorph.operators.cli.main.main(register_command(scans, out, "--scheduler", cluster.address,
                                                              "--no-texture"))
    assert code == 1
    stdout = capsys.readouterr().out
    failed = [line for line in stdout.splitlines() if line.startswith("ben_neutral ")]
    assert len(failed) == 1 and " failed " in failed[0], stdout[-2000:]
    assert "writing its results: " in failed[0] and "ben_neutral_registered.obj" in failed[0]
    assert "3 scans: 2 registered, 0 already done, 1 failed" in stdout
    assert sorted(p.name for p in out.glob("*_registered.json")) == [
        "anna_neutral_registered.json", "anna_smile_registered.json"]
    assert [p.name for p in out.iterdir() if ".partial" in p.name] == []
    assert list((out / "ben_neutral_registered.obj").iterdir()) == []


def test_jobs_2_registers_as_one_process_does(facemorph, scans, serial_outputs, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("FACEMORPH_BLENDER_USER", os.environ["BLENDER_USER_RESOURCES"])  # for the local workers
    out = tmp_path / "jobs2"
    assert facemorph.operators.cli.main.main(register_command(scans, out, "--jobs", "2", "--no-texture")) == 0
    stdout = capsys.readouterr().out
    assert_same_registrations(out, serial_outputs)
    assert_each_scan_once(out, stdout)
    out_bytes, back_bytes, once = traffic(stdout)
    assert out_bytes < 10_000 and back_bytes < 50_000 and once > 1_000_000


def test_jobs_workers_run_one_blas_thread_and_glibcs_own_malloc_tuning(facemorph, monkeypatch):
    """Dask's nanny starts workers with ``MALLOC_TRIM_THRESHOLD_=65536`` unless told
    otherwise, which makes every large numpy array a fresh mmap (35% more CPU per scan),
    and every worker samples its threads' stacks for the dashboard unless told otherwise."""
    monkeypatch.setenv("FACEMORPH_BLENDER_USER", os.environ["BLENDER_USER_RESOURCES"])
    for name in ("MALLOC_TRIM_THRESHOLD_", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
        monkeypatch.delenv(name, raising=False)
    names = ("MALLOC_TRIM_THRESHOLD_", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")
    with facemorph.operators.cli.cluster.dask_executor(jobs=2) as executor:
        found = executor.client.run(lambda: {name: os.environ.get(name) for name in names})
        profiling = executor.client.run(lambda dask_worker: "profile" in dask_worker.periodic_callbacks)
    assert list(found.values()) == [{"MALLOC_TRIM_THRESHOLD_": None, "OPENBLAS_NUM_THREADS": "1",
                                     "OMP_NUM_THREADS": "1"}] * 2
    assert list(profiling.values()) == [False, False]  # Dask's stack sampler: 10-17% of a scan's CPU
    assert "MALLOC_TRIM_THRESHOLD_" not in os.environ  # nor set in the coordinator, for its later children


def test_a_worker_killed_mid_batch_loses_no_scan_and_doubles_none(facemorph, cluster, scans,
                                                                  serial_outputs, tmp_path, capsys):
    out = tmp_path / "killed_worker"
    victim = cluster.worker_pids[0]
    watcher = when_first_scan_is_done(out, lambda: cluster.kill_worker(victim))
    assert facemorph.operators.cli.main.main(register_command(scans, out, "--scheduler", cluster.address)) == 0
    watcher.join(WAIT_SECONDS)
    assert victim not in cluster.worker_pids and len(cluster.worker_pids) == 1
    assert_same_registrations(out, serial_outputs)
    assert_each_scan_once(out, capsys.readouterr().out)


def test_a_killed_coordinator_resumes_without_redoing_finished_scans(facemorph, cluster, scans,
                                                                     serial_outputs, tmp_path):
    out = tmp_path / "killed_coordinator"
    command, env = cli_process(register_command(scans, out, "--scheduler", cluster.address))
    coordinator = subprocess.Popen(command, cwd=facemorph_cli.ROOT, env=env, stdout=subprocess.DEVNULL,
                                   stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + WAIT_SECONDS
        while not list(out.glob("*_registered.json")) and time.monotonic() < deadline:
            assert coordinator.poll() is None, "the coordinator ended before its first scan"
            time.sleep(0.1)
    finally:
        coordinator.send_signal(signal.SIGKILL)
        coordinator.wait()
    finished = {p.name: p.stat().st_mtime_ns for p in out.glob("*_registered.json")}
    assert 1 <= len(finished) < len(SCANS)
    result = subprocess.run(command, cwd=facemorph_cli.ROOT, env=env, capture_output=True, text=True,
                            timeout=WAIT_SECONDS)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert {name: (out / name).stat().st_mtime_ns for name in finished} == finished
    assert result.stdout.count(": skipped") >= len(finished)
    assert_same_registrations(out, serial_outputs)
    assert_each_scan_once(out, result.stdout)
