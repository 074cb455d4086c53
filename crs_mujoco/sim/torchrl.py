"""`PursuitTorchEnv`: a TorchRL `EnvBase` over one `BatchedPursuit` of B envs.

Built by `crs_mujoco.torchrl_env(num_envs, device="cpu", fixed=None, **fields)` (the
`EnvConfig` fields as keywords, as `crs_mujoco.parallel_env` takes them). The
simulation stays on the CPU in numpy; this adapter is the edge where its arrays become
tensors (zero-copy where the dtype allows) on `device`. Keys (B = num_envs, N the
group's agents, docs/env.md: TorchRL):

| key                                  | shape, dtype          | what                                  |
|--------------------------------------|-----------------------|---------------------------------------|
| `(group, "observation")`             | (B, N, D) float32     | the observation vectors (`Observation.pursuer`, `.evader`) |
| `(group, "action_mask")`             | (B, N, M) bool        | allowed moves (hover only out of play) |
| `(group, "action")`                  | (B, N) int64          | input: the move index (`Categorical`, M = 9 / 13) |
| `(group, "reward")`                  | (B, N, 1) float32     | the step reward (0 for agents already out of play) |
| `(group, "info", key)`               | (B, N) float32        | the env's last finished episode: `success`, `steps`, `evader_exit`, and `episodes` finished so far |
| `"state"`                            | (B, S) float32        | the global state (`state_layout`)     |
| `"done"`, `"terminated"`, `"truncated"` | (B, 1) bool        | the episode ended                     |
| `("episode", key)`                   | (B, 1)                | the step's episode: `outcome` int64 (`OUTCOME_NAMES`), `steps` int64, `success`, `evader_exit` bool; meaningful where done |

Groups are `"pursuer"` and `"evader"`; a side named in `fixed` ("rule", "random", or a
run's `policy.pt`) is played inside the env and has no keys. Agents out of play stay in
the tensors (hover-only mask, reward 0). Episodes restart per env: a step restarts the
envs it finished as `BatchedPursuit`'s autoreset would (`BatchedPursuit.reset_envs`),
their `"next"` holding the finished episode's end, and TorchRL's reset of them (the
`"_reset"` mask) hands out the new episode's start; a reset of an env still playing
starts its next episode. So a rollout equals `BatchedPursuit`'s with autoreset on the
same seeds and moves. `step_and_maybe_reset` (collectors, non-stop rollouts) does the
same without TorchRL's generic partial reset. Seeds: `set_seed(s)` or `reset(seed=s)`
start `BatchedPursuit.reset(seed=s)`'s streams (docs/env.md: TorchRL).
"""

from __future__ import annotations

import dataclasses
import numbers
import os
from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.core import OUTCOME_NAMES, Observation
from crs_mujoco.game.moves import MAX_MOVE
from crs_mujoco.game.sides import SIDES, SideSpec
from crs_mujoco.sim.batched import BatchedPursuit

OBS_LOW, OBS_HIGH = -1.0, 2.0
"""Bounds of the observation vectors, as the PettingZoo env's Box (`sim.pettingzoo`)."""
INFO_KEYS = ("success", "steps", "evader_exit", "episodes")
"""`(group, "info", key)`: the env's last finished episode, held until the next ends
(0 before any): success (1.0 / 0.0), steps (the steps metric), evader_exit (1.0 / 0.0),
and how many episodes the env finished since the streams were seeded."""
EPISODE_KEYS = ("outcome", "steps", "success", "evader_exit")
"""`("episode", key)`: the step's episode, meaningful where `done`."""
FIXED_POLICIES = ("rule", "random")
"""Fixed sides by name; anything else in `fixed` is the path of a run's `policy.pt`."""
FIXED_SIDE_STREAM = 0x7A5D
"""Spawn key of the random fixed side's stream (from the env's seeds)."""


class FixedSide(Protocol):
    """A side played inside the env: its moves from the observations."""

    def seed(self, seq: np.random.SeedSequence) -> None:
        """Restart its random stream (after the env's streams were seeded)."""
        ...

    def moves(self, obs: Observation) -> np.ndarray:
        """(B, N) int64 allowed moves of the side's agents in `obs`."""
        ...


class RuleSide:
    """The greedy rule (`game.policies.greedy`, the paper's eqs. 22 and 28)."""

    def __init__(self, spec: SideSpec) -> None:
        self.spec = spec

    def seed(self, seq: np.random.SeedSequence) -> None:
        pass  # draws nothing

    def moves(self, obs: Observation) -> np.ndarray:
        return self.spec.rule_moves(obs)


class RandomSide:
    """Uniform over the allowed moves, from one stream for the batch, seeded from the
    env's seeds (the same seed and num_envs give the same moves)."""

    def __init__(self, spec: SideSpec) -> None:
        self.spec = spec
        self.rng = np.random.default_rng()

    def seed(self, seq: np.random.SeedSequence) -> None:
        self.rng = np.random.default_rng(seq)

    def moves(self, obs: Observation) -> np.ndarray:
        return self.spec.random_moves(obs, self.rng)


def fixed_side(side: str, value: Any, config: EnvConfig) -> FixedSide:
    """The player of `fixed[side]`: 'rule', 'random' or the path of a run's `policy.pt`."""
    spec = SIDES[side]
    if value == "rule":
        return RuleSide(spec)
    if value == "random":
        return RandomSide(spec)
    if not isinstance(value, (str, os.PathLike)):
        raise TypeError(
            f"fixed[{side!r}]={value!r} is invalid: expected one of {FIXED_POLICIES} or the "
            "path of a run's policy.pt"
        )
    if not os.path.isfile(value):
        raise ValueError(
            f"fixed[{side!r}]={str(value)!r} is invalid: expected one of {FIXED_POLICIES} or "
            "the path of a run's policy.pt, and there is no such file"
        )
    # a run's networks: the learners' and the checkpoints' layers (documented arrow up)
    from crs_mujoco.experiments.policy_side import PolicySide

    try:
        return PolicySide(value, side, config)
    except ValueError as err:
        raise ValueError(f"fixed[{side!r}]={str(value)!r} cannot play here: {err}") from None


def state_layout(config: EnvConfig) -> list[tuple[str, int, int]]:
    """The global state's fields as (name, start, stop) columns, in order."""
    NP, NE = config.n_pursuers, config.n_evaders
    fields = [
        ("pursuer_pos", 2 * NP),
        ("evader_pos", 2 * NE),
        ("pursuer_in_play", NP),
        ("evader_in_play", NE),
        ("t", 1),
    ]
    if config.physical:  # the bodies' velocities are part of the state
        fields += [("pursuer_vel", 2 * NP), ("evader_vel", 2 * NE)]
    out, start = [], 0
    for name, width in fields:
        out.append((name, start, start + width))
        start += width
    return out


def _tensor(array: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(array)


_UNSAFE = getattr(TensorDict, "_new_unsafe", None)


def _new_td(source: dict, batch_size: tuple, device: torch.device | None = None) -> TensorDict:
    """A TensorDict of `source` (whose shapes are right by construction), built without
    TensorDict's per-entry checks where tensordict offers that."""
    if _UNSAFE is not None:
        return _UNSAFE(source, batch_size=torch.Size(batch_size), device=device)
    return TensorDict(source, batch_size=batch_size, device=device)


class _Live:
    """What changes from step to step (kept off the `EnvBase`, whose attribute setter
    checks every assignment)."""

    def __init__(self, B: int) -> None:
        self.restarted = np.zeros(B, dtype=bool)
        """Envs whose episode ended in the last step and that the core already restarted:
        their reset hands out the new episode's start."""
        self.held = np.zeros((B, len(INFO_KEYS)), dtype=np.float32)
        """(B, K) the `INFO_KEYS` of each env's last finished episode; replaced, never
        written, once an output shares it."""


def _no_episode(B: int) -> dict[str, np.ndarray]:
    """`("episode", ...)` of a step that ended no episode (and of a reset)."""
    dtypes = (np.int64, np.int64, bool, bool)  # EPISODE_KEYS'
    return {k: np.zeros(B, dtype=dtype) for k, dtype in zip(EPISODE_KEYS, dtypes)}


def _as_bool(mask: np.ndarray) -> np.ndarray:
    """An int8 0 / 1 mask as bool: the same bytes, no copy."""
    return mask.view(np.bool_) if mask.dtype == np.int8 else mask.astype(bool)


class PursuitTorchEnv(EnvBase):
    """The pursuit game of `config` in `num_envs` envs as one TorchRL env (see the module
    docstring for the keys).

    A step restarts the envs whose episode it ended at once, as the core's autoreset
    would (`BatchedPursuit.reset_envs`), and returns in `"next"` the finished episode's
    last observation. TorchRL's reset of those envs (the `"_reset"` mask, as
    `step_and_maybe_reset` sends it) then hands out the new episode's start; a reset of
    an env still playing starts its next episode.
    """

    def __init__(
        self,
        config: EnvConfig,
        num_envs: int,
        device: torch.device | str = "cpu",
        fixed: Mapping[str, FixedSide] | None = None,
    ) -> None:
        self.core = BatchedPursuit(config, num_envs, autoreset=False)
        B = self.core.num_envs
        super().__init__(device=device, batch_size=torch.Size([B]))
        self.config = config
        self.fixed = dict(fixed or {})
        self.groups = [name for name in SIDES if name not in self.fixed]
        """The groups exposed (pursuers first): the sides not played inside."""
        self.group_map = {name: SIDES[name].agent_ids(config) for name in self.groups}
        self._agents = {name: SIDES[name].count(config) for name in self.groups}
        self._state_dim = state_layout(config)[-1][2]
        self._max_steps = np.asarray(self.core.params.max_steps, dtype=np.float64)
        self._cpu = self.device.type == "cpu"
        self._seed: int | None = None
        self._pending_seed = False
        self._started = False
        self._live = _Live(B)
        self._make_specs()

    # -- specs ------------------------------------------------------------------------
    def _make_specs(self) -> None:
        B, dev, cfg = self.batch_size[0], self.device, self.config
        obs, act, rew = {}, {}, {}
        for name in self.groups:
            spec = SIDES[name]
            N, M, D = spec.count(cfg), spec.n_moves, spec.obs_dim(cfg)
            info = Composite(
                {k: Unbounded(shape=(B, N), dtype=torch.float32, device=dev) for k in INFO_KEYS},
                shape=(B, N),
                device=dev,
            )
            obs[name] = Composite(
                {
                    "observation": Bounded(
                        OBS_LOW, OBS_HIGH, shape=(B, N, D), dtype=torch.float32, device=dev
                    ),
                    "action_mask": Binary(n=M, shape=(B, N, M), dtype=torch.bool, device=dev),
                    "info": info,
                },
                shape=(B, N),
                device=dev,
            )
            act[name] = Composite(
                {"action": Categorical(n=M, shape=(B, N), dtype=torch.int64, device=dev)},
                shape=(B, N),
                device=dev,
            )
            rew[name] = Composite(
                {"reward": Unbounded(shape=(B, N, 1), dtype=torch.float32, device=dev)},
                shape=(B, N),
                device=dev,
            )
        flag = {"shape": (B, 1), "dtype": torch.bool, "device": dev}
        obs["state"] = Unbounded(shape=(B, self._state_dim), dtype=torch.float32, device=dev)
        obs["episode"] = Composite(
            {
                "outcome": Categorical(
                    n=len(OUTCOME_NAMES), shape=(B, 1), dtype=torch.int64, device=dev
                ),
                "steps": Unbounded(shape=(B, 1), dtype=torch.int64, device=dev),
                "success": Categorical(n=2, **flag),
                "evader_exit": Categorical(n=2, **flag),
            },
            shape=(B,),
            device=dev,
        )
        self.full_observation_spec = Composite(obs, shape=(B,), device=dev)
        self.full_action_spec = Composite(act, shape=(B,), device=dev)
        self.full_reward_spec = Composite(rew, shape=(B,), device=dev)
        self.full_done_spec = Composite(
            {k: Categorical(n=2, **flag) for k in ("done", "terminated", "truncated")},
            shape=(B,),
            device=dev,
        )

    # -- building the outputs -----------------------------------------------------------
    def _state_vector(self, obs: Observation) -> np.ndarray:
        """(B, S) float32 of `state_layout`: the batch's state, whose observations `obs`
        are. The positions over the arena size are the observations' first two numbers
        (every encoding starts with the agent's own position), so they are copied, not
        divided again."""
        s = self.core.state
        B = s.num_envs
        NP, NE = s.pursuer_in_play.shape[1], s.evader_in_play.shape[1]
        out = np.empty((B, self._state_dim), dtype=np.float32)
        out[:, : 2 * NP].reshape(B, NP, 2)[...] = obs.pursuer[:, :, :2]
        out[:, 2 * NP : 2 * (NP + NE)].reshape(B, NE, 2)[...] = obs.evader[:, :, :2]
        at = 2 * (NP + NE)
        out[:, at : at + NP] = s.pursuer_in_play
        out[:, at + NP : at + NP + NE] = s.evader_in_play
        at += NP + NE
        np.divide(s.t, self._max_steps, out=out[:, at], casting="unsafe")
        if s.pursuer_vel is not None:  # the physical mode's bodies
            at += 1
            np.divide(
                s.pursuer_vel.reshape(B, -1),
                MAX_MOVE,
                out=out[:, at : at + 2 * NP],
                casting="unsafe",
            )
            np.divide(
                s.evader_vel.reshape(B, -1), MAX_MOVE, out=out[:, at + 2 * NP :], casting="unsafe"
            )
        return out

    def _output(
        self,
        obs: Observation,
        state: np.ndarray,
        rewards: dict[str, np.ndarray] | None,
        done: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
        episode: dict[str, np.ndarray] | None,
        info: bool = True,
    ) -> TensorDictBase:
        """One step's (or reset's: no rewards, not done, no episode) results as a
        tensordict on `self.device`; `info=False` leaves the groups' info out. Every array
        is the output's own (made for it, never written again), so the tensors share its
        memory (`torch.from_numpy`)."""
        B = self.batch_size[0]
        held = self._live.held
        out: dict[str, Any] = {}
        for name, N in self._agents.items():
            group = {
                "observation": _tensor(getattr(obs, name)),
                "action_mask": _tensor(_as_bool(getattr(obs, f"{name}_mask"))),
            }
            if info:
                held_n = np.repeat(held[:, None, :], N, axis=1)  # (B, N, K): the group's own
                group["info"] = _new_td(
                    {k: _tensor(held_n[..., j]) for j, k in enumerate(INFO_KEYS)}, (B, N)
                )
            if rewards is not None:
                group["reward"] = _tensor(rewards[name].astype(np.float32)[..., None])
            out[name] = _new_td(group, (B, N))
        out["state"] = _tensor(state)
        if done is None:
            done = (np.zeros(B, bool), np.zeros(B, bool), np.zeros(B, bool))
        if episode is None:
            episode = _no_episode(B)
        for key, flag in zip(("done", "terminated", "truncated"), done):
            out[key] = _tensor(flag[:, None])
        out["episode"] = _new_td({k: _tensor(v[:, None]) for k, v in episode.items()}, (B,))
        td = _new_td(out, (B,), self.device if self._cpu else None)
        return td if self._cpu else td.to(self.device)

    def _restart_output(self, info: bool = True) -> TensorDictBase:
        """The reset's output: every env as it is now (the restarted ones at their start)."""
        obs = self.core.obs
        return self._output(obs, self._state_vector(obs), None, None, None, info)

    # -- EnvBase ------------------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        """The next reset of every env starts the seed streams of `seed` at episode 0
        (`BatchedPursuit.reset(seed=...)`); None leaves the streams as they are."""
        if seed is None:
            return
        if not isinstance(seed, numbers.Integral) or isinstance(seed, bool) or seed < 0:
            raise ValueError(f"seed={seed!r} is invalid: expected a non-negative integer")
        self._seed = int(seed)
        self._pending_seed = True

    def _seed_fixed_sides(self) -> None:
        core = self.core
        entropy = [int(e) for e in core.seed_entropy] + [int(k) for k in core.seed_key]
        for j, side in enumerate(self.fixed.values()):
            side.seed(np.random.SeedSequence(entropy, spawn_key=(FIXED_SIDE_STREAM, j)))

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        """Every env's next episode, or those of the `"_reset"` mask; `seed` (a keyword
        of `env.reset`: an int, or one per env) restarts every env's stream at episode 0."""
        seed = kwargs.pop("seed", None)
        if kwargs:
            raise TypeError(f"reset() got unexpected keyword argument(s) {sorted(kwargs)}")
        B = self.batch_size[0]
        wanted = np.ones(B, dtype=bool)
        if tensordict is not None:
            reset = tensordict.get("_reset", None)
            if reset is not None:
                wanted = reset.reshape(B).cpu().numpy()
        partial = not wanted.all()
        if seed is not None and partial:
            raise ValueError(
                f"reset(seed={seed!r}) with a partial '_reset' mask: a seed restarts every "
                "env's stream; reset all envs to seed them"
            )
        if seed is None and not partial and self._pending_seed:
            seed = self._seed
        if seed is not None or not self._started:
            self.core.reset(seed=seed)
            self._started = True
            self._pending_seed = False
            self._live = _Live(B)
            self._seed_fixed_sides()
        else:
            live = self._live
            again = wanted & ~live.restarted  # still playing: start their next episode
            if np.count_nonzero(again):
                self.core.reset_envs(again)
            live.restarted = live.restarted & ~wanted
        return self._restart_output()

    def step_and_maybe_reset(
        self, tensordict: TensorDictBase
    ) -> tuple[TensorDictBase, TensorDictBase]:
        """`EnvBase.step_and_maybe_reset` (what collectors and non-stop rollouts call),
        with the same results, less TorchRL's generic partial reset: the envs that
        finished are already restarted, so the next root is their start where they
        finished (actions zeroed there, as TorchRL's partial reset pads them) and the step's `"next"`
        elsewhere. (Under a `TransformedEnv` TorchRL's own path runs: the same data.)"""
        if tensordict.device != self.device:
            tensordict = tensordict.to(self.device)
        keys = tensordict.keys()
        if self.run_type_checks or "_step" in keys or "next" in keys:
            tensordict = self.step(tensordict)  # TorchRL's checks, partial steps, a preset "next"
        else:
            # `_step`'s output is complete (every done key, rewards (B, N, 1): what
            # `EnvBase.step`'s post-processing would add or reshape), so it is set as is
            self._assert_tensordict_shape(tensordict)
            tensordict.set("next", self._step(tensordict))
        tensordict_ = self._step_mdp(tensordict)
        live = self._live
        if np.count_nonzero(live.restarted):
            where = live.restarted
            live.restarted = np.zeros_like(where)
            self._restart_into(tensordict_)
            if not where.all():  # TorchRL's partial reset pads the actions with zeros
                mask = torch.from_numpy(where[:, None]).to(self.device)
                for name in self.groups:
                    key = (name, "action")
                    action = tensordict_.get(key, None)
                    if action is not None:
                        tensordict_.set(key, action.masked_fill(mask, 0))
        return tensordict, tensordict_

    def _restart_into(self, td: TensorDictBase) -> None:
        """Write the restarted envs' starts into `td`, a root made by `step_mdp` of the
        step that ended them: the observations, masks and state of every env as it is
        now, not done, no episode (the groups' info is the step's: it holds the episodes
        that just ended)."""
        B, dev = self.batch_size[0], self.device
        obs = self.core.obs
        leaves = {"state": _tensor(self._state_vector(obs))}
        for name in self.groups:
            leaves[name, "observation"] = _tensor(getattr(obs, name))
            leaves[name, "action_mask"] = _tensor(_as_bool(getattr(obs, f"{name}_mask")))
        if not self._cpu:
            leaves = {key: value.to(dev) for key, value in leaves.items()}
        for key in ("done", "terminated", "truncated"):
            leaves[key] = torch.zeros((B, 1), dtype=torch.bool, device=dev)
        episode = {k: _tensor(v[:, None]).to(dev) for k, v in _no_episode(B).items()}
        leaves["episode"] = _new_td(episode, (B,), dev)
        for key, value in leaves.items():
            td.set(key, value)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        core, live = self.core, self._live
        partial = tensordict.get("_step", None)
        if partial is not None and not bool(partial.all()):
            raise ValueError(
                "a partial step ('_step' mask) is not supported: every env of the batch steps "
                "at once (give the envs not to move hover moves)"
            )
        if np.count_nonzero(live.restarted):
            b = int(np.flatnonzero(live.restarted)[0])
            raise RuntimeError(
                f"env {b}'s episode ended in the last step: reset it (a '_reset' mask, as "
                "step_and_maybe_reset sends) before stepping again"
            )
        moves = {}
        for name in self.groups:
            action = tensordict.get((name, "action"), None)
            if action is None:
                raise KeyError(
                    f"the step needs the groups' actions: ({name!r}, 'action') is missing"
                )
            moves[name] = (action if self._cpu else action.cpu()).numpy()
        for name, side in self.fixed.items():
            moves[name] = side.moves(core.obs)
        try:
            result = core.step(moves["pursuer"], moves["evader"])
        except (ValueError, TypeError) as err:
            side = "evader" if str(err).startswith("evader") else "pursuer"
            raise type(err)(f"{err} [the TorchRL env's ({side!r}, 'action')]") from None
        info = result.info
        done = info["done"]
        state = self._state_vector(result.final_obs)  # before any restart: the step's own
        episode = None
        if np.count_nonzero(done):
            episode = {
                "outcome": info["outcome"].astype(np.int64),
                "steps": np.where(done, info["episode_steps"], 0),
                "success": info["success"],  # the step's own array: never written again
                "evader_exit": info["evader_exit"] & done,
            }
            ended = np.stack(
                [info["success"], info["episode_steps"], info["evader_exit"]], axis=1
            ).astype(np.float32)
            held = live.held.copy()  # a new array: earlier outputs share the old one
            held[done, :3] = ended[done]
            held[done, 3] += 1.0
            live.held = held
            core.reset_envs(done)
            live.restarted = done.copy()
        rewards = {"pursuer": result.pursuer_reward, "evader": result.evader_reward}
        return self._output(
            result.final_obs,
            state,
            rewards,
            (done, result.terminated, result.truncated),
            episode,
        )


def _split_fields(kwargs: dict[str, Any]) -> EnvConfig:
    fields = [f.name for f in dataclasses.fields(EnvConfig)]
    unknown = [k for k in kwargs if k not in fields]
    if unknown:
        raise TypeError(
            f"torchrl_env() got unknown keyword argument(s) {unknown}; allowed: num_envs, "
            f"device, fixed and the EnvConfig fields {fields}"
        )
    return EnvConfig(**kwargs)


def torchrl_env(
    num_envs: int,
    device: torch.device | str = "cpu",
    fixed: Mapping[str, Any] | None = None,
    **fields: Any,
) -> PursuitTorchEnv:
    """`PursuitTorchEnv(EnvConfig(**fields), num_envs, device, fixed)`.

    fixed: {side: 'rule' | 'random' | path of a run's policy.pt}, the sides played inside
    the env (at most one: a TorchRL env needs a group to expose)."""
    config = _split_fields(fields)
    try:
        device = torch.device(device)
    except (RuntimeError, TypeError):
        raise ValueError(f"device={device!r} is invalid: expected a torch device") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device={str(device)!r} is invalid: torch sees no CUDA device")
    players: dict[str, FixedSide] = {}
    if fixed is not None:
        if not isinstance(fixed, Mapping):
            raise TypeError(
                f"fixed={fixed!r} is invalid: expected a dict such as {{'evader': 'rule'}}"
            )
        bad = [k for k in fixed if k not in SIDES]
        if bad:
            raise ValueError(f"fixed has unknown side(s) {bad}: the sides are {list(SIDES)}")
        if len(fixed) == len(SIDES):
            raise ValueError(
                "fixed names both sides: a TorchRL env must expose one group; fix one side"
            )
        players = {side: fixed_side(side, fixed[side], config) for side in SIDES if side in fixed}
    return PursuitTorchEnv(config, num_envs, device, players)


__all__ = [
    "EPISODE_KEYS",
    "FIXED_POLICIES",
    "INFO_KEYS",
    "FixedSide",
    "PursuitTorchEnv",
    "RandomSide",
    "RuleSide",
    "fixed_side",
    "state_layout",
    "torchrl_env",
]
