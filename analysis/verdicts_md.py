"""verdicts.md: the verdicts as Markdown, and the lines `python -m analysis` prints.

The verdicts are those of `analysis/verdicts.py` (the paper's section 5 and the
comparisons `REPORTS`), `analysis/reward_curves.py` and `analysis/channel.py`: a summary
table of every claim's verdict per setting, why an experiment got no panel, then per
claim its panels' statistics, and the baselines and cross-play comparisons.
"""

from __future__ import annotations

from .stats import CONTRADICTED, INCONCLUSIVE, SUPPORTED
from .verdicts import CROSSPLAY_PAIRS, REPORTS

# what a claim's table holds where it is not what its name suggests (the steps claims
# are judged on minus the mean steps); printed under the claim's heading in verdicts.md
_STEPS_RHO = (
    "rho is Spearman's of tau and *minus* the mean steps (fewer steps is better): "
    "below 0, the steps rise with tau."
)
TABLE_NOTES = {
    "pursuers_soften_delay": "difference: success per step of tau of the largest team minus "
    "the smallest's (slope_large - slope_small); slopes and lowest: every team's slope and "
    "lowest success, smallest team first; next_team: each team's slope minus the next smaller "
    "team's, 'floor' where the shallower of the two curves falls to 0.1 or below (no sign: "
    "rule 2); floored: the same for the largest-minus-smallest difference.",
    "delay_steps_rise": _STEPS_RHO,
    "delay_steps_rise_pooled": _STEPS_RHO,
    "radius_steps_valley": "values are *minus* the mean steps at each radius (fewer steps "
    "is better), so the steps' interior valley is an interior peak of these values.",
}


def _ci(ci) -> str:
    return f"[{ci[0]:.3f}, {ci[1]:.3f}]"


def _next_team(items: list[dict]) -> str:
    return "; ".join(
        f"{d['difference']:+.3f} {_ci(d['difference_ci95'])}" + (" floor" if d["floored"] else "")
        for d in items
    )


_CELL_FORMATS = {
    "slopes": lambda v: ", ".join(f"{s:+.3f}" for s in v),
    "lowest": lambda v: ", ".join(f"{s:.2f}" for s in v),
    "next_team": _next_team,
    "floored": lambda v: "yes" if v else "no",
}
"""How verdicts.md writes the panel statistics that are lists or flags."""


def short_lines(claims: dict) -> list[str]:
    lines = []
    for name, c in claims.items():
        if name in REPORTS:
            continue
        for setting, s in c["per_setting"].items():
            counts = ", ".join(f"{k} {v}" for k, v in s["counts"].items())
            lines.append(f"{name:<24}{setting:<17} {s['verdict']:<13} ({counts})")
    return lines


def markdown(claims: dict, meta: dict) -> str:
    lines = ["# Verdicts", ""]
    lines.append(
        f"{meta['rows']} result rows; bootstrap of {meta['bootstrap_replicates']} replicates "
        f"(seed {meta['bootstrap_seed']}); rules in `analysis/verdicts.py`."
    )
    lines += ["", "| claim | setting | verdict | panels: supported / contradicted / inconclusive |"]
    lines.append("|---|---|---|---|")
    for name, c in claims.items():
        if name in REPORTS:
            continue
        for setting, s in c["per_setting"].items():
            k = s["counts"]
            lines.append(
                f"| {c['claim']} | {setting} | **{s['verdict']}** | "
                f"{k[SUPPORTED]} / {k[CONTRADICTED]} / {k[INCONCLUSIVE]} |"
            )
    reasons = meta.get("not_judged", [])
    if not any(name not in REPORTS for name in claims):
        lines += [
            "",
            "No verdict: no claim has a panel in these rows"
            + (": " + "; ".join(reasons) + "." if reasons else "."),
        ]
    elif reasons:
        lines += ["", "Not judged: " + "; ".join(reasons) + "."]
    for name, c in claims.items():
        if name in REPORTS:
            continue
        lines += ["", f"## {c['claim']}", ""]
        panels = c["panels"]
        if not panels:
            lines.append(
                "No panel: the rows hold none of this claim's experiment"
                + (
                    ", or its panels do not share their x values yet (a grid still running)."
                    if name.endswith("_pooled")
                    else "."
                )
            )
            continue
        if name in TABLE_NOTES:
            lines += [TABLE_NOTES[name], ""]
        stat_keys = [k for k in panels[0] if k not in ("setting", "scenario", "team", "verdict")]
        lines.append("| setting | scenario | team | " + " | ".join(stat_keys) + " | verdict |")
        lines.append("|---" * (4 + len(stat_keys)) + "|")
        for p in panels:
            cells = []
            for k in stat_keys:
                v = p[k]
                if k in _CELL_FORMATS:
                    cells.append(_CELL_FORMATS[k](v))
                elif k == "seed_means":
                    per = ", ".join(f"{r:+.2f}" for r in v["rho"])
                    ci = "-" if v["rho_ci95"] is None else _ci(v["rho_ci95"])
                    cells.append(f"per seed {per}; t interval {ci}: {v['verdict']}")
                elif isinstance(v, float):
                    cells.append(f"{v:.3f}")
                elif isinstance(v, list) and len(v) == 2 and all(isinstance(u, float) for u in v):
                    cells.append(_ci(v))
                else:
                    cells.append(str(v))
            lines.append(
                f"| {p['setting']} | {p['scenario']} | {p['team']} | "
                + " | ".join(cells)
                + f" | {p['verdict']} |"
            )
    if "baselines" in claims:
        lines += ["", "## Baselines at the default configuration", ""]
        lines.append(
            "| setting | scenario | pursuers | seeds | success [95% CI] | mean steps | "
            "CRS-DQN minus this [95% CI] |"
        )
        lines.append("|---|---:|---|---:|---:|---:|---:|")
        for r in claims["baselines"]["rows"]:
            diff = (
                f"{r['crs_dqn_minus_this']:+.3f} {_ci(r['crs_dqn_minus_this_ci95'])} "
                f"({r['crs_dqn_is']})"
                if "crs_dqn_minus_this" in r
                else "-"
            )
            lines.append(
                f"| {r['setting']} | {r['scenario']} | {r['pursuer_policy']} | {r['seeds']} | "
                f"{r['success']:.3f} {_ci(r['success_ci95'])} | {r['mean_steps']:.1f} | {diff} |"
            )
    if "crossplay" in claims:
        lines += ["", "## What the learning adds over the rule policy (cross-play)", ""]
        lines.append(
            "Per panel, the test success (both sides learned) minus a cross-play game's on "
            "the same runs, the mean over the panel's points with its 95% interval, the "
            "lowest and highest point, and how many points' own intervals lie below / above "
            "0. *learned - rule pursuers*: the test minus the rule pursuers' success against "
            "the learned evader (below 0: the rule pursuers do better). *learned - rule "
            "evader*: the test minus the learned pursuers' success against the rule evader "
            "(above 0: the rule evader is harder prey than the learned one)."
        )
        lines += [
            "",
            "| experiment | setting | scenario | team | learned - rule pursuers [95% CI] "
            "| range | points below / above 0 | learned - rule evader [95% CI] | range "
            "| points below / above 0 |",
            "|---|---|---:|---|---:|---:|---:|---:|---:|---:|",
        ]
        for r in claims["crossplay"]["rows"]:
            cells = []
            for name in CROSSPLAY_PAIRS:
                d = r.get(name)
                if d is None:
                    cells += ["-", "-", "-"]
                    continue
                cells += [
                    f"{d['mean']:+.3f} {_ci(d['mean_ci95'])}",
                    f"{d['lowest']:+.3f} to {d['highest']:+.3f}",
                    f"{d['points_below_0']} / {d['points_above_0']} of {d['points']}",
                ]
            lines.append(
                f"| {r['experiment']} | {r['setting']} | {r['scenario']} | {r['team']} | "
                + " | ".join(cells)
                + " |"
            )
    lines.append("")
    return "\n".join(lines)
