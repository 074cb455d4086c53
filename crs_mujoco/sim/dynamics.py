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

import numbers
from typing import Protocol

import mujoco
import numpy as np

from crs_mujoco.game.core import State
from crs_mujoco.game.motion import Measured
from crs_mujoco.game.params import Params
from crs_mujoco.sim.mjcf import tile_key

__all__ = ["ENVS_PER_MODEL", "Dynamics", "Measured", "Shards", "make_dynamics"]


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


ENVS_PER_MODEL = {"grid": 1024, "physical": 1024}
"""The most envs one MuJoCo model holds, per dynamics; a larger batch is split over
models of this many envs (`Shards`). Chosen by measurement (docs/performance.md:
Batches of thousands): building one model grows faster than its envs, and the
physical broad phase reserves room for every pair of bodies of a model."""


def _implementation(params: Params):
    if params.shape.physical:
        from crs_mujoco.sim.physical import PhysicalDynamics

        return PhysicalDynamics
    from crs_mujoco.sim.grid import GridDynamics

    return GridDynamics


def make_dynamics(params: Params, num_envs: int, envs_per_model: int | None = None) -> Dynamics:
    """The dynamics of `params` (`EnvConfig.dynamics`) for `num_envs` arenas, in models of
    at most `envs_per_model` envs (default `ENVS_PER_MODEL` of the dynamics)."""
    per_model = ENVS_PER_MODEL[params.shape.dynamics] if envs_per_model is None else envs_per_model
    if (
        not isinstance(per_model, numbers.Integral)
        or isinstance(per_model, bool)
        or per_model < 1
    ):
        raise ValueError(
            f"envs_per_model={envs_per_model!r} is invalid: expected an integer >= 1 or None "
            f"(default {ENVS_PER_MODEL})"
        )
    if num_envs <= per_model:
        return _implementation(params)(params, num_envs)
    return Shards(params, num_envs, int(per_model))


def _rows(state: State, start: int, stop: int) -> State:
    """The envs start..stop-1 of `state` (views)."""
    return State(
        **{
            name: None if (value := getattr(state, name)) is None else value[start:stop]
            for name in State.__dataclass_fields__
        }
    )


def _join(parts: list) -> np.ndarray | None:
    """The parts' arrays joined along the envs; None if the parts are None."""
    return None if parts[0] is None else np.concatenate(parts)


class Shards:
    """One dynamics over `num_envs` envs held as consecutive groups of `per_model` envs,
    each group its own MuJoCo model (the last may be smaller). Models of equal tiles are
    built once and copied. Every group steps as a batch of its envs alone would."""

    def __init__(self, params: Params, num_envs: int, per_model: int) -> None:
        cls = _implementation(params)
        self.num_envs = num_envs
        self.per_model = per_model
        self.bounds = [(a, min(a + per_model, num_envs)) for a in range(0, num_envs, per_model)]
        built: dict = {}
        self.parts: list = []
        for a, z in self.bounds:
            part = params.take(np.arange(a, z))
            key = (z - a,) + (
                () if part.uniform else tuple(tile_key(part.config_of(b)) for b in range(z - a))
            )
            if key not in built:
                built[key] = cls.compose(part, z - a)
            self.parts.append(cls(part, z - a, model=built[key]))
        built.clear()
        self.draws = self.parts[0].draws

    def _groups(self, envs: np.ndarray | None):
        """(part, positions in `envs`, its envs there) for each part holding some of `envs`."""
        if envs is None:
            for part, (a, z) in zip(self.parts, self.bounds):
                yield part, slice(a, z), None
            return
        envs = np.asarray(envs, dtype=np.int64)
        which = envs // self.per_model
        for k in np.unique(which):
            at = np.flatnonzero(which == k)
            yield self.parts[k], at, envs[at] - self.bounds[k][0]

    def _gather(self, envs: np.ndarray | None, values: list) -> np.ndarray | None:
        """The groups' results back in the order of `envs`."""
        if values[0][1] is None:
            return None
        if envs is None:
            return np.concatenate([v for _, v in values])
        out = np.empty((len(envs),) + values[0][1].shape[1:], dtype=values[0][1].dtype)
        for at, value in values:
            out[at] = value
        return out

    def obstacles(self, env: int) -> list[dict]:
        k = int(env) // self.per_model
        return self.parts[k].obstacles(int(env) - self.bounds[k][0])

    def new_episodes(self, envs: np.ndarray, keys: np.ndarray | None) -> np.ndarray | None:
        out = [
            (at, part.new_episodes(local, None if keys is None else keys[at]))
            for part, at, local in self._groups(envs)
        ]
        return self._gather(envs, out)

    def place(self, envs: np.ndarray, pursuer_pos: np.ndarray, evader_pos: np.ndarray) -> None:
        for part, at, local in self._groups(envs):
            part.place(local, pursuer_pos[at], evader_pos[at])

    def sight(self, envs: np.ndarray | None = None) -> np.ndarray | None:
        return self._gather(envs, [(at, part.sight(local)) for part, at, local in self._groups(envs)])

    def step(self, moves: np.ndarray) -> Measured:
        parts = [part.step(moves[a:z]) for part, (a, z) in zip(self.parts, self.bounds)]
        return Measured(*(_join([getattr(m, f) for m in parts]) for f in Measured._fields))

    def sync(self, state: State) -> None:
        for part, (a, z) in zip(self.parts, self.bounds):
            part.sync(_rows(state, a, z))

    def snapshot(self) -> dict | None:
        saved = [part.snapshot() for part in self.parts]
        return None if saved[0] is None else {"models": saved, "envs_per_model": self.per_model}

    def restore(self, saved: dict | None, state: State) -> None:
        if saved is not None and saved.get("envs_per_model") != self.per_model:
            raise ValueError(
                f"snapshot's physics state is of models of {saved.get('envs_per_model', 'all')} "
                f"envs; this env holds {self.per_model} envs a model"
            )
        for k, (part, (a, z)) in enumerate(zip(self.parts, self.bounds)):
            part.restore(None if saved is None else saved["models"][k], _rows(state, a, z))

    def mj_models(self) -> list[tuple[mujoco.MjModel, mujoco.MjData]]:
        return [pair for part in self.parts for pair in part.mj_models()]
