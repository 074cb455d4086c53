"""The learners' hyper-parameters: `DQNConfig` (the `[dqn]` section of a preset) and
`MarlConfig` (the `[marl]` section: BenchMARL's algorithms, docs/marl.md).

Defaults are the paper's where it gives them (section 5.1) and written here once;
BenchMARL's algorithms keep BenchMARL's defaults (`MarlConfig` holds only what differs).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

LOSSES = ("mse", "huber")


@dataclass(frozen=True)
class DQNConfig:
    """Hyper-parameters of the learner (the paper's where it gives them)."""

    hidden: tuple[int, ...] = (64, 64)
    """Hidden layer widths of the Q-network MLP (ReLU)."""
    lr: float = 1e-4
    """Adam learning rate α (paper: 1e-4)."""
    gamma: float = 0.95
    """Discount factor γ (paper: 0.95)."""
    target_sync: int = 1000
    """Training steps between copies of the online weights into the target net (paper: 1000)."""
    batch_size: int = 64
    """Transitions per update."""
    buffer_size: int = 20_000
    """Replay capacity per run and side, in transitions."""
    learning_starts: int = 1000
    """Env steps of a run before its first update."""
    loss: str = "mse"
    """'mse' (the paper's eqs. 17, 25 and 31) or 'huber'."""
    double: bool = False
    """Double DQN: the online net chooses the bootstrap move, the target net scores it."""
    eps_start: float = 1.0
    """ε at the first training episode."""
    eps_end: float = 0.05
    """ε after the decay."""
    eps_decay_episodes: int = 500
    """Training episodes over which ε moves linearly from eps_start to eps_end (usually down; a
    flat or rising schedule is allowed)."""
    share_network: bool = True
    """One network per side shared by its agents (the paper); False gives each agent its own."""
    adam_eps: float = 1e-8
    """Adam's ε (torch's default)."""

    def __post_init__(self) -> None:
        hidden = tuple(self.hidden) if isinstance(self.hidden, list) else self.hidden
        if not (
            isinstance(hidden, tuple)
            and all(isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in hidden)
        ):
            raise ValueError(
                f"DQNConfig.hidden={self.hidden!r} is invalid: expected a list of hidden "
                "layer widths, positive integers, e.g. [64, 64] ([] for none)"
            )
        object.__setattr__(self, "hidden", hidden)
        for name in ("target_sync", "batch_size", "buffer_size", "eps_decay_episodes"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"DQNConfig.{name}={value!r} is invalid: expected an integer >= 1")
        if not isinstance(self.learning_starts, int) or self.learning_starts < 0:
            raise ValueError(
                f"DQNConfig.learning_starts={self.learning_starts!r} is invalid: expected an integer >= 0"
            )
        if not (isinstance(self.lr, (int, float)) and math.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"DQNConfig.lr={self.lr!r} is invalid: expected a finite number > 0")
        if not (isinstance(self.gamma, (int, float)) and 0 <= self.gamma <= 1):
            raise ValueError(f"DQNConfig.gamma={self.gamma!r} is invalid: expected 0 <= gamma <= 1")
        for name in ("eps_start", "eps_end"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0 <= value <= 1):
                raise ValueError(
                    f"DQNConfig.{name}={value!r} is invalid: expected 0 <= {name} <= 1"
                )
        if self.loss not in LOSSES:
            raise ValueError(f"DQNConfig.loss={self.loss!r} is invalid: expected one of {LOSSES}")
        if self.batch_size > self.buffer_size:
            raise ValueError(
                f"DQNConfig.batch_size={self.batch_size} is invalid: larger than buffer_size={self.buffer_size}"
            )

    def to_dict(self) -> dict:
        """Plain JSON-ready dict of the fields."""
        out = dataclasses.asdict(self)
        out["hidden"] = list(self.hidden)
        return out

    @classmethod
    def from_dict(cls, data: dict) -> DQNConfig:
        """Inverse of `to_dict`; unknown keys are an error naming them."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"DQNConfig: unknown field(s) {unknown}; known: {sorted(known)}")
        return cls(**data)

    def epsilon(self, episode: np.ndarray) -> np.ndarray:
        """ε for a run in its training episode `episode` (0-based): linear decay, then flat."""
        frac = np.clip(np.asarray(episode, dtype=np.float64) / self.eps_decay_episodes, 0.0, 1.0)
        return self.eps_start + frac * (self.eps_end - self.eps_start)


MARL_TABLES = ("experiment", "algorithm", "model")
"""MarlConfig's tables of BenchMARL fields over BenchMARL's defaults."""


def _plain(value: Any, at: str) -> Any:
    """A TOML / JSON value as it is stored: tables with text keys, lists, numbers, text,
    booleans and null; anything else is a ValueError naming where it is."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (list, tuple)):
        return [_plain(v, f"{at}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, dict):
        bad = [k for k in value if not isinstance(k, str)]
        if bad:
            raise ValueError(f"{at} has key(s) {bad}: expected text keys")
        return {k: _plain(v, f"{at}.{k}") for k, v in value.items()}
    raise ValueError(
        f"{at}={value!r} is invalid: expected a table of numbers, text, booleans or lists"
    )


@dataclass(frozen=True)
class MarlConfig:
    """How a BenchMARL algorithm trains a side (docs/marl.md: the harness). Everything not
    named here is BenchMARL's default; `experiment`, `algorithm` and `model` name fields of
    its `ExperimentConfig`, of the side's algorithm config and of its `MlpConfig` (the
    policy's and the critic's network), checked against BenchMARL when a run starts."""

    frames: int = 0
    """The training budget of a run in env steps (frames: one step of one env); 0 = the
    rule: `train_episodes` x `episode_frames`."""
    episode_frames: int = 0
    """Env steps a training episode counts for in the rule; 0 = `env.max_steps` (an upper
    bound on what a CRS-DQN run of `train_episodes` episodes takes)."""
    experiment: dict = field(default_factory=dict)
    """BenchMARL `ExperimentConfig` fields, e.g. {"lr": 1e-4, "on_policy_n_envs_per_worker": 20}."""
    algorithm: dict = field(default_factory=dict)
    """Fields of the algorithm's config (every learning side's), e.g. {"entropy_coef": 0.01}."""
    model: dict = field(default_factory=dict)
    """`MlpConfig` fields of the networks, e.g. {"num_cells": [64, 64]}."""

    def __post_init__(self) -> None:
        for name in ("frames", "episode_frames"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ValueError(
                    f"MarlConfig.{name}={value!r} is invalid: expected an integer >= 0"
                )
        for name in MARL_TABLES:
            value = getattr(self, name)
            if not isinstance(value, dict):
                raise ValueError(
                    f"MarlConfig.{name}={value!r} is invalid: expected a table of BenchMARL "
                    'fields, e.g. {"lr": 0.0001}'
                )
            object.__setattr__(self, name, _plain(value, f"MarlConfig.{name}"))

    def __hash__(self) -> int:
        return hash(json.dumps(self.to_dict(), sort_keys=True))

    def budget(self, train_episodes: int, max_steps: int) -> int:
        """The training budget in env steps of a run of `train_episodes` episodes of at
        most `max_steps` steps (see `frames` and `episode_frames`)."""
        if self.frames:
            return self.frames
        return train_episodes * (self.episode_frames or max_steps)

    def to_dict(self) -> dict:
        """Plain JSON-ready dict of the fields."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def from_dict(cls, data: dict) -> MarlConfig:
        """Inverse of `to_dict`; unknown keys are an error naming them."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"MarlConfig: unknown field(s) {unknown}; known: {sorted(known)}")
        return cls(**data)
