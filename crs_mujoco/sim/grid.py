"""The grid-exact dynamics (`dynamics="grid"`): tiled arenas whose bodies land on the lattice.

A move of (dx, dy) cells is executed as the joint velocity (dx, dy) / period for one
control period (`physics_substeps` MuJoCo steps of `timestep / physics_substeps`); with
gravity, actuation, contacts and constraints disabled (`mjcf.GRID_DISABLE`), Euler
integrates that velocity exactly up to rounding, and the body is then snapped onto the
lattice, so after every step `qpos` holds the integer positions exactly. A wall stops a
body by the lattice's rule (`game.motion.on_lattice`), and the state's cells are written
back into the bodies (`sync`). One of the two implementations of `sim.dynamics.Dynamics`.
"""

from __future__ import annotations

import mujoco
import numpy as np

from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.core import State
from crs_mujoco.game.motion import Measured, on_lattice
from crs_mujoco.game.params import Params, as_params
from crs_mujoco.sim.mjcf import TILE_BLOCK, TOP_CAMERA, agent_names, build_model, tile_origins

SNAP_TOLERANCE = 1e-6
"""Largest drift (cells) from the lattice that the grid dynamics accepts before snapping."""


class GridDynamics:
    """One MjModel / MjData holding every env; agent positions as a (B, N, 2) view."""

    draws = False
    """New episodes draw nothing of the dynamics from their streams."""

    def __init__(
        self, config: EnvConfig | Params, num_envs: int, model: mujoco.MjModel | None = None
    ) -> None:
        """`model`: a model `compose` made for these envs, used as it is (stepping reads a
        model and writes only its data, so models of equal tiles can be shared)."""
        self.params = as_params(config)
        config = self.params.shape
        self.config = config
        self.num_envs = num_envs
        self.model = self.compose(self.params, num_envs) if model is None else model
        self.data = mujoco.MjData(self.model)
        n_agents = config.n_agents
        self.n_pursuers = config.n_pursuers
        names = agent_names(config)
        qpos_adr = np.empty((num_envs, n_agents, 2), dtype=np.int64)
        dof_adr = np.empty((num_envs, n_agents, 2), dtype=np.int64)
        for b in range(num_envs):
            prefix = f"block_{b // TILE_BLOCK}/env_{b}/"
            for j, name in enumerate(names):
                for axis, joint_name in enumerate(("x", "y")):
                    joint = self.model.joint(f"{prefix}{name}/{joint_name}")
                    qpos_adr[b, j, axis] = joint.qposadr[0]
                    dof_adr[b, j, axis] = joint.dofadr[0]
        expected = np.arange(num_envs * n_agents * 2).reshape(qpos_adr.shape)
        if not (np.array_equal(qpos_adr, expected) and np.array_equal(dof_adr, expected)):
            raise RuntimeError("unexpected joint layout in the tiled model")
        # Views: writing them writes MjData.
        self.qpos = self.data.qpos.reshape(num_envs, n_agents, 2)
        self.qvel = self.data.qvel.reshape(num_envs, n_agents, 2)
        self.period_s = self.model.opt.timestep * config.physics_substeps
        self._period = np.array(self.period_s)
        """period_s as a 0-d array (cheaper to divide by than a Python float)."""

    @staticmethod
    def compose(params: Params, num_envs: int) -> mujoco.MjModel:
        """The tiled model of `num_envs` envs of `params`."""
        return build_model(params, num_envs)

    # -- the dynamics (sim.dynamics.Dynamics) ----------------------------------------
    def obstacles(self, env: int) -> list[dict]:
        """None under the grid rules (`Arena.obstacles`)."""
        return self.params.config_of(int(env)).arena.obstacles()

    def new_episodes(self, envs: np.ndarray, keys: np.ndarray | None) -> None:
        """Nothing to set up, and no start cell excluded."""
        return None

    def place(self, envs: np.ndarray, pursuer_pos: np.ndarray, evader_pos: np.ndarray) -> None:
        """Nothing here: `sync` writes the new episodes' cells into the bodies."""

    def sight(self, envs: np.ndarray | None = None) -> None:
        """Nothing blocks sight on the lattice."""
        return None

    def step(self, moves: np.ndarray) -> Measured:
        """Move every body by `moves` (B, N, 2) int64 cells through mj_step (`advance`),
        stopped by the walls of the walled envs."""
        return on_lattice(self.params, self.advance(moves), self.n_pursuers)

    def sync(self, state: State) -> None:
        """Write the state's cells into the bodies (after a step, a reset, a restore)."""
        self.set_team_positions(state.pursuer_pos, state.evader_pos)

    def snapshot(self) -> None:
        """Nothing beyond the state: the bodies are its cells."""
        return None

    def restore(self, saved: None, state: State) -> None:
        """The bodies of `state`'s cells."""
        self.sync(state)

    def mj_models(self) -> list[tuple[mujoco.MjModel, mujoco.MjData]]:
        """The MuJoCo model and data the envs live in."""
        return [(self.model, self.data)]

    # -- the tiled bodies --------------------------------------------------------------
    def advance(self, displacement: np.ndarray) -> np.ndarray:
        """Drive every body by `displacement` cells over one control period through mj_step.

        displacement: (B, N, 2) int64 cells. Returns the snapped (B, N, 2) int64 positions.
        """
        qpos, qvel = self.qpos, self.qvel
        np.divide(displacement, self._period, out=qvel)
        mujoco.mj_step(self.model, self.data, nstep=self.config.physics_substeps)
        snapped = np.rint(qpos)
        drift = (qpos - snapped).reshape(-1)
        # The sum of squares bounds the largest drift from above (one dot product).
        if drift @ drift > SNAP_TOLERANCE**2 and np.abs(drift).max() > SNAP_TOLERANCE:
            raise RuntimeError(
                f"grid dynamics drifted {np.abs(drift).max():g} cells off the lattice"
            )
        qvel.fill(0.0)
        return snapped.astype(np.int64)

    def set_positions(self, positions: np.ndarray) -> None:
        """Write lattice positions (B, N, 2) int64 into qpos exactly."""
        self.qpos[...] = positions

    def set_team_positions(self, pursuer_pos: np.ndarray, evader_pos: np.ndarray) -> None:
        """Write the pursuers' (B, NP, 2) and the evaders' (B, NE, 2) lattice positions."""
        n = pursuer_pos.shape[1]
        self.qpos[:, :n] = pursuer_pos
        self.qpos[:, n:] = evader_pos

    def update_kinematics(self) -> None:
        """Recompute body poses from qpos (for rendering; mj_step's own pass precedes the snap)."""
        mujoco.mj_kinematics(self.model, self.data)

    def camera_name(self, env: int) -> str:
        """Name of env `env`'s top-down camera in the tiled model."""
        return f"block_{env // TILE_BLOCK}/env_{env}/{TOP_CAMERA}"

    def world_origin(self) -> np.ndarray:
        """(B, 2) world position of each env's lattice origin (metres)."""
        return tile_origins(self.num_envs, self.config.arena_size)
