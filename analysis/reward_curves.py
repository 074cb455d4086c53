"""Verdicts on the paper's statements about the training reward curves (Figs. 5-8).

The paper (section 5.2) says of the curves of the pursuers' mean reward and the
evaders' reward over the 1000 training episodes:

- Figs. 7-8: the pursuers' reward rises with training and the evaders' falls; the
  curves enter a stable range after about 400 episodes with one evader, 600 with two;
- Figs. 5-6 (2 pursuers, 1 evader, R0 = 10..120): the pursuers' reward converges once
  R0 reaches 50 in scenario 1 and 70 in scenario 2.

Each run's curve is cut into 10 blocks of a tenth of its training episodes (100 at the
paper's protocol), and a block's value is its mean. Rules, per panel (a setting, a
start scenario, a team; for Figs. 5-6 also an R0), each statistic computed per seed and
its 95% interval the t interval over the seeds (a panel with one seed is inconclusive):

1. `rewards_rise`: the change from the first block to the last, for the pursuers and for
   the evaders. supported: the pursuers' interval above 0 and the evaders' below 0;
   contradicted: either side's interval on the wrong side of 0; otherwise inconclusive.
2. `rewards_settle`: the share of the curve's range left after the paper's episode T
   (400 of 1000 with one evader, 600 with two, scaled to the run's episodes): the spread
   (highest minus lowest) of the pursuers' block means from T on, over the spread of all
   ten. A curve that moved before T and then stayed has a small share; one that still
   moves after T, or never moved at all (noise only), a large one. supported: the
   interval below SETTLED_SHARE; contradicted: above it; otherwise inconclusive.
3. `r0_threshold`: per setting and scenario, an R0 "converges" when both rules above are
   supported for its cell's pursuers (rule 1's pursuer part only: Figs. 5-6 plot the
   pursuers alone), "does not converge" when either is contradicted (the pursuers'
   reward falls, or moves on after T), and is undetermined otherwise: an R0 not shown
   to converge is not thereby shown not to. The threshold is the smallest R0 from which
   every larger R0 of the grid converges; the thresholds the rows allow are those that
   an undetermined R0 could make, either way (every R0 from it on converges or is
   undetermined, and the R0 below it does not converge or is undetermined; "none" where
   no R0 converges). supported: every threshold allowed is the paper's (50 / 70) or a
   grid step from it; contradicted: none is (also when the only one allowed is "none":
   some R0 above the paper's is shown not to converge); otherwise inconclusive. A
   scenario with fewer than MIN_R0_VALUES values of R0 is not judged.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .stats import CONTRADICTED, INCONCLUSIVE, SUPPORTED, summarize_claim, t_interval

BLOCKS = 10
"""Blocks a training curve is cut into (100 episodes each at the paper's protocol)."""
SETTLED_SHARE = 0.5
"""Rule 2: a curve has settled by T when less than this share of its range is left after T."""
SETTLE_AT = {1: 0.4, 2: 0.6}
"""The paper's T as a fraction of the training episodes, by the number of evaders."""
MIN_R0_VALUES = 3
"""Rule 3 needs at least this many R0 values of a scenario."""
PAPER_R0_THRESHOLD = {1: 50, 2: 70}
"""The R0 from which the paper's Figs. 5-6 converge, by start scenario."""

CLAIMS = {
    "rewards_rise": "the pursuers' training reward rises and the evaders' falls (Figs. 7-8)",
    "rewards_settle": "the training rewards are stable after about 400 episodes with one evader, "
    "600 with two (Figs. 7-8)",
    "r0_threshold": "the pursuers' reward converges from R0 = 50 in scenario 1, 70 in "
    "scenario 2 (Figs. 5-6)",
}


def blocks(curve: Sequence[float], n: int = BLOCKS) -> np.ndarray:
    """The means of `n` consecutive equal blocks of `curve` (a remainder is dropped)."""
    y = np.asarray(curve, dtype=np.float64)
    size = len(y) // n
    if size < 1:
        raise ValueError(f"a curve of {len(y)} episodes cannot be cut into {n} blocks")
    return y[: size * n].reshape(n, size).mean(1)


def change(curve: Sequence[float]) -> float:
    """Last block's mean minus the first's."""
    b = blocks(curve)
    return float(b[-1] - b[0])


def share_after(curve: Sequence[float], fraction: float) -> float:
    """Spread of the block means from `fraction` of the curve on, over the spread of all."""
    b = blocks(curve)
    start = int(round(fraction * BLOCKS))
    whole = b.max() - b.min()
    if whole == 0:
        return 1.0  # a constant curve never moved: nothing converged
    return float((b[start:].max() - b[start:].min()) / whole)


def _sign(ci: list[float] | None) -> int:
    if ci is None:
        return 0
    return 1 if ci[0] > 0 else -1 if ci[1] < 0 else 0


def _stat(values: list[float]) -> dict:
    return {"mean": float(np.mean(values)), "ci95": t_interval(values)}


def rise(rows: Sequence[dict]) -> dict:
    """Rule 1 on one panel's runs (one row per seed)."""
    p = _stat([change(r["train"]["pursuer_reward"]) for r in rows])
    e = _stat([change(r["train"]["evader_reward"]) for r in rows])
    sp, se = _sign(p["ci95"]), _sign(e["ci95"])
    if sp == 1 and se == -1:
        verdict = SUPPORTED
    elif sp == -1 or se == 1:
        verdict = CONTRADICTED
    else:
        verdict = INCONCLUSIVE
    return {
        "pursuer_change": p["mean"],
        "pursuer_change_ci95": p["ci95"],
        "evader_change": e["mean"],
        "evader_change_ci95": e["ci95"],
        "seeds": len(rows),
        "verdict": verdict,
    }


def settle(rows: Sequence[dict], n_evaders: int) -> dict:
    """Rule 2 on one panel's runs."""
    fraction = SETTLE_AT.get(n_evaders, SETTLE_AT[2])
    s = _stat([share_after(r["train"]["pursuer_reward"], fraction) for r in rows])
    ci = s["ci95"]
    if ci is None:
        verdict = INCONCLUSIVE
    elif ci[1] < SETTLED_SHARE:
        verdict = SUPPORTED
    elif ci[0] > SETTLED_SHARE:
        verdict = CONTRADICTED
    else:
        verdict = INCONCLUSIVE
    episodes = min(len(r["train"]["pursuer_reward"]) for r in rows)
    return {
        "after_episode": int(round(fraction * episodes)),
        "share_left": s["mean"],
        "share_left_ci95": ci,
        "seeds": len(rows),
        "verdict": verdict,
    }


def _long_enough(p) -> bool:
    """Every run of the point has both reward curves, of at least BLOCKS episodes (a
    shorter one is left out of the reward rules; `verdicts.not_judged` says so)."""
    return all(
        len(r["train"].get(side) or ()) >= BLOCKS
        for r in p.rows
        for side in ("pursuer_reward", "evader_reward")
    )


def _converges(p) -> bool | None:
    """Rule 3 on one R0 cell: True (the pursuers' reward rises and settles), False (it
    falls, or still moves after T), None (neither shown)."""
    rising = _sign(rise(p.rows)["pursuer_change_ci95"])
    settled = settle(p.rows, p.n_evaders)["verdict"]
    if rising == 1 and settled == SUPPORTED:
        return True
    if rising == -1 or settled == CONTRADICTED:
        return False
    return None


def _thresholds(values: Sequence, state: Sequence[bool | None]) -> list:
    """The thresholds (smallest R0 from which every larger one converges; None: no R0
    does) that the R0 `values` allow, given each one's state (True, False, None:
    undetermined, which may go either way)."""
    allowed = []
    for i in range(len(values) + 1):
        above = all(s is not False for s in state[i:])
        below = i == 0 or state[i - 1] is not True
        if above and below:
            allowed.append(values[i] if i < len(values) else None)
    return allowed


def _panel(p, **stats) -> dict:
    return {
        "setting": p.setting,
        "scenario": p.scenario,
        "team": f"{p.n_pursuers}P/{p.n_evaders}E",
        **stats,
    }


def _claim(name: str, panels: list[dict]) -> dict:
    return summarize_claim(CLAIMS[name], panels)


def reward_verdicts(pts) -> dict:
    """The three claims on the points of the effectiveness and r0 experiments."""
    out: dict[str, dict] = {}
    pts = [p for p in pts if p.experiment not in ("effectiveness", "r0") or _long_enough(p)]
    teams = sorted(
        (p for p in pts if p.experiment == "effectiveness"),
        key=lambda p: (p.setting, p.scenario, p.n_evaders, p.n_pursuers),
    )
    if teams:
        out["rewards_rise"] = _claim("rewards_rise", [_panel(p, **rise(p.rows)) for p in teams])
        out["rewards_settle"] = _claim(
            "rewards_settle", [_panel(p, **settle(p.rows, p.n_evaders)) for p in teams]
        )
    r0 = [p for p in pts if p.experiment == "r0"]
    if r0:
        panels = []
        for setting, scenario in sorted({(p.setting, p.scenario) for p in r0}):
            items = sorted(
                (p for p in r0 if (p.setting, p.scenario) == (setting, scenario)),
                key=lambda p: p.x,
            )
            if len(items) < MIN_R0_VALUES:
                continue  # e.g. the R0 = 100 cell a delay sweep holds: no threshold to find
            state = [_converges(p) for p in items]
            values = [p.x for p in items]
            allowed = _thresholds(values, state)
            paper = PAPER_R0_THRESHOLD.get(scenario)
            step = min(np.diff(values)) if len(values) > 1 else 0

            near = [v is not None and paper is not None and abs(v - paper) <= step for v in allowed]
            if all(near):
                verdict = SUPPORTED
            elif not any(near):
                verdict = CONTRADICTED
            else:
                verdict = INCONCLUSIVE
            panels.append(
                {
                    "setting": setting,
                    "scenario": scenario,
                    "team": f"{items[0].n_pursuers}P/{items[0].n_evaders}E",
                    "converged_r0": [v for v, c in zip(values, state) if c is True],
                    "not_converged_r0": [v for v, c in zip(values, state) if c is False],
                    "threshold": allowed[0] if len(allowed) == 1 else None,
                    "thresholds_allowed": allowed,
                    "paper_threshold": paper,
                    "seeds": min(len(p.rows) for p in items),
                    "verdict": verdict,
                }
            )
        if panels:
            out["r0_threshold"] = _claim("r0_threshold", panels)
    return out
