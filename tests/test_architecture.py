"""The shape of the package: layers that import only downwards, no import circle, small modules.

Every `import` statement counts, also those inside functions (a lazy import is still an
arrow between two modules). The layers, bottom first:

| layer                     | may import (besides itself)                                  |
|---------------------------|--------------------------------------------------------------|
| `files`, `resources`      | nothing of the package                                       |
| `game`                    | `resources` (the obstacle maps' names)                       |
| `sim`                     | `game`, `resources`; `sim.pettingzoo` also `record` (its `render()` draws with the videos' renderer) |
| `record`                  | `game`, `sim`, `files`, `resources`                          |
| `learn`                   | `game`, `sim`                                                |
| `experiments`             | `game`, `sim`, `learn`, `record`, `files`, `resources`       |
| `cli`                     | everything                                                   |
| `analysis` (outside)      | `crs_mujoco.files`, `crs_mujoco.experiments.grid` (setting names) |
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MAX_LINES = 600

ALLOWED = {
    "files": set(),
    "resources": set(),
    "game": {"resources"},
    "sim": {"game", "resources"},
    "record": {"game", "sim", "files", "resources"},
    "learn": {"game", "sim"},
    "experiments": {"game", "sim", "learn", "record", "files", "resources"},
    "cli": {"game", "sim", "learn", "record", "experiments", "files", "resources"},
}
EXCEPTIONS = {("crs_mujoco.sim.pettingzoo", "record")}


def _modules() -> dict[str, Path]:
    out = {}
    for top in ("crs_mujoco", "analysis"):
        for path in (ROOT / top).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


def _imports(path: Path, name: str, modules: dict[str, Path]) -> set[str]:
    """The package's modules that `name` imports (a `from x import y` of a module y is y)."""
    found = set()
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(
                    package.split(".")[: len(package.split(".")) - node.level + 1] + [base]
                )
                base = base.rstrip(".")
            targets = [
                f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base
                for alias in node.names
            ]
        else:
            continue
        for target in targets:
            while target and target not in modules:
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(path, name, modules) for name, path in modules.items()}


def _layer(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] != "crs_mujoco" or len(parts) == 1:
        return None
    return parts[1].removesuffix("__main__") or None


def test_no_module_is_longer_than_600_lines():
    long = {
        name: n
        for name, path in _modules().items()
        if (n := len(path.read_text().splitlines())) > MAX_LINES
    }
    assert not long, long


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import circles of a graph: its strongly connected components of 2+ modules."""
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(v: str) -> None:  # Tarjan's algorithm
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return cycles


ANALYSIS_EXCEPTIONS = {
    ("analysis.blind_start", "crs_mujoco.experiments.rollout"): "it measures the rules "
    "themselves on the grid's cells, playing the fixed policies, rather than reading rows",
}
"""The analysis reads rows; these modules of it also play episodes, and why."""


def test_there_is_no_import_circle():
    assert _cycles(_graph()) == []


def test_layers_import_only_downwards():
    bad = []
    for module, targets in _graph().items():
        layer = _layer(module)
        for target in targets:
            if module.startswith("analysis"):
                if (
                    target.startswith("crs_mujoco")
                    and target not in ("crs_mujoco.files", "crs_mujoco.experiments.grid")
                    and (module, target) not in ANALYSIS_EXCEPTIONS
                ):
                    bad.append((module, target))
                continue
            if layer is None or layer not in ALLOWED:
                continue  # the package's __init__ / __main__ and the cli are the top
            other = _layer(target)
            if other is None:
                if layer != "cli":  # only the top imports the public facade
                    bad.append((module, target))
            elif other != layer and other not in ALLOWED[layer]:
                if (module, other) not in EXCEPTIONS:
                    bad.append((module, target))
    assert not bad, bad


def test_the_checker_sees_lazy_imports_and_circles(tmp_path):
    """The checks above can fail: a lazy import inside a function is an arrow, and a
    circle through three modules is found."""
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    source = "def f():\n    from crs_mujoco.learn.trainer import Trainer\n"
    path = tmp_path / "core.py"
    path.write_text(source)
    found = _imports(path, "crs_mujoco.game.core", _modules())
    assert found == {"crs_mujoco.learn.trainer"}
