"""`BatchedPursuit`: many pursuit games in one MuJoCo model, stepped together.

The rules come from `core` (pure functions); how the bodies move, from one
`sim.dynamics.Dynamics` (the grid's lattice or the physical bodies, chosen once from the
config: the shell never asks which); this shell owns the per-env seed streams, the
episodes' starts and the automatic resets.

Seed stream (documented contract): episode e of env b draws its start positions from
`np.random.default_rng(np.random.SeedSequence(entropy, spawn_key=(key, e)))`, where
`reset(seed=s)` with an int gives every env entropy s and key b, and `reset(seed=[s_0,
..., s_{B-1}])` gives env b entropy s_b and key 0. So a single env reset with seed s
replays exactly env b of a batch reset with `seed=[..., s, ...]` at position b, and
`reset(seed=s)` on a single env equals env 0 of a batch reset with s. `reset()` with
no seed draws fresh entropy from the OS (recorded in `seed_entropy`). Every finished
env starts its next episode (e + 1) at once (Gymnasium's "same-step" autoreset): the
step returns the new episode's first observation in `obs` and the finished episode's
last one in `final_obs`.
"""

from __future__ import annotations

import functools
import numbers
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from crs_mujoco.game import core, sensor, streams
from crs_mujoco.game.arrays import any_last
from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.core import Observation, State
from crs_mujoco.game.masks import Aim
from crs_mujoco.game.moves import HOVER
from crs_mujoco.game.params import batch_params
from crs_mujoco.game.sensor import Perception
from crs_mujoco.game.sides import EVADER, PURSUER
from crs_mujoco.game.starts import StartSampler
from crs_mujoco.sim.dynamics import Dynamics, make_dynamics


class StepResult(NamedTuple):
    """What `BatchedPursuit.step` returns (B envs)."""

    obs: Observation
    """Observations to act on next: a new episode's first where an env finished."""
    pursuer_reward: np.ndarray
    """(B, NP) float64 step rewards (0 for pursuers already out of play)."""
    evader_reward: np.ndarray
    """(B, NE) float64."""
    terminated: np.ndarray
    """(B,) bool."""
    truncated: np.ndarray
    """(B,) bool."""
    final_obs: Observation
    """The step's own successor observations, before any reset (for bootstrapping)."""
    info: dict
    """Per-env arrays describing the step before any reset; see `BatchedPursuit.step`."""


def _select(tree, where: np.ndarray, fresh):
    """Where `where` ((B,) bool) holds, take `fresh`'s leaves (arrays of the selected envs)."""
    if tree is None:  # a field unused in this batch (e.g. Perception.reports)
        return None
    if isinstance(tree, tuple):
        return type(tree)(*(_select(a, where, b) for a, b in zip(tree, fresh)))
    out = tree.copy()
    out[where] = fresh
    return out


@functools.lru_cache(maxsize=8)
def _move_count(n_moves: int) -> np.ndarray:
    """n_moves as a read-only 0-d uint64 array (compares faster than a Python int)."""
    out = np.array(n_moves, dtype=np.uint64)
    out.setflags(write=False)
    return out


def _check_actions(actions, shape: tuple[int, int], n_moves: int, role: str, in_play) -> np.ndarray:
    """The moves as (B, N) int64, HOVER for agents out of play (their moves are ignored)."""
    arr = np.asarray(actions)
    if arr.shape != shape:
        raise ValueError(
            f"{role}_actions must have shape (num_envs, n_{role}s) = {shape}; got {arr.shape}"
        )
    if arr.dtype.kind not in "iu":  # bool is kind "b"
        raise TypeError(
            f"{role}_actions must hold integers in 0..{n_moves - 1}; got dtype {arr.dtype}"
        )
    moves = np.where(in_play, arr, HOVER).astype(np.int64, copy=False)
    # A negative move, seen as unsigned, is beyond every move too.
    if np.count_nonzero(moves.view(np.uint64) >= _move_count(n_moves)):
        b, i = np.argwhere((moves < 0) | (moves >= n_moves))[0]
        raise ValueError(
            f"{role}_actions[{b}, {i}] ({role}_{i} of env {b}) = {arr[b, i]} is out of range: "
            f"allowed moves are 0..{n_moves - 1}"
        )
    return moves


def _enforce_masks(
    actions: np.ndarray, mask: np.ndarray, in_play: np.ndarray, role: str, config: EnvConfig
) -> np.ndarray:
    """Apply `config.invalid_moves` to the moves of agents in play that `mask` forbids.

    actions: (B, N) int64; mask: (B, N, M) int8, the masks of the observation acted on.
    'hover' replaces such a move by HOVER (whether or not the mask allows hover), 'error'
    raises a ValueError naming the first one.
    """
    allowed = np.take_along_axis(mask, actions[..., None], -1)[..., 0].astype(bool)
    forbidden = ~allowed & in_play
    if not forbidden.any():
        return actions
    if config.invalid_moves == "hover":
        return np.where(forbidden, HOVER, actions)
    b, i = np.argwhere(forbidden)[0]
    raise ValueError(
        f"{role}_actions[{b}, {i}] ({role}_{i} of env {b}) = {actions[b, i]} is forbidden by "
        f"its action mask: allowed moves are {np.flatnonzero(mask[b, i]).tolist()} "
        f"(EnvConfig.invalid_moves='error')"
    )


class BatchedPursuit:
    """`num_envs` independent pursuit games advanced by one `mj_step` per control step.

    `step` returns a `StepResult` whose `info` holds, per env and before any reset:
    `t` (B,), `episode` (B,) index of the episode the step belonged to,
    `pursuer_pos` (B, NP, 2) / `evader_pos` (B, NE, 2) cells after the step,
    `pursuer_in_play` / `evader_in_play`, `pursuer_moved` / `evader_moved`,
    `pursuer_left` / `evader_left`, `captured` (B, NE), `regime` (B, NP, NE) and
    `perceived_pos` (B, NP, NE, 2) as of `final_obs`, `pursuer_terms` / `evader_terms`
    (dicts of reward terms), `outcome` (B,) int8 (`core.OUTCOME_NAMES`), `done` (B,),
    `success` (B,) all evaders captured, `evader_exit` (B,) an evader left the arena
    this episode, and `episode_steps` (B,) the steps metric (length if success, else
    max_steps), the last three meaningful where `done`.
    """

    def __init__(
        self,
        config: EnvConfig | Sequence[EnvConfig],
        num_envs: int,
        autoreset: bool = True,
        envs_per_model: int | None = None,
    ) -> None:
        """`envs_per_model`: the most envs one MuJoCo model holds; a larger batch is split
        over several (default: `sim.dynamics.ENVS_PER_MODEL` of the dynamics, chosen by
        measurement, docs/performance.md). Grid results do not depend on it; physical
        ones are exactly reproducible for the same split (docs/rules.md: Physical mode)."""
        if not isinstance(num_envs, numbers.Integral) or isinstance(num_envs, bool) or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r} is invalid: expected an integer >= 1")
        if not isinstance(config, EnvConfig) and not (
            isinstance(config, Sequence) and all(isinstance(c, EnvConfig) for c in config)
        ):
            raise TypeError(
                f"config must be an EnvConfig or a sequence of EnvConfigs; got {type(config).__name__}"
            )
        self.num_envs = int(num_envs)
        self.params = batch_params(config, self.num_envs)
        self.config = self.params.shape
        """The first env's config (every env shares its shape fields; see `params`)."""
        self.autoreset = autoreset
        self.dynamics: Dynamics = make_dynamics(self.params, self.num_envs, envs_per_model)
        """How the bodies move (`sim/dynamics.py`): the grid's lattice or, with
        `dynamics="physical"` (docs/rules.md: Physical mode), bodies with mass."""
        # One start sampler per distinct config; env b uses sampler `_sampler_of[b]`.
        samplers: dict[EnvConfig, int] = {}
        self._sampler_of = np.array(
            [
                samplers.setdefault(self.params.config_of(b), len(samplers))
                for b in range(self.num_envs)
            ]
        )
        self.samplers = [StartSampler(c) for c in samplers]
        self.sampler = self.samplers[0]
        self.seed_entropy = np.zeros(self.num_envs, dtype=object)
        self.seed_key = np.arange(self.num_envs)
        self.episode = np.zeros(self.num_envs, dtype=np.int64)
        self._state: State | None = None
        self._obs: Observation | None = None
        self._done = np.zeros(self.num_envs, dtype=bool)

    # -- state ------------------------------------------------------------------------
    def obstacles(self, env_index: int) -> list[dict]:
        """Env `env_index`'s obstacles in its current episode, as dicts (`game/obstacles.py`):
        none under the grid rules (`Arena.obstacles`)."""
        if not (isinstance(env_index, numbers.Integral) and 0 <= env_index < self.num_envs):
            raise ValueError(
                f"env_index={env_index!r} is invalid: expected an integer in 0..{self.num_envs - 1}"
            )
        return self.dynamics.obstacles(int(env_index))

    @property
    def state(self) -> State:
        """The current batch state (read-only view of the game)."""
        if self._state is None:
            raise RuntimeError("call reset() before using the environment")
        return self._state

    @property
    def obs(self) -> Observation:
        """The observations of the current state."""
        if self._obs is None:
            raise RuntimeError("call reset() before using the environment")
        return self._obs

    def snapshot(self) -> dict:
        """Everything needed to continue exactly from here (for checkpoints)."""
        out = {
            "state": self.state,
            "obs": self.obs,
            "episode": self.episode.copy(),
            "seed_entropy": self.seed_entropy.copy(),
            "seed_key": self.seed_key.copy(),
            "done": self._done.copy(),
        }
        saved = self.dynamics.snapshot()
        if saved is not None:  # the bodies hold more than the state (the physical mode)
            out["physics"] = saved
        return out

    def restore(self, snap: dict) -> None:
        """Continue from a `snapshot` of an env with the same config and num_envs."""
        state = snap["state"]
        if state.num_envs != self.num_envs or state.pursuer_pos.shape[1] != self.config.n_pursuers:
            raise ValueError("snapshot does not match this env's num_envs or agent counts")
        obs = snap["obs"]
        if obs.perception.age is None:  # a snapshot from before the channel: its ages
            age = sensor.paper_age(obs.perception.regime, self.params.tau)
            obs = obs._replace(perception=obs.perception._replace(age=age))
        self._obs = obs
        self.episode = snap["episode"].copy()
        self.seed_entropy = snap["seed_entropy"].copy()
        self.seed_key = snap["seed_key"].copy()
        self._done = snap["done"].copy()
        if "key" not in vars(state):  # a snapshot of 0.1, before episodes had stream keys
            keys = self._episode_keys(np.arange(self.num_envs))
            if keys is None:
                keys = np.zeros((self.num_envs, 2), np.uint32)
            state = core.State(**vars(state), key=keys)
        # a snapshot from before the history was bounded by the episode: re-laid
        self._state = core.resize_history(state, self.params.history_len)
        self.dynamics.restore(snap.get("physics"), self._state)

    def episode_seed(self, env: int, episode: int) -> np.random.SeedSequence:
        """The seed stream of env `env`'s episode `episode` (docs/rules.md: Seeds and episodes)."""
        return np.random.SeedSequence(
            int(self.seed_entropy[env]), spawn_key=(int(self.seed_key[env]), int(episode))
        )

    def episode_rng(self, env: int, episode: int) -> np.random.Generator:
        """The generator that draws env `env`'s start positions for episode `episode`."""
        return np.random.default_rng(self.episode_seed(env, episode))

    def _episode_keys(self, envs: np.ndarray) -> np.ndarray | None:
        """(len(envs), 2) uint32 stream keys of the envs' current episodes; None (keys of
        zeros) when no rule of the batch draws, which saves deriving them at every reset."""
        if not sensor.model_for(self.params).draws and not self.dynamics.draws:
            return None
        return streams.episode_keys(
            self.seed_entropy[envs], self.seed_key[envs], self.episode[envs]
        )

    def _fresh(self, envs: np.ndarray) -> State:
        """The envs' new episodes at t = 0, their obstacles and bodies placed at once (the
        other envs' bodies are left as they are)."""
        keys = self._episode_keys(envs)
        excluded = self.dynamics.new_episodes(envs, keys)
        rngs = [self.episode_rng(b, self.episode[b]) for b in envs]
        if len(self.samplers) == 1:
            pursuers, evaders = self.sampler.sample_batch(rngs, excluded)
        else:
            cfg = self.config
            pursuers = np.zeros((len(envs), cfg.n_pursuers, 2), dtype=np.int64)
            evaders = np.zeros((len(envs), cfg.n_evaders, 2), dtype=np.int64)
            which = self._sampler_of[envs]
            for s in np.unique(which):
                rows = np.flatnonzero(which == s)
                p, e = self.samplers[s].sample_batch(
                    [rngs[r] for r in rows], None if excluded is None else excluded[rows]
                )
                pursuers[rows], evaders[rows] = p, e
        self.dynamics.place(envs, pursuers, evaders)
        sight = self.dynamics.sight(envs)
        return core.initial_state(self.params.take(envs), pursuers, evaders, keys, sight)

    # -- API --------------------------------------------------------------------------
    def reset(self, seed: int | Sequence[int] | None = None) -> tuple[Observation, dict]:
        """Start a new episode in every env. Returns (observations, info with positions).

        With a seed, the seed streams restart at episode 0. Without one, every env
        moves on to its next episode of the current stream (as Gymnasium's reset does),
        or, before any seed was given, fresh entropy is drawn from the OS.
        """
        if seed is None and self._state is not None:
            self.episode += 1
        else:
            self._seed(seed)
            self.episode[:] = 0
        return self._start()

    def reset_streams(
        self, entropy: Sequence[int], key: Sequence[int], episode: Sequence[int]
    ) -> tuple[Observation, dict]:
        """Start env b in episode `episode[b]` of the seed stream (`entropy[b]`, `key[b]`).

        Re-plays a logged episode from its start: the start positions are drawn from
        `SeedSequence(entropy, spawn_key=(key, episode))`, exactly as when it was played.
        """
        columns = {"entropy": entropy, "key": key, "episode": episode}
        for name, values in columns.items():
            columns[name] = values = list(values)
            if not self._per_env_ints(values):
                raise ValueError(
                    f"reset_streams: {name} must be {self.num_envs} non-negative ints; got {values!r}"
                )
        self.seed_entropy[:] = [int(v) for v in columns["entropy"]]
        self.seed_key = np.asarray(columns["key"], dtype=np.int64)
        self.episode = np.asarray(columns["episode"], dtype=np.int64)
        return self._start()

    def reset_envs(self, where) -> tuple[Observation, dict]:
        """Start the next episode (e + 1 of its own stream) of each env where `where`
        ((B,) bool) holds, exactly as the autoreset starts it after a finished episode;
        the other envs go on untouched. Returns (observations, info) of the whole batch,
        as `reset` does. For envs that restart per env (TorchRL's partial `_reset`): with
        `autoreset=False`, stepping, then resetting the finished envs here, plays the
        same episodes as `autoreset=True` with the same seeds and moves."""
        state = self.state
        mask = np.asarray(where)
        if mask.shape != (self.num_envs,) or mask.dtype != bool:
            raise ValueError(
                f"reset_envs: where must be a bool array of shape ({self.num_envs},); "
                f"got {mask.dtype} {mask.shape}"
            )
        if np.count_nonzero(mask):
            envs = np.flatnonzero(mask)
            self.episode[envs] += 1
            fresh = self._fresh(envs)
            fresh_obs = core.observe(self.params.take(envs), fresh)
            self._state = core.reset_where(state, mask, fresh)
            self._obs = _select(self.obs, mask, fresh_obs)
            self._done = self._done & ~mask
            self.dynamics.sync(self._state)
        return self._obs, self._info_of(self._state, self._obs)

    def _per_env_ints(self, values: list) -> bool:
        """One non-negative integer per env."""
        return len(values) == self.num_envs and all(
            isinstance(v, numbers.Integral) and not isinstance(v, bool) and v >= 0 for v in values
        )

    def current_info(self) -> dict:
        """The info dict of the current state, as `reset` returns it."""
        return self._info_of(self.state, self.obs)

    def start_from(self, pursuer_pos, evader_pos) -> tuple[Observation, dict]:
        """Restart every env's current episode at t = 0 from the given positions instead
        of drawn ones: (B, NP, 2) and (B, NE, 2) cells (metres in the physical mode, where
        the bodies start at rest). For scripted scenarios and tests; the episodes keep
        their seed streams and obstacles. Call `reset` first."""
        state = self.state
        cfg = self.config
        for name, pos, n in (
            ("pursuer_pos", pursuer_pos, cfg.n_pursuers),
            ("evader_pos", evader_pos, cfg.n_evaders),
        ):
            if np.shape(pos) != (self.num_envs, n, 2):
                raise ValueError(
                    f"start_from: {name} must have shape {(self.num_envs, n, 2)}; got {np.shape(pos)}"
                )
        self.dynamics.place(np.arange(self.num_envs), pursuer_pos, evader_pos)
        sight = self.dynamics.sight()
        self._state = core.initial_state(self.params, pursuer_pos, evader_pos, state.key, sight)
        self.dynamics.sync(self._state)
        self._obs = core.observe(self.params, self._state)
        self._done[:] = False
        return self._obs, self._info_of(self._state, self._obs)

    def _start(self) -> tuple[Observation, dict]:
        self._state = self._fresh(np.arange(self.num_envs))
        self.dynamics.sync(self._state)
        self._obs = core.observe(self.params, self._state)
        self._done[:] = False
        return self._obs, self._info_of(self._state, self._obs)

    def _seed(self, seed: int | Sequence[int] | None) -> None:
        allowed = (
            f"expected None, a non-negative integer or {self.num_envs} non-negative "
            "integers (one per env)"
        )
        if seed is None:
            self.seed_entropy[:] = np.random.SeedSequence().entropy
            self.seed_key = np.arange(self.num_envs)
        elif isinstance(seed, numbers.Integral) and not isinstance(seed, bool):
            if seed < 0:
                raise ValueError(f"seed={seed} is invalid: {allowed}")
            self.seed_entropy[:] = int(seed)
            self.seed_key = np.arange(self.num_envs)
        elif isinstance(seed, (Sequence, np.ndarray)) and not isinstance(seed, (str, bytes)):
            seeds = list(seed)
            if not self._per_env_ints(seeds):
                raise ValueError(f"seed={seed!r} is invalid: {allowed}")
            self.seed_entropy[:] = [int(s) for s in seeds]
            self.seed_key = np.zeros(self.num_envs, dtype=np.int64)
        else:
            raise TypeError(f"seed={seed!r} is invalid: seeds are integers; {allowed}")

    def _info_of(self, state: State, obs: Observation) -> dict:
        return {
            "t": state.t,
            "episode": self.episode.copy(),
            "pursuer_pos": state.pursuer_pos,
            "evader_pos": state.evader_pos,
            "pursuer_in_play": state.pursuer_in_play,
            "evader_in_play": state.evader_in_play,
            "regime": obs.perception.regime,
            "perceived_pos": obs.perception.position,
            "age": obs.perception.age,
        }

    def rule_actions(self) -> tuple[np.ndarray, np.ndarray]:
        """The greedy rule policy's moves for the current observations (both sides)."""
        return PURSUER.rule_moves(self.obs), EVADER.rule_moves(self.obs)

    def step(self, pursuer_actions, evader_actions) -> StepResult:
        """Advance every env one control step; finished envs start their next episode.

        Actions are (B, NP) and (B, NE) move indices. Those of agents out of play are
        ignored, whatever their value. A move that the agent's mask in `obs` (the observation
        the actions respond to) forbids is handled by `EnvConfig.invalid_moves`: executed
        ('execute', the default), replaced by hover ('hover'), or refused with a ValueError
        before anything moves ('error').
        """
        state = self.state
        if not self.autoreset and np.count_nonzero(self._done):
            raise RuntimeError("an episode has ended; call reset() before stepping again")
        cfg, params = self.config, self.params
        moves = []
        for side, actions, in_play in (
            (PURSUER, pursuer_actions, state.pursuer_in_play),
            (EVADER, evader_actions, state.evader_in_play),
        ):
            a = _check_actions(actions, in_play.shape, side.n_moves, side.name, in_play)
            if cfg.invalid_moves != "execute":
                a = _enforce_masks(a, getattr(self.obs, side.key("mask")), in_play, side.name, cfg)
            moves.append(side.moves[a])  # agents out of play hover
        measured = self.dynamics.step(np.concatenate(moves, axis=1))
        new_state, tr, perception = core.transition(params, state, measured)
        final_obs = core.observe(params, new_state, perception)
        done = tr.terminated | tr.truncated

        info = self._info_of(new_state, final_obs)
        success = tr.outcome == core.CAPTURED_ALL
        info["pursuer_moved"] = tr.pursuer_moved
        info["evader_moved"] = tr.evader_moved
        info["pursuer_left"] = tr.pursuer_left
        info["evader_left"] = tr.evader_left
        info["captured"] = tr.captured
        info["pursuer_blocked"] = tr.pursuer_blocked
        info["evader_blocked"] = tr.evader_blocked
        info["pursuer_terms"] = tr.pursuer_terms
        info["evader_terms"] = tr.evader_terms
        info["outcome"] = tr.outcome
        info["done"] = done
        info["success"] = success
        info["evader_exit"] = any_last(new_state.evader_exited)
        info["episode_steps"] = np.where(success, new_state.t, params.max_steps)

        obs = final_obs
        if self.autoreset and np.count_nonzero(done):
            envs = np.flatnonzero(done)
            self.episode[envs] += 1
            fresh = self._fresh(envs)
            fresh_obs = core.observe(params.take(envs), fresh)
            new_state = core.reset_where(new_state, done, fresh)
            obs = _select(final_obs, done, fresh_obs)
        else:
            self._done = done
        self._state = new_state
        self._obs = obs
        self.dynamics.sync(new_state)
        return StepResult(
            obs, tr.pursuer_reward, tr.evader_reward, tr.terminated, tr.truncated, final_obs, info
        )


__all__ = ["Aim", "BatchedPursuit", "Observation", "Perception", "StepResult"]
