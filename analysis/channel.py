"""Verdicts on the experiments of the paper's future work (its section 6): the
communication channel (docs/rules.md: Communication channel; presets `train/loss.toml`,
`loss_stale.toml`, `jitter.toml`) and heterogeneous teams (`mixed_team.toml`). Not
claims of the paper. Computed like the
paper's claims (`analysis/verdicts.py`): on the point estimates and on every bootstrap
replicate, 95% percentile intervals, per panel (a setting, a start scenario, a team).

1. "Success falls as packet loss grows" (`loss`, `loss_stale`): rule 1 of verdicts.py
   (Spearman's rho of packet_loss and success; supported when its interval lies below 0).
2. "Keeping stale reports helps" (`loss_stale` against `loss`): the mean over the loss
   values both have of success with reports kept minus success without. supported: the
   interval lies above 0; contradicted: below 0 (keeping them hurts).
3. "A jittery delay hurts more than a fixed one of the same mean" (`jitter`): per delay
   model other than `fixed`, its success minus the fixed delay's. supported: the
   interval lies below 0; contradicted: above 0 (the jitter helps).
4. "A mixed team does better than a uniform one of the same mean radii"
   (`mixed_team`): per panel, the success of the team whose pursuers' radii differ minus
   that of the uniform team. supported: the interval lies above 0; contradicted: below.
"""

from __future__ import annotations

import numpy as np

from .panels import curve_at, curves_of, panel_entry
from .stats import interval, summarize_claim, verdict_of
from .verdicts import monotone_decrease

CHANNEL_CLAIMS = {
    "loss_monotone": "success falls as packet loss grows (tau = 5, nothing kept)",
    "loss_stale_monotone": "success falls as packet loss grows, reports kept 3 steps",
    "stale_helps": "keeping stale reports (3 steps) helps, over the loss values",
    "jitter_hurts": "a jittery delay hurts more than a fixed delay of the same mean (5)",
    "mixed_team_better": "a team of one long-range and short-range pursuers does better "
    "than a uniform team of the same mean radii",
}
"""The channel's claims, by the key they have among the verdicts."""


def _difference(a: tuple, b: tuple) -> tuple[float, list[float]]:
    """mean(a - b) over the x values of two curves (x, est (n,), reps (R, n)) that share
    them, and its interval."""
    est = float(np.mean(np.asarray(a[1]) - np.asarray(b[1])))
    reps = (np.asarray(a[2]) - np.asarray(b[2])).mean(axis=1)
    return est, interval(reps)


def _against_reference(curves: dict, is_reference, names, label, better: int) -> list[dict]:
    """Per panel with exactly one reference point (`is_reference(x)`), each other point's
    success minus the reference's with its interval; supported where the interval lies
    on the claim's side of 0 (`better`: +1 above, -1 below), contradicted on the other.
    names: the panel keys of (the comparison's label, the reference's and the other's
    success)."""
    panels = []
    for key, (x, est, reps) in curves.items():
        refs = [j for j, v in enumerate(x) if is_reference(v)]
        if len(refs) != 1:
            continue
        ref = refs[0]
        for j, value in enumerate(x):
            if j == ref:
                continue
            ci = interval(reps[:, j] - reps[:, ref])
            panels.append(
                panel_entry(
                    key,
                    **{
                        names[0]: label(value, x[ref]),
                        names[1]: float(est[ref]),
                        names[2]: float(est[j]),
                    },
                    difference=float(est[j] - est[ref]),
                    difference_ci95=ci,
                    verdict=verdict_of(ci, better),
                )
            )
    return panels


def channel_verdicts(pts) -> dict:
    """The channel's claims found among the points (an experiment not run gives none)."""
    out: dict[str, dict] = {}
    for experiment, name in (("loss", "loss_monotone"), ("loss_stale", "loss_stale_monotone")):
        curves = curves_of(pts, experiment)
        panels = [
            panel_entry(k, **monotone_decrease(*v)) for k, v in curves.items() if len(v[0]) >= 3
        ]
        if panels:
            out[name] = summarize_claim(CHANNEL_CLAIMS[name], panels)
    plain, kept = curves_of(pts, "loss"), curves_of(pts, "loss_stale")
    panels = []
    for key in sorted(set(plain) & set(kept)):
        common = [x for x in plain[key][0] if x in set(kept[key][0])]
        if not common:
            continue
        diff, ci = _difference(curve_at(kept[key], common), curve_at(plain[key], common))
        verdict = verdict_of(ci, 1)
        panels.append(
            panel_entry(
                key, packet_loss=common, difference=diff, difference_ci95=ci, verdict=verdict
            )
        )
    if panels:
        out["stale_helps"] = summarize_claim(CHANNEL_CLAIMS["stale_helps"], panels)
    panels = _against_reference(
        curves_of(pts, "jitter"),
        is_reference=lambda x: x == "fixed",
        names=("delay", "success_fixed", "success_jitter"),
        label=lambda x, ref: f"{x} - {ref}",
        better=-1,  # the claim: jitter lowers success
    )
    if panels:
        out["jitter_hurts"] = summarize_claim(CHANNEL_CLAIMS["jitter_hurts"], panels)
    panels = _against_reference(
        curves_of(pts, "mixed_team"),
        is_reference=lambda x: not isinstance(x, str),  # one rd for every pursuer
        names=("rd", "success_uniform", "success_mixed"),
        label=lambda x, ref: f"{x} against {ref:g}",
        better=1,  # the claim: the mixed team raises success
    )
    if panels:
        out["mixed_team_better"] = summarize_claim(CHANNEL_CLAIMS["mixed_team_better"], panels)
    return out


# -- figures --------------------------------------------------------------------------
JITTER_ORDER = ("fixed", "uniform", "geometric")


def _team(team: tuple[int, int]) -> str:
    return f"{team[0]}P/{team[1]}E"


def _values(points, metric: str) -> tuple[np.ndarray, np.ndarray]:
    """(y, err) of points for errorbar / bar: the metric and its interval's distances."""
    y = np.array([q.success if metric == "success" else q.steps for q in points])
    return y, np.abs(np.array([q.ci(metric) for q in points]).T - y)


def _axes(ax, metric: str, title: str | None = None) -> None:
    ax.set_ylabel("success rate" if metric == "success" else "mean steps")
    if metric == "success":
        ax.set_ylim(0, 1.05)
    if title:
        ax.set_title(title)


def _bars(ax, groups: list, series: list, find, label, metric: str) -> None:
    """Grouped bars: per group (an x tick) one bar per series, `find(group, series)` the
    point or None, `label(series)` the legend's text."""
    width = 0.8 / len(series)
    for m, one in enumerate(series):
        here = [find(group, one) for group in groups]
        pos = [i - 0.4 + width * (m + 0.5) for i, q in enumerate(here) if q]
        here = [q for q in here if q]
        if here:
            y, err = _values(here, metric)
            ax.bar(pos, y, width, yerr=err, capsize=2, label=label(one))


def _figure(rows: int, height: float):
    from .figures import _plt

    return _plt().subplots(rows, 2, figsize=(10, height * rows), squeeze=False)


def _finish(fig, axes, title: str, items, out, stem: str, ncol: int, bottom: float) -> list:
    from .figures import _legend_below, _save, protocol

    _legend_below(fig, axes[0, 0], ncol=ncol)
    fig.suptitle(
        f"{title} ({items[0].setting}, {protocol(items)})\nerror bars: 95% bootstrap intervals",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, bottom, 1, 1))
    return _save(fig, out, stem)


METRICS = ("success", "steps")


def _loss_figure(loss, out, setting: str) -> list:
    scenarios = sorted({p.scenario for p in loss})
    fig, axes = _figure(len(scenarios), 3.6)
    for row, scenario in enumerate(scenarios):
        for col, metric in enumerate(METRICS):
            ax = axes[row, col]
            for t, team in enumerate(sorted({p.team for p in loss})):
                for exp, style in (("loss", "-"), ("loss_stale", "--")):
                    here = sorted(
                        (
                            q
                            for q in loss
                            if (q.experiment, q.scenario, q.team) == (exp, scenario, team)
                        ),
                        key=lambda q: q.x,
                    )
                    if not here:
                        continue
                    y, err = _values(here, metric)
                    kept = "kept 3 steps" if exp == "loss_stale" else "nothing kept"
                    ax.errorbar(
                        [q.x for q in here],
                        y,
                        yerr=err,
                        color=f"C{t}",
                        ls=style,
                        marker="o",
                        ms=3,
                        capsize=2,
                        label=f"{_team(team)}, {kept}",
                    )
            ax.set_xlabel("packet loss (delayed band)")
            _axes(ax, metric, f"scenario {scenario}")
    title = "packet loss at tau = 5, with and without stale reports"
    return _finish(fig, axes, title, loss, out, f"loss_{setting}", 3, 0.08)


def _jitter_figure(jitter, out, setting: str) -> list:
    scenarios = sorted({p.scenario for p in jitter})
    teams = sorted({p.team for p in jitter})
    fig, axes = _figure(len(scenarios), 3.6)
    for row, scenario in enumerate(scenarios):
        for col, metric in enumerate(METRICS):
            ax = axes[row, col]

            def find(team, model, scenario=scenario):
                key = (scenario, team, model)
                return next((q for q in jitter if (q.scenario, q.team, q.x) == key), None)

            _bars(ax, teams, list(JITTER_ORDER), find, str, metric)
            ax.set_xticks(range(len(teams)), [_team(t) for t in teams])
            _axes(ax, metric, f"scenario {scenario}")
    title = "delay models of mean 5: fixed 5, uniform 1..9, geometric from 1"
    return _finish(fig, axes, title, jitter, out, f"jitter_{setting}", 3, 0.08)


def _mixed_figure(mixed, out, setting: str) -> list:
    panels = sorted({(p.scenario, p.team) for p in mixed})
    radii = sorted({p.x for p in mixed}, key=lambda x: (isinstance(x, str), str(x)))
    fig, axes = _figure(1, 3.8)

    def find(panel, x):
        return next((q for q in mixed if (q.scenario, q.team, q.x) == (*panel, x)), None)

    def label(x) -> str:
        return f"rd = {x}" if isinstance(x, str) else f"rd = {x:g} each"

    for col, metric in enumerate(METRICS):
        ax = axes[0, col]
        _bars(ax, panels, radii, find, label, metric)
        ax.set_xticks(range(len(panels)), [f"sc. {s}, {_team(t)}" for s, t in panels])
        _axes(ax, metric)
    title = "a mixed team against a uniform one of the same mean radii"
    return _finish(fig, axes, title, mixed, out, f"mixed_team_{setting}", 2, 0.1)


def channel_figures(pts, out) -> list:
    """Per setting: `loss_<setting>` (success and mean steps against packet loss, a line
    per team, solid without kept reports, dashed with them; a row per scenario),
    `jitter_<setting>` (bars per team and delay model) and `mixed_team_<setting>` (bars
    per scenario and team, uniform and mixed radii). Error bars: the 95% bootstrap
    intervals. Returns the files written."""
    written = []
    for setting in sorted({p.setting for p in pts}):
        mine = [p for p in pts if p.setting == setting]
        loss = [p for p in mine if p.experiment in ("loss", "loss_stale")]
        if loss:
            written += _loss_figure(loss, out, setting)
        jitter = [p for p in mine if p.experiment == "jitter"]
        if jitter:
            written += _jitter_figure(jitter, out, setting)
        mixed = [p for p in mine if p.experiment == "mixed_team"]
        if mixed:
            written += _mixed_figure(mixed, out, setting)
    return written
