"""The import graph runs one way: data -> simulation -> predictor -> env -> agents -> experiments.

Every import counts, also those inside functions (a lazy import is still a dependency).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sumo_net", "scenarios", "highd2sumo", "pdrl")
LAYERS = (
    ("sumo_net", "scenarios"),
    ("highd2sumo",),
    ("pdrl", "pdrl.paths"),
    ("pdrl.sim",),
    ("pdrl.predictor",),
    ("pdrl.envs",),
    ("pdrl.agents",),
    ("pdrl.experiments",),
    ("pdrl.cli", "pdrl.__main__"),
)
"""Lowest first: a module may import its own layer and the ones before it, never a later one."""


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def production_modules() -> dict[str, Path]:
    found = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            found[module_name(path)] = path
    return found


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    """Project modules ``name`` imports (``from a import b`` counts b when b is a module)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_pkg = path.name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = name.split(".") if is_pkg else name.split(".")[:-1]
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name:
                out.add(t)
    return out


def layer_of(name: str) -> int:
    best, rank = -1, -1
    for i, group in enumerate(LAYERS):
        for prefix in group:
            if (name == prefix or name.startswith(prefix + ".")) and len(prefix) > best:
                best, rank = len(prefix), i
    assert rank >= 0, f"{name} is in no layer of tests/test_architecture.py"
    return rank


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    mods = production_modules()
    known = set(mods)
    return {name: imports_of(name, path, known) for name, path in mods.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt) :] + [nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_no_import_cycle(graph):
    assert find_cycle(graph) is None, " -> ".join(find_cycle(graph) or [])


def test_no_stage_imports_a_later_one(graph):
    bad = [f"{a} imports {b}" for a, deps in graph.items() for b in deps if layer_of(b) > layer_of(a)]
    assert not bad, "\n".join(bad)


def test_production_code_does_not_import_tests():
    known = {"tests"}
    bad = []
    for path in [*production_modules().values(), *sorted((ROOT / "benchmarks").glob("*.py"))]:
        if imports_of(module_name(path), path, known | {module_name(path)}) & known:
            bad.append(str(path.relative_to(ROOT)))
    assert not bad, bad


def test_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None
