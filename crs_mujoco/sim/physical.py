"""The physical dynamics (docs/rules.md: Physical mode): bodies with mass,
force-limited velocity control and contacts, many arenas tiled in one model.

Each agent is the sphere of its MJCF template (`models/pursuer.xml`, `evader.xml`: 1 kg)
of radius `body_radius` on two slide joints, driven through its two motors (`gear` set
to the side's force limit, control in [-1, 1]) by a velocity controller run every substep:

    force = clip(kv * (v_target - v), -max_force, max_force),   kv = mass / substep

so that without the limit the body reaches the commanded velocity in one substep, and
with it accelerates at most at max_force / mass. A move (dx, dy) commands the velocity
(dx, dy) cells per control step (a control step is `timestep` of `models/arena.xml`,
one second, cut into `physics_substeps` MuJoCo steps) for the whole step. Contacts are
on: agents against the walls (when the arena has them), the obstacles and (knob
`agent_contacts`) each other. An agent out of play holds still where it left play and
takes no part in contacts (docs/rules.md: Physical mode).

Contacts are detected `margin` ahead: the most a body travels in one substep at the
largest move (2 cells a step, so 2 / substeps metres). A body moving at 2 m/s with 10
substeps of 0.1 s goes 0.2 m a substep, so a contact detected only at touching lets
it sink up to 0.2 m into a wall before the solver pushes back (at 20 substeps,
measured: 5 cm). With
the margin, the solver holds each collision sphere about `margin` off what it touches;
the collision sphere is the body's radius less the margin, so the body's disc ends up
touching the wall, and no collision sphere penetrates by more than the margin.

`PhysicalArenas.step` returns the positions (float64 metres), each pursuer-evader
pair's smallest centre distance over the step's substeps (for capture "at any
substep") and whether each agent touched a wall during the step (for the boundary
penalty). `PhysicalDynamics` is the physical implementation of `sim.dynamics.Dynamics`
over them: the config's obstacles (a map's, or `random:N` boxes drawn per episode from
its stream, with the start cells they exclude), bodies placed at rest, agents out of
play frozen, and a step measured as the core reads it (`game.motion.Measured`). The tiled layout is measured against `mujoco.rollout` in
`benchmarks/physics_layout.py` (docs/performance.md: Physical mode: layout): on one
thread it is the faster, and it needs no copy of the state per substep.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import mujoco
import numpy as np

from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.core import State
from crs_mujoco.game.motion import Measured
from crs_mujoco.game.moves import MAX_MOVE
from crs_mujoco.game.obstacles import (
    check_obstacle,
    episode_obstacles,
    map_names,
    parse_obstacles,
)
from crs_mujoco.game.params import Params, as_params
from crs_mujoco.game.starts import excluded_cells, excluded_cells_of_boxes
from crs_mujoco.sim.mjcf import (
    OBSTACLE_HEIGHT,
    TILE_BLOCK,
    agent_names,
    build_model,
    check_arena,
    tile_origins,
)
from crs_mujoco.sim.sight import SightModels, place_geom

NEAR_MOVES = 2.0
"""How many longest moves a body is allowed per control step when pairs are pruned for
the capture test (a body pushed by another can go faster than it is commanded; twice the
longest move is a wide bound: a push transfers at most the pusher's speed)."""


def closest_approach(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """(...) the smallest length of r(s) = before + s (after - before) for s in [0, 1]:
    how close two bodies moving in straight lines came, from their offsets (..., 2) at
    the start and the end of a substep."""
    move = after - before
    length2 = (move * move).sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.clip(-(before * move).sum(-1) / length2, 0.0, 1.0)
    s = np.where(length2 > 0, s, 0.0)
    nearest = before + s[..., None] * move
    return np.sqrt((nearest * nearest).sum(-1))


class PhysicalArenas:
    """`num_envs` arenas of a physical `config` (its arena, teams, boundary and physical
    knobs; per-env `Params` may differ in the boundary) with physical bodies."""

    def __init__(
        self,
        config: EnvConfig | Params,
        num_envs: int,
        obstacles: Sequence[Sequence[dict]] | None = None,
        model: mujoco.MjModel | None = None,
    ) -> None:
        """`obstacles`: per env, its obstacle dicts (`game/obstacles.py`); every env has
        the same shapes in the same order (a map, or `random:N` boxes), placed as it says
        (`set_obstacles` moves them later, e.g. per episode). `model`: a model
        `build_model` made for these envs and the first env's obstacles, copied (the
        arenas write into theirs)."""
        params = as_params(config)
        config = params.shape
        if not config.physical:
            raise ValueError(
                f"PhysicalArenas needs EnvConfig.dynamics='physical'; got {config.dynamics!r}"
            )
        self.config = config
        self.substeps = config.physics_substeps
        self.num_envs = num_envs
        per_env = [list(o) for o in obstacles] if obstacles is not None else [[]] * num_envs
        if len(per_env) != num_envs:
            raise ValueError(
                f"obstacles: expected one list per env ({num_envs}), got {len(per_env)}"
            )
        template = [check_obstacle(o, f"obstacles[0][{i}]") for i, o in enumerate(per_env[0])]
        if model is None:
            self.model = build_model(params, num_envs, physical=True, obstacles=template)
        else:
            self.model = copy.copy(model)
        self.data = mujoco.MjData(self.model)
        n = config.n_agents
        self.n_pursuers = config.n_pursuers
        self.qpos = self.data.qpos.reshape(num_envs, n, 2)
        self.qvel = self.data.qvel.reshape(num_envs, n, 2)
        self.ctrl = self.data.ctrl.reshape(num_envs, n, 2)
        self.substep_s = self.model.opt.timestep
        self.period_s = self.substep_s * self.substeps
        names = agent_names(config)
        bodies = np.empty((num_envs, n), dtype=np.int64)
        for b in range(num_envs):
            for j, name in enumerate(names):
                bodies[b, j] = self.model.body(f"block_{b // TILE_BLOCK}/env_{b}/{name}/body").id
        self.mass = self.model.body_mass[bodies]  # (B, N)
        force = np.concatenate(
            [
                np.broadcast_to(config.pursuer_max_force, (self.n_pursuers,)),
                np.broadcast_to(config.evader_max_force, (n - self.n_pursuers,)),
            ]
        )
        self.max_force = np.broadcast_to(force[None, :, None], (num_envs, n, 2)).copy()
        self.model.actuator_gear[:, 0] = self.max_force.reshape(-1)
        self.model.actuator_ctrlrange[:] = (-1.0, 1.0)
        self.kv = (self.mass / self.substep_s)[..., None]
        # which agent each geom is, and which geoms are walls: for the wall-contact flags
        self._agent_of_geom = np.full(self.model.ngeom, -1, dtype=np.int64)
        self._geom_of_agent = np.full((num_envs, n), -1, dtype=np.int64)
        for b in range(num_envs):
            for j in range(n):
                for g in np.flatnonzero(self.model.geom_bodyid == bodies[b, j]):
                    self._agent_of_geom[g] = b * n + j
                    self._geom_of_agent[b, j] = g
        self._walled = np.broadcast_to(params.wall, (num_envs,)).copy()
        """Which envs have walls (per-env Params may differ in the boundary)."""
        # detect contacts one substep's largest travel ahead; shrink the collision spheres
        # by as much, so that bodies still meet walls and each other at their radius
        self.margin = MAX_MOVE / self.substeps  # below body_radius (EnvConfig checks)
        agent_geoms = self._agent_of_geom >= 0
        self.radii = np.broadcast_to(np.asarray(config.agent_radii), (num_envs, n)).copy()
        """(B, N) each agent's body radius, metres."""
        sphere = (self.radii - self.margin).reshape(-1)
        order = self._geom_of_agent.reshape(-1)
        self.model.geom_size[order, 0] = sphere
        self.model.geom_rbound[order] = sphere
        self.model.geom_margin[agent_geoms] = self.margin
        if not config.agent_contacts:
            self.model.geom_contype[agent_geoms] = 2
            self.model.geom_conaffinity[agent_geoms] = (
                1  # walls (type 1) see agents, agents not each other
            )
        self._contype = self.model.geom_contype[self._geom_of_agent].copy()
        self._conaffinity = self.model.geom_conaffinity[self._geom_of_agent].copy()
        self._frozen = np.zeros((num_envs, n), dtype=bool)
        """Agents out of play: held still, out of every contact."""
        self._track = np.empty((self.substeps + 1, num_envs, n, 2))
        """`step`'s positions at each substep's start and the end."""
        self.origins = tile_origins(num_envs, config.arena_size, row=True)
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
        self.occludes = bool(template) and config.occlusion == "block"
        """Whether obstacles block sight (`sight`)."""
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
            self.model.body_pos[self.model.geom_bodyid[geom]] = (x, y, OBSTACLE_HEIGHT)
            place_geom(self.model, geom, {**o, "center": [0.0, 0.0]}, 0.0, 0.0, OBSTACLE_HEIGHT)
        self._sight.set(env, items)
        self._obstacles[env] = items
        if forward:
            mujoco.mj_forward(self.model, self.data)

    def sight_blocked(self, envs: np.ndarray | None = None) -> np.ndarray:
        """(E, NP, NE) bool: each pursuer's link to each evader crosses an obstacle now, in
        the envs `envs` (all by default) (MuJoCo ray casts against the sight geoms,
        `sim/sight.py`)."""
        p = self.n_pursuers
        envs = np.arange(self.num_envs) if envs is None else np.asarray(envs, dtype=np.int64)
        if not self._shapes:
            return np.zeros((len(envs), p, self.config.n_agents - p), dtype=bool)
        return self._sight.blocked(self.qpos[envs, :p], self.qpos[envs, p:], envs)

    def sight(self, envs: np.ndarray | None = None) -> np.ndarray | None:
        """(E, NP, NE) bool: each pursuer's line of sight to each evader is clear now (in
        the envs `envs`, all by default); None when nothing can block it (no obstacles,
        or `occlusion='none'`)."""
        return ~self.sight_blocked(envs) if self.occludes else None

    def set_positions(self, positions: np.ndarray) -> None:
        """Place every agent at rest at `positions` (B, N, 2) metres, all in play."""
        self.place(np.arange(self.num_envs), positions)

    def place(self, envs: np.ndarray, positions: np.ndarray, forward: bool = True) -> None:
        """Start the envs `envs` afresh: their agents at rest at `positions` (E, N, 2)
        metres, all in play (in contacts again). `forward=False` leaves MuJoCo's derived
        quantities (poses, contacts) to the next step's own pass (ray casts and `step`
        read `qpos` itself), which saves a whole-model `mj_forward` per reset."""
        envs = np.asarray(envs, dtype=np.int64)
        self.qpos[envs] = positions
        self.qvel[envs] = 0.0
        self._set_frozen(envs, np.zeros((len(envs), self.config.n_agents), dtype=bool))
        if forward:
            mujoco.mj_forward(self.model, self.data)

    def freeze(self, out_of_play: np.ndarray) -> None:
        """Hold the agents where `out_of_play` (B, N) holds still and out of contacts
        (they left play); the others take part as before."""
        changed = out_of_play != self._frozen
        if np.count_nonzero(changed):
            envs = np.flatnonzero(changed.any(-1))
            self._set_frozen(envs, out_of_play[envs])

    def _set_frozen(self, envs: np.ndarray, frozen: np.ndarray) -> None:
        geoms = self._geom_of_agent[envs]
        self.model.geom_contype[geoms] = np.where(frozen, 0, self._contype[envs])
        self.model.geom_conaffinity[geoms] = np.where(frozen, 0, self._conaffinity[envs])
        self._frozen[envs] = frozen

    def velocity(self) -> np.ndarray:
        """(B, N, 2) float64: the agents' velocities, cells per control step."""
        return self.qvel * self.period_s

    def get_state(self) -> dict:
        """Everything to continue the physics exactly (MuJoCo's integration state, the
        agents out of play, the obstacles)."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, state, spec)
        return {
            "mj_state": state,
            "frozen": self._frozen.copy(),
            "obstacles": [self.obstacles(b) for b in range(self.num_envs)],
        }

    def set_state(self, saved: dict) -> None:
        """Continue from `get_state`'s dict of a model of the same shape."""
        for b, items in enumerate(saved["obstacles"]):
            self.set_obstacles(b, items, forward=False)
        self._set_frozen(np.arange(self.num_envs), saved["frozen"])
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        mujoco.mj_setState(self.model, self.data, saved["mj_state"], spec)
        mujoco.mj_forward(self.model, self.data)

    def step(self, moves: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Command the velocity `moves` (B, N, 2) cells per control step for one step;
        agents out of play (`freeze`) hold still whatever their moves.

        Returns (positions (B, N, 2) float64 metres, the smallest pursuer-evader centre
        distance over the step (B, NP, NE); inf for a pair too far apart at the start to
        come within `capture_radius` in the step; wall contact during the step (B, N) bool).
        The smallest distance is exact for the substeps' straight moves: each pair's
        closest approach between consecutive substeps (`closest_approach`), so a pair
        that crosses between two substeps is not missed whatever their number.
        """
        target = np.asarray(moves, dtype=np.float64) / self.period_s
        frozen = self._frozen
        if np.count_nonzero(frozen):
            target = np.where(frozen[..., None], 0.0, target)
            self.qvel[frozen] = 0.0
        track = self._track  # the positions at the start of each substep, and at the end
        track[0] = self.qpos
        force = np.empty_like(self.qvel)
        for s in range(self.substeps):
            np.subtract(target, self.qvel, out=force)
            np.multiply(self.kv, force, out=force)
            np.minimum(force, self.max_force, out=force)
            np.maximum(force, -self.max_force, out=force)
            np.divide(force, self.max_force, out=self.ctrl)
            mujoco.mj_step(self.model, self.data)
            track[s + 1] = self.qpos
        check_arena(self.model, self.data)
        return self.qpos.copy(), self._closest(track), self._wall_touched(track[:-1])

    def _closest(self, track: np.ndarray) -> np.ndarray:
        """(B, NP, NE): each pair's smallest centre distance over the substeps' straight
        moves between the positions `track` (S + 1, B, N, 2); inf for pairs too far
        apart at the start to come within the capture radius in the step."""
        n, p = self.config.n_agents, self.n_pursuers
        closest = np.full((self.num_envs, p, n - p), np.inf)
        # Only pairs that can come within the capture radius in this step need their
        # closest approach: both move at most MAX_MOVE (and a little more when pushed),
        # so pairs farther apart than capture_radius + 2 * NEAR_MOVES * MAX_MOVE at the
        # start keep an infinite `closest` (no capture either way).
        start = track[0]
        offset = start[:, :p, None] - start[:, None, p:]  # (B, NP, NE, 2) pursuer - evader
        reach = self.config.capture_radius + 2 * NEAR_MOVES * MAX_MOVE
        near = np.nonzero((offset * offset).sum(-1) <= reach * reach)
        b, i, k = near
        if len(b):
            offsets = track[:, b, i] - track[:, b, p + k]  # (S + 1, M, 2)
            closest[near] = closest_approach(offsets[:-1], offsets[1:]).min(axis=0)
        return closest

    def _wall_touched(self, track: np.ndarray) -> np.ndarray:
        """(B, N) bool: the agents in play that touched a wall in a substep, from the
        positions `track` (S, B, N, 2) at the substeps' starts, where MuJoCo detects
        contacts. A wall's inner face stands on the arena's side and an agent's collision
        sphere (radius `body_radius - margin`) meets it within `margin`: a contact exists
        while the centre is closer to a side than `body_radius` (the same test as
        MuJoCo's contact list, `tests/test_physical.py`)."""
        L, W = self.config.arena_size
        x, y = track[..., 0], track[..., 1]
        gap = np.minimum(np.minimum(x, L - x), np.minimum(y, W - y))  # (S, B, N)
        touched = (gap < self.radii).any(axis=0)
        touched &= self._walled[:, None] & ~self._frozen
        return touched


class PhysicalDynamics:
    """The physical dynamics of `config` (sim.dynamics.Dynamics) over `PhysicalArenas`:
    obstacles from `EnvConfig.obstacles`, bodies placed at rest, agents out of play
    frozen, a step measured for the core."""

    def __init__(
        self, config: EnvConfig | Params, num_envs: int, model: mujoco.MjModel | None = None
    ) -> None:
        """`model`: a model `compose` made for these envs (copied: the arenas write into it)."""
        params = as_params(config)
        cfg = params.shape
        self.num_envs = num_envs
        self.n_pursuers = cfg.n_pursuers
        self.capture_radius = cfg.capture_radius
        self._kind, self._arg = parse_obstacles(cfg.obstacles, map_names(), "EnvConfig.obstacles")
        self.draws = self._kind == "random"
        """Each episode draws its `random:N` boxes from its stream."""
        items, self._excluded = self._template(cfg)
        self._arena_size, self._clearance = cfg.arena_size, max(cfg.agent_radii)
        self.arenas = PhysicalArenas(params, num_envs, [items] * num_envs, model)

    @staticmethod
    def _template(cfg: EnvConfig) -> tuple[list[dict], np.ndarray | None]:
        """The obstacles every env starts with (the map's; `random:N` placeholders until each
        episode draws its own) and, for a map, the start cells they exclude (1, L + 1, W + 1)."""
        from crs_mujoco.sim.obstacle_maps import load_map

        kind, arg = parse_obstacles(cfg.obstacles, map_names(), "EnvConfig.obstacles")
        if kind == "map":
            items = load_map(arg, cfg.arena_size)
            return items, excluded_cells(items, cfg.arena_size, max(cfg.agent_radii))[None]
        if kind == "random":
            return episode_obstacles(np.zeros((1, 2)), arg, cfg.arena_size)[0], None
        return [], None

    @classmethod
    def compose(cls, params: Params, num_envs: int) -> mujoco.MjModel:
        """The tiled model of `num_envs` envs of `params`, with their obstacle geoms."""
        items = cls._template(params.shape)[0]
        template = [check_obstacle(o, f"obstacles[0][{i}]") for i, o in enumerate(items)]
        return build_model(params, num_envs, physical=True, obstacles=template)

    def obstacles(self, env: int) -> list[dict]:
        """Env `env`'s obstacles in its current episode, as dicts (metres)."""
        return self.arenas.obstacles(int(env))

    def new_episodes(self, envs: np.ndarray, keys: np.ndarray | None) -> np.ndarray | None:
        """Place the envs' obstacles of their new episodes (drawn from the episode's stream
        for `random:N`); returns the start cells they exclude, (E, L + 1, W + 1) or None."""
        if not self.draws:
            if self._excluded is None:
                return None
            return np.broadcast_to(self._excluded, (len(envs),) + self._excluded.shape[1:])
        drawn = episode_obstacles(keys, self._arg, self._arena_size)
        for b, items in zip(envs, drawn):
            self.arenas.set_obstacles(int(b), items, forward=False)
        centre = np.array([[o["center"] for o in items] for items in drawn])
        half = np.array([[o["half_size"] for o in items] for items in drawn])
        return excluded_cells_of_boxes(centre, half, self._arena_size, self._clearance)

    def place(self, envs: np.ndarray, pursuer_pos: np.ndarray, evader_pos: np.ndarray) -> None:
        """The envs' bodies at rest at their start positions (metres), all in play."""
        both = np.concatenate([pursuer_pos, evader_pos], 1).astype(np.float64)
        self.arenas.place(envs, both, forward=False)

    def sight(self, envs: np.ndarray | None = None) -> np.ndarray | None:
        """(E, NP, NE) line of sight now (`PhysicalArenas.sight`); None: nothing blocks."""
        return self.arenas.sight(envs)

    def step(self, moves: np.ndarray) -> Measured:
        """One control step of force-limited velocity control towards `moves` (B, N, 2)."""
        pos, closest, touched = self.arenas.step(moves)
        return Measured(
            pos,
            touched,
            closest <= self.capture_radius,
            self.arenas.velocity(),
            self.arenas.sight(),
        )

    def sync(self, state: State) -> None:
        """The bodies are the state; those out of play hold still, out of contacts."""
        in_play = np.concatenate([state.pursuer_in_play, state.evader_in_play], 1)
        self.arenas.freeze(~in_play)

    def snapshot(self) -> dict:
        """MuJoCo's integration state, the frozen agents, the obstacles (`get_state`)."""
        return self.arenas.get_state()

    def restore(self, saved: dict | None, state: State) -> None:
        """Continue from a `snapshot` of arenas of the same shape."""
        if saved is None:
            raise ValueError("snapshot holds no physics state: it is not of a physical env")
        if "models" in saved:
            raise ValueError(
                f"snapshot's physics state is of models of {saved['envs_per_model']} envs; "
                f"this env holds its {self.num_envs} envs in one model"
            )
        self.arenas.set_state(saved)

    def mj_models(self) -> list[tuple[mujoco.MjModel, mujoco.MjData]]:
        """The MuJoCo model and data the envs live in."""
        return [(self.arenas.model, self.arenas.data)]
