"""Runs: what one training run is (`RunConfig`), and what a Trainer's runs share.

A run is one configuration (`EnvConfig`, `DQNConfig`, `MarlConfig`, the policies and
the protocol) and one seed; `RunConfig.seeds` lists the seeds of the runs of one configuration,
which are trained together. `run_streams(seed)` derives a run's own random stream
(exploration, replay sampling) and its network-init seed from its seed.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from crs_mujoco.game import sides
from crs_mujoco.game.config import EnvConfig
from crs_mujoco.learn.config import DQNConfig, MarlConfig

if TYPE_CHECKING:
    import torch

DQN_POLICIES = ("crs-dqn", "dqn")
"""Learned by the lockstep trainer: 'crs-dqn' masked, 'dqn' over all moves (mask 'none')."""
MARL_POLICIES = ("mappo", "ippo", "qmix", "vdn", "iql", "masac")
"""Learned through BenchMARL (`experiments.marl`, docs/marl.md), in its own env."""
MARL_ON_POLICY = ("mappo", "ippo")
"""The on-policy ones (the rest are off-policy): both sides learning in one BenchMARL
experiment need algorithms of one kind."""
POLICIES = ("crs-dqn", "dqn", "rule", "random", *MARL_POLICIES)
"""'crs-dqn': learned, masked; 'dqn': learned over all moves (mask 'none'); 'rule': the
greedy rule; 'random': uniform over the allowed moves; MARL_POLICIES: BenchMARL's."""
LEARNED = DQN_POLICIES + MARL_POLICIES
SIDES = tuple(sides.SIDES)
"""Side names, pursuers first."""
TEST_SEED_OFFSET = 1_000_003
"""Test episodes of seed s are episodes 0.. of the env seed s + TEST_SEED_OFFSET."""


AUTO_THREADS_MIN_RUNS = 8
"""With torch_threads=0, batches of at least this many runs use every core. Measured on
the quiet 2-core machine, walled arena, 2 threads against 1: K = 8 and 16 train 9-39%
faster, K = 20-58 (the sweep's chunks) 13-28%, K = 220 48%; a single run is within
noise (+-10%). On a machine loaded by other jobs set torch_threads=1."""


def auto_threads(requested: int, runs: int) -> int:
    """torch CPU threads for a trainer of `runs` runs (`requested` 0 means auto)."""
    if requested:
        return requested
    return (os.cpu_count() or 1) if runs >= AUTO_THREADS_MIN_RUNS else 1


def test_seed(seed: int) -> int:
    """The start-position seed of a run's test episodes."""
    return int(seed) + TEST_SEED_OFFSET


@dataclass(frozen=True)
class RunConfig:
    """Everything a training run needs; written to `config.json` of its folder."""

    env: EnvConfig = field(default_factory=EnvConfig)
    """The game."""
    dqn: DQNConfig = field(default_factory=DQNConfig)
    """The learner."""
    marl: MarlConfig = field(default_factory=MarlConfig)
    """How a BenchMARL algorithm trains (a side whose policy is in MARL_POLICIES)."""
    pursuer_policy: str = "crs-dqn"
    """Pursuers' policy: one of POLICIES."""
    evader_policy: str = "crs-dqn"
    """Evaders' policy: one of POLICIES."""
    frozen: tuple[str, ...] = ()
    """Learned sides that act greedily and never update ('pursuer', 'evader')."""
    train_episodes: int = 1000
    """Training episodes per run (paper: 1000)."""
    test_episodes: int = 500
    """Test episodes per run, ε = 0 (paper: 500)."""
    seeds: tuple[int, ...] = (0,)
    """One run per seed, all trained together."""
    device: str = "auto"
    """'auto' (CUDA when torch sees it, else CPU), 'cpu' or 'cuda'."""
    checkpoint_every: int = 100
    """Training episodes (of the slowest run) between checkpoints."""
    torch_threads: int = 0
    """CPU threads for torch; 0 = auto: 1 below AUTO_THREADS_MIN_RUNS runs (small matmuls
    are fastest on one thread), all cores from there on."""

    def __post_init__(self) -> None:
        for name in ("seeds", "frozen"):
            value = getattr(self, name)
            if isinstance(value, list):
                object.__setattr__(self, name, tuple(value))
        for side in SIDES:
            policy = getattr(self, f"{side}_policy")
            if policy not in POLICIES:
                raise ValueError(
                    f"RunConfig.{side}_policy={policy!r} is invalid: expected one of {POLICIES}"
                )
        for side in self.frozen:
            if side not in SIDES:
                raise ValueError(f"RunConfig.frozen has {side!r}: expected sides among {SIDES}")
        for name, least in (
            ("train_episodes", 0),
            ("test_episodes", 0),
            ("checkpoint_every", 1),
            ("torch_threads", 0),
        ):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < least:
                raise ValueError(
                    f"RunConfig.{name}={value!r} is invalid: expected an integer >= {least}"
                )
        if not self.seeds or not all(
            isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in self.seeds
        ):
            raise ValueError(
                f"RunConfig.seeds={self.seeds!r} is invalid: expected non-negative integers"
            )
        if len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"RunConfig.seeds={self.seeds!r} is invalid: seeds repeat")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(
                f"RunConfig.device={self.device!r} is invalid: expected 'auto', 'cpu' or 'cuda'"
            )
        self._check_learners()

    def _check_learners(self) -> None:
        """Two learning sides train in one loop: the lockstep trainer's (CRS-DQN) or one
        BenchMARL experiment, whose collection loop is on-policy or off-policy."""
        if not self.train_episodes:
            return
        learning = {s: getattr(self, f"{s}_policy") for s in SIDES if self.learns(s)}
        marl = {s: p for s, p in learning.items() if p in MARL_POLICIES}
        if not marl:
            return
        given = ", ".join(f"{s}_policy={p!r}" for s, p in learning.items())
        if len(marl) < len(learning):
            raise ValueError(
                f"RunConfig {given} is invalid: a BenchMARL algorithm and CRS-DQN cannot "
                "learn in one run (BenchMARL's collection loop against the lockstep trainer); "
                "play the other side with 'rule' or 'random', or give both sides BenchMARL "
                "algorithms"
            )
        kinds = {p in MARL_ON_POLICY for p in marl.values()}
        if len(kinds) > 1:
            raise ValueError(
                f"RunConfig {given} is invalid: both sides learn in one BenchMARL experiment, "
                f"whose collection loop is on-policy {MARL_ON_POLICY} or off-policy "
                f"{tuple(p for p in MARL_POLICIES if p not in MARL_ON_POLICY)}: pick both "
                "from one kind"
            )
        frozen = [s for s in self.frozen if getattr(self, f"{s}_policy") in LEARNED]
        if frozen:
            raise ValueError(
                f"RunConfig.frozen={list(self.frozen)!r} is invalid with a BenchMARL side "
                f"learning: the frozen {frozen[0]}s have no trained networks to play; play "
                "them with 'rule' or 'random'"
            )

    @property
    def marl_sides(self) -> dict[str, str]:
        """{side: policy} of the sides BenchMARL trains (learning, MARL_POLICIES)."""
        return {
            s: getattr(self, f"{s}_policy")
            for s in SIDES
            if self.learns(s) and getattr(self, f"{s}_policy") in MARL_POLICIES
        }

    def marl_budget(self) -> int:
        """The training budget of each run of a BenchMARL side, in env steps (`MarlConfig`)."""
        return self.marl.budget(self.train_episodes, self.env.max_steps)

    @property
    def game(self) -> EnvConfig:
        """The env config the runs play: a 'dqn' side plays without a mask."""
        cfg = self.env
        if self.pursuer_policy == "dqn":
            cfg = dataclasses.replace(cfg, pursuer_mask="none")
        if self.evader_policy == "dqn":
            cfg = dataclasses.replace(cfg, evader_mask="none")
        return cfg

    def learns(self, side: str) -> bool:
        return getattr(self, f"{side}_policy") in LEARNED and side not in self.frozen

    def torch_device(self) -> torch.device:
        import torch

        if self.device == "auto":
            return torch.device("cuda" if torch.cuda.is_available() else "cpu")
        if self.device == "cuda" and not torch.cuda.is_available():
            raise ValueError(
                "RunConfig.device='cuda' but torch sees no CUDA device; use 'cpu' or 'auto'"
            )
        return torch.device(self.device)

    def to_dict(self) -> dict[str, Any]:
        """The fields as plain data; `marl` is left out while it holds its defaults, so
        that the files of a CRS-DQN run (and the cell ids of docs/experiments.md) are as
        they were before it existed."""
        out = dataclasses.asdict(self)
        out["env"] = self.env.to_dict()
        out["dqn"] = self.dqn.to_dict()
        if self.marl == MarlConfig():
            del out["marl"]
        else:
            out["marl"] = self.marl.to_dict()
        out["seeds"] = list(self.seeds)
        out["frozen"] = list(self.frozen)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunConfig:
        data = dict(data)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"RunConfig: unknown field(s) {unknown}; known: {sorted(known)}")
        if "env" in data:
            data["env"] = EnvConfig.from_dict(data["env"])
        if "dqn" in data:
            data["dqn"] = DQNConfig.from_dict(dict(data["dqn"]))
        if "marl" in data:
            data["marl"] = MarlConfig.from_dict(dict(data["marl"]))
        return cls(**data)


def run_streams(seed: int) -> tuple[np.random.Generator, int]:
    """A run's exploration / replay stream and its network-init seed, from its seed."""
    seq = np.random.SeedSequence(int(seed), spawn_key=(7,))
    init_seed = int(seq.generate_state(1, np.uint32)[0])
    return np.random.default_rng(seq), init_seed


COMMON_FIELDS = (
    "dqn",
    "pursuer_policy",
    "evader_policy",
    "frozen",
    "train_episodes",
    "test_episodes",
    "device",
    "checkpoint_every",
    "torch_threads",
)
"""RunConfig fields that every cell of one Trainer shares (cells differ in env and seeds)."""

TEAM_FIELDS = ("n_pursuers", "n_evaders")
"""Shape fields in which the cells of one Trainer may differ: each team size plays in a
`BatchedPursuit` of its own, and all share the learners (see `dqn.DQNLearner`)."""
