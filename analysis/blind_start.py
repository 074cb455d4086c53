"""`python -m analysis.blind_start [PRESET ...] [--setting walled-paper] [--out DIR]`:
how many episodes the pursuers lose before they have perceived anything.

The paper's eq. 21 leaves an evader between rc and rd *missing* while t < tau: no
position tau steps old exists yet (docs/rules.md, reading 5). Scenario 2 starts every
pursuer in that band, so for its first tau steps no pursuer perceives its evader, and
the paper's mask then allows only hover (no aim), whatever the policy; the evader, who
sees everything, flees. An evader that is beyond rd of every pursuer when the window
ends is not perceived again by pursuers that can only hover.

For every cell of the presets' grids (default: those of Figs. 9-14) this plays
fixed policies (default: rule pursuers against rule evaders) on the episodes of the
sweep's test phase count and writes, per cell: the success rate, the share of episodes
in which no pursuer perceived an evader at any step (`never_seen`), that share among
the failed episodes (`never_seen_of_failed`) and the success of the episodes with some
perception (`success_if_seen`). It separates what the start costs from what stale
positions cost during a chase.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from crs_mujoco.experiments.grid import GRID_SETTINGS, expand, sweep_preset_names
from crs_mujoco.experiments.rollout import FIXED_POLICIES, fixed_policy, play
from crs_mujoco.files import atomic_write, write_csv, write_json

from .aggregate import CELL_FIELDS
from .experiments import EXPERIMENTS

PRESETS = ("delay_one_evader", "delay_two_evaders", "radius", "ratio")
COLUMNS = (
    *CELL_FIELDS,
    "episodes",
    "success_rate",
    "never_seen",
    "never_seen_of_failed",
    "success_if_seen",
)


def measure_cell(cell, pursuer: str, evader: str, episodes: int, num_envs: int, seed: int):
    """The rows of one cell from `episodes` episodes: one per experiment of the grid that
    holds it (each with its own x axis), the same numbers in each."""
    env = cell.run.env
    records, _ = play(
        env,
        fixed_policy(pursuer, "pursuer"),
        fixed_policy(evader, "evader"),
        episodes,
        num_envs=num_envs,
        seed=seed,
        progress=False,
    )
    # a record's missing_share is None when no link had both agents in play
    never = [r["missing_share"] in (None, 1.0) for r in records]
    failed = [not r["success"] for r in records]
    seen = [r for r, n in zip(records, never) if not n]
    n_failed = sum(failed)
    numbers = {
        "episodes": len(records),
        "success_rate": sum(r["success"] for r in records) / len(records),
        "never_seen": sum(never) / len(records),
        "never_seen_of_failed": (
            sum(n and f for n, f in zip(never, failed)) / n_failed if n_failed else None
        ),
        "success_if_seen": sum(r["success"] for r in seen) / len(seen) if seen else None,
    }
    rows = []
    for experiment in cell.experiments:
        axis = EXPERIMENTS[experiment]["x"]
        if axis is None:
            continue
        rows.append(
            {
                "experiment": experiment,
                "setting": cell.setting,
                "scenario": env.scenario,
                "n_pursuers": env.n_pursuers,
                "n_evaders": env.n_evaders,
                "axis": axis,
                "x": getattr(env, axis),
                **numbers,
            }
        )
    return rows


def measure(
    presets: Sequence[str] = PRESETS,
    setting: str = "walled-paper",
    pursuer: str = "rule",
    evader: str = "rule",
    episodes: int | None = None,
    num_envs: int = 100,
    seed: int = 0,
    progress: bool = True,
    overrides: Sequence[str] = (),
) -> list[dict]:
    """The rows of every cell of the presets' grids in `setting` (`measure_cell`), sorted
    by experiment, scenario, team and x. `episodes`: default each cell's test episodes;
    `overrides`: `[section.]field=value` items for every cell (e.g.
    `env.known_start=true`: the same cells with the start positions known)."""
    from tqdm.auto import tqdm

    if episodes is not None and episodes < 1:
        raise ValueError(f"--episodes={episodes} is invalid: expected >= 1")
    cells = [
        c
        for c in expand(presets, setting, overrides=overrides)
        if any(EXPERIMENTS[e]["x"] for e in c.axes)
    ]
    rows = []
    for cell in tqdm(cells, desc="cells", unit="cell", disable=not progress):
        n = episodes or cell.run.test_episodes
        rows.extend(measure_cell(cell, pursuer, evader, n, num_envs, seed))
    rows.sort(
        key=lambda r: (r["experiment"], r["scenario"], r["n_evaders"], r["n_pursuers"], r["x"])
    )
    return rows


def _fmt(v) -> str:
    if v is None:
        return "-"
    return f"{v:.3f}" if isinstance(v, float) else str(v)


def markdown(rows: list[dict], meta: dict) -> str:
    """Per experiment and panel, the four numbers at each x."""
    lines = [
        "# The blind start",
        "",
        f"{meta['pursuer']} pursuers against {meta['evader']} evaders, setting "
        f"`{meta['setting']}`"
        + (f" with {', '.join(meta['overrides'])}" if meta.get("overrides") else "")
        + f", {meta['episodes']} episodes a cell (seed {meta['seed']}); "
        "rules in `analysis/blind_start.py`. never seen: the share of episodes in which "
        "no pursuer perceived an evader at any step.",
    ]
    panels: dict[tuple, list[dict]] = {}
    for r in rows:
        key = (r["experiment"], r["scenario"], r["n_pursuers"], r["n_evaders"])
        panels.setdefault(key, []).append(r)
    for (experiment, scenario, npur, nev), items in panels.items():
        axis = items[0]["axis"]
        lines += [
            "",
            f"## {experiment}, scenario {scenario}, {npur}P/{nev}E",
            "",
            f"| {axis} | success | never seen | never seen, of the failed | success if seen |",
            "|---:|---:|---:|---:|---:|",
        ]
        for r in items:
            lines.append(
                f"| {_fmt(r['x'])} | {_fmt(r['success_rate'])} | {_fmt(r['never_seen'])} | "
                f"{_fmt(r['never_seen_of_failed'])} | {_fmt(r['success_if_seen'])} |"
            )
    return "\n".join(lines) + "\n"


def write(rows: list[dict], meta: dict, out: Path) -> None:
    """table.csv, table.md and meta.json in `out`, each written atomically."""
    write_csv(out / "table.csv", [{k: "" if r[k] is None else r[k] for k in COLUMNS} for r in rows])
    text = markdown(rows, meta)
    atomic_write(out / "table.md", lambda f: f.write(text.encode()))
    write_json(out / "meta.json", meta)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.blind_start", description=__doc__)
    ap.add_argument("presets", nargs="*", default=list(PRESETS), help="sweep presets")
    ap.add_argument("--setting", default="walled-paper", choices=GRID_SETTINGS)
    ap.add_argument("--pursuer-policy", default="rule", choices=FIXED_POLICIES)
    ap.add_argument("--evader-policy", default="rule", choices=FIXED_POLICIES)
    ap.add_argument("--episodes", type=int, help="episodes a cell (default: its test episodes)")
    ap.add_argument("--num-envs", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a field of every cell, e.g. env.known_start=true (repeatable)",
    )
    ap.add_argument("--out", type=Path, default=Path("analysis/results/blind-start"))
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    known = sweep_preset_names()
    for name in args.presets:
        if name not in known:
            print(f"error: unknown sweep preset {name!r}: expected one of {known}", file=sys.stderr)
            return 2
    try:
        rows = measure(
            args.presets,
            args.setting,
            args.pursuer_policy,
            args.evader_policy,
            args.episodes,
            args.num_envs,
            args.seed,
            progress=not args.quiet,
            overrides=args.set,
        )
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    meta = {
        "presets": list(args.presets),
        "setting": args.setting,
        "pursuer": args.pursuer_policy,
        "evader": args.evader_policy,
        "episodes": args.episodes or "each cell's test episodes",
        "num_envs": args.num_envs,
        "seed": args.seed,
        "overrides": list(args.set),
    }
    write(rows, meta, args.out)
    print(f"{len(rows)} cells -> {args.out}/table.md, table.csv")
    return 0


if __name__ == "__main__":
    sys.exit(main())
