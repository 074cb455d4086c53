"""Experiment grids of the paper's section 5: expansion, batched training, result rows.

A sweep preset is a TOML file under `train/` with the usual `[env]` / `[dqn]` / `[run]`
sections (the base configuration) and a `[grid]` section naming the axes:

    [grid]
    experiment = "delay"          # the name the analysis knows it by
    figures = [9, 10]             # the paper's figures it reproduces (documentation)
    tau = [1, 2, ..., 10]         # a field (bare or 'section.field') -> its values
    team = [{ n_pursuers = 1, n_evaders = 1 }, ...]   # a named axis of field tables

The grid is the product of the axes in file order, times the setting axis (`SETTINGS`:
the paper's literal rules and the walled arena), times the seeds. A cell is one
configuration (a `RunConfig` without seeds); its id is a hash of that configuration, so
the same configuration reached from two presets is one cell, trained once.

Running: cells are grouped by what one `Trainer` batches (the env shape fields of
`rules.SHAPE_FIELDS` and the run fields of `trainer.COMMON_FIELDS`; with `mix_teams`
the team sizes are not split, since one Trainer can hold several), and each group's
(cell, seed) runs are cut into chunks of at most `max_runs`, each trained and tested in
lockstep by one Trainer. A run's row is written (atomically, `DIR/rows/<cell>-s<seed>.json`)
as soon as its test episodes are done. `DIR/grid.json` describes the grid; a sweep
into a folder holding another grid is refused. A rerun skips every run whose row exists
and never rewrites a row. A chunk's Trainer is checkpointed every `checkpoint_minutes`
(`DIR/checkpoints/`), so a killed sweep resumes a chunk where its checkpoint left it;
runs of a chunk without a checkpoint are trained again from the start.

Backends: `local` trains the chunks one after another in this process; `ray` sends each
chunk to a Ray task (an existing cluster at `ray_address`, or a local Ray instance) and
writes the rows as tasks finish. A run's result does not depend on the other runs of
its chunk (README, "Many runs at once"), so both backends give the same rows.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import itertools
import json
import math
import socket
import time
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from crs_mujoco.records import provenance, write_json

PRESET_DIR = Path(__file__).resolve().parent.parent / "train"
SETTINGS: dict[str, dict[str, Any]] = {
    "literal": {"boundary": "exit", "pursuer_mask": "paper", "evader_mask": "paper"},
    "walled": {"boundary": "wall", "pursuer_mask": "halfplane", "evader_mask": "halfplane"},
}
"""The setting axis: env fields of the paper's literal rules and of the walled arena
(`train/walled.toml`: walls instead of exits and the halfplane masks of both sides)."""
SETTING_CHOICES = ("literal", "walled", "both")
BACKENDS = ("local", "ray")
ALL_PRESETS = ("r0", "effectiveness", "delay", "radius", "ratio")
"""`all`: the presets of the paper's Figs. 5-14."""
GRID_KEYS = ("experiment", "figures")
"""Keys of [grid] that describe it rather than name an axis."""
QUICK = {"train_episodes": 4, "test_episodes": 4}
"""--quick: each axis cut to its first and last value, and these episode counts."""
QUICK_DQN = {"learning_starts": 100, "eps_decay_episodes": 2}
MAX_RUNS = 220
"""Runs per Trainer (the batch size measured in benchmarks/train_throughput.py)."""
ID_EXCLUDED = ("seeds", "device", "torch_threads", "checkpoint_every")
"""RunConfig fields that do not define a cell (where and how fast it runs)."""
ROW_FORMAT = 1


# -- presets and grids ----------------------------------------------------------------
def sweep_preset_names() -> list[str]:
    names = []
    for path in sorted(PRESET_DIR.glob("*.toml")):
        with path.open("rb") as f:
            if "grid" in tomllib.load(f):
                names.append(path.stem)
    return names


def load_sweep_preset(name_or_path: str) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """([grid] table, base sections {'env', 'dqn', 'run'}) of `train/NAME.toml` or a path."""
    from crs_mujoco.runs import SECTIONS, read_preset_file

    path, data = read_preset_file(name_or_path, sweep_preset_names() + ["all"])
    grid = dict(data.pop("grid", {}))
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise ValueError(
            f"preset {path}: unknown section(s) {unknown}; sections: {sorted(SECTIONS) + ['grid']}"
        )
    grid.setdefault("experiment", path.stem)
    return grid, {name: dict(data.get(name, {})) for name in SECTIONS}


def _owner(key: str) -> tuple[str, str]:
    """(section, field) of `[section.]field`; a bare field must belong to one section."""
    from crs_mujoco.runs import SECTIONS, _fields

    if "." in key:
        section, name = key.split(".", 1)
        if section in SECTIONS and name in _fields(SECTIONS[section]):
            return section, name
    else:
        owners = [s for s, cls in SECTIONS.items() if key in _fields(cls)]
        if len(owners) == 1:
            return owners[0], key
    raise ValueError(f"{key!r} is not a field of {sorted(SECTIONS)}")


def _assignments(axis: str, value: Any) -> dict[tuple[str, str], Any]:
    """The fields one axis value sets: {(section, field): value}."""
    if isinstance(value, dict):
        return {_owner(k): v for k, v in value.items()}
    return {_owner(axis): value}


@dataclass(frozen=True)
class Cell:
    """One configuration of the grid (a run without seeds)."""

    cell_id: str
    """Hash of the configuration (`cell_id`)."""
    setting: str
    run: Any
    """RunConfig with seeds=(0,)."""
    axes: dict[str, dict[str, Any]]
    """{experiment: {axis: value}} for every experiment that holds this cell."""

    @property
    def experiments(self) -> list[str]:
        return sorted(self.axes)


def _canonical(value: Any) -> Any:
    """Numbers as floats, so that rd = 20 (a TOML integer) and rd = 20.0 name one cell."""
    if isinstance(value, dict):
        return {k: _canonical(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    return value


def cell_id(run) -> str:
    """A stable name of a configuration: hash of its RunConfig without ID_EXCLUDED."""
    data = run.to_dict()
    for name in ID_EXCLUDED:
        data.pop(name)
    text = json.dumps(_canonical(data), sort_keys=True, separators=(",", ":"))
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def expand(
    presets: Sequence[str],
    setting: str = "both",
    quick: bool = False,
    overrides: Sequence[str] = (),
    train_episodes: int | None = None,
    test_episodes: int | None = None,
) -> list[Cell]:
    """Every cell of the presets' grids, in each setting; cells shared by presets merged.

    `overrides` are `[section.]field=value` items applied to every base configuration
    (they may not set a setting field or an axis field).
    """
    from crs_mujoco.runs import apply_override, build_run

    if setting not in SETTING_CHOICES:
        raise ValueError(f"unknown setting {setting!r}: expected one of {SETTING_CHOICES}")
    settings = list(SETTINGS) if setting == "both" else [setting]
    names: list[str] = []
    for name in presets:
        names.extend(ALL_PRESETS if name == "all" else [name])
    if not names:
        raise ValueError("no preset given")
    cells: dict[str, Cell] = {}
    for name in names:
        grid, base = load_sweep_preset(name)
        experiment = str(grid["experiment"])
        axes = {k: v for k, v in grid.items() if k not in GRID_KEYS}
        for axis, values in axes.items():
            if not isinstance(values, list) or not values:
                raise ValueError(f"preset {name}: axis {axis!r} needs a non-empty list of values")
            for value in values:
                _assignments(axis, value)  # fails early on an unknown field
        if quick:
            axes = {k: [v[0], v[-1]] if len(v) > 1 else v for k, v in axes.items()}
        for item in overrides:
            apply_override(base, item)
            key = item.split("=", 1)[0]
            sec_field = _owner(key)
            if sec_field[0] == "env" and sec_field[1] in SETTINGS["literal"]:
                raise ValueError(f"--set {key}: the setting axis decides {sec_field[1]}")
            for axis, values in axes.items():
                if any(sec_field in _assignments(axis, v) for v in values):
                    raise ValueError(f"--set {key}: preset {name} varies it (axis {axis!r})")
        run = base["run"]
        if quick:
            run.update(QUICK)
            base["dqn"] = {**QUICK_DQN, **base["dqn"]}
        if train_episodes is not None:
            run["train_episodes"] = train_episodes
        if test_episodes is not None:
            run["test_episodes"] = test_episodes
        run["seeds"] = [0]
        for set_name in settings:
            for combo in itertools.product(*axes.values()):
                sections = {k: dict(v) for k, v in base.items()}
                for field_name, value in SETTINGS[set_name].items():
                    if field_name in sections["env"]:
                        raise ValueError(
                            f"preset {name} sets env.{field_name}: the setting axis decides it"
                        )
                    sections["env"][field_name] = value
                for axis, value in zip(axes, combo):
                    for (section, field_name), v in _assignments(axis, value).items():
                        sections[section][field_name] = v
                try:
                    cfg = build_run(sections)
                except (TypeError, ValueError) as err:
                    raise ValueError(
                        f"preset {name}, cell {dict(zip(axes, combo))}: {err}"
                    ) from None
                if cfg.test_episodes < 1:
                    raise ValueError(f"preset {name}: a sweep needs test_episodes >= 1")
                cid = cell_id(cfg)
                point = {"setting": set_name, **dict(zip(axes, combo))}
                if cid in cells:
                    cells[cid].axes[experiment] = point
                else:
                    cells[cid] = Cell(cid, set_name, cfg, {experiment: point})
    return list(cells.values())


def group_key(run, mix_teams: bool = False) -> str:
    """Cells with equal keys share a Trainer: of one team size, or of any with `mix_teams`."""
    from crs_mujoco.rules import SHAPE_FIELDS
    from crs_mujoco.trainer import COMMON_FIELDS, TEAM_FIELDS

    game = run.game
    fields = [f for f in SHAPE_FIELDS if not (mix_teams and f in TEAM_FIELDS)]
    shape = {name: getattr(game, name) for name in fields}
    common = {name: getattr(run, name) for name in COMMON_FIELDS}
    common["dqn"] = dataclasses.asdict(common["dqn"])
    return json.dumps({"shape": shape, "common": common}, sort_keys=True, default=list)


@dataclass(frozen=True)
class Chunk:
    """Runs trained together by one Trainer: [(cell, seed), ...]."""

    members: tuple[tuple[Cell, int], ...]

    @property
    def chunk_id(self) -> str:
        keys = ",".join(f"{c.cell_id}-s{s}" for c, s in self.members)
        return hashlib.sha1(keys.encode()).hexdigest()[:12]


def chunks(
    cells: Sequence[Cell],
    seeds: Sequence[int],
    max_runs: int = MAX_RUNS,
    mix_teams: bool = False,
) -> list[Chunk]:
    """The grid's runs cut into Trainer-sized chunks of one group each, evenly sized.

    The cut depends on the grid and the seeds only (not on what is finished), so a
    resumed sweep finds its chunks' checkpoints again. Each team size has chunks of its
    own, unless `mix_teams` (one Trainer then holds several team sizes: fewer, larger
    chunks, each lockstep stepping an env per team size). On the 2-core CPU mixing was
    slower (`benchmarks/sweep_throughput.py --end-to-end 20,10`: the whole walled grid at
    one seed took 117 s in 6 chunks of one team size, 140 s in 2 mixed chunks of 111):
    it is meant for a device whose lockstep costs its kernel launches (a GPU).
    """
    if max_runs < 1:
        raise ValueError(f"max_runs={max_runs} must be >= 1")
    groups: dict[str, list[tuple[Cell, int]]] = {}
    for cell in cells:
        for seed in seeds:
            groups.setdefault(group_key(cell.run, mix_teams), []).append((cell, seed))
    out = []
    for members in groups.values():
        n = math.ceil(len(members) / max_runs)
        size = math.ceil(len(members) / n)
        for i in range(n):
            out.append(Chunk(tuple(members[i * size : (i + 1) * size])))
    return out


# -- result rows ----------------------------------------------------------------------
def row_name(cid: str, seed: int) -> str:
    return f"{cid}-s{seed}.json"


def _curve(values: list[float]) -> list[float]:
    return [round(float(v), 3) for v in values]


def make_row(cell: Cell, seed: int, records: list[dict], chunk: Chunk, wall_s: float) -> dict:
    """The result of one finished run: its cell, test metrics and training curves."""
    import numpy as np

    from crs_mujoco.metrics import summarize

    train = sorted((r for r in records if r["phase"] == "train"), key=lambda r: r["episode"])
    test = sorted((r for r in records if r["phase"] == "test"), key=lambda r: r["episode"])
    steps = np.array([r["steps"] for r in test], dtype=np.float64)
    summary = summarize(
        [r["success"] for r in test], steps.tolist(), [r["evader_exit"] for r in test]
    )
    summary["successes"] = int(sum(r["success"] for r in test))
    summary["exits"] = int(sum(r["evader_exit"] for r in test))
    summary["steps_sd"] = float(steps.std(ddof=1)) if len(steps) > 1 else 0.0
    summary["mean_length"] = float(np.mean([r["length"] for r in test]))
    run = dataclasses.replace(cell.run, seeds=(seed,))
    return {
        "format": ROW_FORMAT,
        "cell_id": cell.cell_id,
        "seed": seed,
        "setting": cell.setting,
        "experiments": cell.experiments,
        "axes": cell.axes,
        "run": run.to_dict(),
        "test": summary,
        "train": {
            "episodes": len(train),
            "success_rate": float(np.mean([r["success"] for r in train])) if train else None,
            "pursuer_reward": _curve([r["pursuer_mean_reward"] for r in train]),
            "evader_reward": _curve([r["evader_mean_reward"] for r in train]),
            "length": [int(r["length"]) for r in train],
        },
        "env_steps": {
            "train": int(sum(r["length"] for r in train)),
            "test": int(sum(r["length"] for r in test)),
        },
        "chunk": {"id": chunk.chunk_id, "runs": len(chunk.members), "wall_s": round(wall_s, 2)},
    }


RESULT_KEYS = ("cell_id", "seed", "setting", "experiments", "axes", "run", "test", "train")
"""Row fields that are results (the rest says where and how fast it ran)."""


def result_part(row: dict) -> dict:
    return {k: row[k] for k in RESULT_KEYS}


def read_rows(out: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((Path(out) / "rows").glob("*.json"))]


# -- training one chunk ---------------------------------------------------------------
def train_chunk(
    chunk: Chunk,
    done: set[tuple[str, int]],
    on_row: Callable[[dict], None],
    on_episodes: Callable[[int], None] | None = None,
    checkpoint: Path | None = None,
    checkpoint_minutes: float = 10.0,
) -> int:
    """Train and test the chunk's runs not in `done`; `on_row(row)` as each run finishes.

    Returns the env steps taken. With `checkpoint`, the Trainer is saved there every
    `checkpoint_minutes` and resumed from it when it holds this chunk.
    """
    import torch

    from crs_mujoco.trainer import Trainer

    start = time.perf_counter()
    by_key = {f"{c.cell_id}-s{s}": (c, s) for c, s in chunk.members}
    state = None
    members = [(c, s) for c, s in chunk.members if (c.cell_id, s) not in done]
    if checkpoint is not None and checkpoint.is_file():
        saved = torch.load(checkpoint, map_location="cpu", weights_only=False)
        # the checkpointed Trainer holds the runs that were pending when it started
        if saved.get("members") and set(saved["members"]) <= set(by_key):
            state = saved["state"]
            members = [by_key[k] for k in saved["members"]]
    if not members:
        return 0
    keys = [f"{c.cell_id}-s{s}" for c, s in members]
    # one RunConfig per cell, holding the seeds of its runs in this chunk
    order: dict[str, list[int]] = {}
    by_id = {}
    for c, s in members:
        order.setdefault(c.cell_id, []).append(s)
        by_id[c.cell_id] = c
    runs = [dataclasses.replace(by_id[cid].run, seeds=tuple(seeds)) for cid, seeds in order.items()]
    trainer = Trainer(runs)
    if state is not None:
        trainer.load_state_dict(state)
    cells = [by_id[cid] for cid in order]
    written = {(cells[c].cell_id, s) for c, s in trainer.members} & done
    seen = len(trainer.records)
    last_save = time.perf_counter()
    target = trainer.run.test_episodes
    while trainer.advance():
        if len(trainer.records) != seen:
            if on_episodes is not None:
                on_episodes(len(trainer.records) - seen)
            if trainer.phase == "test":
                finished = [
                    k
                    for k in range(trainer.K)
                    if trainer.done_count[k] >= target
                    and (cells[trainer.members[k][0]].cell_id, trainer.members[k][1]) not in written
                ]
                if finished:
                    _emit(trainer, cells, finished, chunk, start, written, on_row)
            seen = len(trainer.records)
        if checkpoint is not None and time.perf_counter() - last_save > 60 * checkpoint_minutes:
            from crs_mujoco.runs import save_torch

            save_torch(checkpoint, {"members": keys, "state": trainer.state_dict()})
            last_save = time.perf_counter()
    rest = [
        k
        for k in range(trainer.K)
        if (cells[trainer.members[k][0]].cell_id, trainer.members[k][1]) not in written
    ]
    if rest:
        _emit(trainer, cells, rest, chunk, start, written, on_row)
    if checkpoint is not None and checkpoint.is_file():
        checkpoint.unlink()
    return int(sum(r["length"] for r in trainer.records))


def _emit(trainer, cells, runs: list[int], chunk: Chunk, start: float, written: set, on_row):
    wanted = set(runs)
    per_run: dict[int, list[dict]] = {k: [] for k in runs}
    for r in trainer.records:
        if r["run"] in wanted:
            per_run[r["run"]].append(r)
    wall = time.perf_counter() - start
    for k in runs:
        c, seed = trainer.members[k]
        on_row(make_row(cells[c], seed, per_run[k], chunk, wall))
        written.add((cells[c].cell_id, seed))


def _ray_chunk(chunk: Chunk, done: set[tuple[str, int]]) -> tuple[list[dict], int]:
    """A chunk's rows, computed in a Ray worker (no checkpoint: the worker's disk is its own)."""
    rows: list[dict] = []
    steps = train_chunk(chunk, done, rows.append)
    return rows, steps


# -- the sweep ------------------------------------------------------------------------
def grid_description(cells: Sequence[Cell], presets: Sequence[str], setting: str, quick: bool):
    return {
        "presets": list(presets),
        "setting": setting,
        "quick": quick,
        "cells": {
            c.cell_id: {"setting": c.setting, "axes": c.axes, "run": c.run.to_dict()} for c in cells
        },
    }


def check_grid(out: Path, grid: dict) -> dict:
    """The grid.json to write: refuses a folder that holds a different grid."""
    path = out / "grid.json"
    if not path.is_file():
        if (out / "rows").is_dir() and any((out / "rows").glob("*.json")):
            raise ValueError(f"{out} holds result rows but no grid.json: choose another --out")
        return grid
    saved = json.loads(path.read_text())
    old, new = set(saved.get("cells", {})), set(grid["cells"])
    if old != new:
        raise ValueError(
            f"{out} holds results of a different grid ({len(old - new)} of its {len(old)} cells "
            f"are not in this one, {len(new - old)} of these {len(new)} are new; presets "
            f"{saved.get('presets')}, setting {saved.get('setting')!r}, quick "
            f"{saved.get('quick')}): choose another --out"
        )
    return {**grid, "seeds": sorted(set(saved.get("seeds", [])) | set(grid.get("seeds", [])))}


def _connect_ray(address: str | None):
    try:
        import ray
    except ImportError:
        raise ValueError("--backend ray needs Ray: pip install 'crs-mujoco[ray]'") from None
    if address and "://" not in address and address != "auto":
        host, _, port = address.rpartition(":")
        try:
            socket.create_connection((host or "127.0.0.1", int(port)), timeout=5).close()
        except (OSError, ValueError) as err:
            raise ValueError(f"cannot reach a Ray cluster at {address!r}: {err}") from None
    try:
        if address:
            ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
        else:
            ray.init(ignore_reinit_error=True, log_to_driver=False, include_dashboard=False)
    except Exception as err:  # ray raises ConnectionError, RuntimeError, ValueError...
        raise ValueError(
            f"cannot start or reach Ray at {address or 'a local instance'}: {err}"
        ) from None
    return ray


def run_sweep(
    presets: Sequence[str],
    out: Path,
    seeds: int = 1,
    setting: str = "both",
    quick: bool = False,
    backend: str = "local",
    ray_address: str | None = None,
    overrides: Sequence[str] = (),
    train_episodes: int | None = None,
    test_episodes: int | None = None,
    max_runs: int = MAX_RUNS,
    checkpoint_minutes: float = 10.0,
    progress: bool = True,
    shard: tuple[int, int] = (0, 1),
    mix_teams: bool = False,
) -> dict:
    """Expand, train and test every missing (cell, seed) of the grid into `out`; a summary.

    `shard=(i, n)` trains only the chunks whose index is i modulo n, so that n processes
    (or machines sharing the folder) can split one grid; each writes its own rows.
    """
    from tqdm.auto import tqdm

    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}: expected one of {BACKENDS}")
    if seeds < 1:
        raise ValueError(f"--seeds={seeds} must be >= 1")
    out = Path(out)
    cells = expand(presets, setting, quick, overrides, train_episodes, test_episodes)
    seed_list = list(range(seeds))
    grid = {**grid_description(cells, presets, setting, quick), "seeds": seed_list}
    grid = check_grid(out, grid)
    rows_dir = out / "rows"
    done = (
        {
            (p.name.rsplit("-s", 1)[0], int(p.stem.rsplit("-s", 1)[1]))
            for p in rows_dir.glob("*.json")
        }
        if rows_dir.is_dir()
        else set()
    )
    index, count = shard
    if not (count >= 1 and 0 <= index < count):
        raise ValueError(f"--shard {index}/{count} is invalid: expected I/N with 0 <= I < N")
    work = [
        ch
        for i, ch in enumerate(chunks(cells, seed_list, max_runs, mix_teams))
        if i % count == index and any((c.cell_id, s) not in done for c, s in ch.members)
    ]
    ray = _connect_ray(ray_address) if backend == "ray" and work else None
    write_json(out / "grid.json", {**grid, "provenance": provenance()})
    total_runs = len(cells) * len(seed_list)
    pending = [(c, s) for ch in work for c, s in ch.members if (c.cell_id, s) not in done]
    if count > 1:
        total_runs = len(done) + len(pending)  # this shard's view
    episodes = sum(c.run.train_episodes + c.run.test_episodes for c, _ in pending)
    bar = tqdm(total=episodes, unit="ep", disable=not progress, desc="sweep", smoothing=0.05)
    new_rows = []

    def on_row(row: dict) -> None:
        path = rows_dir / row_name(row["cell_id"], row["seed"])
        if path.exists():  # never rewrite a result row
            return
        write_json(path, row)
        new_rows.append(row)
        bar.set_postfix(rows=f"{len(done) + len(new_rows)}/{total_runs}", refresh=False)

    start = time.perf_counter()
    env_steps = 0
    if backend == "local":
        for i, ch in enumerate(work):
            bar.set_description(f"sweep chunk {i + 1}/{len(work)} ({len(ch.members)} runs)")
            env_steps += train_chunk(
                ch,
                done,
                on_row,
                bar.update,
                out / "checkpoints" / f"{ch.chunk_id}.pt",
                checkpoint_minutes,
            )
    elif work:
        remote = ray.remote(num_cpus=1)(_ray_chunk)
        tasks = {remote.remote(ch, done): ch for ch in work}
        while tasks:
            ready, _ = ray.wait(list(tasks), num_returns=1)
            ch = tasks.pop(ready[0])
            rows, steps = ray.get(ready[0])
            env_steps += steps
            for row in rows:
                on_row(row)
            bar.update(
                sum(
                    c.run.train_episodes + c.run.test_episodes
                    for c, s in ch.members
                    if (c.cell_id, s) not in done
                )
            )
    bar.close()
    wall = time.perf_counter() - start
    return {
        "out": str(out),
        "cells": len(cells),
        "runs": total_runs,
        "skipped": total_runs - len(pending),
        "new_rows": len(new_rows),
        "chunks": len(work),
        "wall_s": wall,
        "env_steps": env_steps,
        "env_steps_per_s": env_steps / wall if wall > 0 else math.nan,
        "rows": new_rows,
        "shard": list(shard),
    }


def format_sweep_summary(summary: dict) -> str:
    index, count = summary.get("shard", (0, 1))
    runs = f"{summary['runs']} runs" + (f" in shard {index}/{count}" if count > 1 else "")
    lines = [
        f"grid          {summary['cells']} cells, {runs} "
        f"({summary['skipped']} already done, {summary['new_rows']} new rows)",
        f"wall time     {summary['wall_s']:.1f} s in {summary['chunks']} chunk(s)",
        f"env steps     {summary['env_steps']:,} ({summary['env_steps_per_s']:,.0f} per s, "
        "training and test, counting only the runs trained now)",
    ]
    by: dict[tuple[str, str], list[float]] = {}
    for row in summary["rows"]:
        for exp in row["experiments"]:
            by.setdefault((exp, row["setting"]), []).append(row["test"]["success_rate"])
    for (exp, setting), rates in sorted(by.items()):
        lines.append(
            f"{exp:<14}{setting:<8} {len(rates)} new rows, mean test success "
            f"{sum(rates) / len(rates):.3f}"
        )
    lines.append(
        f"rows in       {summary['out']}/rows/; figures and verdicts: "
        f"python -m analysis {summary['out']} --out {summary['out']}/analysis"
    )
    return "\n".join(lines)


# -- command line ---------------------------------------------------------------------
def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register `crs-mujoco sweep`."""
    sw = subparsers.add_parser(
        "sweep",
        help="train and test every cell of an experiment grid (resumes into an existing --out)",
    )
    sw.add_argument(
        "presets",
        nargs="+",
        metavar="PRESET",
        help=f"sweep preset(s) under train/ or TOML paths; 'all' = {' '.join(ALL_PRESETS)}",
    )
    sw.add_argument("--seeds", type=int, default=1, help="seeds 0..S-1 per cell (default 1)")
    sw.add_argument(
        "--setting", default="both", help="'literal', 'walled' or 'both' (default both)"
    )
    sw.add_argument(
        "--quick", action="store_true", help="first and last value of each axis, 4+4 episodes"
    )
    sw.add_argument("--backend", default="local", help="'local' (default) or 'ray'")
    sw.add_argument(
        "--ray-address", default=None, help="an existing Ray cluster (default: a local instance)"
    )
    sw.add_argument("--episodes", type=int, default=None, help="training episodes per run")
    sw.add_argument("--test-episodes", type=int, default=None, help="test episodes per run")
    sw.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a base field of every cell, e.g. dqn.eps_decay_episodes=100 (repeatable)",
    )
    sw.add_argument(
        "--max-runs", type=int, default=MAX_RUNS, help=f"runs per Trainer (default {MAX_RUNS})"
    )
    sw.add_argument(
        "--checkpoint-minutes",
        type=float,
        default=10.0,
        help="minutes between checkpoints of a chunk (local backend; default 10)",
    )
    sw.add_argument(
        "--shard",
        default="0/1",
        metavar="I/N",
        help="train only chunks I, I+N, I+2N, ... (N processes splitting one grid; default 0/1)",
    )
    sw.add_argument(
        "--mix-teams",
        action="store_true",
        help="batch every team size in one Trainer (for GPUs; slower on a small CPU)",
    )
    sw.add_argument("--out", required=True, help="sweep folder (grid.json, rows/)")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.set_defaults(func=cmd_sweep)
    return sw


def cmd_sweep(args: argparse.Namespace) -> Path:
    try:
        index, _, count = args.shard.partition("/")
        try:
            shard = (int(index), int(count))
        except ValueError:
            raise ValueError(f"--shard {args.shard!r} is invalid: expected I/N, e.g. 0/2") from None
        summary = run_sweep(
            args.presets,
            Path(args.out),
            seeds=args.seeds,
            setting=args.setting,
            quick=args.quick,
            backend=args.backend,
            ray_address=args.ray_address,
            overrides=args.set,
            train_episodes=args.episodes,
            test_episodes=args.test_episodes,
            max_runs=args.max_runs,
            checkpoint_minutes=args.checkpoint_minutes,
            progress=not args.quiet,
            shard=shard,
            mix_teams=args.mix_teams,
        )
    except (TypeError, ValueError) as err:
        raise SystemExit(f"error: {err}") from None
    print(format_sweep_summary(summary))
    return Path(args.out)
