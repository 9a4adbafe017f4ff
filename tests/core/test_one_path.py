"""One path for every job: the benchmarks, Register Scan and the command line reach the same core
driver and the same texture entry point."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
COMMAND_LINE = ROOT / "operators" / "cli" / "batch.py"
OPERATOR = ROOT / "operators" / "ops" / "registration.py"
BENCHMARKS = (ROOT / "benchmarks" / "registration.py", ROOT / "benchmarks" / "texture.py")


def calls_into(path, module, function):
    """Whether the file imports ``function`` from the core ``module`` and calls it."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    imported = any(isinstance(node, ast.ImportFrom) and (node.module or "").endswith(f"facemorph_addon.{module}")
                   and function in {alias.name for alias in node.names} for node in ast.walk(tree))
    called = any(isinstance(node, ast.Call) and getattr(node.func, "id", None) == function
                 for node in ast.walk(tree))
    return imported and called


def test_the_benchmarks_and_the_command_line_register_through_the_same_driver():
    for path in (*BENCHMARKS, COMMAND_LINE, OPERATOR):
        assert calls_into(path, "registration.batch", "register_batch"), path


def test_the_texture_benchmark_and_the_command_line_register_textures_through_the_same_entry_point():
    for path in (ROOT / "benchmarks" / "texture.py", COMMAND_LINE, OPERATOR):
        assert calls_into(path, "texture.scan_texture", "register_scan_texture"), path


def test_no_benchmark_runs_the_pipeline_or_the_texture_chain_itself():
    """Scans reach the pipeline only through the driver, textures only through the entry point
    (the real scans of the registration benchmark too)."""
    steps = (("registration.pipeline", "register"), ("texture.registration", "sample_scan_texture"),
             ("texture.registration", "sample_vertex_colors"), ("texture.registration", "complete_texture"),
             ("texture.registration", "register_texture"), ("texture.approximation", "approximation_texture"),
             ("texture.approximation", "complete_with_model"))
    for path in BENCHMARKS:
        assert [step for step in steps if calls_into(path, *step)] == [], path


def test_no_layer_above_the_core_runs_the_registration_pipeline_itself():
    """The Blender layer neither grows models nor picks a pass's model; the benchmark may
    build a model from registrations it already has (leave-one-expression-out), but the
    pass rule (which results a scan's later pass uses) stays the driver's."""
    for path in sorted((ROOT / "operators").rglob("*.py")):
        assert not calls_into(path, "registration.bootstrapping", "bootstrapped_model"), path
    for path in (ROOT / "benchmarks" / "registration.py", *sorted((ROOT / "operators").rglob("*.py"))):
        assert not calls_into(path, "registration.bootstrapping", "other_persons_model"), path
