"""The physical dynamics (being built): bodies with mass, force-limited velocity control and
contacts, many arenas tiled in one model.

Each agent is the sphere of its MJCF template (`models/pursuer.xml`, `evader.xml`: 1 kg,
radius 0.4 m) on two slide joints, driven through its two motors (`gear` set to the
side's force limit, control in [-1, 1]) by a velocity controller run every substep:

    force = clip(kv * (v_target - v), -max_force, max_force),   kv = mass / substep

so that without the limit the body reaches the commanded velocity in one substep, and
with it accelerates at most at max_force / mass. A move (dx, dy) commands the velocity
(dx, dy) cells per control step (a control step is `timestep` of `models/arena.xml`,
one second, cut into `substeps` MuJoCo steps) for the whole step. Contacts are on:
agents against the walls (when the arena has them) and against each other.

Contacts are detected `margin` ahead: the most a body travels in one substep at the
largest move (2 cells a step, so 2 / substeps metres). A body moving at 2 m/s with 20
substeps of 0.05 s goes 0.1 m a substep, so a contact detected only at touching lets
it sink up to 0.1 m into a wall before the solver pushes back (measured: 5 cm). With
the margin, the solver holds each collision sphere about `margin` off what it touches;
the collision sphere is the body's radius less the margin, so the body's disc ends up
touching the wall, and no collision sphere penetrates by more than the margin.

`PhysicalArenas.step` returns the positions (float64 metres), each pursuer-evader
pair's smallest centre distance over the step's substeps (for capture "at any
substep") and whether each agent touched a wall during the step (for the boundary
penalty). The tiled layout is measured against `mujoco.rollout` in
`benchmarks/physics_layout.py` (docs/performance.md: Physical mode: layout): on one
thread it is the faster, and it needs no copy of the state per substep.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.moves import EVADER_MOVES
from crs_mujoco.game.obstacles import check_obstacle
from crs_mujoco.sim.physics import (
    OBSTACLE_HEIGHT,
    TILE_BLOCK,
    agent_names,
    build_model,
    tile_origins,
)
from crs_mujoco.sim.sight import SightModels, place_geom

MAX_MOVE = float(np.sqrt((EVADER_MOVES**2).sum(-1)).max())
"""Cells per control step of the longest move (2: the evaders' moves hold the pursuers')."""


@dataclass(frozen=True)
class PhysicalParams:
    """The knobs of the physical dynamics (defaults: see docs/rules.md when it is wired)."""

    substeps: int = 20
    """MuJoCo steps per control step (a control step is one second)."""
    pursuer_max_force: float = 4.0
    """Newtons: a 1 kg pursuer reaches 2 cells per step from rest in half a step."""
    evader_max_force: float = 4.0
    """Newtons, the evaders' limit."""
    agent_contacts: bool = True
    """Agents collide with each other (always with walls and obstacles)."""

    def __post_init__(self) -> None:
        if not (
            isinstance(self.substeps, int)
            and not isinstance(self.substeps, bool)
            and self.substeps >= 1
        ):
            raise ValueError(f"substeps={self.substeps!r} is invalid: expected an integer >= 1")
        for name in ("pursuer_max_force", "evader_max_force"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(
                    f"{name}={value!r} is invalid: expected a finite number > 0 (newtons)"
                )


class PhysicalArenas:
    """`num_envs` arenas of `config` (its arena, teams and boundary) with physical bodies."""

    def __init__(
        self,
        config: EnvConfig,
        num_envs: int,
        params: PhysicalParams | None = None,
        obstacles: Sequence[Sequence[dict]] | None = None,
    ) -> None:
        """`obstacles`: per env, its obstacle dicts (`game/obstacles.py`); every env has
        the same shapes in the same order (a map, or `random:N` boxes), placed as it says
        (`set_obstacles` moves them later, e.g. per episode)."""
        self.config = config
        self.params = params or PhysicalParams()
        self.num_envs = num_envs
        per_env = [list(o) for o in obstacles] if obstacles is not None else [[]] * num_envs
        if len(per_env) != num_envs:
            raise ValueError(
                f"obstacles: expected one list per env ({num_envs}), got {len(per_env)}"
            )
        template = [check_obstacle(o, f"obstacles[0][{i}]") for i, o in enumerate(per_env[0])]
        base = dataclasses.replace(config, physics_substeps=self.params.substeps)
        self.model = build_model(base, num_envs, physical=True, obstacles=template)
        self.data = mujoco.MjData(self.model)
        n = config.n_agents
        self.n_pursuers = config.n_pursuers
        self.qpos = self.data.qpos.reshape(num_envs, n, 2)
        self.qvel = self.data.qvel.reshape(num_envs, n, 2)
        self.ctrl = self.data.ctrl.reshape(num_envs, n, 2)
        self.substep_s = self.model.opt.timestep
        self.period_s = self.substep_s * self.params.substeps
        names = agent_names(config)
        bodies = np.empty((num_envs, n), dtype=np.int64)
        for b in range(num_envs):
            for j, name in enumerate(names):
                bodies[b, j] = self.model.body(f"block_{b // TILE_BLOCK}/env_{b}/{name}/body").id
        self.mass = self.model.body_mass[bodies]  # (B, N)
        force = np.where(
            np.arange(n) < self.n_pursuers,
            self.params.pursuer_max_force,
            self.params.evader_max_force,
        )
        self.max_force = np.broadcast_to(force[None, :, None], (num_envs, n, 2)).copy()
        self.model.actuator_gear[:, 0] = self.max_force.reshape(-1)
        self.model.actuator_ctrlrange[:] = (-1.0, 1.0)
        self.kv = (self.mass / self.substep_s)[..., None]
        # which agent each geom is, and which geoms are walls: for the wall-contact flags
        self._agent_of_geom = np.full(self.model.ngeom, -1, dtype=np.int64)
        for b in range(num_envs):
            for j in range(n):
                for g in np.flatnonzero(self.model.geom_bodyid == bodies[b, j]):
                    self._agent_of_geom[g] = b * n + j
        self._wall = np.array(
            ["/wall_" in (self.model.geom(g).name or "") for g in range(self.model.ngeom)]
        )
        # detect contacts one substep's largest travel ahead; shrink the collision spheres
        # by as much, so that bodies still meet walls and each other at their radius
        self.margin = MAX_MOVE / self.params.substeps
        agent_geoms = self._agent_of_geom >= 0
        self.radius = float(self.model.geom_size[agent_geoms, 0].max())
        if self.margin >= self.radius:
            raise ValueError(
                f"substeps={self.params.substeps} is too few: a body would travel "
                f"{self.margin:g} m a substep, more than its radius {self.radius:g} m"
            )
        self.model.geom_size[agent_geoms, 0] -= self.margin
        self.model.geom_rbound[agent_geoms] -= self.margin
        self.model.geom_margin[agent_geoms] = self.margin
        if not self.params.agent_contacts:
            agents = self._agent_of_geom >= 0
            self.model.geom_contype[agents] = 2
            self.model.geom_conaffinity[agents] = (
                1  # walls (type 1) see agents, agents not each other
            )
        self.origins = tile_origins(num_envs, config.arena_size)
        self._shapes = [o["shape"] for o in template]
        self._obstacles: list[list[dict]] = [[] for _ in range(num_envs)]
        self._geoms = np.array(
            [
                [
                    self.model.geom(f"block_{b // TILE_BLOCK}/env_{b}/obstacle_{i}").id
                    for i in range(len(template))
                ]
                for b in range(num_envs)
            ],
            dtype=np.int64,
        ).reshape(num_envs, len(template))
        self._sight = SightModels([template] * num_envs)
        for b, items in enumerate(per_env):
            self.set_obstacles(b, items, forward=False)
        mujoco.mj_forward(self.model, self.data)

    def obstacles(self, env: int) -> list[dict]:
        """Env `env`'s obstacles, as dicts in arena coordinates (metres)."""
        return [dict(o) for o in self._obstacles[env]]

    def set_obstacles(self, env: int, obstacles: Sequence[dict], forward: bool = True) -> None:
        """Move and resize env `env`'s obstacles (the same shapes, in the same order)."""
        items = [check_obstacle(o, f"obstacles[{i}]") for i, o in enumerate(obstacles)]
        shapes = [o["shape"] for o in items]
        if shapes != self._shapes:
            raise ValueError(
                f"env {env}'s obstacles have the shapes {shapes}; this model holds {self._shapes}"
            )
        for geom, o in zip(self._geoms[env], items):
            x, y = np.asarray(o["center"]) + self.origins[env]
            place_geom(
                self.model, geom, {**o, "center": [x, y]}, 0.0, OBSTACLE_HEIGHT, OBSTACLE_HEIGHT
            )
        self._sight.set(env, items)
        self._obstacles[env] = items
        if forward:
            mujoco.mj_forward(self.model, self.data)

    def sight_blocked(self) -> np.ndarray:
        """(B, NP, NE) bool: each pursuer's link to each evader crosses an obstacle now
        (MuJoCo ray casts against the sight geoms, `sim/sight.py`)."""
        p = self.n_pursuers
        out = np.zeros((self.num_envs, p, self.config.n_agents - p), dtype=bool)
        if not self._shapes:
            return out
        return self._sight.blocked(self.qpos[:, :p], self.qpos[:, p:])

    def set_positions(self, positions: np.ndarray) -> None:
        """Place every agent at rest at `positions` (B, N, 2) metres."""
        self.qpos[...] = positions
        self.qvel[...] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def step(self, moves: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Command the velocity `moves` (B, N, 2) cells per control step for one step.

        Returns (positions (B, N, 2) float64 metres, the smallest pursuer-evader centre
        distance over the substeps (B, NP, NE), wall contact during the step (B, N) bool).
        """
        target = np.asarray(moves, dtype=np.float64) / self.period_s
        n, p = self.config.n_agents, self.n_pursuers
        closest = np.full((self.num_envs, p, n - p), np.inf)
        touched = np.zeros(self.num_envs * n, dtype=bool)
        for _ in range(self.params.substeps):
            force = np.clip(self.kv * (target - self.qvel), -self.max_force, self.max_force)
            self.ctrl[...] = force / self.max_force
            mujoco.mj_step(self.model, self.data)
            pos = self.qpos
            gap = np.sqrt(((pos[:, :p, None] - pos[:, None, p:]) ** 2).sum(-1))
            np.minimum(closest, gap, out=closest)
            touched |= self._wall_contacts()
        return self.qpos.copy(), closest, touched.reshape(self.num_envs, n)

    def _wall_contacts(self) -> np.ndarray:
        """(B * N,) bool: the agents in contact with a wall now."""
        out = np.zeros(self.num_envs * self.config.n_agents, dtype=bool)
        ncon = self.data.ncon
        if ncon == 0:
            return out
        geoms = self.data.contact.geom[:ncon]
        agent = self._agent_of_geom[geoms]
        wall = self._wall[geoms]
        hit = np.concatenate([agent[:, 0][wall[:, 1]], agent[:, 1][wall[:, 0]]])
        out[hit[hit >= 0]] = True
        return out
