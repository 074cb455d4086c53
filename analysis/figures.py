"""The paper's figures from aggregated points, in its panel layout, as PNG and SVG.

- Figs. 5-6 (r0): one panel per R0, the pursuers' mean reward per training episode,
  scenario 1 (Fig. 5) and scenario 2 (Fig. 6).
- Figs. 7-8 (effectiveness): (a) pursuers' and (b) evaders' mean reward per training
  episode in scenario 1, (c), (d) in scenario 2; one line per team; one evader (Fig. 7)
  and two (Fig. 8).
- Figs. 9-10 (delay): (a) success rate and (b) mean steps against tau in scenario 1,
  (c), (d) in scenario 2; one line per team; one evader (Fig. 9) and two (Fig. 10).
- Figs. 11-14 (radius, ratio): the same four panels as bars.
- baselines: success rate and mean steps per pursuer policy, both scenarios.

Reward curves are smoothed by a centred moving average over `smooth_window` episodes
(a tenth of the training episodes by default), then averaged over seeds; the band is
the range over seeds. Error bars are the bootstrap 95% intervals of
`analysis/aggregate.py`. One figure per experiment, evader count and setting:
`figNN_<experiment>_<setting>.{png,svg}`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .experiments import EXPERIMENTS, x_key

FORMATS = ("png", "svg")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    matplotlib.rcParams["svg.hashsalt"] = "crs-mujoco"  # SVG ids stable across rebuilds
    import matplotlib.pyplot as plt

    return plt


def smooth(y: Sequence[float], window: int) -> np.ndarray:
    """Centred moving average; the window shrinks at the ends."""
    y = np.asarray(y, dtype=np.float64)
    if window <= 1 or len(y) < 2:
        return y
    c = np.concatenate([[0.0], np.cumsum(y)])
    half = window // 2
    i = np.arange(len(y))
    lo = np.clip(i - half, 0, len(y))
    hi = np.clip(i + half + 1, 0, len(y))
    return (c[hi] - c[lo]) / (hi - lo)


def _save(fig, out: Path, stem: str) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for fmt in FORMATS:
        path = out / f"{stem}.{fmt}"
        tmp = out / f".{stem}.tmp.{fmt}"
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format=fmt, metadata=_meta(fmt))
        tmp.replace(path)
        paths.append(path)
    _plt().close(fig)
    return paths


def _meta(fmt: str) -> dict:
    # no creation dates: rebuilding the figures from the same rows gives the same files
    return {"Software": None} if fmt == "png" else {"Date": None, "Creator": None}


def _curve(rows: Sequence[dict], key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean, low, high) over seeds of the smoothed per-episode reward curves."""
    n = min(len(r["train"][key]) for r in rows)
    window = max(1, n // 10)
    ys = np.stack([smooth(r["train"][key][:n], window) for r in rows])
    return ys.mean(0), ys.min(0), ys.max(0)


def _evaders(n: int) -> str:
    return "1 evader" if n == 1 else f"{n} evaders"


def protocol(items) -> str:
    """The runs' protocol for a title: training + test episodes and seeds per cell."""
    rows = [r for p in items for r in p.rows]
    train = sorted({r["train"]["episodes"] for r in rows})
    test = sorted({r["test"]["episodes"] for r in rows})
    seeds = sorted({len(p.rows) for p in items})
    join = "/".join
    return (
        f"{join(map(str, train))} + {join(map(str, test))} episodes, "
        f"{join(map(str, seeds))} seed{'s' if seeds != [1] else ''} per cell"
    )


def _legend_below(fig, ax, ncol: int = 4) -> None:
    """One legend for the figure, below the panels (off the data)."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False)


def _team_label(team: tuple[int, int]) -> str:
    return f"{team[0]} pursuer{'s' if team[0] > 1 else ''}"


def _x_label(experiment: str, x) -> str:
    if experiment == "ratio":
        from fractions import Fraction

        return str(Fraction(int(x), 30).limit_denominator(10))
    return str(x)


def reward_curves_r0(pts, out: Path, setting: str) -> list[Path]:
    plt = _plt()
    written = []
    for fig_no, scenario in ((5, 1), (6, 2)):
        items = sorted(
            (p for p in pts if p.setting == setting and p.scenario == scenario), key=lambda p: p.x
        )
        if not items:
            continue
        cols = 4
        rows = -(-len(items) // cols)
        fig, axes = plt.subplots(
            rows, cols, figsize=(3.2 * cols, 2.4 * rows), squeeze=False, sharey=True
        )
        for ax, p in zip(axes.flat, items):
            mean, lo, hi = _curve(p.rows, "pursuer_reward")
            ep = np.arange(1, len(mean) + 1)
            ax.plot(ep, mean, lw=1.2)
            ax.fill_between(ep, lo, hi, alpha=0.25)
            ax.set_title(f"({chr(97 + items.index(p))}) R0 = {p.x:g}", fontsize=9)
            ax.tick_params(labelsize=7)
        for ax in list(axes.flat)[len(items) :]:
            ax.axis("off")
        fig.supxlabel("training episode")
        fig.supylabel("pursuers' mean episode reward")
        fig.suptitle(
            f"Fig. {fig_no}: reward against R0, scenario {scenario} ({setting}, "
            f"{protocol(items)})\nline: mean over the seeds of the smoothed curves; band: "
            "their lowest and highest",
            fontsize=10,
        )
        fig.tight_layout()
        written += _save(fig, out, f"fig{fig_no:02d}_r0_{setting}")
    return written


def reward_curves_teams(pts, out: Path, setting: str) -> list[Path]:
    plt = _plt()
    written = []
    for fig_no, ne in ((7, 1), (8, 2)):
        items = [p for p in pts if p.setting == setting and p.n_evaders == ne]
        if not items:
            continue
        fig, axes = plt.subplots(2, 2, figsize=(10, 7), squeeze=False, sharey=True)
        for row, scenario in enumerate((1, 2)):
            for col, (key, who) in enumerate(
                (("pursuer_reward", "pursuers"), ("evader_reward", "evaders"))
            ):
                ax = axes[row, col]
                for p in sorted(
                    (p for p in items if p.scenario == scenario), key=lambda p: p.n_pursuers
                ):
                    mean, lo, hi = _curve(p.rows, key)
                    ep = np.arange(1, len(mean) + 1)
                    (line,) = ax.plot(ep, mean, lw=1.2, label=_team_label(p.team))
                    ax.fill_between(ep, lo, hi, alpha=0.2, color=line.get_color())
                ax.set_title(
                    f"({chr(97 + 2 * row + col)}) {who}' mean reward, scenario {scenario}",
                    fontsize=10,
                )
                ax.set_xlabel("training episode")
        _legend_below(fig, axes[0, 0])
        fig.suptitle(
            f"Fig. {fig_no}: {_evaders(ne)} ({setting}, {protocol(items)})\nline: mean over "
            "the seeds of the smoothed curves; band: their lowest and highest",
            fontsize=10,
        )
        fig.tight_layout(rect=(0, 0.05, 1, 1))
        written += _save(fig, out, f"fig{fig_no:02d}_effectiveness_{setting}")
    return written


def metric_panels(pts, out: Path, setting: str, experiment: str, bars: bool) -> list[Path]:
    plt = _plt()
    spec = EXPERIMENTS[experiment]
    written = []
    for fig_no, ne in zip(spec["figures"], (1, 2)):
        items = [p for p in pts if p.setting == setting and p.n_evaders == ne]
        if not items:
            continue
        fig, axes = plt.subplots(2, 2, figsize=(10, 7), squeeze=False, sharey="col")
        xs = sorted({p.x for p in items})
        teams = sorted({p.team for p in items})
        for row, scenario in enumerate((1, 2)):
            for col, (metric, label) in enumerate(
                (("success", "success rate"), ("steps", "mean steps"))
            ):
                ax = axes[row, col]
                width = 0.8 / max(1, len(teams))
                for t, team in enumerate(teams):
                    here = sorted(
                        (p for p in items if p.scenario == scenario and p.team == team),
                        key=lambda p: p.x,
                    )
                    if not here:
                        continue
                    y = np.array([p.success if metric == "success" else p.steps for p in here])
                    ci = np.array([p.ci(metric) for p in here])
                    err = np.abs(ci.T - y)
                    idx = np.array([xs.index(p.x) for p in here], dtype=np.float64)
                    if bars:
                        pos = idx - 0.4 + width * (t + 0.5)
                        ax.bar(pos, y, width, yerr=err, capsize=2, label=_team_label(team))
                    else:
                        ax.errorbar(
                            [p.x for p in here],
                            y,
                            yerr=err,
                            marker="o",
                            ms=3,
                            capsize=2,
                            label=_team_label(team),
                        )
                if bars:
                    ax.set_xticks(range(len(xs)), [_x_label(experiment, x) for x in xs])
                ax.set_xlabel(spec["label"])
                ax.set_ylabel(label)
                if metric == "success":
                    ax.set_ylim(0, 1.05)
                ax.set_title(f"({chr(97 + 2 * row + col)}) {label}, scenario {scenario}")
        _legend_below(fig, axes[0, 0])
        fig.suptitle(
            f"Fig. {fig_no}: {experiment}, {_evaders(ne)} ({setting}, {protocol(items)})\n"
            "error bars: 95% bootstrap intervals (seeds, then test episodes)",
            fontsize=10,
        )
        fig.tight_layout(rect=(0, 0.05, 1, 1))
        written += _save(fig, out, f"fig{fig_no:02d}_{experiment}_{setting}")
    return written


CROSSPLAY_STYLE = {
    "test": ("both learned (the test)", "-", "o", True),
    "learned-vs-rule": ("learned pursuers vs rule evader", "--", "^", False),
    "learned-vs-random": ("learned pursuers vs random evader", ":", "s", False),
    "rule-vs-learned": ("rule pursuers vs learned evader", "-.", "v", True),
    "random-vs-learned": ("random pursuers vs learned evader", (0, (1, 1)), "D", True),
}
"""Label, line style, marker and whether the marker is filled, of each game in the
cross-play figures: no two games share a line style and marker."""
CROSSPLAY_OFFSET = 0.1
"""Sideways offset between the games' points, as a share of the smallest step of x, so
that a game at the same success as another (the learned pursuers against the rule
evader and against the learned one) does not hide it."""


def _offsets(xs: Sequence[float], n: int) -> np.ndarray:
    """(n,) sideways offsets of n games' points, centred on 0."""
    steps = np.diff(sorted(set(xs)))
    unit = float(steps.min()) if len(steps) else 1.0
    return (np.arange(n) - (n - 1) / 2) * CROSSPLAY_OFFSET * unit


def crossplay_panels(pts, out: Path, setting: str, experiment: str) -> list[Path]:
    """Per figure of the experiment: the test success of every team against its x, beside
    each learned side's success against the fixed opponents (the means over the seeds,
    with 95% bootstrap intervals), one panel per scenario and team; each game with its
    own line style and marker, its points offset sideways. None when no row has
    cross-play games."""
    plt = _plt()
    spec = EXPERIMENTS[experiment]
    written = []
    for fig_no, ne in zip(spec["figures"], (1, 2)):
        items = [p for p in pts if p.setting == setting and p.n_evaders == ne]
        if not any(
            p.crossplay(k) is not None for p in items for k in CROSSPLAY_STYLE if k != "test"
        ):
            continue
        teams = sorted({p.team for p in items})
        fig, axes = plt.subplots(
            2, len(teams), figsize=(4.4 * len(teams), 7), squeeze=False, sharey=True
        )
        numeric = all(isinstance(p.x, (int, float)) for p in items)
        for row, scenario in enumerate((1, 2)):
            for col, team in enumerate(teams):
                ax = axes[row, col]
                here = sorted(
                    (p for p in items if p.scenario == scenario and p.team == team),
                    key=lambda p: x_key(p.x),
                )
                xs = np.array([p.x for p in here] if numeric else range(len(here)), float)
                games = [
                    key
                    for key in CROSSPLAY_STYLE
                    if key == "test" or any(p.crossplay(key) is not None for p in here)
                ]
                for key, shift in zip(games, _offsets(xs, len(games))):
                    label, style, marker, filled = CROSSPLAY_STYLE[key]
                    metric = "success" if key == "test" else key
                    ys, err = [], []
                    for p in here:
                        y = p.success if key == "test" else p.crossplay(key)
                        if y is None or (key != "test" and key not in p.crossplay_reps):
                            ys.append(np.nan)
                            err.append((np.nan, np.nan))
                            continue
                        lo, hi = p.ci(metric)
                        ys.append(y)
                        err.append((max(0.0, y - lo), max(0.0, hi - y)))
                    bars = ax.errorbar(
                        xs + shift,
                        ys,
                        yerr=np.array(err).T,
                        linestyle=style,
                        marker=marker,
                        ms=4,
                        lw=1.1,
                        elinewidth=0.8,
                        capsize=2,
                        label=label,
                    )
                    if not filled:
                        bars.lines[0].set_markerfacecolor("white")
                if not numeric:
                    ax.set_xticks(xs, [_x_label(experiment, p.x) for p in here])
                ax.set_ylim(0, 1.05)
                ax.set_xlabel(spec["label"])
                ax.set_title(f"scenario {scenario}, {_team_label(team)}", fontsize=10)
                if col == 0:
                    ax.set_ylabel("test success rate")
        _legend_below(fig, axes[0, 0], ncol=3)
        fig.suptitle(
            f"Fig. {fig_no} cross-play: {experiment}, {_evaders(ne)} ({setting}, "
            f"{protocol(items)})\nlines: test success, the mean over the seeds; error bars: "
            "95% bootstrap intervals; the games' points are set slightly apart along x",
            fontsize=10,
        )
        fig.tight_layout(rect=(0, 0.08, 1, 1))
        written += _save(fig, out, f"fig{fig_no:02d}_{experiment}_{setting}_crossplay")
    return written


def baselines_figure(pts, out: Path) -> list[Path]:
    plt = _plt()
    settings = sorted({p.setting for p in pts})
    fig, axes = plt.subplots(
        len(settings), 2, figsize=(10, 3.5 * len(settings)), squeeze=False, sharey="col"
    )
    for r, setting in enumerate(settings):
        here = [p for p in pts if p.setting == setting]
        policies = sorted({p.x for p in here}, key=lambda x: (x != "crs-dqn", x))
        for c, (metric, label) in enumerate((("success", "success rate"), ("steps", "mean steps"))):
            ax = axes[r, c]
            for s, scenario in enumerate((1, 2)):
                items = {p.x: p for p in here if p.scenario == scenario}
                ys = [
                    (items[x].success if metric == "success" else items[x].steps)
                    if x in items
                    else np.nan
                    for x in policies
                ]
                ci = [items[x].ci(metric) if x in items else (np.nan, np.nan) for x in policies]
                err = np.abs(np.array(ci).T - np.array(ys))
                pos = np.arange(len(policies)) - 0.2 + 0.4 * s
                ax.bar(pos, ys, 0.4, yerr=err, capsize=2, label=f"scenario {scenario}")
            ax.set_xticks(range(len(policies)), policies)
            ax.set_ylabel(label)
            ax.set_title(f"{label}, {setting}: pursuer policy vs a CRS-DQN evader", fontsize=10)
    _legend_below(fig, axes[0, 0])
    fig.suptitle(f"Baselines ({protocol(pts)}); error bars: 95% bootstrap intervals", fontsize=10)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return _save(fig, out, "baselines")


def all_figures(pts, out: Path) -> list[Path]:
    """Every figure the points allow; returns the files written."""
    written: list[Path] = []
    for setting in sorted({p.setting for p in pts}):
        mine = [p for p in pts if p.setting == setting]
        by = {e: [p for p in mine if p.experiment == e] for e in {p.experiment for p in mine}}
        if by.get("r0"):
            written += reward_curves_r0(by["r0"], out, setting)
        if by.get("effectiveness"):
            written += reward_curves_teams(by["effectiveness"], out, setting)
        if by.get("delay"):
            written += metric_panels(by["delay"], out, setting, "delay", bars=False)
        for exp in ("radius", "ratio"):
            if by.get(exp):
                written += metric_panels(by[exp], out, setting, exp, bars=True)
        for exp in ("delay", "radius", "ratio"):
            if by.get(exp):
                written += crossplay_panels(by[exp], out, setting, exp)
    base = [p for p in pts if p.experiment == "baselines"]
    if base:
        written += baselines_figure(base, out)
    return written
