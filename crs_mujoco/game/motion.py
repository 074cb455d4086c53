"""What one control step's motion did to the bodies, the same for every dynamics.

The rules of a step (`core.transition`) start from where the moves left the bodies and
what happened on the way. The dynamics that moved them (`crs_mujoco.sim.dynamics`)
measures it as a `Measured`; the core never asks which dynamics it was:

| field      | grid dynamics (`on_lattice`)                   | physical dynamics (`sim/physical.py`) |
|------------|------------------------------------------------|---------------------------------------|
| `pos`      | old cell + move, each coordinate clipped into [1, L-1] / [1, W-1] in a walled env (docs/rules.md: Readings where the paper is silent, 1) | where contacts left the body, metres |
| `touched`  | a wall clipped the move                         | the body touched a wall at a substep |
| `met`      | the pair ends on one cell                        | the pair came within `capture_radius` at a substep (closest approach between substeps) |
| `velocity` | None (the lattice has none)                      | at the step's end, cells per control step |
| `sight`    | None (nothing blocks)                            | the ray casts' line of sight at the step's end (None: nothing can block) |
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from crs_mujoco.game.arena import clip_to_walls
from crs_mujoco.game.params import Params, as_params


class Measured(NamedTuple):
    """What the dynamics measured over one control step (B envs, N = NP + NE agents,
    pursuers first)."""

    pos: np.ndarray
    """(B, N, 2): where each body ended the step (int64 cells, float64 metres in the
    physical mode); for an agent out of play, where it already was."""
    touched: np.ndarray
    """(B, N) bool: a wall stopped the body during the step (False without walls)."""
    met: np.ndarray
    """(B, NP, NE) bool: pursuer i and evader k met during the step (the capture's
    geometry; the core decides who was in play)."""
    velocity: np.ndarray | None = None
    """(B, N, 2) float64 velocities at the step's end, cells per control step; None
    where bodies have none (the lattice)."""
    sight: np.ndarray | None = None
    """(B, NP, NE) bool line of sight at the new positions; None: nothing blocks."""


def on_lattice(config, moved_to: np.ndarray, n_pursuers: int) -> Measured:
    """The lattice's measurement of a step: `moved_to` (B, N, 2) int64, old cell + move
    (the old cell for an agent out of play), stopped by the walls of the walled envs."""
    params: Params = as_params(config)
    wall, size = params.wall, params.shape.arena_size
    if isinstance(wall, np.ndarray) or wall:
        pos = clip_to_walls(moved_to, size)
        if isinstance(wall, np.ndarray):  # per env
            pos = np.where(wall[:, None, None], pos, moved_to)
        off = pos != moved_to
        touched = off[..., 0] | off[..., 1]
    else:
        pos, touched = moved_to, np.zeros(moved_to.shape[:2], dtype=bool)
    same = pos[:, :n_pursuers, None] == pos[:, None, n_pursuers:]
    return Measured(pos, touched, same[..., 0] & same[..., 1])
