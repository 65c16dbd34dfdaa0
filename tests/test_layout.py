"""The one-way import rule: reaction <- envs <- tasks <- tools, and only tests import tools."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("reaction", "envs", "tasks", "tools")
# What each package may import of the project (benchmarks use the library, never the CLI).
ALLOWED = {
    "reaction": {"reaction"},
    "envs": {"reaction", "envs"},
    "tasks": {"reaction", "envs", "tasks"},
    "tools": {"reaction", "envs", "tasks", "tools"},
    "benchmarks": {"reaction", "envs", "tasks", "benchmarks"},
}


def _project_imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names & (set(LAYERS) | {"benchmarks"})


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_imports_flow_one_way(package):
    violations = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for imported in sorted(_project_imports(path) - ALLOWED[package]):
            violations.append(f"{path.relative_to(ROOT)} imports {imported}")
    assert not violations, "\n".join(violations)
