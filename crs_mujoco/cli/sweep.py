"""`crs-mujoco sweep`: train and test every cell of an experiment grid into a folder."""

from __future__ import annotations

import argparse
from pathlib import Path

from crs_mujoco.experiments.grid import ALL_PRESETS, MAX_RUNS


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
        if row["test"]["success_rate"] is None:  # no test episodes
            continue
        for exp in row["experiments"]:
            by.setdefault((exp, row["setting"]), []).append(row["test"]["success_rate"])
    for (exp, setting), rates in sorted(by.items()):
        lines.append(
            f"{exp:<14}{setting:<17} {len(rates)} new rows, mean test success "
            f"{sum(rates) / len(rates):.3f}"
        )
    lines.append(
        f"rows in       {summary['out']}/rows/; figures and verdicts: "
        f"crs-mujoco analyze {summary['out']} --out {summary['out']}/analysis"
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
        "--setting",
        default="grid",
        metavar="NAMES",
        help="settings, comma-separated: exit-paper (the paper's rules), walled-paper "
        "(walls instead of exits), walled-halfplane (walls and the halfplane masks), "
        "physical (walled-paper with bodies, forces and contacts), physical-obstacles "
        "(the same among random obstacles); 'grid' (default: the three grid settings), "
        "'all' or 'both' (exit-paper,walled-halfplane)",
    )
    sw.add_argument(
        "--quick", action="store_true", help="first and last value of each axis, 4+4 episodes"
    )
    sw.add_argument("--backend", default="local", help="'local' (default) or 'ray'")
    sw.add_argument(
        "--ray-address",
        default=None,
        help="an existing Ray cluster (default: a local instance, listening on 127.0.0.1 only)",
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
    sw.add_argument(
        "--rows-from",
        action="append",
        default=[],
        metavar="SOURCE",
        help="first adopt this grid's runs from committed rows (e.g. analysis/results/X/"
        "rows.jsonl.gz) or another sweep folder: they are not trained again (repeatable)",
    )
    sw.add_argument("--out", required=True, help="sweep folder (grid.json, rows/)")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.set_defaults(func=cmd_sweep)
    return sw


def cmd_sweep(args: argparse.Namespace) -> Path:
    from crs_mujoco.cli.runs import out_folder
    from crs_mujoco.experiments.sweep import run_sweep  # imports torch: only for a sweep

    try:
        out = out_folder(args.out)
        index, _, count = args.shard.partition("/")
        try:
            shard = (int(index), int(count))
        except ValueError:
            raise ValueError(f"--shard {args.shard!r} is invalid: expected I/N, e.g. 0/2") from None
        summary = run_sweep(
            args.presets,
            out,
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
            rows_from=[Path(p) for p in args.rows_from],
        )
    except (TypeError, ValueError) as err:
        raise SystemExit(f"error: {err}") from None
    print(format_sweep_summary(summary))
    return out
