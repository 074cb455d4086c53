"""How bodies move: the one seam between the batched shell and its dynamics.

`BatchedPursuit` (sim/batched.py) holds one `Dynamics`, chosen once from the config
(`make_dynamics`), and never asks which it has (as dm_control's suite gives each task
a `Physics` with named measurements). Both implementations tile their arenas into one
MuJoCo model (`sim/mjcf.py`) and hand the core the same `Measured` of every step
(`game/motion.py`), so the rules never ask either.

| method                  | `GridDynamics` (sim/grid.py)                  | `PhysicalDynamics` (sim/physical.py)          |
|-------------------------|-----------------------------------------------|-----------------------------------------------|
| `obstacles(b)`          | none (the grid rules have none)                | the map's, or the episode's `random:N` boxes  |
| `new_episodes(envs, keys)` | nothing; no start cell excluded             | draws the episodes' boxes from their streams; the start cells a disc would overlap |
| `place(envs, p, e)`     | nothing (`sync` writes the cells)              | the bodies at rest at their start, all in play |
| `sight(envs)`           | None: nothing blocks                           | MuJoCo ray casts against the obstacles (None without obstacles or occlusion) |
| `step(moves)`           | mj_step at the move's velocity, snapped to the lattice, walls by the lattice's rule | force-limited velocity control over the substeps, contacts, closest approaches, wall touches |
| `sync(state)`           | writes the state's cells into the bodies       | agents out of play hold still, out of contacts |
| `snapshot()`, `restore(saved, state)` | None (the state is the bodies); writes the cells | MuJoCo's integration state, frozen agents, obstacles |
| `draws`                 | False                                          | True under `random:N` (each episode draws its boxes) |
| `mj_models()`           | its one (model, data)                          | its one (model, data)                          |
"""

from __future__ import annotations

from typing import Protocol

import mujoco
import numpy as np

from crs_mujoco.game.core import State
from crs_mujoco.game.motion import Measured
from crs_mujoco.game.params import Params

__all__ = ["Dynamics", "Measured", "make_dynamics"]


class Dynamics(Protocol):
    """How the bodies of `num_envs` arenas move (the table above)."""

    num_envs: int
    draws: bool
    """Whether a new episode draws from its stream here (the shell then derives the
    episodes' stream keys at every reset)."""

    def obstacles(self, env: int) -> list[dict]:
        """Env `env`'s obstacles in its current episode, as dicts (`game/obstacles.py`)."""
        ...

    def new_episodes(self, envs: np.ndarray, keys: np.ndarray | None) -> np.ndarray | None:
        """Set up the envs' new episodes (their obstacles) from their stream keys (E, 2)
        (None when nothing draws); returns the start cells they exclude (E, L + 1, W + 1)
        bool, or None when none is."""
        ...

    def place(self, envs: np.ndarray, pursuer_pos: np.ndarray, evader_pos: np.ndarray) -> None:
        """Put the envs' bodies at rest at their start positions (E, NP, 2), (E, NE, 2)."""
        ...

    def sight(self, envs: np.ndarray | None = None) -> np.ndarray | None:
        """(E, NP, NE) bool: each pursuer's line of sight to each evader is clear now, in
        the envs `envs` (all by default); None when nothing can block it."""
        ...

    def step(self, moves: np.ndarray) -> Measured:
        """Move every body by `moves` (B, N, 2) int64 cells per control step (agents out of
        play are given zero moves) for one control step; what it measured."""
        ...

    def sync(self, state: State) -> None:
        """Bring the bodies in line with `state` after a step, a reset or a restart."""
        ...

    def snapshot(self) -> dict | None:
        """What, beyond the state, continuing exactly needs (None: nothing)."""
        ...

    def restore(self, saved: dict | None, state: State) -> None:
        """Continue from a `snapshot` taken with `state`."""
        ...

    def mj_models(self) -> list[tuple[mujoco.MjModel, mujoco.MjData]]:
        """The MuJoCo models and data the envs live in (timers, diagnostics)."""
        ...


def make_dynamics(params: Params, num_envs: int) -> Dynamics:
    """The dynamics of `params` (`EnvConfig.dynamics`) for `num_envs` arenas."""
    if params.shape.physical:
        from crs_mujoco.sim.physical import PhysicalDynamics

        return PhysicalDynamics(params, num_envs)
    from crs_mujoco.sim.grid import GridDynamics

    return GridDynamics(params, num_envs)
