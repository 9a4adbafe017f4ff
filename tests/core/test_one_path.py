"""One path for every job: the benchmark and the command line reach the same core driver."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def calls_into(path, module, function):
    """Whether the file imports ``function`` from the core ``module`` and calls it."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    imported = any(isinstance(node, ast.ImportFrom) and (node.module or "").endswith(f"facemorph_addon.{module}")
                   and function in {alias.name for alias in node.names} for node in ast.walk(tree))
    called = any(isinstance(node, ast.Call) and getattr(node.func, "id", None) == function
                 for node in ast.walk(tree))
    return imported and called


def test_the_benchmark_and_the_command_line_register_through_the_same_driver():
    for path in (ROOT / "benchmarks" / "registration.py", ROOT / "operators" / "cli" / "batch.py",
                 ROOT / "operators" / "ops" / "registration.py"):
        assert calls_into(path, "registration.batch", "register_batch"), path


def test_no_layer_above_the_core_runs_the_registration_pipeline_itself():
    """The Blender layer neither grows models nor picks a pass's model; the benchmark may
    build a model from registrations it already has (leave-one-expression-out), but the
    pass rule (which results a scan's later pass uses) stays the driver's."""
    for path in sorted((ROOT / "operators").rglob("*.py")):
        assert not calls_into(path, "registration.bootstrapping", "bootstrapped_model"), path
    for path in (ROOT / "benchmarks" / "registration.py", *sorted((ROOT / "operators").rglob("*.py"))):
        assert not calls_into(path, "registration.bootstrapping", "other_persons_model"), path
