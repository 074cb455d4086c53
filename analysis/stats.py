"""The statistics the verdicts are computed with, and the words a verdict is given in.

Every rule of the analysis (`analysis/verdicts.py`, `analysis/reward_curves.py`,
`analysis/channel.py`) is written with these: Spearman's rank correlation and the
least-squares slope of curves whose values are (B, n) matrices of bootstrap replicates
(one row per replicate, `analysis/aggregate.py`), the 95% percentile interval of
replicates, the 95% t interval over seeds, the side of 0 an interval lies on, and how a
claim's panels sum to its verdict per setting (`combine`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

SUPPORTED, CONTRADICTED, INCONCLUSIVE, MIXED = "supported", "contradicted", "inconclusive", "mixed"


# -- statistics on (B, n) replicate matrices ------------------------------------------
def ranks(y: np.ndarray) -> np.ndarray:
    """Ranks along the last axis, ties getting their average rank (1-based).

    rank_i = #{j: y_j < y_i} + (#{j: y_j == y_i} + 1) / 2, by broadcasting (curves are short).
    """
    y = np.asarray(y, dtype=np.float64)
    less = (y[..., :, None] > y[..., None, :]).sum(-1)
    equal = (y[..., :, None] == y[..., None, :]).sum(-1)
    return less + (equal + 1) / 2.0


def spearman(x: Sequence[float], y: np.ndarray) -> np.ndarray:
    """Spearman's rho of x (n,) with each row of y (..., n); nan where y is constant."""
    rx = ranks(np.asarray(x, dtype=np.float64))
    ry = ranks(y)
    rx = rx - rx.mean()
    ry = ry - ry.mean(-1, keepdims=True)
    denom = np.sqrt((rx * rx).sum() * (ry * ry).sum(-1))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(denom > 0, (ry * rx).sum(-1) / np.where(denom > 0, denom, 1), np.nan)


def slope(x: Sequence[float], y: np.ndarray) -> np.ndarray:
    """Least-squares slope of each row of y (..., n) on x (n,)."""
    x = np.asarray(x, dtype=np.float64)
    xc = x - x.mean()
    return ((y - y.mean(-1, keepdims=True)) * xc).sum(-1) / (xc * xc).sum()


def interval(reps: np.ndarray) -> list[float]:
    """The 95% percentile interval of the replicates' finite values (NaN, NaN if none)."""
    reps = np.asarray(reps, dtype=np.float64)
    reps = reps[np.isfinite(reps)]
    if len(reps) == 0:
        return [float("nan"), float("nan")]
    return [float(v) for v in np.percentile(reps, [2.5, 97.5])]


def sign_of(ci: Sequence[float]) -> int:
    """+1 if the interval lies above 0, -1 below, 0 when it contains 0 (or is undefined)."""
    lo, hi = ci
    if lo > 0:
        return 1
    if hi < 0:
        return -1
    return 0


def verdict_of(ci: Sequence[float], side: int) -> str:
    """SUPPORTED where the interval lies on the claim's `side` of 0 (+1 above, -1
    below), CONTRADICTED where it lies on the other, INCONCLUSIVE where it holds 0."""
    return {side: SUPPORTED, -side: CONTRADICTED, 0: INCONCLUSIVE}[sign_of(ci)]


def t_interval(values: Sequence[float]) -> list[float] | None:
    """The 95% t interval of the mean of `values` (None for fewer than 2)."""
    from scipy import stats

    v = np.asarray(values, dtype=np.float64)
    if len(v) < 2:
        return None
    half = stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v))
    return [float(v.mean() - half), float(v.mean() + half)]


# -- claims over the panels -----------------------------------------------------------
def combine(verdicts: Sequence[str]) -> str:
    """A claim's verdict in one setting from its panels' (the rule in
    `analysis/verdicts.py`): supported when at least half of them are supported and none
    contradicted, contradicted the other way round, otherwise mixed (some of each) or
    inconclusive."""
    n = len(verdicts)
    if n == 0:
        return INCONCLUSIVE
    sup, con = verdicts.count(SUPPORTED), verdicts.count(CONTRADICTED)
    if sup * 2 >= n and con == 0:
        return SUPPORTED
    if con * 2 >= n and sup == 0:
        return CONTRADICTED
    if sup and con:
        return MIXED
    return INCONCLUSIVE


def summarize_claim(text: str, panels: list[dict]) -> dict:
    """A claim's panels with its verdict per setting (`combine`); `text`: the claim's
    statement."""
    settings = sorted({p["setting"] for p in panels})
    per_setting = {
        s: {
            "verdict": combine([p["verdict"] for p in panels if p["setting"] == s]),
            "panels": len([p for p in panels if p["setting"] == s]),
            "counts": {
                v: sum(1 for p in panels if p["setting"] == s and p["verdict"] == v)
                for v in (SUPPORTED, CONTRADICTED, INCONCLUSIVE)
            },
        }
        for s in settings
    }
    return {
        "claim": text,
        "per_setting": per_setting,
        "panels": panels,
    }
