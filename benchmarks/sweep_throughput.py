"""Throughput of `crs-mujoco sweep` on the whole grid of one setting, and its projection.

The grid is every cell of the paper's Figs. 5-14 (`crs_mujoco.experiments.grid.ALL_PRESETS`) in
one setting at one seed, with the paper's protocol (1000 training + 500 test episodes),
cut into the sweep's own chunks (one Trainer each, grouped by team size). For every
chunk the script measures a real slice:

1. training: a Trainer of the chunk's runs is stepped until every run is past
   `learning_starts` (the warm-up is timed too), then for `--seconds` of locksteps in
   which every run steps its env and updates both sides;
2. test: a Trainer of the same runs with `train_episodes = 0` is stepped for a fifth of
   `--seconds` (ε = 0, no updates).

env-steps/s = env steps of the runs still in their phase / seconds. The projection of
the whole grid adds, per chunk, runs x 1000 x L_train / training rate + runs x 500 x
L_test / test rate, for three episode lengths L: those seen in the timed windows (early,
near-random episodes), those of a finished sweep's rows (`--lengths-from DIR`: trained
episodes, if given), and `max_steps` (every episode to the end). A lockstep trainer also
waits for its slowest run, which this projection ignores (it assumes the runs of a
chunk have equal episode lengths).

With `--end-to-end E,T` it also sweeps the whole grid for real at a reduced protocol (E
training + T test episodes per run, every chunk trained and tested to its end through
`sweep.train_chunk`, the lockstep waiting for each chunk's slowest run included), twice
side by side: cut into chunks of one team size each (`crs-mujoco sweep`'s default) and
with the team sizes batched together (`--mix-teams`), and prints the wall times and
their ratio. `--end-to-end-only` skips the windows.

Run:  MUJOCO_GL=egl .venv/bin/python benchmarks/sweep_throughput.py [--setting walled-halfplane]
      [--seconds 20] [--lengths-from analysis/results/section5/rows.jsonl.gz] [--json PATH]
"""

from __future__ import annotations

import argparse
import dataclasses
import gzip
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_common import base_machine_info, fmt_rate, set_gl, verdict  # noqa: E402

TRAIN_EPISODES = 1000
TEST_EPISODES = 500
TARGET_MINUTES = 40.0
"""The whole grid of one setting at one seed, 1000 + 500 episodes per cell."""


def _window(trainer, seconds: float, warm: bool) -> dict[str, Any]:
    """Step `trainer` for `seconds` (after the warm-up if `warm`); steps, time, lengths."""
    t0 = time.perf_counter()
    if warm:  # until every run updates in every lockstep
        need = trainer.run.dqn.learning_starts
        while trainer.env_steps.min() < need and trainer.advance():
            pass
    else:  # past the env's construction (the model is compiled at the first step)
        for _ in range(5):
            trainer.advance()
    warm_s = time.perf_counter() - t0
    n_records = len(trainer.records)
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        active = int((trainer.done_count < trainer.target()).sum())
        if not trainer.advance():
            break
        steps += active
    wall = time.perf_counter() - t0
    lengths = [r["length"] for r in trainer.records[n_records:]]
    return {
        "env_steps": steps,
        "seconds": wall,
        "rate": steps / wall if wall > 0 else float("nan"),
        "episodes": len(lengths),
        "mean_length": sum(lengths) / len(lengths) if lengths else None,
        "warmup_s": warm_s,
    }


def lengths_from(source: Path, setting: str) -> tuple[float, float] | None:
    """Mean training and test episode lengths of the `setting` rows of a finished sweep.

    `source`: a sweep folder or a consolidated `rows.jsonl.gz` (as `analysis` writes).
    """
    if source.is_dir():
        rows = [json.loads(p.read_text()) for p in (source / "rows").glob("*.json")]
    else:
        with gzip.open(source, "rt") as f:
            rows = [json.loads(line) for line in f if line.strip()]
    from crs_mujoco.experiments.grid import setting_name

    rows = [r for r in rows if setting_name(r.get("setting", "")) == setting_name(setting)]
    if not rows:
        return None
    train = sum(r["env_steps"]["train"] for r in rows) / sum(r["train"]["episodes"] for r in rows)
    test = sum(r["env_steps"]["test"] for r in rows) / sum(r["test"]["episodes"] for r in rows)
    return train, test


FLOOR_TARGET = 0.45
"""Training at least this fraction of the floor set by the learner's matmuls."""


def torch_threads() -> int:
    import torch

    return torch.get_num_threads()


def matmul_rate(members: int, width: int, threads: int, seconds: float = 1.0) -> float:
    """Multiply-adds per second of batched fp32 matmuls of the learner's dominant shape:
    `members` products of a (64, width) batch by a (width, width) layer."""
    import torch

    if threads:
        torch.set_num_threads(threads)
    a = torch.randn(members, 64, width)
    b = torch.randn(members, width, width)
    for _ in range(10):
        torch.bmm(a, b)
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        torch.bmm(a, b)
        n += 1
    return n * members * 64 * width * width / (time.perf_counter() - start)


def update_macs(run) -> float:
    """Multiply-adds one training env step of one run costs its learning sides: per side,
    a batch update (online forward, target forward, backward at about twice a forward) and
    the forward pass that chose its agents' moves."""
    from crs_mujoco.game.sides import SIDES

    total = 0.0
    for name, side in SIDES.items():
        if not run.learns(name):
            continue
        sizes = [side.obs_dim(run.game), *run.dqn.hidden, side.n_moves]
        forward = sum(a * b for a, b in zip(sizes, sizes[1:]))
        copies = 1 if run.dqn.share_network else side.count(run.game)
        total += copies * 4 * run.dqn.batch_size * forward + side.count(run.game) * forward
    return total


def end_to_end(setting: str, train: int, test: int, threads: int) -> dict[str, Any]:
    """Wall time of the whole grid at `train` + `test` episodes: split by team, and mixed."""
    from crs_mujoco.experiments import grid, sweep

    cells = grid.expand(list(grid.ALL_PRESETS), setting, train_episodes=train, test_episodes=test)
    if threads:
        cells = [
            dataclasses.replace(c, run=dataclasses.replace(c.run, torch_threads=threads))
            for c in cells
        ]
    out = {"train_episodes": train, "test_episodes": test, "cells": len(cells)}
    for name, mix in (("one team size a chunk", False), ("team sizes together", True)):
        cut = grid.chunks(cells, [0], mix_teams=mix)
        t0 = time.perf_counter()
        steps = sum(sweep.train_chunk(ch, set(), lambda row: None) for ch in cut)
        wall = time.perf_counter() - t0
        out[name] = {
            "chunks": [len(ch.members) for ch in cut],
            "wall_s": wall,
            "env_steps": steps,
            "rate": steps / wall,
        }
        print(
            f"end to end, {name}: {len(cut)} chunks {out[name]['chunks']}, {wall:.1f} s, "
            f"{steps:,} env steps, {fmt_rate(steps / wall)} env-steps/s",
            flush=True,
        )
    split, mixed = out["one team size a chunk"], out["team sizes together"]
    out["speedup"] = split["wall_s"] / mixed["wall_s"]
    return out


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    args = parse_args(argv)
    set_gl()
    from crs_mujoco.experiments import grid

    e2e = None
    if args.end_to_end:
        train, test = (int(x) for x in args.end_to_end.split(","))
        print(f"machine: {base_machine_info()}")
        e2e = end_to_end(args.setting, train, test, args.threads)
        print(
            f"\n| whole {args.setting} grid, seed 0, {train} + {test} episodes | chunks | wall time "
            "| env steps | env-steps/s |\n|---|---|---:|---:|---:|"
        )
        for name in ("one team size a chunk", "team sizes together"):
            r = e2e[name]
            print(
                f"| {name} | {len(r['chunks'])} ({', '.join(map(str, r['chunks']))} runs) | "
                f"{r['wall_s'] / 60:.2f} min | {r['env_steps']:,} | {fmt_rate(r['rate'])} |"
            )
        print(f"\nteam sizes together: {e2e['speedup']:.2f}x the speed of one team size a chunk")
        if args.end_to_end_only:
            if args.json:
                Path(args.json).write_text(json.dumps({"end_to_end": e2e}, indent=2) + "\n")
            return {"end_to_end": e2e}
    from crs_mujoco.learn.trainer import Trainer

    cells = grid.expand(list(grid.ALL_PRESETS), args.setting)
    seeds = list(range(args.seeds))
    all_chunks = grid.chunks(cells, seeds, args.max_runs)
    chunks = all_chunks
    if args.chunks:
        chunks = chunks[: args.chunks]
    machine = base_machine_info()
    print(f"machine: {machine}")
    print(
        f"grid: {len(cells)} cells x {len(seeds)} seed(s) ({args.setting}, {TRAIN_EPISODES} + "
        f"{TEST_EPISODES} episodes each) in {len(all_chunks)} chunks of at most {args.max_runs} "
        f"runs; measuring {len(chunks)}"
    )
    results = []
    for ch in chunks:
        runs = [
            dataclasses.replace(c.run, seeds=(seed,), torch_threads=args.threads)
            for c, seed in ch.members
        ]
        game = runs[0].game
        trainer = Trainer(runs)
        threads = torch_threads()
        macs = matmul_rate(len(runs), max(runs[0].dqn.hidden), threads)
        floor = macs / update_macs(runs[0])
        train = _window(trainer, args.seconds, warm=True)
        test_runs = [dataclasses.replace(r, train_episodes=0) for r in runs]
        test = _window(Trainer(test_runs), args.seconds / 5, warm=False)
        results.append(
            {
                "chunk": ch.chunk_id,
                "runs": len(runs),
                "team": f"{game.n_pursuers}P/{game.n_evaders}E",
                "max_steps": max(r.env.max_steps for r in runs),
                "train": train,
                "test": test,
                "matmul_macs_per_s": macs,
                "floor_env_steps_per_s": floor,
                "fraction_of_floor": train["rate"] / floor,
            }
        )
        print(
            f"chunk {ch.chunk_id} {game.n_pursuers}P/{game.n_evaders}E {len(runs):>3} runs: "
            f"training {fmt_rate(train['rate'])} env-steps/s (warm-up {train['warmup_s']:.1f} s, "
            f"mean length {train['mean_length'] or float('nan'):.1f}), "
            f"test {fmt_rate(test['rate'])} env-steps/s; floor {fmt_rate(floor)} env-steps/s "
            f"({macs / 1e9:.1f} G multiply-adds/s): {train['rate'] / floor:.0%} of it"
        )
    real = lengths_from(Path(args.lengths_from), args.setting) if args.lengths_from else None
    projections = {}
    for name in ("window", "sweep rows", "max_steps"):
        if name == "sweep rows" and real is None:
            continue
        total = 0.0
        for r in results:
            if name == "window":
                lt = r["train"]["mean_length"] or r["max_steps"]
                ls = r["test"]["mean_length"] or r["max_steps"]
            elif name == "sweep rows":
                lt, ls = real
            else:
                lt = ls = r["max_steps"]
            total += r["runs"] * TRAIN_EPISODES * lt / r["train"]["rate"]
            total += r["runs"] * TEST_EPISODES * ls / r["test"]["rate"]
        measured = len(results) < len(all_chunks)
        projections[name] = {"minutes": total / 60, "partial": measured}
    steps = sum(r["train"]["env_steps"] for r in results)
    secs = sum(r["train"]["seconds"] for r in results)
    # the floor of the whole training: every env step at its chunk's floor rate
    floor_secs = sum(r["train"]["env_steps"] / r["floor_env_steps_per_s"] for r in results)
    data = {
        "fraction_of_floor": floor_secs / secs if secs else None,
        "machine": machine,
        "setting": args.setting,
        "cells": len(cells),
        "seeds": len(seeds),
        "max_runs": args.max_runs,
        "chunks": results,
        "training_rate_overall": steps / secs if secs else None,
        "lengths_from_rows": real,
        "projection_minutes": projections,
        "end_to_end": e2e,
    }
    print()
    print("| episode lengths assumed | projected wall time of the grid |")
    print("|---|---:|")
    for name, p in projections.items():
        note = " (measured chunks only)" if p["partial"] else ""
        print(f"| {name} | {p['minutes']:.1f} min{note} |")
    print(
        f"\ntraining env-steps/s over the timed windows: {fmt_rate(data['training_rate_overall'])}"
        f", {data['fraction_of_floor']:.0%} of the matmul floor measured in this run "
        f"(target {FLOOR_TARGET:.0%})"
    )
    for name, p in projections.items():
        print(
            f"target <= {TARGET_MINUTES:.0f} min with {name} lengths: "
            f"{verdict(p['minutes'] <= TARGET_MINUTES)}"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(data, indent=2) + "\n")
    return data


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    from crs_mujoco.experiments.grid import MAX_RUNS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--setting",
        default="walled-halfplane",
        help="one setting: exit-paper, walled-paper or walled-halfplane (default)",
    )
    ap.add_argument("--seconds", type=float, default=20.0, help="timed training seconds a chunk")
    ap.add_argument("--chunks", type=int, default=0, help="measure only the first N chunks")
    ap.add_argument("--seeds", type=int, default=1, help="seeds 0..S-1 per cell (default 1)")
    ap.add_argument(
        "--max-runs", type=int, default=MAX_RUNS, help=f"runs per chunk (default {MAX_RUNS})"
    )
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: the trainer's auto)")
    ap.add_argument(
        "--lengths-from", default=None, help="a finished sweep folder or its rows.jsonl.gz"
    )
    ap.add_argument(
        "--end-to-end",
        default=None,
        metavar="E,T",
        help="also sweep the whole grid at E + T episodes, split by team and mixed",
    )
    ap.add_argument("--end-to-end-only", action="store_true", help="skip the timed windows")
    ap.add_argument("--json", default=None, help="also write the figures here")
    args = ap.parse_args(argv)
    for name in ("seeds", "max_runs"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} {getattr(args, name)}: expected an integer >= 1")
    if args.end_to_end is not None:
        parts = args.end_to_end.split(",")
        if len(parts) != 2 or not all(x.strip().isdigit() and int(x) >= 1 for x in parts):
            ap.error(f"--end-to-end {args.end_to_end!r}: expected E,T, two integers >= 1")
    elif args.end_to_end_only:
        ap.error("--end-to-end-only needs --end-to-end E,T")
    return args


if __name__ == "__main__":
    main()
