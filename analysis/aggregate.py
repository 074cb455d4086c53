"""Sweep result rows -> per-cell aggregates with 95% intervals, a results table, verdicts.

Sources are sweep folders (`grid.json` + `rows/`, written by `crs-mujoco sweep`) or
consolidated row files (`rows.jsonl.gz`, written here), so that figures and verdicts can
be rebuilt from committed rows without training; `analysis/rows.py` reads and checks
them. Here: the points (one per cell and experiment) and their bootstrap, the results
table, and `analyze`, the whole analysis (`python -m analysis`, `crs-mujoco analyze`),
which writes the verdicts (`analysis/verdicts.py`, `reward_curves.py`, `channel.py`;
verdicts.md by `verdicts_md.py`), the training blocks (`blocks.py`) and the figures
(`figures.py`).

Uncertainty: a cell's success rate and mean steps are the means over its seeds of each
seed's test-episode mean. Their 95% intervals are percentile intervals of a two-level
bootstrap: seeds are resampled with replacement, then each drawn seed's test episodes
(a success count is redrawn as Binomial(n, p); a mean number of steps as normal with the
seed's standard error, clipped to [1, max_steps]: no interval of mean steps goes below
1 step). Cells are independent runs and are resampled independently;
every statistic of the verdicts (`analysis/verdicts.py`) is recomputed on the same
replicates. With one seed only the test episodes are resampled, so the intervals then
say nothing about seed-to-seed variation.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .experiments import EXPERIMENTS, x_key
from .rows import load_rows, write_rows

BOOTSTRAP = 2000
"""Default bootstrap replicates."""


@dataclass
class Point:
    """One cell of one experiment, aggregated over its seeds."""

    experiment: str
    setting: str
    scenario: int
    n_pursuers: int
    n_evaders: int
    x: object
    """The experiment's axis value (tau, rd, rc, r0, policy; None for effectiveness)."""
    cell_id: str
    rows: list[dict] = field(default_factory=list)
    """One row per seed, sorted by seed."""
    success_reps: np.ndarray | None = None
    """(B,) bootstrap replicates of the success rate."""
    steps_reps: np.ndarray | None = None
    crossplay_reps: dict[str, np.ndarray] = field(default_factory=dict)
    """(B,) bootstrap replicates of each cross-play success rate every row has (the same
    seeds drawn as for `success_reps`, so a difference of the two is paired)."""

    @property
    def seeds(self) -> list[int]:
        return [r["seed"] for r in self.rows]

    @property
    def team(self) -> tuple[int, int]:
        return (self.n_pursuers, self.n_evaders)

    @property
    def success(self) -> float:
        return float(np.mean([r["test"]["success_rate"] for r in self.rows]))

    @property
    def steps(self) -> float:
        return float(np.mean([r["test"]["mean_steps"] for r in self.rows]))

    @property
    def exit_rate(self) -> float:
        return float(np.mean([r["test"]["exit_rate"] for r in self.rows]))

    @property
    def episodes(self) -> int:
        return int(sum(r["test"]["episodes"] for r in self.rows))

    def crossplay(self, key: str) -> float | None:
        """Mean over the seeds of the cross-play success rate `key` (`learn.crossplay`),
        or None where a row has none (rows of earlier versions, or a side that did not
        learn)."""
        values = [r.get("crossplay", {}).get(key, {}).get("success_rate") for r in self.rows]
        if not values or any(v is None for v in values):
            return None
        return float(np.mean(values))

    def ci(self, metric: str) -> tuple[float, float]:
        """The 95% interval of 'success', 'steps' or a cross-play pairing's success."""
        if metric in ("success", "steps"):
            reps = self.success_reps if metric == "success" else self.steps_reps
        else:
            reps = self.crossplay_reps[metric]
        return tuple(float(v) for v in np.percentile(reps, [2.5, 97.5]))


# -- aggregation ----------------------------------------------------------------------
def _x_of(experiment: str, row: dict):
    name = EXPERIMENTS.get(experiment, {}).get("x")
    if name is None:
        return None
    run = row["run"]
    value = run["env"][name] if name in run["env"] else run[name]
    if isinstance(value, list):  # one value per pursuer (a heterogeneous team): a label
        return "/".join(f"{v:g}" for v in value)
    if isinstance(value, float) and value.is_integer():
        return int(value)  # rd = 20.0 and rd = 20 are one point
    return value


def _one_cell_a_point(pts) -> None:
    """Refuse rows in which two cells are one point of a figure (the same experiment,
    setting, scenario, team and x): cells of two protocols, or of other knobs, would be
    drawn and judged as one curve with that x twice."""
    from crs_mujoco.files import first_difference

    seen: dict[tuple, Point] = {}
    for p in pts:
        key = (p.experiment, p.setting, p.scenario, p.n_pursuers, p.n_evaders, x_key(p.x))
        other = seen.setdefault(key, p)
        if other is p:
            continue
        labels = (f"in {other.cell_id}", f"in {p.cell_id}")
        differ = first_difference(other.rows[0]["run"], p.rows[0]["run"], "run", labels)
        raise ValueError(
            f"two cells ({other.cell_id}, {p.cell_id}) are one point of the {p.experiment} "
            f"figure ({p.setting}, scenario {p.scenario}, {p.n_pursuers}P/{p.n_evaders}E, "
            f"x = {p.x}): they differ in {differ}; analyse their rows apart (one --out each)"
        )


def points(rows: Sequence[dict]) -> list[Point]:
    """One Point per (experiment, cell), its rows sorted by seed."""
    out: dict[tuple[str, str], Point] = {}
    for row in rows:
        env = row["run"]["env"]
        for exp in row["experiments"]:
            key = (exp, row["cell_id"])
            if key not in out:
                out[key] = Point(
                    exp,
                    row["setting"],
                    int(env["scenario"]),
                    int(env["n_pursuers"]),
                    int(env["n_evaders"]),
                    _x_of(exp, row),
                    row["cell_id"],
                )
            out[key].rows.append(row)
    for p in out.values():
        p.rows.sort(key=lambda r: r["seed"])
    _one_cell_a_point(out.values())
    return sorted(
        out.values(),
        key=lambda p: (p.experiment, p.setting, p.scenario, p.n_evaders, p.n_pursuers, x_key(p.x)),
    )


def bootstrap(pts: Sequence[Point], replicates: int, seed: int = 0) -> None:
    """Fill each point's success_reps, steps_reps and crossplay_reps (see the module
    docstring).

    Each cell draws from its own generator, seeded by `seed` and its cell id, so that its
    replicates (and every verdict built on them) do not depend on which other rows were
    loaded with it.
    """
    for p in pts:
        rng = np.random.default_rng(
            [seed, int(hashlib.sha1(p.cell_id.encode()).hexdigest()[:8], 16)]
        )
        test = [r["test"] for r in p.rows]
        n = np.array([t["episodes"] for t in test], dtype=np.int64)
        rate = np.array([t["success_rate"] for t in test])
        mean = np.array([t["mean_steps"] for t in test])
        se = np.array([t.get("steps_sd", 0.0) for t in test]) / np.sqrt(n)
        pick = rng.integers(0, len(n), size=(replicates, len(n)))
        p.success_reps = (rng.binomial(n[pick], rate[pick]) / n[pick]).mean(1)
        cap = float(p.rows[0]["run"]["env"]["max_steps"])
        draw = mean[pick] + se[pick] * rng.standard_normal(pick.shape)
        p.steps_reps = np.clip(draw, 1.0, cap).mean(1)  # steps lie in [1, max_steps]
        # the cross-play games of the same runs: the same seeds, drawn after the test's
        # (so adding them changed none of the replicates above)
        p.crossplay_reps = {}
        for key in CROSSPLAY_KEYS:
            games = [r.get("crossplay", {}).get(key) for r in p.rows]
            if any(g is None or g.get("success_rate") is None for g in games):
                continue
            # played on the run's test episodes (rows that do not say how many: as many)
            gn = np.array(
                [g.get("episodes", r["test"]["episodes"]) for g, r in zip(games, p.rows)],
                dtype=np.int64,
            )
            rate = np.array([g["success_rate"] for g in games])
            p.crossplay_reps[key] = (rng.binomial(gn[pick], rate[pick]) / gn[pick]).mean(1)


# -- the results table ----------------------------------------------------------------
CROSSPLAY_KEYS = ("learned-vs-rule", "rule-vs-learned", "learned-vs-random", "random-vs-learned")
"""The cross-play pairings of a row (pursuers first; `crs_mujoco.learn.crossplay`)."""
CROSSPLAY_FIELDS = tuple("xp_" + k.replace("-", "_") for k in CROSSPLAY_KEYS)
"""Table columns: each pairing's success rate, the mean over the seeds."""
CELL_FIELDS = ("experiment", "setting", "scenario", "n_pursuers", "n_evaders", "axis", "x")
"""The columns that name a point of a figure (a cell in one experiment), first in every
table of the analysis."""
TABLE_FIELDS = (
    *CELL_FIELDS,
    "seeds",
    "test_episodes",
    "success_rate",
    "success_lo",
    "success_hi",
    "mean_steps",
    "steps_lo",
    "steps_hi",
    "exit_rate",
    "success_per_seed",
    "train_episodes",
    *CROSSPLAY_FIELDS,
)


def table(pts: Sequence[Point]) -> list[dict]:
    out = []
    for p in pts:
        s_lo, s_hi = p.ci("success")
        t_lo, t_hi = p.ci("steps")
        out.append(
            {
                "experiment": p.experiment,
                "setting": p.setting,
                "scenario": p.scenario,
                "n_pursuers": p.n_pursuers,
                "n_evaders": p.n_evaders,
                "axis": EXPERIMENTS.get(p.experiment, {}).get("x") or "",
                "x": "" if p.x is None else p.x,
                "seeds": len(p.rows),
                "test_episodes": p.episodes,
                "success_rate": round(p.success, 4),
                "success_lo": round(s_lo, 4),
                "success_hi": round(s_hi, 4),
                "mean_steps": round(p.steps, 2),
                "steps_lo": round(t_lo, 2),
                "steps_hi": round(t_hi, 2),
                "exit_rate": round(p.exit_rate, 4),
                "success_per_seed": " ".join(f"{r['test']['success_rate']:.3f}" for r in p.rows),
                "train_episodes": p.rows[0]["train"]["episodes"],
                **{
                    name: "" if (v := p.crossplay(key)) is None else round(v, 4)
                    for name, key in zip(CROSSPLAY_FIELDS, CROSSPLAY_KEYS)
                },
            }
        )
    return out


def table_markdown(rows: Sequence[dict]) -> str:
    lines = []
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["experiment"], r["setting"]), []).append(r)
    for (exp, setting), items in groups.items():
        axis = items[0]["axis"] or "-"
        # the cross-play columns of the pairings some row of the group has
        xp = [f for f in CROSSPLAY_FIELDS if any(r[f] != "" for r in items)]
        xp_head = "".join(f" | {f.removeprefix('xp_').replace('_', '-')}" for f in xp)
        lines += [
            f"### {exp}, {setting}",
            "",
            f"| scenario | team (P/E) | {axis} | seeds | success [95% CI] | mean steps [95% CI] "
            f"| exit rate{xp_head} |",
            "|---:|---:|---:|---:|---:|---:|---:|" + "---:|" * len(xp),
        ]
        for r in items:
            cells = "".join(f" | {r[f]:.3f}" if r[f] != "" else " | -" for f in xp)
            lines.append(
                f"| {r['scenario']} | {r['n_pursuers']}/{r['n_evaders']} | {r['x']} | {r['seeds']} "
                f"| {r['success_rate']:.3f} [{r['success_lo']:.3f}, {r['success_hi']:.3f}] "
                f"| {r['mean_steps']:.1f} [{r['steps_lo']:.1f}, {r['steps_hi']:.1f}] "
                f"| {r['exit_rate']:.3f}{cells} |"
            )
        if xp:
            lines += [
                "",
                "Cross-play columns: the test success rate (mean over the seeds) of the trained "
                "pursuers or evaders against the fixed `rule` / `random` opponents, pursuers "
                "first (`learned-vs-rule`: learned pursuers, rule evader).",
            ]
        lines.append("")
    return "\n".join(lines)


def _write_csv(path: Path, rows: Sequence[dict]) -> None:
    from crs_mujoco.files import atomic_write

    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(TABLE_FIELDS), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write(path, lambda f: f.write(text.getvalue().encode()))


# -- the whole analysis ---------------------------------------------------------------
def run_summary(rows: Sequence[dict]) -> dict:
    """What was run: cells, seeds, episodes and recorded wall time per experiment."""
    out: dict[str, dict] = {}
    chunk_wall: dict[str, float] = {}
    for r in rows:
        chunk = r.get("chunk", {})
        if chunk:
            chunk_wall[chunk["id"]] = max(chunk_wall.get(chunk["id"], 0.0), chunk["wall_s"])
        for exp in r["experiments"]:
            e = out.setdefault(
                exp,
                {"cells": set(), "rows": 0, "seeds": set(), "settings": set(), "episodes": set()},
            )
            e["cells"].add(r["cell_id"])
            e["rows"] += 1
            e["seeds"].add(r["seed"])
            e["settings"].add(r["setting"])
            e["episodes"].add((r["train"]["episodes"], r["test"]["episodes"]))
    summary = {
        exp: {
            "cells": len(e["cells"]),
            "rows": e["rows"],
            "seeds": sorted(e["seeds"]),
            "settings": sorted(e["settings"]),
            "train_test_episodes": sorted(e["episodes"]),
        }
        for exp, e in sorted(out.items())
    }
    return {
        "experiments": summary,
        "rows": len(rows),
        "chunks": len(chunk_wall),
        "chunk_wall_s_total": round(sum(chunk_wall.values()), 1),
        "env_steps": int(sum(r.get("env_steps", {}).get("train", 0) for r in rows))
        + int(sum(r.get("env_steps", {}).get("test", 0) for r in rows)),
    }


def analyze(
    sources: Sequence[Path],
    out: Path,
    replicates: int = BOOTSTRAP,
    seed: int = 0,
    figures: bool = True,
    experiments: Sequence[str] | None = None,
) -> dict:
    """Rows -> out/{rows.jsonl.gz, table.csv, table.md, verdicts.json, verdicts.md,
    training.md, figures/}.

    `experiments`: only these experiments' points (a cell shared with another
    experiment counts in the named ones alone); all rows are still consolidated."""
    from crs_mujoco.files import atomic_write, refuse_foreign_folder, writable_folder, write_json

    from . import verdicts as verdicts_mod
    from . import verdicts_md

    out = writable_folder(Path(out))
    refuse_foreign_folder(out, "analysis")
    rows = load_rows(sources)
    if not rows:
        raise ValueError(f"no result rows in {[str(s) for s in sources]}")
    pts = points(rows)
    if experiments is not None:
        unknown = sorted(set(experiments) - set(EXPERIMENTS))
        if unknown:
            raise ValueError(
                f"unknown experiment(s) {unknown}: expected names among {sorted(EXPERIMENTS)}"
            )
        pts = [p for p in pts if p.experiment in experiments]
        if not pts:
            raise ValueError(f"the rows hold no point of the experiments {list(experiments)}")
    bootstrap(pts, replicates, seed)
    tab = table(pts)
    if not any(Path(s).resolve() == (out / "rows.jsonl.gz").resolve() for s in sources):
        write_rows(out / "rows.jsonl.gz", rows)
    _write_csv(out / "table.csv", tab)
    atomic_write(out / "table.md", lambda f: f.write(table_markdown(tab).encode()))
    from .channel import channel_verdicts
    from .reward_curves import reward_verdicts

    verdicts = {
        **verdicts_mod.all_verdicts(pts),
        **reward_verdicts(pts),
        **channel_verdicts(pts),
    }
    meta = {
        "not_judged": verdicts_mod.not_judged(pts, verdicts),
        "bootstrap_replicates": replicates,
        "bootstrap_seed": seed,
        "only_experiments": None if experiments is None else list(experiments),
        "figures": figures,
        "sources": [str(s) for s in sources],
        **run_summary(rows),
    }
    write_json(out / "verdicts.json", {"meta": meta, "claims": verdicts})
    from . import blocks

    atomic_write(
        out / "training.md",
        lambda f: f.write(blocks.markdown(blocks.training_blocks(pts)).encode()),
    )
    atomic_write(
        out / "verdicts.md", lambda f: f.write(verdicts_md.markdown(verdicts, meta).encode())
    )
    written = []
    if figures:
        from . import figures as figures_mod
        from .channel import channel_figures

        written = figures_mod.all_figures(pts, out / "figures")
        written += channel_figures(pts, out / "figures")
    return {
        "out": out,
        "points": len(pts),
        "rows": len(rows),
        "figures": written,
        "claims": verdicts,
    }


def add_arguments(ap: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The analysis' options, shared by `python -m analysis` and `crs-mujoco analyze`."""
    ap.add_argument("sources", nargs="+", help="sweep folders or rows.jsonl.gz files")
    ap.add_argument("--out", required=True, help="folder for the table, verdicts and figures")
    ap.add_argument("--bootstrap", type=int, default=BOOTSTRAP, help="bootstrap replicates")
    ap.add_argument("--seed", type=int, default=0, help="seed of the bootstrap generator")
    ap.add_argument("--no-figures", action="store_true", help="table and verdicts only")
    ap.add_argument(
        "--experiments",
        default=None,
        metavar="NAME,...",
        help=f"only these experiments (of {', '.join(EXPERIMENTS)}; default all)",
    )
    return ap


DESCRIPTION = "Aggregate sweep rows: results table, verdicts per claim, figures."


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m analysis", description=DESCRIPTION)
    return add_arguments(ap).parse_args(argv)


def run(args: argparse.Namespace) -> Path:
    """The analysis of parsed options (`add_arguments`): writes `--out` and prints what
    it found; a bad option or row is a one-line `SystemExit("error: ...")`."""
    if args.bootstrap < 100:
        raise SystemExit(f"error: --bootstrap={args.bootstrap} must be >= 100")
    try:
        result = analyze(
            [Path(s) for s in args.sources],
            Path(args.out),
            args.bootstrap,
            args.seed,
            not args.no_figures,
            None if args.experiments is None else args.experiments.split(","),
        )
    except ValueError as err:
        raise SystemExit(f"error: {err}") from None
    from .verdicts_md import short_lines

    print(f"{result['rows']} rows, {result['points']} cells x experiments -> {result['out']}/")
    for line in short_lines(result["claims"]):
        print(line)
    if result["figures"]:
        print(f"{len(result['figures'])} figure files in {result['out']}/figures/")
    return Path(args.out)


def main(argv: Sequence[str] | None = None) -> Path:
    return run(parse_args(argv))
