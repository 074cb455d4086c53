"""Observation encodings (docs/rules.md: Observations and action masks).

'paper': own position followed by the perceived positions of the others, each divided
by the arena size (x / L, y / W). A pursuer's others are the evaders, in index order,
a missing one padded with the pursuer's own position; an evader's others are the
pursuers, one out of play (or out of sight, with `occlude_evaders`) padded with the
evader's own position. 'paper+regime' appends, for a pursuer, four numbers per evader:
the flags (fresh, delayed, stale) and the perceived position's age in steps divided by
`AGE_SCALE`, ages above `AGE_CAP` read as `AGE_CAP` (0 where missing, when all three
flags are 0). 'paper+velocity' (physical
mode) appends every agent's own velocity,
cells per control step divided by the longest move (`MAX_MOVE`, 2), so in [-1, 1]
while the body moves no faster than it is ever commanded to.

| agent   | 'paper' layout                          | length     |
|---------|-----------------------------------------|------------|
| pursuer | own (2), evader_0..evader_{NE-1} (2 each) | 2 + 2 NE   |
| evader  | own (2), pursuer_0..pursuer_{NP-1} (2 each)| 2 + 2 NP  |
"""

from __future__ import annotations

import functools

import numpy as np

from crs_mujoco.game.moves import MAX_MOVE
from crs_mujoco.game.sensor import DELAYED, FRESH, STALE

AGE_SCALE = 10.0
"""'paper+regime' divides ages by this many steps (the paper's longest delay)."""
AGE_CAP = 20
"""Ages above this many steps read as this many (the scaled age stays within 2, the
observation Box's bound)."""
REGIME_FEATURES = 4
"""'paper+regime' numbers per evader: fresh, delayed, stale flags and the scaled age."""


@functools.lru_cache(maxsize=64)
def _scale(arena_size: tuple[int, int]) -> np.ndarray:
    """(2,) float64 (L, W), read-only: what cells are divided by."""
    out = np.asarray(arena_size, dtype=np.float64)
    out.setflags(write=False)
    return out


def _encode(cells: np.ndarray, arena_size) -> np.ndarray:
    """(B, N, K, 2) int64 cells -> (B, N, 2 K) float32 as (x / L, y / W), divided in float64."""
    B, N = cells.shape[:2]
    return (cells / _scale(tuple(arena_size))).astype(np.float32).reshape(B, N, -1)


def _with_velocity(out: np.ndarray, velocity: np.ndarray | None) -> np.ndarray:
    if velocity is None:
        return out
    return np.concatenate([out, (velocity / MAX_MOVE).astype(np.float32)], axis=-1)


def pursuer_observation(
    own_pos: np.ndarray,
    perceived_pos: np.ndarray,
    regime: np.ndarray,
    arena_size,
    mode: str,
    velocity: np.ndarray | None = None,
    age: np.ndarray | None = None,
) -> np.ndarray:
    """own_pos: (B, NP, 2) int64 (float64 metres in the physical mode); perceived_pos:
    (B, NP, NE, 2) (own where missing); regime: (B, NP, NE) int8; velocity: (B, NP, 2)
    cells per step, appended under 'paper+velocity'; age: (B, NP, NE) int64 steps (-1
    missing), needed by 'paper+regime'. Returns (B, NP, D) float32."""
    out = _encode(np.concatenate([own_pos[:, :, None], perceived_pos], axis=2), arena_size)
    if mode == "paper+regime":
        if age is None:
            raise ValueError("observation 'paper+regime' needs the perceived positions' age")
        B, NP = own_pos.shape[:2]
        scaled = np.clip(age, 0, AGE_CAP) / AGE_SCALE
        features = np.stack([regime == FRESH, regime == DELAYED, regime == STALE, scaled], -1)
        out = np.concatenate([out, features.astype(np.float32).reshape(B, NP, -1)], axis=-1)
    return _with_velocity(out, velocity if mode == "paper+velocity" else None)


def evader_observation(
    own_pos: np.ndarray,
    pursuer_pos: np.ndarray,
    pursuer_in_play: np.ndarray,
    arena_size,
    velocity: np.ndarray | None = None,
) -> np.ndarray:
    """own_pos: (B, NE, 2); pursuer_pos: (B, NP, 2); pursuer_in_play: (B, NP) bool, or
    (B, NE, NP) the pursuers each evader sees; velocity: (B, NE, 2) cells per step,
    appended when given. Returns (B, NE, D) float32."""
    own = own_pos[:, :, None, :]
    seen = pursuer_in_play if pursuer_in_play.ndim == 3 else pursuer_in_play[:, None, :]
    others = np.where(seen[..., None], pursuer_pos[:, None, :, :], own)
    return _with_velocity(_encode(np.concatenate([own, others], axis=2), arena_size), velocity)
