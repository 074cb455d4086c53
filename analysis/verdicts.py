"""A verdict per claim of the paper's section 5, computed from the rows with its uncertainty.

Every statistic is computed on the point estimates and on each bootstrap replicate of
`analysis/aggregate.py` (seeds, then test episodes, resampled); its 95% interval is the
2.5-97.5 percentile range of the replicates. A panel is one curve of the paper's
figures: a setting, a start scenario and a team. Rules, per panel:

1. "Success falls as tau grows" (Figs. 9-10): Spearman's rank correlation rho of tau
   and the success rate. supported: the interval of rho lies below 0; contradicted:
   above 0; otherwise inconclusive. A curve (or a replicate) that is the same at every
   tau has no trend and counts as rho = 0 (Spearman's rho is undefined there), so a
   curve of zeros with one success somewhere is not a trend. The pooled version applies
   the same rule to the mean of rho over every panel of a setting (a weaker, average
   statement: success tends to fall with tau across teams and scenarios). With few
   seeds the bootstrap interval is close to [lowest seed, highest seed], so a pooled
   verdict also gets an interval over the seeds: the pooled rho of each seed's own
   curves, and the t interval of their mean (`seed_means`); where the two intervals
   give different verdicts, the claim says so (`intervals_agree: false`).
2. "More pursuers soften the effect of delay" (Figs. 9-10): per scenario and evader
   count, the least-squares slope of success on tau for the largest team minus that of
   the smallest, and for each team minus that of the next smaller one. A comparison
   whose shallower curve falls to FLOOR (0.1) or below at some tau is at the floor and
   counts for neither side: that curve is shallow because it had little left to lose,
   not because its team softened the delay. supported: some comparison off the floor
   has its interval above 0 (the larger team loses less success per step of delay) and
   none below 0 (no added pursuer steepens the decline); contradicted: the same with the
   sides swapped; otherwise inconclusive. The panel lists every team's slope and lowest
   success (`slopes`, `lowest`) and the next-team comparisons (`next_team`).
3. "Success peaks at an interior radius" (Figs. 11-12, rc = rd / 2 in {5, ..., 25}):
   supported when some interior rd has a success rate above both end points, each
   difference with its interval above 0 (the interior rc values 10, 15, 20 are 1/10
   to 1/5 of the 100-cell arena, and the peak's rc is reported); contradicted when
   every interior point lies below an end point with that difference's interval
   below 0; otherwise inconclusive.
4. "The rc / rd ratio shows increase, decrease, increase" (Figs. 13-14): supported
   when there are ratios a < b < c < d with success(b) > success(a),
   success(b) > success(c) and success(d) > success(c), all three differences with
   intervals on the right side of 0; contradicted when no such a, b, c, d exist even
   counting differences whose interval contains 0 as either sign; otherwise
   inconclusive.

The paper's companion statements on the mean steps are tested by the same rules on
minus the mean steps (fewer steps is better): "steps rise with tau" is rule 1 on
-steps (rho's interval below 0: steps rise), "steps are lowest at an interior radius"
is rule 3 on -steps (values are then reported as minus the steps).

A claim's verdict per setting sums its panels: supported when at least half of the
panels are supported and none contradicted, contradicted when at least half are
contradicted and none supported, otherwise mixed (some of each) or inconclusive. No
correction for the many panels is made: each panel's interval is a 95% interval.

The baselines comparison (not a claim of the paper) reports, per setting and scenario,
CRS-DQN's success minus each baseline's with its interval.

Here also: which claims each experiment's points feed and why an experiment got no
judged panel (`not_judged`). The statistics and the summing of panels are in
`analysis/stats.py`, the points grouped by panel in `analysis/panels.py`, and
verdicts.md is written by `analysis/verdicts_md.py`.
"""

from __future__ import annotations

import itertools
import warnings
from collections.abc import Sequence

import numpy as np

from .experiments import EXPERIMENTS, x_key
from .panels import by_panel, curve_at, curves_of, every_panel, panel_entry, seed_curves_of
from .reward_curves import BLOCKS, MIN_R0_VALUES
from .stats import (
    CONTRADICTED,
    INCONCLUSIVE,
    SUPPORTED,
    interval,
    sign_of,
    slope,
    spearman,
    summarize_claim,
    t_interval,
    verdict_of,
)

CLAIMS = {
    "delay_monotone": "success falls monotonically as tau grows (Figs. 9-10)",
    "pursuers_soften_delay": "more pursuers soften the effect of delay (Figs. 9-10)",
    "delay_monotone_pooled": "success falls as tau grows, pooled: mean rho over all panels",
    "delay_steps_rise": "mean steps rise as tau grows (Figs. 9-10)",
    "delay_steps_rise_pooled": "mean steps rise as tau grows, pooled: mean rho over all panels",
    "radius_steps_valley": "mean steps are lowest at an interior radius (Figs. 11-12)",
    "radius_interior_peak": "success peaks at an interior radius, rc about 1/10-1/5 of the arena "
    "(Figs. 11-12)",
    "ratio_up_down_up": "success against rc / rd shows increase, decrease, increase (Figs. 13-14)",
}


# -- the four claims on one panel -----------------------------------------------------
def monotone_decrease(x: Sequence[float], est: np.ndarray, reps: np.ndarray) -> dict:
    """Claim 1 on one curve: est (n,), reps (B, n)."""
    # a curve that is the same at every tau has no trend: rho = 0 (Spearman's is undefined)
    rho = float(np.nan_to_num(spearman(x, np.asarray(est)[None])[0]))
    rho_reps = np.nan_to_num(spearman(x, reps))
    ci = interval(rho_reps)
    verdict = verdict_of(ci, -1)
    return {"rho": rho, "rho_ci95": ci, "verdict": verdict}


FLOOR = 0.1
"""Rule 2: a curve whose success falls to this or below at some tau is at the floor: its
slope is bounded by how little it had left to lose, so a comparison in which it is the
shallower curve does not tell a softening from a floor."""


def _pair(x: Sequence[float], small: tuple, large: tuple) -> dict:
    """slope(large team) - slope(small team) with its interval; each team (est (n,),
    reps (B, n)); `floored` when the shallower of the two curves reaches FLOOR."""
    s_small = float(slope(x, np.asarray(small[0])[None])[0])
    s_large = float(slope(x, np.asarray(large[0])[None])[0])
    ci = interval(slope(x, large[1]) - slope(x, small[1]))
    shallower = large if s_large >= s_small else small
    floored = bool(np.min(shallower[0]) <= FLOOR)
    return {
        "slope_small": s_small,
        "slope_large": s_large,
        "difference": s_large - s_small,
        "difference_ci95": ci,
        "floored": floored,
        "sign": 0 if floored else sign_of(ci),
    }


def softening(x: Sequence[float], teams: Sequence[tuple]) -> dict:
    """Claim 2 on the curves of 2 or more team sizes (sorted by size), each (est (n,),
    reps (B, n)) at the tau values `x`: the largest team against the smallest, and each
    team against the next larger one."""
    ends = _pair(x, teams[0], teams[-1])
    steps = [_pair(x, a, b) for a, b in zip(teams, teams[1:])]
    signs = {s["sign"] for s in (ends, *steps)}  # a comparison at the floor has sign 0
    if 1 in signs and -1 not in signs:
        verdict = SUPPORTED
    elif -1 in signs and 1 not in signs:
        verdict = CONTRADICTED
    else:
        verdict = INCONCLUSIVE
    return {
        "slope_small": ends["slope_small"],
        "slope_large": ends["slope_large"],
        "difference": ends["difference"],
        "difference_ci95": ends["difference_ci95"],
        "floored": ends["floored"],
        "slopes": [round(float(slope(x, np.asarray(t[0])[None])[0]), 4) for t in teams],
        "lowest": [round(float(np.min(t[0])), 4) for t in teams],
        "next_team": [
            {
                "difference": round(s["difference"], 4),
                "difference_ci95": [round(v, 4) for v in s["difference_ci95"]],
                "floored": s["floored"],
            }
            for s in steps
        ],
        "verdict": verdict,
    }


def interior_peak(x: Sequence[float], est: np.ndarray, reps: np.ndarray) -> dict:
    """Claim 3 on one curve (x sorted)."""
    est = np.asarray(est, dtype=np.float64)
    n = len(est)
    best, found, every_below = None, False, True
    for b in range(1, n - 1):
        ci_first = interval(reps[:, b] - reps[:, 0])
        ci_last = interval(reps[:, b] - reps[:, -1])
        s1, s2 = sign_of(ci_first), sign_of(ci_last)
        if s1 == 1 and s2 == 1 and (best is None or est[b] > est[best]):
            best, found = b, True
        if not (s1 == -1 or s2 == -1):
            every_below = False
    verdict = SUPPORTED if found else CONTRADICTED if every_below else INCONCLUSIVE
    argmax = int(np.argmax(est))
    return {
        "argmax_x": x[argmax],
        "peak_x": None if best is None else x[best],
        "values": [round(float(v), 4) for v in est],
        "verdict": verdict,
    }


def up_down_up(x: Sequence[float], est: np.ndarray, reps: np.ndarray) -> dict:
    """Claim 4 on one curve (x sorted)."""
    n = reps.shape[1]
    sign = {}
    for i, j in itertools.combinations(range(n), 2):
        sign[(i, j)] = sign_of(interval(reps[:, j] - reps[:, i]))  # + : rises from i to j
    supported, possible = None, False
    for a, b, c, d in itertools.combinations(range(n), 4):
        steps = (sign[(a, b)], -sign[(b, c)], sign[(c, d)])
        if all(s == 1 for s in steps) and supported is None:
            supported = [x[a], x[b], x[c], x[d]]
        if all(s != -1 for s in steps):
            possible = True
    verdict = SUPPORTED if supported else INCONCLUSIVE if possible else CONTRADICTED
    return {
        "values": [round(float(v), 4) for v in np.asarray(est)],
        "pattern_at": supported,
        "verdict": verdict,
    }


# -- claims over the panels -----------------------------------------------------------
def _claim(name: str, panels: list[dict]) -> dict:
    return summarize_claim(CLAIMS[name], panels)


def _at_least_three(curves: dict) -> dict:
    return {k: v for k, v in curves.items() if len(v[0]) >= 3}


def pooled_rho(curves: dict, seed_curves: dict | None = None) -> list[dict]:
    """Rule 1 on the mean of the panels' rho, one 'panel' per setting (all its teams and
    scenarios); a constant panel counts as rho = 0. With `seed_curves` (`seed_curves_of`),
    also the pooled rho of each seed and the t interval of their mean."""
    out = []
    for setting in sorted({k[0] for k in curves}):
        keys = [k for k in curves if k[0] == setting]
        x = curves[keys[0]][0]
        if not all(curves[k][0] == x for k in keys):
            continue
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            reps = np.nan_to_num(np.stack([spearman(x, curves[k][2]) for k in keys])).mean(0)
            est = float(np.nan_to_num([spearman(x, curves[k][1][None])[0] for k in keys]).mean())
        ci = interval(reps)
        verdict = verdict_of(ci, -1)
        if np.isnan(est):
            verdict = INCONCLUSIVE
        entry = {
            "setting": setting,
            "scenario": "all",
            "team": f"mean of {len(keys)} panels",
            "rho": est,
            "rho_ci95": ci,
            "verdict": verdict,
        }
        if seed_curves is not None:
            entry.update(_seed_means(x, [seed_curves[k][1] for k in keys], verdict))
        out.append(entry)
    return out


def _seed_means(x, per_seed_panels: list[dict], verdict: str) -> dict:
    """The pooled rho of each seed (the mean over the panels of its own curves' rho), the
    t interval of their mean, its verdict and whether it agrees with `verdict`."""
    seeds = sorted(set.intersection(*(set(d) for d in per_seed_panels)))
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        means = [
            float(np.nan_to_num([spearman(x, d[s][None])[0] for d in per_seed_panels]).mean())
            for s in seeds
        ]
    ci = t_interval(means)
    seeds_verdict = INCONCLUSIVE if ci is None else verdict_of(ci, -1)
    return {
        "seed_means": {"seeds": seeds, "rho": means, "rho_ci95": ci, "verdict": seeds_verdict},
        "intervals_agree": seeds_verdict == verdict,
    }


def all_verdicts(pts) -> dict:
    out: dict[str, dict] = {}
    # a panel of fewer than 3 tau values (cells another grid shares, while a grid still
    # runs) has no trend to judge, as a radius panel of fewer than 3 radii
    delay = _at_least_three(curves_of(pts, "delay"))
    if delay:
        panels = [panel_entry(k, **monotone_decrease(*v)) for k, v in delay.items()]
        out["delay_monotone"] = _claim("delay_monotone", panels)
        out["delay_monotone_pooled"] = _claim(
            "delay_monotone_pooled", pooled_rho(delay, seed_curves_of(pts, "delay"))
        )

        soft = []
        for setting, scenario, ne in sorted({(k[0], k[1], k[2][1]) for k in delay}):
            teams = sorted(k[2] for k in delay if k[:2] == (setting, scenario) and k[2][1] == ne)
            if len(teams) < 2:
                continue
            curves = [delay[(setting, scenario, team)] for team in teams]
            # a grid still running may hold more tau values for one team: compare the shared
            common = [x for x in curves[0][0] if all(x in set(c[0]) for c in curves[1:])]
            if len(common) < 2:
                continue
            stats = softening(common, [curve_at(curve, common)[1:] for curve in curves])
            soft.append(
                {
                    "setting": setting,
                    "scenario": scenario,
                    "team": f"{teams[0][0]}P vs {teams[-1][0]}P against {ne}E",
                    "teams": "/".join(f"{team[0]}P" for team in teams),
                    **stats,
                }
            )
        if soft:
            out["pursuers_soften_delay"] = _claim("pursuers_soften_delay", soft)
        steps = _at_least_three(curves_of(pts, "delay", "neg_steps"))
        panels = [panel_entry(k, **monotone_decrease(*v)) for k, v in steps.items()]
        out["delay_steps_rise"] = _claim("delay_steps_rise", panels)
        out["delay_steps_rise_pooled"] = _claim(
            "delay_steps_rise_pooled",
            pooled_rho(steps, seed_curves_of(pts, "delay", "neg_steps")),
        )
    radius = curves_of(pts, "radius")
    if radius:
        panels = [panel_entry(k, **interior_peak(*v)) for k, v in radius.items() if len(v[0]) >= 3]
        out["radius_interior_peak"] = _claim("radius_interior_peak", panels)
        steps = curves_of(pts, "radius", "neg_steps")
        panels = [panel_entry(k, **interior_peak(*v)) for k, v in steps.items() if len(v[0]) >= 3]
        out["radius_steps_valley"] = _claim("radius_steps_valley", panels)
    ratio = curves_of(pts, "ratio")
    if ratio:
        panels = [panel_entry(k, **up_down_up(*v)) for k, v in ratio.items() if len(v[0]) >= 4]
        out["ratio_up_down_up"] = _claim("ratio_up_down_up", panels)
    base = baselines(pts)
    if base:
        out["baselines"] = base
    cross = crossplay_comparison(pts)
    if cross:
        out["crossplay"] = cross
    return out


REPORTS = ("baselines", "crossplay")
"""Entries of the verdicts that are comparisons, not claims of the paper (no per-setting
verdict)."""


CROSSPLAY_PAIRS = {
    "pursuers": (
        "rule-vs-learned",
        "learned pursuers minus rule pursuers, against the learned evader",
    ),
    "evader": (
        "learned-vs-rule",
        "learned pursuers against the learned evader minus against the rule evader",
    ),
}
"""The two cross-play comparisons per panel: the test success minus a pairing's."""


def crossplay_comparison(pts) -> dict | None:
    """What the learning adds over the rule policy, from the cross-play games of the same
    runs: per experiment and panel (setting, scenario, team), the test success (both sides
    learned) minus the rule pursuers' against the learned evader (`pursuers`: below 0,
    the learned pursuers do worse than the rule), and minus the learned pursuers' against
    the rule evader (`evader`: above 0, the rule evader is harder prey than the learned
    one). Each: the mean over the panel's points with its interval (the paired bootstrap
    replicates of `analysis/aggregate.py`), and how many points' own intervals lie below
    and above 0. The experiments of curves only: effectiveness' cells are points of the
    delay curves, and the baselines vary the pursuers' policy themselves."""
    rows = []
    curves = [p for p in pts if p.experiment not in ("effectiveness", "baselines")]
    for (setting, scenario, team), items in every_panel(curves):
        experiment = items[0].experiment
        entry = {
            "experiment": experiment,
            "setting": setting,
            "scenario": scenario,
            "team": f"{team[0]}P/{team[1]}E",
        }
        for name, (key, _) in CROSSPLAY_PAIRS.items():
            here = [p for p in items if key in p.crossplay_reps]
            if not here:
                continue
            est = np.array([p.success - p.crossplay(key) for p in here])
            reps = np.stack([p.success_reps - p.crossplay_reps[key] for p in here], axis=1)
            signs = [sign_of(interval(reps[:, i])) for i in range(len(here))]
            ci = interval(reps.mean(1))
            entry[name] = {
                "points": len(here),
                "mean": round(float(est.mean()), 4),
                "mean_ci95": [round(v, 4) for v in ci],
                "lowest": round(float(est.min()), 4),
                "highest": round(float(est.max()), 4),
                "points_below_0": signs.count(-1),
                "points_above_0": signs.count(1),
            }
        if any(name in entry for name in CROSSPLAY_PAIRS):
            rows.append(entry)
    if not rows:
        return None
    return {"claim": "what the learning adds over the rule policy (cross-play)", "rows": rows}


EXPERIMENT_CLAIMS = {
    "delay": (
        "delay_monotone",
        "delay_monotone_pooled",
        "pursuers_soften_delay",
        "delay_steps_rise",
        "delay_steps_rise_pooled",
    ),
    "radius": ("radius_interior_peak", "radius_steps_valley"),
    "ratio": ("ratio_up_down_up",),
    "effectiveness": ("rewards_rise", "rewards_settle"),
    "r0": ("r0_threshold",),
    "baselines": ("baselines",),
    "loss": ("loss_monotone", "stale_helps"),
    "loss_stale": ("loss_stale_monotone", "stale_helps"),
    "jitter": ("jitter_hurts",),
    "mixed_team": ("mixed_team_better",),
}
"""The verdict entries each experiment's points feed (rules here, in
`analysis/reward_curves.py` and in `analysis/channel.py`)."""


MIN_X = {"delay": 3, "radius": 3, "ratio": 4, "loss": 3, "loss_stale": 3}
"""The x values a panel needs to be judged (a trend, a peak, up-down-up)."""


def not_judged(pts, claims: dict) -> list[str]:
    """Why an experiment whose points are in `pts` got no judged panel in `claims`: one
    line per such experiment (none when every experiment was judged)."""
    out = []
    for experiment in sorted({p.experiment for p in pts}):
        names = EXPERIMENT_CLAIMS.get(experiment, ())
        if any(claims.get(n, {}).get("panels") or claims.get(n, {}).get("rows") for n in names):
            continue
        items = [p for p in pts if p.experiment == experiment]
        panels = by_panel(items, experiment)
        axis = EXPERIMENTS.get(experiment, {}).get("x") or "x"
        values = sorted({len(ps) for _, ps in panels})
        if experiment in ("effectiveness", "r0"):
            episodes = sorted(
                {len(r["train"].get("pursuer_reward") or ()) for p in items for r in p.rows}
            )
            if episodes[0] < BLOCKS:
                out.append(
                    f"{experiment}: training curves of {'/'.join(map(str, episodes))} "
                    f"episode(s), fewer than the {BLOCKS} blocks the reward rules cut a curve into"
                )
                continue
        if experiment in MIN_X or experiment == "r0":
            need = MIN_X.get(experiment, MIN_R0_VALUES)
            xs = sorted({p.x for p in items}, key=x_key)
            shown = ", ".join(str(x) for x in xs)
            unit = "R0" if experiment == "r0" else axis
            out.append(
                f"{experiment}: no panel has the {need} {unit} values its rule needs "
                f"({len(panels)} panel(s) with {'/'.join(map(str, values))} value(s); "
                f"{unit} = {shown})"
            )
            continue
        if experiment == "jitter":
            out.append("jitter: no panel holds the fixed delay beside a jittery one")
            continue
        if experiment == "mixed_team":
            out.append("mixed_team: no panel holds a uniform team beside a mixed one")
            continue
        out.append(f"{experiment}: its {len(items)} point(s) give no panel of its rules")
    return out


def baselines(pts) -> dict | None:
    """CRS-DQN's success minus each pursuer baseline's, per setting and scenario."""
    items = [p for p in pts if p.experiment == "baselines"]
    if not items:
        return None
    rows = []
    for setting, scenario in sorted({(p.setting, p.scenario) for p in items}):
        here = {p.x: p for p in items if (p.setting, p.scenario) == (setting, scenario)}
        ref = here.get("crs-dqn")
        for policy, p in sorted(here.items()):
            row = {
                "setting": setting,
                "scenario": scenario,
                "pursuer_policy": policy,
                "success": p.success,
                "success_ci95": list(p.ci("success")),
                "mean_steps": p.steps,
                "seeds": len(p.rows),
            }
            if ref is not None and policy != "crs-dqn":
                ci = interval(ref.success_reps - p.success_reps)
                row["crs_dqn_minus_this"] = ref.success - p.success
                row["crs_dqn_minus_this_ci95"] = ci
                row["crs_dqn_is"] = {1: "better", -1: "worse", 0: "not distinguishable"}[
                    sign_of(ci)
                ]
            rows.append(row)
    return {"claim": "what the learning adds at the default configuration", "rows": rows}
