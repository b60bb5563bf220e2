"""The house's shape: files of one concern (at most about 600 lines), no import circle, data flowing one way."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "sdftrack"
MAX_LINES = 600
# The stages in data-flow order; a module may import its own stage and those before it, never a later one.
# measure (DFS estimation and sensing cues from samples) sits below simulate because signal mode runs the
# receiver's own measurement chain on the samples it synthesises, as a real recording goes through it.
# "api" is the package's face, sdftrack/__init__.py, which hands on the stages' entry points.
STAGE_ORDER = ("core", "scenario", "io", "measure", "simulate", "estimate", "evaluate", "report", "cli", "api")


def _modules(package: Path = PACKAGE) -> dict[str, Path]:
    modules = {}
    for path in package.rglob("*.py"):
        parts = list(path.relative_to(package.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        modules[".".join(parts)] = path
    return modules


def _imports(path: Path, name: str, modules: dict[str, Path]) -> set[str]:
    """sdftrack modules that ``path`` imports anywhere (top level or inside a function)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            # `from pkg import module` names a module; `from module import name` names the module.
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base for alias in node.names]
        else:
            continue
        for target in targets:
            while target and target not in modules:
                target = target.rpartition(".")[0]
            if target and target != name and target != "sdftrack":
                found.add(target)
    return found


def _stage(module: str) -> str:
    parts = module.split(".")
    if len(parts) == 1:
        return "api"
    return parts[1] if parts[1] in STAGE_ORDER else "core"


def _graph(package: Path = PACKAGE) -> dict[str, set[str]]:
    modules = _modules(package)
    return {name: _imports(path, name, modules) for name, path in modules.items()}


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on_stack, circles = {}, {}, [], set(), []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for other in graph.get(node, ()):
            if other not in index:
                visit(other)
                low[node] = min(low[node], low[other])
            elif other in on_stack:
                low[node] = min(low[node], index[other])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return circles


@pytest.mark.parametrize("path", sorted(PACKAGE.rglob("*.py")), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_file_is_over_600_lines(path):
    lines = len(path.read_text(encoding="utf-8").splitlines())
    assert lines <= MAX_LINES, f"{path.relative_to(PACKAGE.parent)} has {lines} lines: split it by concern"


def test_no_import_circle():
    circles = _circles(_graph())
    assert not circles, f"modules that import each other in a circle: {circles}"


def test_data_flows_one_way():
    backwards = [
        f"{module} ({_stage(module)}) imports {target} ({_stage(target)})"
        for module, targets in _graph().items()
        for target in targets
        if STAGE_ORDER.index(_stage(target)) > STAGE_ORDER.index(_stage(module))
    ]
    assert not backwards, "imports against the data flow:\n" + "\n".join(sorted(backwards))


def test_the_checker_sees_a_circle_and_a_backward_import(tmp_path):
    # The checks must be able to fail: a circle through a function-level import, and an import against the flow.
    package = tmp_path / "sdftrack"
    (package / "estimate").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "estimate" / "__init__.py").write_text("")
    (package / "estimate" / "a.py").write_text("from sdftrack.estimate.b import x\n")
    (package / "estimate" / "b.py").write_text("def f():\n    from sdftrack.estimate import a\nx = 1\n")
    (package / "scenario.py").write_text("import sdftrack.estimate.a\n")
    graph = _graph(package)
    assert _circles(graph) == [["sdftrack.estimate.a", "sdftrack.estimate.b"]]
    assert graph["sdftrack.scenario"] == {"sdftrack.estimate.a"}


def test_evaluate_records_and_scoring_import_no_orchestrator():
    # The records and the scoring sit below the orchestrators, so no two orchestrators import each other.
    orchestrators = {
        f"sdftrack.evaluate.{name}" for name in ("runner", "sweep", "suite", "closed_loop", "store", "parallel")
    }
    graph = _graph()
    for module in ("results", "scoring", "closed_loop"):
        assert not graph[f"sdftrack.evaluate.{module}"] & orchestrators, module
