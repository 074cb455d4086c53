"""The points of an experiment grouped as the paper's figures draw them.

A panel is one curve of a figure: a setting, a start scenario and a team (pursuers,
evaders), its points sorted along the experiment's x (`analysis/experiments.py`). A
curve is (x, est (n,), reps (B, n)): one metric's point estimates along x and their
bootstrap replicates (`analysis/aggregate.py`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .experiments import x_key


def by_panel(pts, experiment: str) -> list[tuple[tuple, list]]:
    """The experiment's points by panel (setting, scenario, team), panels sorted, each
    panel's points sorted by x."""
    groups: dict[tuple, list] = {}
    for p in pts:
        if p.experiment == experiment:
            groups.setdefault((p.setting, p.scenario, p.team), []).append(p)
    return [(key, sorted(items, key=lambda p: x_key(p.x))) for key, items in sorted(groups.items())]


def every_panel(pts) -> list[tuple[tuple, list]]:
    """`by_panel` of every experiment with points, in experiment order."""
    out = []
    for experiment in sorted({p.experiment for p in pts}):
        out += by_panel(pts, experiment)
    return out


def curves_of(pts, experiment: str, metric: str = "success"):
    """{(setting, scenario, team): (x sorted, est (n,), reps (B, n))} for an experiment;
    metric 'success', or 'neg_steps' (minus the mean steps: fewer steps is better)."""
    out = {}
    for key, items in by_panel(pts, experiment):
        x = [p.x for p in items]
        if metric == "success":
            est = np.array([p.success for p in items])
            reps = np.stack([p.success_reps for p in items], axis=1)
        else:
            est = -np.array([p.steps for p in items])
            reps = -np.stack([p.steps_reps for p in items], axis=1)
        out[key] = (x, est, reps)
    return out


def seed_curves_of(pts, experiment: str, metric: str = "success") -> dict:
    """{(setting, scenario, team): (x sorted, {seed: (n,) values of that seed's runs})},
    for the seeds every point of the panel has."""
    out = {}
    for key, items in by_panel(pts, experiment):
        seeds = set.intersection(*(set(p.seeds) for p in items))
        per_seed = {}
        for seed in sorted(seeds):
            rows = [next(r for r in p.rows if r["seed"] == seed) for p in items]
            if metric == "success":
                per_seed[seed] = np.array([r["test"]["success_rate"] for r in rows])
            else:
                per_seed[seed] = -np.array([r["test"]["mean_steps"] for r in rows])
        out[key] = ([p.x for p in items], per_seed)
    return out


def curve_at(curve: tuple, xs: Sequence) -> tuple:
    """A curve (x, est (n,), reps (B, n)) at the x values `xs` only (itself when it has
    exactly those: a copy would sum its replicates in another order)."""
    x, est, reps = curve
    if list(x) == list(xs):
        return curve
    idx = [list(x).index(v) for v in xs]
    return list(xs), np.asarray(est)[idx], np.asarray(reps)[:, idx]


def panel_entry(key, **stats) -> dict:
    """A panel's entry in a claim: its setting, scenario and team ('2P/1E'), then `stats`."""
    setting, scenario, team = key
    return {"setting": setting, "scenario": scenario, "team": f"{team[0]}P/{team[1]}E", **stats}
