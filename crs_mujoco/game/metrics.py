"""Episode metrics (docs/rules.md: Metrics) with 95% confidence intervals.

Success: every evader was captured. Steps: the episode's length if it succeeded, else
`max_steps`. Exit rate: share of episodes in which an evader left the arena.
Rates get Wilson score intervals (well behaved at 0 and 1); means get normal
intervals with the sample standard deviation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from crs_mujoco.game.core import OUTCOME_NAMES
from crs_mujoco.game.sensor import MISSING, REGIMES

LINK_COLUMNS = (*(f"{name}_share" for name in REGIMES), "mean_age")
"""The per-episode sensor columns (`link_counts`, `episode_record`)."""

Z95 = 1.959963984540054
"""Two-sided 95% standard normal quantile."""


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial rate; (0, 1) when n == 0."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def mean_interval(
    values: Sequence[float], z: float = Z95, floor: float = -math.inf
) -> tuple[float, float, float]:
    """(mean, low, high): normal 95% interval of the mean; zero width for n == 1.

    `floor` is the least value the quantity can take (0 for a count of steps): a skewed
    sample's normal interval can reach below it (steps 1, 1, 1, 150: about -35), and a
    mean below the floor is impossible, so the low end is clipped there."""
    x = np.asarray(values, dtype=np.float64)
    if len(x) == 0:
        return (math.nan, math.nan, math.nan)
    m = float(x.mean())
    if len(x) == 1:
        return (m, m, m)
    half = z * float(x.std(ddof=1)) / math.sqrt(len(x))
    return (m, max(m - half, floor), m + half)


def summarize(success: Sequence[bool], steps: Sequence[int], evader_exit: Sequence[bool]) -> dict:
    """The metrics of a set of episodes, JSON-ready: a metric that no episode
    defines (the rates and means of no episodes) is None."""
    success = np.asarray(success, dtype=bool)
    exits = np.asarray(evader_exit, dtype=bool)
    n = len(success)
    mean_steps, lo, hi = (None, None, None) if n == 0 else mean_interval(steps, floor=0.0)
    return {
        "episodes": n,
        "success_rate": float(success.mean()) if n else None,
        "success_ci95": list(wilson_interval(int(success.sum()), n)),
        "mean_steps": mean_steps,
        "mean_steps_ci95": [lo, hi],
        "exit_rate": float(exits.mean()) if n else None,
        "exit_ci95": list(wilson_interval(int(exits.sum()), n)),
    }


def link_counts(perception, pursuer_in_play: np.ndarray, evader_in_play: np.ndarray) -> np.ndarray:
    """(B, len(REGIMES) + 1) float64: per env, how many pursuer-evader links of both
    agents in play are in each regime of `perception` (what the pursuers saw when they
    chose a step's moves), and the sum of the ages of those perceived (not missing);
    summed over an episode's steps for `episode_record`."""
    regime = perception.regime
    links = pursuer_in_play[:, :, None] & evader_in_play[:, None, :]
    out = np.empty((len(regime), len(REGIMES) + 1))
    for code in range(len(REGIMES)):
        out[:, code] = ((regime == code) & links).sum((1, 2))
    out[:, -1] = np.where(links & (regime != MISSING), perception.age, 0).sum((1, 2))
    return out


def _link_columns(counts: np.ndarray) -> dict:
    """The shares of link-steps per regime and the mean age of the perceived ones (None
    where no link was perceived)."""
    total = counts[: len(REGIMES)].sum()
    perceived = total - counts[MISSING]
    out = {
        f"{name}_share": float(counts[code] / total) if total else None
        for code, name in enumerate(REGIMES)
    }
    out["mean_age"] = float(counts[-1] / perceived) if perceived else None
    return out


def episode_record(
    info: dict, b: int, pursuer_return, evader_return, links: np.ndarray | None = None
) -> dict:
    """The per-episode columns of `episodes.csv`, for env b of a step's info where it is
    done. pursuer_return / evader_return: (NP,) / (NE,) the episode's returns per agent;
    links: env b's `link_counts` summed over the episode (the sensor columns)."""
    extra = {} if links is None else _link_columns(links)
    return {
        "length": int(info["t"][b]),
        "outcome": OUTCOME_NAMES[info["outcome"][b]],
        "success": bool(info["success"][b]),
        "steps": int(info["episode_steps"][b]),
        "evader_exit": bool(info["evader_exit"][b]),
        "pursuer_mean_reward": float(np.mean(pursuer_return)),
        "evader_mean_reward": float(np.mean(evader_return)),
        **extra,
    }
