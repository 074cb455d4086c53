"""The shape of the package: layers that import only downwards, no import circle, small modules.

Every `import` statement counts, also those inside functions (a lazy import is still an
arrow between two modules). The layers, bottom first:

| layer                     | may import (besides itself)                                  |
|---------------------------|--------------------------------------------------------------|
| `files`, `resources`      | nothing of the package                                       |
| `game`                    | `resources` (the obstacle maps' names)                       |
| `sim`                     | `game`, `resources`; `sim.pettingzoo` also `record` (its `render()` draws with the videos' renderer); `sim.torchrl` also `experiments` (a side it plays from a run's `policy.pt`, `experiments.policy_side`) |
| `record`                  | `game`, `sim`, `files`, `resources`                          |
| `learn`                   | `game`, `sim`                                                |
| `experiments`             | `game`, `sim`, `learn`, `record`, `files`, `resources`, `benchmarl` (`experiments.marl`: BenchMARL's training of a run) |
| `benchmarl`               | `game`, `sim` (BenchMARL's task over the TorchRL env, `sim.torchrl`) |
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
    "experiments": {"game", "sim", "learn", "record", "files", "resources", "benchmarl"},
    "benchmarl": {"game", "sim"},
    "cli": {"game", "sim", "learn", "record", "experiments", "files", "resources"},
}
EXCEPTIONS = {("crs_mujoco.sim.pettingzoo", "record"), ("crs_mujoco.sim.torchrl", "experiments")}
"""The arrows up, both lazy imports of one feature: the PettingZoo env's `render()` draws
with the videos' renderer, and the TorchRL env plays a fixed side from a run's
`policy.pt` (read by the checkpoints' safe loader, acted by the learner's networks)."""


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


# -- the dynamics seam (crs_mujoco/sim/dynamics.py) -------------------------------------

SEAM = {
    "crs_mujoco.sim.grid": "GridDynamics",
    "crs_mujoco.sim.physical": "PhysicalDynamics",
    "crs_mujoco.sim.dynamics": "Shards",
}
"""The implementations of `sim.dynamics.Dynamics` (Shards: a batch over several models)."""


def test_both_dynamics_implement_the_protocol_with_its_signatures():
    import importlib
    import inspect

    from crs_mujoco.sim.dynamics import Dynamics

    wanted = {
        name: inspect.signature(member)
        for name, member in vars(Dynamics).items()
        if callable(member) and not name.startswith("_")
    }
    assert set(wanted) >= {"place", "step", "sync", "snapshot", "restore", "obstacles", "sight"}
    for module, name in SEAM.items():
        cls = getattr(importlib.import_module(module), name)
        assert hasattr(cls, "draws") or "draws" in inspect.getsource(cls), name
        for method, signature in wanted.items():
            got = inspect.signature(getattr(cls, method))
            assert list(got.parameters) == list(signature.parameters), (name, method)


DYNAMICS_CLASSES = {"GridDynamics", "PhysicalDynamics", "PhysicalArenas"}


def _mode_tests(source: str, flags=("physical", "physics", "dynamics")) -> list[int]:
    """The lines where code asks which dynamics it has: reads a `.physical` flag,
    compares something named in `flags` (`physics is None`, `dynamics == "grid"`), or
    tests an object against a dynamics class."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Attribute) and node.attr == "physical" and "physical" in flags:
            lines.append(node.lineno)
        elif isinstance(node, ast.Compare):
            names = {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}
            names |= {n.attr for n in ast.walk(node) if isinstance(n, ast.Attribute)}
            if names & set(flags):
                lines.append(node.lineno)
        elif isinstance(node, ast.Call) and getattr(node.func, "id", None) == "isinstance":
            if {n.id for n in ast.walk(node.args[1]) if isinstance(n, ast.Name)} & DYNAMICS_CLASSES:
                lines.append(node.lineno)
    return sorted(set(lines))


def test_the_batched_shell_and_the_core_never_ask_which_dynamics_they_have():
    """`BatchedPursuit` branched on `self.physical` nine times and `core.transition` on
    `physics is None`: the shell holds one `Dynamics` and the core reads one `Measured`.
    (The core still reads the config's units, `config.physical`: positions are metres
    in the physical mode, docs/rules.md.)"""
    assert _mode_tests((ROOT / "crs_mujoco/sim/batched.py").read_text()) == []
    core = (ROOT / "crs_mujoco/game/core.py").read_text()
    assert _mode_tests(core, flags=("physics", "dynamics")) == []
    # the check sees what it looks for
    asks = (
        "if self.physical:\n    pass\n",
        "if config.physical:\n    pass\n",
        "x = physics is None\n",
        "y = cfg.dynamics == 'grid'\n",
        "ok = isinstance(d, PhysicalDynamics)\n",
    )
    for source in asks:
        assert _mode_tests(source) == [1], source
