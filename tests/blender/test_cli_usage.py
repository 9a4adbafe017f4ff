"""The command line as a fresh user meets it: bad usage is refused before any work with a
message naming the option and the path (exit 2), every option has help, and the
developer script runs the CLI where it is called."""

import argparse
import json
import os
import shutil
import subprocess

import pytest

import facemorph_cli

SAMPLES = facemorph_cli.ROOT / "samples"
REFERENCE = SAMPLES / "reference" / "reference.json"
HEAD, HEAD_OPEN = SAMPLES / "reference" / "head_closed.obj", SAMPLES / "reference" / "head_open.obj"
SCAN = SAMPLES / "scans" / "anna_smile.ply"
DEV = facemorph_cli.ROOT / "dev"


@pytest.fixture(autouse=True)
def empty_scene_afterwards(facemorph):
    """Commands run in this process leave their imported objects behind."""
    yield
    facemorph.operators.data.scene.empty_scene()


def run_dev(*args, cwd):
    return subprocess.run(["bash", str(DEV), *map(str, args)], cwd=cwd, capture_output=True, text=True,
                          env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))


def test_dev_help_is_the_header_and_an_unknown_command_is_refused(tmp_path):
    shown = run_dev("help", cwd=tmp_path)
    assert shown.returncode == 0 and shown.stdout.startswith("facemorph developer commands")
    assert "set -euo" not in shown.stdout and "cd " not in shown.stdout
    assert "  cli ARGS..." in shown.stdout
    typo = run_dev("hlep", cwd=tmp_path)
    assert typo.returncode == 2
    assert typo.stderr.startswith("dev: unknown command 'hlep'\n") and shown.stdout in typo.stderr


def test_dev_cli_resolves_relative_paths_in_the_callers_directory(tmp_path):
    shutil.copy(HEAD, tmp_path / "a.obj")
    shutil.copy(HEAD_OPEN, tmp_path / "b.obj")
    done = run_dev("cli", "build-model", "a.obj", "b.obj", "-o", "m.npz", cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert (tmp_path / "m.npz").is_file() and not (facemorph_cli.ROOT / "m.npz").exists()


def outputs(tmp_path):
    """A command per subcommand whose output is ``{OUT}``, all else valid."""
    (tmp_path / "missing.json").write_text("[0]")
    return {"register": ["register", SCAN, "--reference", REFERENCE, "-o", "{OUT}"],
            "detect-landmarks": ["detect-landmarks", SCAN, "--reference", REFERENCE, "-o", "{OUT}"],
            "demo": ["demo", "-o", "{OUT}"],
            "make-samples": ["make-samples", "-o", "{OUT}"],
            "build-model": ["build-model", HEAD, HEAD_OPEN, "-o", "{FILE}"],
            "build-model --blend": ["build-model", HEAD, HEAD_OPEN, "-o", tmp_path / "m.npz", "--blend", "{FILE}"],
            "fit": ["fit", HEAD, "--model", HEAD, "-o", "{FILE}"],
            "import-model": ["import-model", "--ict", tmp_path, "-o", "{FILE}"],
            "fill-holes": ["fill-holes", HEAD, "--missing", tmp_path / "missing.json", "--method", "laplace",
                           "-o", "{FILE}"],
            "make-prior": ["make-prior", "--ict", tmp_path, "-o", "{FILE}"],
            "identify": ["identify", "--model", HEAD, "--gallery", HEAD, "--probes", HEAD_OPEN, "-o", "{FILE}"],
            "transfer-model": ["transfer-model", "--reference", REFERENCE, "-o", "{FILE}"]}


FOLDER_COMMANDS = ("register", "detect-landmarks", "demo", "make-samples")


FILE_COMMANDS = ("build-model", "build-model --blend", "fit", "import-model", "fill-holes", "make-prior",
                 "transfer-model", "identify")


@pytest.mark.parametrize("command, target", [
    *[(command, target) for command in FOLDER_COMMANDS + FILE_COMMANDS
      for target in ("/sys/facemorph_out", "/proc/facemorph_out", "/dev/null")],
    *[(command, "{tmp}") for command in FILE_COMMANDS]])
def test_every_output_is_checked_before_any_work(cli, tmp_path, capsys, command, target):
    is_folder = command in FOLDER_COMMANDS
    target = target.format(tmp=tmp_path)
    hint = f" (in '{os.path.dirname(target)}')" if is_folder else ""
    problem = {"/sys/facemorph_out": f"cannot be written{hint}: permission denied",
               "/proc/facemorph_out": f"cannot be written{hint}: no such file or directory",
               "/dev/null": "is not a folder" if is_folder else "is not a regular file",
               str(tmp_path): "is a folder: name a file in it"}[target]
    argv = [str(a).replace("{OUT}", target).replace("{FILE}", target) for a in outputs(tmp_path)[command]]
    assert cli(*argv) == 2
    captured = capsys.readouterr()
    option = "--blend" if "--blend" in command else "-o/--output"
    kind = "folder" if is_folder else "file"
    assert f"argument {option}: output {kind} '{target}' {problem}" in captured.err, captured.err
    assert f"usage: blender -c facemorph {command.split()[0]}" in captured.err
    assert captured.out == "" and not (tmp_path / "m.npz").exists()


def two_persons(folder):
    """Two neutral faces, ``a.obj`` and ``b.obj``, in ``folder``."""
    shutil.copy(HEAD, folder / "a.obj")
    shutil.copy(HEAD_OPEN, folder / "b.obj")
    return folder / "a.obj", folder / "b.obj"


def test_a_late_write_failure_names_the_file_not_its_temporary(cli, tmp_path, capsys, monkeypatch, facemorph):
    """The output's folder turns read-only after the check: the message names the model file
    and says why in words."""
    a, b = two_persons(tmp_path)
    atomic = facemorph.facemorph_addon.files.atomic

    def read_only(*args, **kwargs):
        raise OSError(30, "Read-only file system", str(tmp_path / ".m.pid1@host.x.partial.npz"))
    monkeypatch.setattr(atomic.tempfile, "mkstemp", read_only)
    assert cli("build-model", a, b, "-o", tmp_path / "m.npz") == 1
    error = capsys.readouterr().err
    assert f"error: cannot write '{tmp_path / 'm.npz'}': read-only file system" in error, error
    assert "partial" not in error and "Errno" not in error


def test_detect_landmarks_on_a_folder_without_scans_says_so(cli, tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert cli("detect-landmarks", tmp_path / "empty", "--reference", REFERENCE, "-o", tmp_path / "marks") == 1
    assert f"error: no .ply or .obj scan files in '{tmp_path / 'empty'}'" in capsys.readouterr().err
    assert not (tmp_path / "marks").exists()


def reference_copy(tmp_path):
    """The sample reference folder copied into ``tmp_path``; returns its reference file."""
    shutil.copytree(SAMPLES / "reference", tmp_path / "reference")
    return tmp_path / "reference" / "reference.json"


def test_detect_landmarks_uses_the_reference_s_prior_by_default_and_says_which(cli, tmp_path, capsys):
    reference = reference_copy(tmp_path)
    assert cli("detect-landmarks", SCAN, "--reference", reference, "-o", tmp_path / "none") == 0
    assert "model: none (no reference.prior.npz beside the reference" in capsys.readouterr().out
    prior = reference.with_suffix(".prior.npz")
    assert cli("build-model", *two_persons(tmp_path), "-o", prior) == 0
    capsys.readouterr()
    assert cli("detect-landmarks", SCAN, "--reference", reference, "-o", tmp_path / "marks") == 0
    assert f"model: {prior} (the reference's prior" in capsys.readouterr().out
    assert cli("detect-landmarks", SCAN, "--reference", reference, "--model", prior, "-o", tmp_path / "m2") == 0
    assert f"model: {prior}\n" in capsys.readouterr().out


@pytest.mark.parametrize("options, message", [
    (["--bootstrap-passes", "2"], "--bootstrap-passes: only with --bootstrap"),
    (["--no-texture", "--tsize", "512"], "--tsize: not with --no-texture"),
    (["--no-rec", "--expression-sigma", "0.5", "--fill-with-expression"],
     "--expression-sigma, --fill-with-expression: not with --no-rec"),
    (["--expression-sigma", "0", "--expression-fallback", "0.3"],
     "--expression-fallback: not with --expression-sigma 0"),
    (["--expression-fallback", "0", "--expression-fallback-landmarks", "0.2"],
     "--expression-fallback-landmarks: not with --expression-fallback 0"),
])
def test_register_refuses_options_it_would_ignore(cli, tmp_path, capsys, options, message):
    assert cli("register", SCAN, "--reference", REFERENCE, "-o", tmp_path / "out", *options) == 2
    captured = capsys.readouterr()
    assert f"register: error: {message}" in captured.err, captured.err
    assert captured.out == "" and not (tmp_path / "out").exists()


def test_a_typo_d_option_is_named_with_the_nearest_known_one(cli, tmp_path, capsys):
    assert cli("register", "--reference", REFERENCE, "--wsmoth", "0.3", "-o", tmp_path / "out", SCAN) == 2
    error = capsys.readouterr().err
    assert error.startswith("usage: blender -c facemorph register "), error
    assert error.endswith("register: error: unrecognized option: --wsmoth (did you mean --wsmooth?)\n"), error
    assert str(SCAN) not in error


@pytest.mark.parametrize("argv, message", [
    (["transfer-model", "--reference", REFERENCE, "--landmark-map", "nose_tip"],
     "argument --landmark-map: expects NAME=PRIOR_NAME, got 'nose_tip'"),
    (["register", SCAN, "--reference", "{tmp}/absent.json", "-o", "{tmp}/out"],
     "argument --reference: reference file '{tmp}/absent.json' does not exist"),
    (["detect-landmarks", SCAN, "--reference", REFERENCE, "--model", "{tmp}/absent.npz", "-o", "{tmp}/out"],
     "argument --model: model file '{tmp}/absent.npz' does not exist"),
    (["build-model", "--xp", "{tmp}/absent.ini", "-o", "{tmp}/m.npz"],
     "argument --xp: expression config '{tmp}/absent.ini' does not exist"),
    (["transfer-model", "--prior", "{tmp}/absent.npz", "--reference", REFERENCE],
     "argument --prior: prior '{tmp}/absent.npz' does not exist"),
    (["fill-holes", HEAD, "--missing", "{tmp}/absent.json", "--method", "laplace", "-o", "{tmp}/x.obj"],
     "argument --missing: missing-vertex file '{tmp}/absent.json' does not exist"),
])
def test_malformed_values_and_missing_inputs_are_bad_usage(cli, tmp_path, capsys, argv, message):
    assert cli(*[str(a).replace("{tmp}", str(tmp_path)) for a in argv]) == 2
    assert message.replace("{tmp}", str(tmp_path)) in capsys.readouterr().err


def test_a_missing_landmark_file_offers_automatic_landmarks(cli, tmp_path, capsys):
    shutil.copy(SCAN, tmp_path / "anna.ply")
    assert cli("register", tmp_path / "anna.ply", "--reference", REFERENCE, "-o", tmp_path / "out",
               "--no-texture") == 1
    out = capsys.readouterr().out
    assert (f"landmark file '{tmp_path / 'anna.landmarks.json'}' does not exist: pass --auto-landmarks"
            in out), out
    assert "detect-landmarks" in out


def test_fill_holes_names_the_model_it_needs_and_the_method_that_needs_none(cli, tmp_path, capsys):
    (tmp_path / "missing.json").write_text("[0]")
    base = ["fill-holes", HEAD, "--missing", tmp_path / "missing.json", "-o", tmp_path / "x.obj"]
    assert cli(*base) == 2
    assert "--method poisson needs --model MODEL" in capsys.readouterr().err
    assert cli(*base, "--method", "laplace", "--model", HEAD) == 2
    assert "--model: not with --method laplace" in capsys.readouterr().err
    assert cli("fill-holes", "--help") == 0
    assert "(default poisson;" in " ".join(capsys.readouterr().out.split())
    assert not (tmp_path / "x.obj").exists()


def test_every_argument_has_help_and_states_its_default(facemorph):
    parser = facemorph.operators.cli.main.build_parser()
    for name, command in parser.commands.items():
        for action in command._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            where = f"{name} {'/'.join(action.option_strings) or action.dest}"
            assert action.help, f"{where} has no help"
            if action.default not in (None, False, argparse.SUPPRESS) and not isinstance(action.default, bool):
                assert "default" in action.help, f"{where} does not state its default {action.default!r}"
            metavar = action.metavar or ""
            assert "_" not in metavar or "=" in metavar, f"{where} shows the internal metavar {metavar}"
        usage = command.format_usage()
        assert not any("_" in word and "=" not in word and word.strip("[]").isupper() for word in usage.split()), usage


@pytest.mark.parametrize("separated", ["b.obj, c.obj", "b.obj,c.obj", "b.obj  c.obj", "b.obj,\n    c.obj"])
def test_expression_config_lists_take_commas_and_whitespace(cli, tmp_path, capsys, separated):
    two_persons(tmp_path)
    shutil.copy(HEAD_OPEN, tmp_path / "c.obj")
    (tmp_path / "xp.ini").write_text(f"[p]\nneutral = a.obj\nxps = {separated}\n[q]\nneutral = b.obj\nxps = a.obj\n")
    assert cli("build-model", "--xp", tmp_path / "xp.ini", "-o", tmp_path / "m.npz") == 0, capsys.readouterr().err
    assert "reading 5 meshes" in capsys.readouterr().out


def test_register_prints_no_blender_chatter_and_done_scans_keep_their_figures(cli, tmp_path, capfd):
    shutil.copy(SCAN, tmp_path / "anna.ply")
    shutil.copy(SCAN.with_suffix(".landmarks.json"), tmp_path / "anna.landmarks.json")
    command = ["register", tmp_path / "anna.ply", "--reference", REFERENCE, "-o", tmp_path / "out", "--no-texture"]
    assert cli(*command) == 0
    first = capfd.readouterr().out
    assert "Writing to" not in first and "partial" not in first and "export of" not in first, first
    assert cli(*command) == 0
    again = capfd.readouterr().out
    summary = json.loads((tmp_path / "out" / "anna_registered.json").read_text())
    row = next(line for line in again.splitlines() if line.startswith("anna "))
    assert row.split()[1:5] == ["skipped", "0.0", f"{summary['median_distance_reference_units']:.4g}",
                                f"{summary['no_data_percent']:.1f}"], row
    assert "nan" not in row
