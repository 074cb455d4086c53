"""Target choice and the task-aware action masks ("CRS", docs/rules.md: Observations and action masks).

A pursuer aims at the evader with the smallest perceived distance; an evader flees
the pursuer in play with the smallest true distance (ties: lowest index). The aim
vector `v` is aim point minus own position (pursuer) or own position minus the fled
pursuer (evader). Masks per mode, with "no aim" meaning nothing to aim at or flee:

| mode        | no aim or v = 0 | otherwise                                          |
|-------------|-----------------|----------------------------------------------------|
| 'paper'     | hover only      | every non-hover move of largest cosine with v (1e-9)|
| 'halfplane' | hover only      | hover and every move with a positive dot with v     |
| 'none'      | every move      | every move                                         |
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np

from crs_mujoco.game.arrays import any_last, rows
from crs_mujoco.game.moves import EVADER_MOVES, HOVER, PURSUER_MOVES

_FAR = np.iinfo(np.int64).max
"""Squared distance that ranks after every real one (missing evader, pursuer out of play)."""
COSINE_TOLERANCE = 1e-9
"""Moves whose cosine with v is within this of the best are all allowed ('paper')."""


class Aim(NamedTuple):
    """Where each agent is heading (pursuer) or what it is fleeing (evader)."""

    vector: np.ndarray
    """(B, N, 2) int64 cells: v (zero where there is no aim)."""
    has_aim: np.ndarray
    """(B, N) bool: False where the agent has nothing to aim at or flee."""
    target: np.ndarray
    """(B, N) int64: index of the evader aimed at / pursuer fled (-1 without aim)."""


def _pick(vectors: np.ndarray, index: np.ndarray) -> np.ndarray:
    """vectors: (B, N, K, 2), index: (B, N) into K. Returns (B, N, 2)."""
    B, N, K, _ = vectors.shape
    flat = vectors.reshape(B * N, K, 2)
    return flat[rows(B * N), index.reshape(-1)].reshape(B, N, 2)


def pursuer_aim(own_pos: np.ndarray, perceived_pos: np.ndarray, perceived_dist: np.ndarray) -> Aim:
    """Nearest perceived evader (ties: lowest index).

    own_pos: (B, NP, 2) int64; perceived_pos: (B, NP, NE, 2) int64;
    perceived_dist: (B, NP, NE) float64, inf where missing: the square root of the exact
    integer square sum of `perceived_pos - own_pos`, so it ranks and ties the evaders as
    the integer squares do (distinct squares below 2**50 keep distinct roots).
    """
    diff = perceived_pos - own_pos[:, :, None, :]
    target = perceived_dist.argmin(axis=-1)  # missing evaders (inf) rank after every seen one
    has_aim = any_last(np.isfinite(perceived_dist))
    vector = _pick(diff, target) * has_aim[..., None]
    return Aim(vector, has_aim, np.where(has_aim, target, -1))


def table_of(role: str) -> np.ndarray:
    """The move table of 'pursuer' or 'evader'."""
    return PURSUER_MOVES if role == "pursuer" else EVADER_MOVES


def evader_aim(own_pos: np.ndarray, pursuer_pos: np.ndarray, pursuer_in_play: np.ndarray) -> Aim:
    """Nearest pursuer in play, by true distance (ties: lowest index).

    own_pos: (B, NE, 2) int64 (float64 in the physical mode); pursuer_pos: (B, NP, 2);
    pursuer_in_play: (B, NP) bool, or (B, NE, NP) per evader (the pursuers it can see).
    """
    away = own_pos[:, :, None, :] - pursuer_pos[:, None, :, :]  # (B, NE, NP, 2)
    sq = away * away
    d2 = sq[..., 0] + sq[..., 1]
    seen = pursuer_in_play if pursuer_in_play.ndim == 3 else pursuer_in_play[:, None, :]
    d2 = np.where(seen, d2, _FAR)
    target = d2.argmin(axis=-1)
    if pursuer_in_play.ndim == 3:
        has_aim = any_last(pursuer_in_play)
    else:
        has_aim = any_last(pursuer_in_play)[:, None].repeat(own_pos.shape[1], axis=1)
    vector = _pick(away, target) * has_aim[..., None]
    return Aim(vector, has_aim, np.where(has_aim, target, -1))


def action_mask(aim: Aim, table: np.ndarray, mode: str) -> np.ndarray:
    """Allowed moves under `mode`. aim: per agent (B, N); table: (M, 2). Returns (B, N, M) bool."""
    shape = aim.has_aim.shape + (len(table),)
    if mode == "none":
        return np.ones(shape, dtype=bool)
    v = aim.vector
    active = aim.has_aim & (v != 0).any(-1)
    dots = v @ table.T  # (B, N, M) exact integers
    if mode == "halfplane":
        mask = dots > 0
    elif mode == "paper":
        norms = np.sqrt((table * table).sum(-1)).astype(np.float64)
        norms[HOVER] = np.inf  # hover has no direction and is never best-aligned
        v_norm = np.sqrt((v * v).sum(-1))[..., None]
        with np.errstate(divide="ignore", invalid="ignore"):
            cosine = dots / (norms * v_norm)
        best = cosine.max(axis=-1, keepdims=True)
        mask = cosine >= best - COSINE_TOLERANCE
    else:
        raise ValueError(f"unknown mask mode {mode!r}; expected 'paper', 'halfplane' or 'none'")
    mask[..., HOVER] = mode == "halfplane"
    mask &= active[..., None]
    mask[..., HOVER] |= ~active
    return mask


@functools.lru_cache(maxsize=32)
def _mask_lookup(role: str, mode: str, reach: int) -> np.ndarray:
    table = table_of(role)
    axis = np.arange(-reach, reach + 1)
    v = np.stack(np.meshgrid(axis, axis, indexing="ij"), -1).reshape(1, -1, 2)
    aim = Aim(v, np.ones(v.shape[:2], dtype=bool), np.zeros(v.shape[:2], dtype=np.int64))
    out = action_mask(aim, table, mode).reshape(len(axis), len(axis), len(table))
    out.setflags(write=False)
    return out


LOOKUP_REACH_MAX = 512
"""The largest reach of a lookup table (about 14 MB of masks, 110 MB while it is built);
beyond it (arenas over 500 cells) masks are computed directly, which gives the same."""


def action_mask_cached(aim: Aim, role: str, mode: str, reach: int) -> np.ndarray:
    """`action_mask` through a table of every aim vector with |v_x|, |v_y| <= reach.

    The masks of 'paper' and 'halfplane' depend on v alone (no aim gives v = 0, whose
    mask is hover only), so they are computed once per vector by `action_mask` itself
    and looked up. Vectors beyond `reach`, and every vector when `reach` exceeds
    LOOKUP_REACH_MAX, fall back to the direct computation.
    """
    v = aim.vector
    if (
        mode == "none"
        or reach > LOOKUP_REACH_MAX
        or np.maximum.reduce(np.abs(v), axis=None, initial=0) > reach
    ):
        return action_mask(aim, table_of(role), mode)
    return _mask_lookup(role, mode, reach)[v[..., 0] + reach, v[..., 1] + reach]
