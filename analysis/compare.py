"""`python -m analysis.compare A B [--experiment delay] [--out FILE]`: one experiment's
curves in two result sources, panel by panel (a start scenario and a team present in
both): the least-squares slope of success on the experiment's x in each, and the
difference (B minus A) with its 95% bootstrap interval (each cell's own replicates,
`aggregate.bootstrap`). Written for "does inertia change how delay hurts?" (A the grid
reference `walled-paper`, B `physical`, docs/results.md), for any two settings.

A difference whose interval lies above 0 says that success falls less steeply (or
rises more) in B; below 0, more steeply; otherwise the two slopes are not told apart.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .aggregate import BOOTSTRAP, bootstrap, points
from .panels import curve_at, curves_of
from .rows import load_rows
from .stats import interval, sign_of, slope


def compare(
    a: Sequence[Path], b: Sequence[Path], experiment: str, replicates: int, seed: int = 0
) -> list[dict]:
    """One dict per shared panel: scenario, team, both settings, both slopes, the
    difference with its interval and what it says."""
    sides = []
    for sources in (a, b):
        pts = [p for p in points(load_rows(sources)) if p.experiment == experiment]
        if not pts:
            raise ValueError(
                f"{[str(s) for s in sources]}: no point of the experiment {experiment!r}"
            )
        bootstrap(pts, replicates, seed)
        sides.append(curves_of(pts, experiment))
    out = []
    first = {(k[1], k[2]): (k[0], v) for k, v in sides[0].items()}
    for key, curve_b in sorted(sides[1].items()):
        setting_b, scenario, team = key
        if (scenario, team) not in first:
            continue
        setting_a, curve_a = first[(scenario, team)]
        xs = [x for x in curve_a[0] if x in set(curve_b[0])]
        if len(xs) < 2:
            continue
        ca, cb = curve_at(curve_a, xs), curve_at(curve_b, xs)
        sa = float(slope(xs, np.asarray(ca[1])[None])[0])
        sb = float(slope(xs, np.asarray(cb[1])[None])[0])
        ci = interval(slope(xs, cb[2]) - slope(xs, ca[2]))
        says = {1: f"{setting_b} less steep", -1: f"{setting_b} steeper", 0: "not told apart"}
        out.append(
            {
                "scenario": scenario,
                "team": f"{team[0]}P/{team[1]}E",
                "a": setting_a,
                "b": setting_b,
                "slope_a": sa,
                "slope_b": sb,
                "difference": sb - sa,
                "difference_ci95": ci,
                "says": says[sign_of(ci)],
            }
        )
    return out


def markdown(rows: list[dict], experiment: str) -> str:
    lines = (
        [
            f"| scenario | team | slope of success, {rows[0]['a']} | slope, {rows[0]['b']} | "
            "difference [95% CI] | says |",
            "|---:|---|---:|---:|---:|---|",
        ]
        if rows
        else [f"no panel of {experiment} in both sources"]
    )
    for r in rows:
        lo, hi = r["difference_ci95"]
        lines.append(
            f"| {r['scenario']} | {r['team']} | {r['slope_a']:+.4f} | {r['slope_b']:+.4f} | "
            f"{r['difference']:+.4f} [{lo:+.4f}, {hi:+.4f}] | {r['says']} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("a", type=Path, help="the reference: a sweep folder or a result folder")
    p.add_argument("b", type=Path, help="the other source")
    p.add_argument("--experiment", default="delay", help="the experiment (default delay)")
    p.add_argument("--bootstrap", type=int, default=BOOTSTRAP, help="replicates per cell")
    p.add_argument("--out", type=Path, help="also write the table to this markdown file")
    args = p.parse_args(argv)
    try:
        rows = compare([args.a], [args.b], args.experiment, args.bootstrap)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    text = markdown(rows, args.experiment)
    print(text, end="")
    if args.out:
        from crs_mujoco.files import atomic_write

        atomic_write(args.out, lambda f: f.write(text.encode()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
