"""A side played greedily by a saved run's networks: a fixed opponent for envs that
expose only the other side (`crs_mujoco.torchrl_env(fixed={"evader": "run/policy.pt"})`).

A run folder's `policy.pt` (`experiments.runs`) holds `{"run": RunConfig.to_dict(),
"networks": {side: the learned side's networks}}`, one network per run (seed) of a
CRS-DQN side ('crs-dqn' or 'dqn') or one actor per run of a BenchMARL side
(`learn.actor`). The side's agents play its first run's network (`run_index` 0: the run
of its first seed), greedily over the moves the env's masks allow (a 'dqn' side trained
without masks is held to the env's). The file is read by `checkpoints.load`, which runs
no code the file names.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from crs_mujoco.experiments import checkpoints
from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.core import Observation
from crs_mujoco.game.sides import SIDES
from crs_mujoco.learn.actor import ActorLearner
from crs_mujoco.learn.run import LEARNED, RunConfig
from crs_mujoco.learn.trainer import make_learner

SHAPE_FIELDS = ("n_pursuers", "n_evaders", "observation", "arena_size")
"""What a network's inputs depend on: a policy file plays only games that agree on them."""


class PolicySide:
    """The `side` of games of `config`, played by the networks of the run in `path`."""

    def __init__(self, path: str | Path, side: str, config: EnvConfig, run_index: int = 0) -> None:
        path = Path(path)
        stored = checkpoints.load(path, "cpu", "policy")
        if not (
            isinstance(stored, dict)
            and {"run", "networks"} <= set(stored)
            and isinstance(stored["networks"], dict)
        ):
            raise ValueError(f"{path} is not a policy file of crs-mujoco (no run and networks)")
        try:
            run = RunConfig.from_dict(stored["run"])
        except (TypeError, ValueError) as err:
            raise ValueError(
                f"{path} holds a run config this version cannot read ({err})"
            ) from None
        policy = getattr(run, f"{side}_policy")
        if policy not in LEARNED or side not in stored["networks"]:
            raise ValueError(
                f"{path} holds no learned {side} networks: its run played the {side}s with "
                f"{policy!r} (fix that side as {policy!r} instead, if it is 'rule' or 'random')"
            )
        for name in SHAPE_FIELDS:
            saved, wanted = getattr(run.env, name), getattr(config, name)
            if saved != wanted:
                raise ValueError(
                    f"{path} was trained with {name}={saved!r}, but this env has "
                    f"{name}={wanted!r}: its {side} networks do not fit"
                )
        runs = len(run.seeds)
        if not 0 <= run_index < runs:
            raise ValueError(f"run_index={run_index} is invalid: {path} holds runs 0..{runs - 1}")
        self.spec = SIDES[side]
        self.path = path
        games = [run.game] * runs
        self.learner = make_learner(run, self.spec, [0] * runs, games, torch.device("cpu"))
        try:
            self.learner.load_policy_state(stored["networks"][side])
        except ValueError as err:
            raise ValueError(f"{path}: its {side} {err}") from None
        self.run_index = run_index
        self.n_agents = self.spec.count(config)
        if isinstance(self.learner, ActorLearner):
            return
        # CRS-DQN's ensemble (`learn.dqn.DQNLearner`): one member per run, or per run and
        # agent without a shared network
        per = 1 if self.learner.shared else self.n_agents  # members of one run
        self.members = slice(run_index * per, (run_index + 1) * per)

    def seed(self, seq: np.random.SeedSequence) -> None:
        pass  # greedy: draws nothing

    def moves(self, obs: Observation) -> np.ndarray:
        """(B, N) the network's best allowed moves."""
        if isinstance(self.learner, ActorLearner):  # a BenchMARL side's actor
            return self.learner.moves_of(
                self.run_index, self.spec.observation(obs), self.spec.allowed(obs)
            )
        vectors = torch.from_numpy(np.ascontiguousarray(self.spec.observation(obs)))
        allowed = torch.from_numpy(self.spec.allowed(obs))
        B, N, _ = vectors.shape
        if self.learner.shared:  # one member: every env's agents are its rows
            q = self.learner.q.greedy(
                vectors.reshape(1, B * N, -1), allowed.reshape(1, B * N, -1), self.members
            )
            return q.reshape(B, N).numpy()
        # a member per agent: agent i's rows of every env
        q = self.learner.q.greedy(
            vectors.transpose(0, 1).contiguous(), allowed.transpose(0, 1).contiguous(), self.members
        )
        return q.transpose(0, 1).numpy()
