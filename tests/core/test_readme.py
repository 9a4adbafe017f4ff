"""The README's Python examples (the SLURM and Kubernetes scripts) as a user pastes them."""

import ast
import re
from pathlib import Path

README = Path(__file__).resolve().parents[2] / "README.md"


def python_blocks():
    """The parsed ``python`` code blocks of the README."""
    return [ast.parse(block) for block in
            re.findall(r"^```python\n(.*?)^```", README.read_text(encoding="utf-8"), re.S | re.M)]


def test_the_readme_s_python_examples_parse():
    assert len(python_blocks()) >= 2


def test_a_subprocess_started_by_an_example_keeps_the_environment():
    calls = [node for tree in python_blocks() for node in ast.walk(tree)
             if isinstance(node, ast.Call) and ast.unparse(node.func).startswith("subprocess.")]
    assert calls
    for call in calls:
        for keyword in call.keywords:
            if keyword.arg == "env":
                assert isinstance(keyword.value, ast.Dict)
                unpacked = [ast.unparse(value) for key, value in
                            zip(keyword.value.keys, keyword.value.values) if key is None]
                assert unpacked == ["os.environ"], ast.unparse(call)
