"""The evaluate stage's layout: no import circle, data records below the orchestrators, data flowing one way."""

from __future__ import annotations

import ast
from pathlib import Path

import sdftrack

PACKAGE = Path(sdftrack.__file__).parent
EVALUATE = PACKAGE / "evaluate"


def imported_modules(path: Path) -> set[str]:
    """Every ``sdftrack`` module a file imports, at module level or inside a function."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names if alias.name.startswith("sdftrack"))
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("sdftrack"):
            found.add(node.module)
    return found


def evaluate_graph() -> dict[str, set[str]]:
    """sdftrack.evaluate modules and the sdftrack.evaluate modules each imports."""
    modules = {f"sdftrack.evaluate.{p.stem}": p for p in EVALUATE.glob("*.py") if p.stem != "__init__"}
    return {name: {m for m in imported_modules(path) if m in modules} for name, path in modules.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of ``graph`` as a path (first == last), or None."""
    state: dict[str, int] = {}  # 1 on the current path, 2 done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for target in sorted(graph.get(node, ())):
            if state.get(target) == 1:
                return [*path[path.index(target) :], target]
            if target not in state and (cycle := visit(target)):
                return cycle
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_cycle_finder_finds_a_circle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) is None


def test_no_import_circle_in_evaluate():
    assert find_cycle(evaluate_graph()) is None


def test_records_and_scoring_import_no_orchestrator():
    orchestrators = {f"sdftrack.evaluate.{name}" for name in ("runner", "sweep", "closed_loop", "store", "parallel")}
    graph = evaluate_graph()
    assert not graph["sdftrack.evaluate.results"] & orchestrators
    assert not graph["sdftrack.evaluate.scoring"] & orchestrators
    assert not graph["sdftrack.evaluate.closed_loop"] & orchestrators  # simulation only


def test_evaluate_imports_only_earlier_stages():
    later = ("sdftrack.report", "sdftrack.cli")
    for path in EVALUATE.glob("*.py"):
        assert not {m for m in imported_modules(path) if m.startswith(later)}, path.name
