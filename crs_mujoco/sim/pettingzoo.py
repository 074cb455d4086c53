"""`PursuitEnv`: the PettingZoo `ParallelEnv` over one `BatchedPursuit` env.

Constructors, as PettingZoo's own environments offer them (keyword arguments: the
`EnvConfig` fields plus the env options `render_mode` and `mask_in`):
`crs_mujoco.parallel_env(**kwargs)` (this class), `crs_mujoco.raw_env(**kwargs)` (the AEC
env converted from it, unwrapped) and `crs_mujoco.env(**kwargs)` (that AEC env wrapped in
`AssertOutOfBoundsWrapper` and `OrderEnforcingWrapper`). An unknown keyword is a
TypeError naming it and the allowed ones.

| item          | pursuers                                   | evaders                                  |
|---------------|--------------------------------------------|------------------------------------------|
| agent ids     | `pursuer_0` .. `pursuer_{NP-1}`            | `evader_0` .. `evader_{NE-1}`            |
| actions       | `Discrete(9)`, `crs_mujoco.PURSUER_MOVES`  | `Discrete(13)`, `crs_mujoco.EVADER_MOVES`|
| observation   | own (x/L, y/W), then each evader as perceived (own where missing) | own, then each pursuer in play (own where out of play) |
| action_mask   | int8 (9,), from `pursuer_mask`             | int8 (13,), from `evader_mask`           |
| reward terms  | shaping (eq. 8) + boundary (eq. 9) + capture +R0 | shaping (eq. 13) + boundary (eq. 14) + capture -R0 |

Observations by `mask_in`: `"observation"` (default) gives
`{"observation": float32 vector, "action_mask": int8 vector}` (a `Dict` space);
`"info"` gives the float32 vector alone (a `Box` space, as SuperSuit's wrappers need) and
puts the mask in `infos[agent]["action_mask"]`.

Infos hold numeric arrays and floats only (so that TorchRL's `PettingZooWrapper` can
stack them), never NaN (PettingZoo's seed tests compare them with `np.allclose`), as of
the returned observation:

| key                | agents     | dtype, shape     | value                                          |
|--------------------|------------|------------------|------------------------------------------------|
| `position`         | all        | float64 (2,)     | (x, y) cells after the step (where it left, for an agent leaving play) |
| `reward/shaping`, `reward/boundary`, `reward/capture` | all | float | the reward's terms (they sum to it); 0.0 after reset |
| `sensor_regime`    | pursuers   | int8 (NE,)       | per evader, a code indexing `crs_mujoco.REGIMES` |
| `sensor_position`  | pursuers   | float64 (NE, 2)  | per evader, the perceived (x, y) cells; the pursuer's own position where missing (the observation's convention; `sensor_regime` says missing) |
| `sensor_age`       | pursuers   | int64 (NE,)      | steps since the perceived position was true: 0 fresh, the delay when delayed, the delay plus the steps since it arrived when stale, -1 missing |
| `action_mask`      | all, with `mask_in="info"` | int8 (9,) / (13,) | the observation's action mask |

Actions (a dict from agent id to move index):

| actions given for                      | behaviour                                           |
|----------------------------------------|-----------------------------------------------------|
| an agent in `agents`                   | an integer in 0..8 (pursuer) / 0..12 (evader), else TypeError / ValueError naming it; a move its mask forbids follows `EnvConfig.invalid_moves`: `"execute"` (default) makes it, `"hover"` replaces it by hover, `"error"` raises ValueError naming agent, env, move and the allowed moves |
| an agent in `agents`, left out         | ValueError naming it                                |
| an agent that already left play (in `possible_agents`, not in `agents`) | ignored, whatever the value (wrappers such as TorchRL's `PettingZooWrapper` keep sending them) |
| a name that is no agent of the env     | ValueError naming it                                |

An agent that leaves play gets its final observation (hover-only mask), reward and
`terminations[agent] = True` in that step and is then removed from `agents`
(docs/rules.md: One control step, step 6).
`state()` is every agent's true position over the arena size, pursuers first
(`state_space`).
"""

from __future__ import annotations

import dataclasses
import numbers
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import AssertOutOfBoundsWrapper, OrderEnforcingWrapper

from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.rewards import TERMS
from crs_mujoco.game.sides import side_of
from crs_mujoco.sim.batched import BatchedPursuit
from crs_mujoco.sim.mjcf import agent_names

OBS_LOW, OBS_HIGH = -1.0, 2.0
"""Bounds of the observation and state Boxes: positions / arena size stay within (-1, 2)
(a body leaves at most two cells outside), regime flags within [0, 1]."""
RENDER_SIZE = (480, 480)
"""(width, height) in pixels of `render()`'s frames."""
RENDER_FPS = 10
"""Frames per second of the videos (`crs-mujoco render --fps` default)."""
MASK_IN = ("observation", "info")
"""Where the action mask goes: in a Dict observation, or in the infos."""
ENV_OPTIONS = ("render_mode", "mask_in")
"""Keyword arguments of the constructors that are not EnvConfig fields."""


class PursuitEnv(ParallelEnv):
    """The pursuit game of `config` as a PettingZoo parallel env (one MuJoCo arena)."""

    metadata = {
        "name": "crs_pursuit_v0",
        "render_modes": ["rgb_array"],
        "render_fps": RENDER_FPS,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        config: EnvConfig | None = None,
        render_mode: str | None = None,
        mask_in: str = "observation",
    ) -> None:
        self.config = config if config is not None else EnvConfig()
        if render_mode not in (None, "rgb_array"):
            raise ValueError(
                f"render_mode={render_mode!r} is invalid: expected None or 'rgb_array'"
            )
        if mask_in not in MASK_IN:
            raise ValueError(f"mask_in={mask_in!r} is invalid: expected one of {MASK_IN}")
        self.render_mode = render_mode
        self.mask_in = mask_in
        self.core = BatchedPursuit(self.config, 1, autoreset=False)
        self.possible_agents = agent_names(self.config)
        self.agents: list[str] = []
        self._started = False
        """Whether reset() has begun an episode (step() before it says so)."""
        self._slot = {a: side_of(a) for a in self.possible_agents}
        """Each agent's (side, index)."""
        self._where = {a: (side.name, i) for a, (side, i) in self._slot.items()}
        """Each agent's (side name, index)."""
        self._column = {a: j for j, a in enumerate(self.possible_agents)}
        """Each agent's column among all agents, pursuers first."""
        self.observation_spaces = {a: self._observation_space(a) for a in self.possible_agents}
        self.action_spaces = {
            a: spaces.Discrete(self._slot[a][0].n_moves) for a in self.possible_agents
        }
        self.state_space = spaces.Box(OBS_LOW, OBS_HIGH, (2 * self.config.n_agents,), np.float32)
        self._renderer = None
        self._render_frames: list = []
        """Frames of this episode rendered so far (the trails), the latest last."""
        self._render_episode = -1

    # -- spaces -----------------------------------------------------------------------
    def _observation_space(self, agent: str) -> spaces.Space:
        side = self._slot[agent][0]
        box = spaces.Box(OBS_LOW, OBS_HIGH, (side.obs_dim(self.config),), np.float32)
        if self.mask_in == "info":
            return box
        return spaces.Dict(
            {"observation": box, "action_mask": spaces.Box(0, 1, (side.n_moves,), np.int8)}
        )

    def observation_space(self, agent: str) -> spaces.Space:
        """The agent's observation space (the same object every call)."""
        if agent not in self.observation_spaces:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        """The agent's action space (the same object every call)."""
        if agent not in self.action_spaces:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
        return self.action_spaces[agent]

    # -- conversions ------------------------------------------------------------------
    def _convert(self, obs, info: dict, terms: dict | None, agents: list[str]):
        """(observations, infos) of env 0 for `agents`; terms: each side's reward terms
        (`info["pursuer_terms"]`, ...), None for zeros (after reset).

        Each array is built once per side for the step and handed out by rows, one row per
        agent: the rows are the agents' own (no two share memory), and a copy of what the
        core keeps.
        """
        vectors = {"pursuer": obs.pursuer[0].copy(), "evader": obs.evader[0].copy()}
        masks = {"pursuer": obs.pursuer_mask[0].copy(), "evader": obs.evader_mask[0].copy()}
        position = {
            "pursuer": info["pursuer_pos"][0].astype(np.float64),
            "evader": info["evader_pos"][0].astype(np.float64),
        }
        regime = info["regime"][0].astype(np.int8)
        sensed = info["perceived_pos"][0].astype(np.float64)  # own position where missing
        age = info["age"][0].astype(np.int64)
        if terms is None:
            values = dict.fromkeys(TERMS, [0.0] * self.config.n_agents)
            values = {"pursuer": values, "evader": values}
        else:
            values = {
                side: {k: terms[side][k][0].tolist() for k in TERMS}
                for side in ("pursuer", "evader")
            }
        in_info = self.mask_in == "info"
        observations, infos = {}, {}
        for agent in agents:
            side, i = self._where[agent]
            out: dict[str, Any] = {"position": position[side][i]}
            if side == "pursuer":
                out["sensor_regime"] = regime[i]
                out["sensor_position"] = sensed[i]
                out["sensor_age"] = age[i]
            for k in TERMS:
                out[k] = values[side][k][i]
            if in_info:
                out["action_mask"] = masks[side][i]
                observations[agent] = vectors[side][i]
            else:
                observations[agent] = {
                    "observation": vectors[side][i],
                    "action_mask": masks[side][i],
                }
            infos[agent] = out
        return observations, infos

    # -- API --------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode; without a seed, the next episode of the current seed stream."""
        if seed is not None and (not isinstance(seed, numbers.Integral) or isinstance(seed, bool)):
            raise TypeError(
                f"seed={seed!r} is invalid: seeds are integers; expected None or a "
                "non-negative integer"
            )
        if seed is not None and seed < 0:
            raise ValueError(f"seed={seed} is invalid: expected None or a non-negative integer")
        obs, info = self.core.reset(seed=seed)
        self.agents = list(self.possible_agents)
        self._started = True
        return self._convert(obs, info, None, self.agents)

    def _action(self, actions: dict, agent: str, n: int) -> int:
        if agent not in actions:
            raise ValueError(f"no action given for {agent}, which is in play")
        a = actions[agent]
        if type(a) is int and 0 <= a < n:
            return a
        if isinstance(a, np.ndarray) and a.shape == ():
            a = a.item()
        if not isinstance(a, numbers.Integral) or isinstance(a, bool):
            raise TypeError(f"action for {agent} must be an integer in 0..{n - 1}; got {a!r}")
        if not 0 <= a < n:
            raise ValueError(
                f"action for {agent} = {a} is out of range: allowed moves are 0..{n - 1}"
            )
        return int(a)

    def step(self, actions: dict):
        """One control step; actions of agents that already left play are ignored."""
        if not self.agents:
            raise RuntimeError(
                "the episode has ended; call reset()"
                if self._started
                else "no episode has begun: call reset() before step()"
            )
        slot = self._slot
        unknown = [a for a in actions if a not in slot]
        if unknown:
            raise ValueError(
                f"actions for unknown agents {unknown}; agents are {self.possible_agents}"
            )
        row = [0] * self.config.n_agents  # agents out of play: ignored
        for agent in self.agents:
            row[self._column[agent]] = self._action(actions, agent, slot[agent][0].n_moves)
        moves = np.array([row], dtype=np.int64)
        n = self.config.n_pursuers
        result = self.core.step(moves[:, :n], moves[:, n:])
        info = result.info
        terminated = bool(result.terminated[0])
        truncated = bool(result.truncated[0])
        acting = self.agents
        obs, infos = self._convert(
            result.final_obs,
            info,
            {"pursuer": info["pursuer_terms"], "evader": info["evader_terms"]},
            acting,
        )
        reward = {
            "pursuer": result.pursuer_reward[0].tolist(),
            "evader": result.evader_reward[0].tolist(),
        }
        left = {
            "pursuer": info["pursuer_left"][0].tolist(),
            "evader": info["evader_left"][0].tolist(),
        }
        rewards, terms, truncs = {}, {}, {}
        for agent in acting:
            side, i = self._where[agent]
            gone = left[side][i]
            rewards[agent] = reward[side][i]
            terms[agent] = gone or terminated
            truncs[agent] = truncated and not gone
        self.agents = [a for a in acting if not (terms[a] or truncs[a])]
        return obs, rewards, terms, truncs, infos

    def obstacles(self) -> list[dict]:
        """The current episode's obstacles, as dicts (`game/obstacles.py`); none under the
        grid rules."""
        return self.core.obstacles(0)

    def state(self) -> np.ndarray:
        """Global state: every agent's true position / arena size, pursuers first."""
        s = self.core.state
        pos = np.concatenate([s.pursuer_pos[0], s.evader_pos[0]]) / np.asarray(
            self.config.arena_size
        )
        return pos.reshape(-1).astype(np.float32)

    def render(self):
        """The current state from the arena's top camera, (480, 480, 3) uint8, or None.

        Drawn by `record.video.TraceRenderer`, the renderer of the videos, with the same
        overlays (rc / rd rings, links by regime, stale markers, captures, the episode's
        obstacles in the physical mode). The trails
        show the frames rendered earlier in this episode, so render every step for
        full trails.
        """
        if self.render_mode is None:
            return None
        from crs_mujoco.record.trace import frame_of
        from crs_mujoco.record.video import TraceRenderer

        if self._renderer is None:
            self._renderer = TraceRenderer(self.config, RENDER_SIZE[0], RENDER_SIZE[1])
        state = self.core.state
        frame = frame_of(self.core.current_info(), 0, state.evader_captured[0])
        episode = int(self.core.episode[0])
        frames = self._render_frames
        if self._render_episode != episode or (frames and frames[-1].t > frame.t):
            frames.clear()
        elif frames and frames[-1].t == frame.t:
            frames.pop()  # rendered twice in one step: keep the latest
        self._render_episode = episode
        frames.append(frame)
        del frames[: -(self._renderer.trail + 1)]
        self._renderer.obstacles = self.core.obstacles(0)  # the episode's (physical mode)
        return self._renderer.render(frame, frames[:-1])

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._render_frames.clear()


# -- constructors -----------------------------------------------------------------------
def _split(kwargs: dict[str, Any], caller: str) -> tuple[EnvConfig, dict[str, Any]]:
    """(EnvConfig of the field kwargs, env options); an unknown kwarg is a TypeError."""
    fields = [f.name for f in dataclasses.fields(EnvConfig)]
    unknown = [k for k in kwargs if k not in fields and k not in ENV_OPTIONS]
    if unknown:
        raise TypeError(
            f"{caller}() got unknown keyword argument(s) {unknown}; allowed: the EnvConfig "
            f"fields {fields} and the env options {list(ENV_OPTIONS)}"
        )
    options = {k: v for k, v in kwargs.items() if k in ENV_OPTIONS}
    return EnvConfig(**{k: v for k, v in kwargs.items() if k in fields}), options


def parallel_env(**kwargs: Any) -> PursuitEnv:
    """`PursuitEnv(EnvConfig(**fields), render_mode=..., mask_in=...)` from keyword arguments."""
    config, options = _split(kwargs, "parallel_env")
    return PursuitEnv(config, **options)


def raw_env(**kwargs: Any) -> AECEnv:
    """The AEC env converted from `parallel_env(**kwargs)`, without wrappers."""
    config, options = _split(kwargs, "raw_env")
    return parallel_to_aec_wrapper(PursuitEnv(config, **options))


def env(**kwargs: Any) -> AECEnv:
    """`raw_env(**kwargs)` wrapped as PettingZoo wraps its own discrete-action envs."""
    config, options = _split(kwargs, "env")
    aec = parallel_to_aec_wrapper(PursuitEnv(config, **options))
    return OrderEnforcingWrapper(AssertOutOfBoundsWrapper(aec))
