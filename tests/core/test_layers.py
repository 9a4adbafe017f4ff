"""The layers' imports: the core never imports the Blender layer, and no two modules of the
Blender layer import each other (directly or round a loop) when they load."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def module_name(path):
    """``operators/ops/registration.py`` -> ``operators.ops.registration``; a package's
    ``__init__.py`` -> the package."""
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def load_time_imports(path, known):
    """The modules of ``known`` that ``path`` imports at load time (its top-level relative
    imports, and the packages those run first), its own enclosing packages left out."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if not (isinstance(node, ast.ImportFrom) and node.level):
            continue
        base = package.split(".")[:len(package.split(".")) - node.level + 1]
        module = ".".join(base + ([node.module] if node.module else []))
        found |= {module} | {f"{module}.{alias.name}" for alias in node.names}
    with_packages = {".".join(target.split(".")[:i + 1]) for target in found for i in range(target.count(".") + 1)}
    return {target for target in with_packages & known if not name.startswith(target + ".") and target != name}


def first_cycle(graph):
    """One import loop of ``graph`` (module -> imported modules) as a list, or None."""
    state = {}

    def visit(module, trail):
        state[module] = "open"
        for target in sorted(graph[module]):
            if state.get(target) == "open":
                return trail[trail.index(target):] + [target]
            if target not in state:
                loop = visit(target, trail + [target])
                if loop:
                    return loop
        state[module] = "done"
        return None

    for module in sorted(graph):
        if module not in state:
            loop = visit(module, [module])
            if loop:
                return loop
    return None


def test_the_blender_layer_has_no_import_loop():
    paths = sorted((ROOT / "operators").rglob("*.py"))
    known = {module_name(path) for path in paths}
    graph = {module_name(path): load_time_imports(path, known) for path in paths}
    assert len(graph) > 40 and graph["operators.ops.build_model"] >= {"operators.data.mesh_data"}
    assert first_cycle(graph) is None


def test_a_loop_is_found():
    assert first_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]


def test_the_core_never_imports_the_blender_layer():
    blocked = {"operators", "bpy", "mathutils", "bmesh"}
    for path in sorted((ROOT / "facemorph_addon").rglob("*.py")):
        imported = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom):
                imported |= {node.module.split(".")[0]} if node.module else {alias.name for alias in node.names}
            elif isinstance(node, ast.Import):
                imported |= {alias.name.split(".")[0] for alias in node.names}
        assert not imported & blocked, path
