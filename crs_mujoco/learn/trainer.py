"""The lockstep trainer: training and evaluation of many independent runs at once.

A run is one configuration and one seed (`run.RunConfig`). A `Trainer` advances K runs
together: the runs of each team size are the envs of one `BatchedPursuit`, and each
learning side is one `protocol.Learner` over all runs (for CRS-DQN, `dqn.DQNLearner`,
whose networks are members of one ensemble), so one env step per team size and one
update step per side serve every run. Each run has its own random streams (start
positions, exploration, replay sampling), so a run trained in a batch makes the same
draws as the run trained alone (docs/batching.md says what is and is not bitwise
identical).

The protocol (the paper's section 5.1, every number a knob of `RunConfig`):
`train_episodes` training episodes with exploration, then `test_episodes` test
episodes without exploration or learning, on a separate start-position stream
(`run.test_seed`) that is the same for every policy evaluated on that seed.

One lockstep, for every run still in its phase:
  act     each side: its learner (exploring in training) or a fixed policy (rule/random)
  step    the batched env; finished episodes restart by themselves
  store   every learning side observes the transitions of its agents that moved
  learn   one update per learning side, for the runs its learner finds ready
  record  finished episodes (returns, length, outcome, the metrics of docs/rules.md)
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.core import Observation
from crs_mujoco.game.metrics import LINK_COLUMNS, episode_record, link_counts, summarize
from crs_mujoco.game.params import SHAPE_FIELDS
from crs_mujoco.game.sides import SIDES, SideSpec
from crs_mujoco.learn.actor import ActorLearner
from crs_mujoco.learn.dqn import DQNLearner
from crs_mujoco.learn.policies import fixed_moves
from crs_mujoco.learn.protocol import Learner, Transitions
from crs_mujoco.learn.run import (
    COMMON_FIELDS,
    LEARNED,
    MARL_POLICIES,
    TEAM_FIELDS,
    RunConfig,
    auto_threads,
    run_streams,
    test_seed,
)
from crs_mujoco.sim.batched import BatchedPursuit, StepResult


def make_learner(
    run: RunConfig, spec: SideSpec, inits: list[int], games: Sequence[EnvConfig], device
) -> Learner:
    """The learner of a side whose policy is learned: DQN ('crs-dqn' masked, 'dqn' over all
    moves, which `RunConfig.game` unmasks), or the actors of a BenchMARL side
    (`actor.ActorLearner`: BenchMARL trains them, the trainer plays them frozen)."""
    policy = getattr(run, spec.key("policy"))
    if policy in MARL_POLICIES:
        return ActorLearner(
            policy,
            [spec.obs_dim(g) for g in games],
            [spec.count(g) for g in games],
            spec.n_moves,
            device,
        )
    return DQNLearner(
        run.dqn,
        inits,
        [spec.obs_dim(g) for g in games],
        [spec.count(g) for g in games],
        spec.n_moves,
        device,
    )


class Side:
    """How one side of every run chooses its moves, and learns if it does."""

    def __init__(
        self,
        run: RunConfig,
        spec: SideSpec,
        inits: list[int],
        device: torch.device,
        games: Sequence[EnvConfig],
    ) -> None:
        self.spec = spec
        self.policy = getattr(run, spec.key("policy"))
        self.learning = run.learns(spec.name)
        """The learner updates (a learned policy that is not frozen)."""
        self.learner: Learner | None = None
        if self.policy in LEARNED:
            self.learner = make_learner(run, spec, inits, games, device)

    def act(
        self,
        obs: Observation,
        explore: np.ndarray,
        rngs: list[np.random.Generator],
        active: np.ndarray,
        runs: slice,
    ) -> np.ndarray:
        """Moves (K, N) of the runs `runs` in `obs`; explore: (K,) exploration rates."""
        if self.learner is None:
            return fixed_moves(self.policy, self.spec, obs, active, rngs)
        return self.learner.act(
            self.spec.observation(obs), self.spec.allowed(obs), runs, active, rngs, explore
        )

    def transitions(self, runs: np.ndarray, obs, actions, result: StepResult) -> Transitions:
        """The step's transitions of this side for the runs in `runs` ((K,) bool)."""
        spec, info = self.spec, result.info
        # an agent's transition is terminal when it left play or the episode terminated;
        # truncation bootstraps
        return Transitions(
            obs=spec.observation(obs),
            action=actions,
            reward=getattr(result, spec.key("reward")),
            next_obs=spec.observation(result.final_obs),
            next_allowed=spec.allowed(result.final_obs),
            terminal=info[spec.key("left")] | result.terminated[:, None],
            moved=info[spec.key("moved")] & runs[:, None],
        )


class Trainer:
    """Runs trained and tested in lockstep: every seed of every cell. See the module docstring.

    `run` is one RunConfig (its seeds are the runs) or a sequence of them ("cells":
    configurations x seeds), which must agree on COMMON_FIELDS and whose envs must
    share the shape fields of `params.SHAPE_FIELDS` other than the team sizes
    (TEAM_FIELDS). Runs of one team size are one group, stepped by one `BatchedPursuit`;
    `members` lists the runs group by group (the cells' order within a group), and
    every group's runs update together in one ensemble step per lockstep.
    """

    def __init__(self, run: RunConfig | Sequence[RunConfig]) -> None:
        self.cells = [run] if isinstance(run, RunConfig) else list(run)
        if not self.cells:
            raise ValueError("Trainer needs at least one RunConfig")
        for c, cell in enumerate(self.cells):
            for name in COMMON_FIELDS:
                if getattr(cell, name) != getattr(self.cells[0], name):
                    raise ValueError(
                        f"cells of one Trainer must share {name}: cell 0 has "
                        f"{getattr(self.cells[0], name)!r}, cell {c} has {getattr(cell, name)!r}"
                    )
        run = self.run = self.cells[0]
        learning_marl = [s for s, p in run.marl_sides.items() if run.train_episodes]
        if learning_marl:
            raise ValueError(
                f"the {learning_marl[0]}s' {getattr(run, learning_marl[0] + '_policy')!r} learns "
                "through BenchMARL (experiments.marl), not in the lockstep trainer: a Trainer "
                "plays it frozen (RunConfig.frozen), with train_episodes=0"
            )
        shape_of = [tuple(getattr(cell.game, f) for f in SHAPE_FIELDS) for cell in self.cells]
        for c, cell in enumerate(self.cells):
            for name in SHAPE_FIELDS:
                if name not in TEAM_FIELDS and getattr(cell.game, name) != getattr(run.game, name):
                    raise ValueError(
                        f"cells of one Trainer must share env.{name}: cell 0 has "
                        f"{getattr(run.game, name)!r}, cell {c} has {getattr(cell.game, name)!r}"
                    )
        self.members: list[tuple[int, int]] = []
        """(cell index, seed) of each run, group by group: the trainer's run order."""
        self.groups: list[slice] = []
        """The runs of each team size, as slices of the run order."""
        for shape in dict.fromkeys(shape_of):  # in order of first appearance
            start = len(self.members)
            self.members += [
                (c, s)
                for c, cell in enumerate(self.cells)
                if shape_of[c] == shape
                for s in cell.seeds
            ]
            self.groups.append(slice(start, len(self.members)))
        self.games = [self.cells[c].game for c, _ in self.members]
        self.device = run.torch_device()
        if self.device.type == "cpu":
            torch.set_num_threads(auto_threads(run.torch_threads, len(self.members)))
        seeds = [s for _, s in self.members]
        streams = [run_streams(s) for s in seeds]
        self.rngs = [rng for rng, _ in streams]
        inits = [init for _, init in streams]
        # the evaders' networks draw from the next init seed of each run
        self.sides = {
            name: Side(run, spec, [i + offset for i in inits], self.device, self.games)
            for offset, (name, spec) in enumerate(SIDES.items())
        }
        self.K = len(seeds)
        self.records: list[dict] = []
        self.losses: list[dict] = []
        self.phase = "train"
        self.envs: list[BatchedPursuit] | None = None
        """One env per group, built at the first lockstep."""
        self.done_count = np.zeros(self.K, dtype=np.int64)
        self.env_steps = np.zeros(self.K, dtype=np.int64)
        self.p_return = [
            np.zeros((g.stop - g.start, self.games[g.start].n_pursuers)) for g in self.groups
        ]
        self.e_return = [
            np.zeros((g.stop - g.start, self.games[g.start].n_evaders)) for g in self.groups
        ]
        """Each group's running episode returns (runs, agents)."""
        self.links = [np.zeros((g.stop - g.start, len(LINK_COLUMNS))) for g in self.groups]
        """Each group's running episode `metrics.link_counts` (runs, regimes + age sum)."""
        self.recorder = None
        """An optional `trace.EpisodeRecorder`: sees every reset and step (its `select`
        gets (run index, episode index within the phase); `phase` says which phase).
        Only for a trainer of one team size."""

    @property
    def env(self) -> BatchedPursuit | None:
        """The env of a trainer of one team size (None before the first lockstep)."""
        if len(self.groups) > 1:
            raise ValueError(f"this trainer has {len(self.groups)} team sizes: use envs")
        return None if self.envs is None else self.envs[0]

    def _build_envs(self) -> list[BatchedPursuit]:
        return [BatchedPursuit(self.games[g], g.stop - g.start) for g in self.groups]

    # -- phases -------------------------------------------------------------------------
    def _start_phase(self, phase: str) -> None:
        self.phase = phase
        seeds = [s for _, s in self.members]
        if phase != "train":
            seeds = [test_seed(s) for s in seeds]
        if self.recorder is not None and len(self.groups) > 1:
            raise ValueError("episode logging needs a trainer of one team size")
        if self.envs is None:
            self.envs = self._build_envs()
        for g, env in zip(self.groups, self.envs):
            env.reset(seed=seeds[g])
        if self.recorder is not None:
            self.recorder.start(self.envs[0])
        self.done_count[:] = 0
        for returns in (*self.p_return, *self.e_return, *self.links):
            returns[:] = 0.0

    def target(self) -> int:
        return self.run.train_episodes if self.phase == "train" else self.run.test_episodes

    def finished(self) -> bool:
        return self.phase == "done"

    def advance(self) -> bool:
        """One lockstep. Returns False once every run has finished both phases."""
        if self.phase == "done":
            return False
        if self.envs is None:
            self._start_phase("train")
        if (self.done_count >= self.target()).all():
            if self.phase == "train":
                self._start_phase("test")
                if self.run.test_episodes == 0:
                    self.phase = "done"
                    return False
            else:
                self.phase = "done"
                return False
        self._lockstep()
        return True

    def _lockstep(self) -> None:
        training = self.phase == "train"
        active = self.done_count < self.target()
        learners = [side.learner for side in self.sides.values() if side.learning]
        explore_now = (
            learners[0].exploration(self.done_count) if training and learners else np.zeros(self.K)
        )
        idle = np.zeros(self.K)
        explore = {
            name: explore_now if training and side.learning else idle
            for name, side in self.sides.items()
        }
        # act and step, group by group
        steps = []
        for g, env in zip(self.groups, self.envs):
            obs = env.obs
            rngs = self.rngs[g]
            actions = {
                name: side.act(obs, explore[name][g], rngs, active[g], g)
                for name, side in self.sides.items()
            }
            result = env.step(actions["pursuer"], actions["evader"])
            if self.recorder is not None:
                self.recorder.record(env, obs, actions["pursuer"], actions["evader"], result)
            steps.append((obs, actions, result))
        # store and learn
        if training:
            self.env_steps += active
            for name, side in self.sides.items():
                if not side.learning:
                    continue
                for g, (obs, actions, result) in zip(self.groups, steps):
                    side.learner.observe(g, side.transitions(active[g], obs, actions[name], result))
                try:
                    loss = side.learner.update(active, self.env_steps, self.rngs)
                except FloatingPointError as err:
                    raise FloatingPointError(f"{name} {err}") from None
                if np.isfinite(loss).any() and self.env_steps.max() % 100 == 0:
                    self.losses.append(
                        {
                            "side": name,
                            "env_step": int(self.env_steps.max()),
                            "loss": [None if math.isnan(x) else float(x) for x in loss],
                        }
                    )
        # record
        for g, (obs, _, result), p_return, e_return, links in zip(
            self.groups, steps, self.p_return, self.e_return, self.links
        ):
            p_return += result.pursuer_reward
            e_return += result.evader_reward
            info = result.info
            links += link_counts(obs.perception, info["pursuer_moved"], info["evader_moved"])
            for b in np.flatnonzero(info["done"] & active[g]):
                k = g.start + b
                cell, seed = self.members[k]
                self.records.append(
                    {
                        "run": k,
                        "cell": cell,
                        "seed": seed,
                        "phase": self.phase,
                        "episode": int(self.done_count[k]),
                        **episode_record(info, b, p_return[b], e_return[b], links[b]),
                        "epsilon": float(explore_now[k]),
                    }
                )
                self.done_count[k] += 1
            p_return[info["done"]] = 0.0
            e_return[info["done"]] = 0.0
            links[info["done"]] = 0.0

    # -- results ------------------------------------------------------------------------
    def summary(self, phase: str = "test") -> dict:
        """The metrics (docs/rules.md: Metrics) over the phase's episodes of every run (and per run)."""
        rows = [r for r in self.records if r["phase"] == phase]
        out = summarize(
            [r["success"] for r in rows],
            [r["steps"] for r in rows],
            [r["evader_exit"] for r in rows],
        )
        per_run = []
        for k, (cell, seed) in enumerate(self.members):
            mine = [r for r in rows if r["run"] == k]
            if mine:
                per_run.append(
                    {
                        "cell": cell,
                        "seed": seed,
                        **summarize(
                            [r["success"] for r in mine],
                            [r["steps"] for r in mine],
                            [r["evader_exit"] for r in mine],
                        ),
                    }
                )
        out["per_run"] = per_run
        out["phase"] = phase
        return out

    # -- checkpoints --------------------------------------------------------------------
    def state_dict(self) -> dict:
        learners = {
            name: side.learner.state_dict()
            for name, side in self.sides.items()
            if side.learner is not None
        }
        return {
            "runs": [cell.to_dict() for cell in self.cells],
            "learners": learners,
            "rngs": [rng.bit_generator.state for rng in self.rngs],
            "phase": self.phase,
            "envs": None if self.envs is None else [env.snapshot() for env in self.envs],
            "done_count": self.done_count.copy(),
            "env_steps": self.env_steps.copy(),
            "p_return": [r.copy() for r in self.p_return],
            "e_return": [r.copy() for r in self.e_return],
            "links": [r.copy() for r in self.links],
            "records": list(self.records),
            "losses": list(self.losses),
        }

    def load_state_dict(self, state: dict) -> None:
        if "runs" not in state:
            raise ValueError("checkpoint was written by an older crs-mujoco and cannot be resumed")
        saved = [RunConfig.from_dict(d) for d in state["runs"]]
        if saved != self.cells:
            raise ValueError("checkpoint was written by a different run configuration")
        for name, side in self.sides.items():
            if side.learner is None:
                continue
            if name not in state["learners"]:
                raise ValueError(f"checkpoint has no {name} networks")
            try:
                side.learner.load_state_dict(state["learners"][name])
            except ValueError as err:
                raise ValueError(f"checkpoint's {name} {err}") from None
        for rng, st in zip(self.rngs, state["rngs"]):
            rng.bit_generator.state = st
        self.phase = state["phase"]
        if "env" in state:  # written before trainers held several team sizes: one group
            env = state["env"]
            state = {
                **state,
                "envs": None if env is None else [env],
                "p_return": [state["p_return"]],
                "e_return": [state["e_return"]],
            }
        if state["envs"] is not None:
            self.envs = self._build_envs()
            for env, snap in zip(self.envs, state["envs"], strict=True):
                env.restore(snap)
        self.done_count = state["done_count"].copy()
        self.env_steps = state["env_steps"].copy()
        self.p_return = [r.copy() for r in state["p_return"]]
        self.e_return = [r.copy() for r in state["e_return"]]
        self.records = list(state["records"])
        if "links" in state:
            self.links = [r.copy() for r in state["links"]]
        else:  # a checkpoint from before the sensor columns: unknown for its episodes
            self.records = [{**r, **dict.fromkeys(LINK_COLUMNS)} for r in self.records]
        self.losses = list(state["losses"])

    def policy_state(self) -> dict:
        """The learned networks alone (for `eval` and for fixed opponents)."""
        return {
            name: side.learner.policy_state()
            for name, side in self.sides.items()
            if side.learner is not None
        }
