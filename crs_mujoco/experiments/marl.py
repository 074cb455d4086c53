"""The training phase of runs whose sides learn a BenchMARL algorithm (docs/marl.md).

Needs BenchMARL (`.venv-benchmarl`); `experiments.runs` and `experiments.sweep` import
this module only for such runs. `MarlTraining` trains a Trainer's runs one after the
other, each run (a configuration and a seed) one BenchMARL `Experiment` over the
`crs_mujoco.benchmarl` task of its config:

| what                      | how                                                            |
|---------------------------|----------------------------------------------------------------|
| the algorithms            | BenchMARL's, at its defaults (its yaml files), with `RunConfig.marl`'s fields over them; one group per learning side, the other side played inside the env (`rule` or `random`) |
| the budget                | `RunConfig.marl_budget()` env steps (frames), rounded up to whole iterations |
| what differs from BenchMARL's defaults | no evaluation (the run's own test phase is the test), no loggers, no BenchMARL checkpoints (the harness's own), the run's device, an off-policy buffer of at most the budget's frames (the same training) |
| an iteration              | BenchMARL 1.5.2's `_collection_loop` body: collect a batch, extend each group's buffer, its optimiser steps, the exploration's annealing, the collector's weights (`iteration`, the same numbers as `Experiment.run()`) |
| the training episodes     | recorded from the env's core as they end (`EpisodeTap`): the columns of `episodes.csv`, as the lockstep trainer's |
| a checkpoint              | between two iterations: the experiment's state, the optimisers', the random streams, the env's games and the collector's current step (`MemberTraining.state_dict`): a resumed run continues exactly |
| the trained side          | its actor as plain data (`benchmarl.actor_state`, `learn.actor`) |
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import random
import tempfile
import warnings
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
import torch
from benchmarl.algorithms import EnsembleAlgorithmConfig
from benchmarl.experiment import ExperimentConfig
from benchmarl.models import MlpConfig
from benchmarl.utils import seed_everything
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential

import crs_mujoco.benchmarl as cb
from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.metrics import LINK_COLUMNS, episode_record, link_counts
from crs_mujoco.learn.actor import ACTOR_FORMAT
from crs_mujoco.learn.run import RunConfig
from crs_mujoco.sim.torchrl import PursuitTorchEnv, RandomSide

HARNESS_FIELDS = {
    "max_n_frames": "marl.frames or marl.episode_frames (the budget)",
    "max_n_iters": "marl.frames or marl.episode_frames (the budget)",
    "sampling_device": "run.device",
    "train_device": "run.device",
    "buffer_device": "run.device",
    "evaluation": "the run's test phase",
    "loggers": "episodes.csv and --tensorboard",
    "create_json": "summary.json",
    "render": "crs-mujoco render",
    "save_folder": "--out",
    "restore_file": "the run folder's checkpoint.pt",
    "checkpoint_interval": "run.checkpoint_every",
    "checkpoint_at_end": "the run folder's checkpoint.pt",
    "collect_with_grad": "the harness's collection loop",
}
"""ExperimentConfig fields the harness sets, and what sets them instead."""
ACTIVATION_NAMES = {name: cls for cls, name in cb.ACTIVATION_CLASSES.items()}


NOISE = (
    (DeprecationWarning, "SyncDataCollector has been deprecated"),
    (UserWarning, "size_average and reduce args will be deprecated"),
)
"""Warnings BenchMARL 1.5.2 and torchrl 0.11.1 give on every run about their own code
(torchrl's collector BenchMARL builds, a loss's legacy arguments): nothing a user can act
on, so they are not shown."""


@contextlib.contextmanager
def quiet() -> Iterator[None]:
    """Without `NOISE` and torchrl's INFO lines (its buffers' sizes) inside the block."""
    log = logging.getLogger("torchrl")
    level = log.level
    log.setLevel(logging.WARNING)
    try:
        with warnings.catch_warnings():
            for category, message in NOISE:
                warnings.filterwarnings("ignore", message=message, category=category)
            yield
    finally:
        log.setLevel(level)


# -- the BenchMARL experiment of a run ------------------------------------------------------


def _apply(config: Any, fields: dict, what: str) -> Any:
    known = {f.name for f in dataclasses.fields(config)}
    for key, value in fields.items():
        if key not in known:
            raise ValueError(
                f"{what} has no field {key!r}: its fields are {sorted(known)} (BenchMARL "
                f"{type(config).__name__})"
            )
        setattr(config, key, value)
    return config


def model_config(run: RunConfig) -> MlpConfig:
    """BenchMARL's default MLP with `run.marl.model`'s fields over it (an activation by
    its `learn.actor` name, e.g. "relu")."""
    fields = dict(run.marl.model)
    if "activation_class" in fields:
        name = fields["activation_class"]
        if name not in ACTIVATION_NAMES:
            raise ValueError(
                f"marl.model.activation_class={name!r} is invalid: expected one of "
                f"{sorted(ACTIVATION_NAMES)}"
            )
        fields["activation_class"] = ACTIVATION_NAMES[name]
    for key in ("layer_class", "norm_class"):
        if key in fields:
            raise ValueError(
                f"marl.model.{key} is not a knob: a stored actor has torch.nn.Linear layers "
                "and no norm layers"
            )
    return _apply(MlpConfig.get_from_yaml(), fields, "marl.model")


def algorithm_config(run: RunConfig):
    """The BenchMARL algorithm config of the run's learning sides: one algorithm, or one
    per side where the sides' algorithms differ (`EnsembleAlgorithmConfig`)."""
    sides = run.marl_sides
    configs = {
        side: _apply(cb.algorithm_config(name), run.marl.algorithm, f"marl.algorithm ({name})")
        for side, name in sides.items()
    }
    if len(set(sides.values())) == 1:
        return next(iter(configs.values()))
    return EnsembleAlgorithmConfig(algorithm_configs_map=configs)


def experiment_config(run: RunConfig, folder: str, on_policy: bool):
    """BenchMARL's default ExperimentConfig, `run.marl.experiment`'s fields over it, and
    the harness's (`HARNESS_FIELDS`); the budget rounded up to whole iterations."""
    owned = sorted(set(run.marl.experiment) & set(HARNESS_FIELDS))
    if owned:
        raise ValueError(
            f"marl.experiment.{owned[0]} is not a knob here: {HARNESS_FIELDS[owned[0]]} decides it"
        )
    known = {f.name for f in dataclasses.fields(ExperimentConfig)}
    unknown = sorted(set(run.marl.experiment) - known)
    if unknown:
        raise ValueError(
            f"marl.experiment has no field {unknown[0]!r}: its fields are BenchMARL "
            f"ExperimentConfig's, {sorted(known - set(HARNESS_FIELDS))}"
        )
    device = str(run.torch_device())
    config = cb.experiment_config(
        **run.marl.experiment,
        evaluation=False,
        loggers=[],
        create_json=False,
        render=False,
        checkpoint_interval=0,
        checkpoint_at_end=False,
        sampling_device=device,
        train_device=device,
        buffer_device=device,
        save_folder=folder,
    )
    budget = run.marl_budget()
    if budget < 1:
        raise ValueError(
            f"a BenchMARL side needs a training budget: train_episodes={run.train_episodes} "
            f"and marl.frames={run.marl.frames} give {budget} env steps"
        )
    batch = config.collected_frames_per_batch(on_policy)
    config.max_n_frames = math.ceil(budget / batch) * batch
    # the replay buffer is allocated whole (BenchMARL's 1,000,000 frames) and a checkpoint
    # holds it whole: it never holds more than the budget, and a buffer that never fills
    # samples as a larger one does, so it is cut to the budget (the same training)
    config.off_policy_memory_size = min(config.off_policy_memory_size, config.max_n_frames)
    return config


def task_of(run: RunConfig):
    """The `crs_mujoco.benchmarl` task of the run: its game, who learns, the fixed side."""
    sides = run.marl_sides
    game = run.game
    fields = {f.name: getattr(game, f.name) for f in dataclasses.fields(EnvConfig)}
    if len(sides) == 2:
        return cb.task(learn="both", **fields)
    (side,) = sides
    other = "evader" if side == "pursuer" else "pursuer"
    return cb.task(learn=side, opponent=getattr(run, f"{other}_policy"), **fields)


def check_run(run: RunConfig) -> None:
    """Build (without an env) every BenchMARL config of `run`: a bad `marl` field is a
    ValueError naming it, before any work."""
    with tempfile.TemporaryDirectory() as folder:
        algorithm = algorithm_config(run)
        experiment_config(run, folder, algorithm.on_policy())
        model_config(run)
        task_of(run)


# -- the training episodes, from the env's core ---------------------------------------------


class EpisodeTap:
    """The `BatchedPursuit` under a BenchMARL env, recording each episode as it ends (the
    lockstep trainer's columns: `metrics.episode_record`); everything else is the core's."""

    def __init__(self, core, emit) -> None:
        self._core = core
        self._emit = emit
        state = core.state
        B = core.num_envs
        self.p_return = np.zeros((B, state.pursuer_in_play.shape[1]))
        self.e_return = np.zeros((B, state.evader_in_play.shape[1]))
        self.links = np.zeros((B, len(LINK_COLUMNS)))

    def __getattr__(self, name: str):
        return getattr(self._core, name)

    def _clear(self, envs) -> None:
        for running in (self.p_return, self.e_return, self.links):
            running[envs] = 0.0

    def step(self, pursuer_actions, evader_actions):
        obs = self._core.obs
        result = self._core.step(pursuer_actions, evader_actions)
        self.p_return += result.pursuer_reward
        self.e_return += result.evader_reward
        info = result.info
        self.links += link_counts(obs.perception, info["pursuer_moved"], info["evader_moved"])
        for b in np.flatnonzero(info["done"]):
            self._emit(episode_record(info, b, self.p_return[b], self.e_return[b], self.links[b]))
        self._clear(info["done"])
        return result

    def reset(self, *args, **kwargs):
        self._clear(slice(None))
        return self._core.reset(*args, **kwargs)

    def reset_envs(self, envs):
        self._clear(envs)  # an episode cut short by a reset is not recorded
        return self._core.reset_envs(envs)

    def state_dict(self) -> dict:
        return {"snapshot": self._core.snapshot(), "running": [a.copy() for a in self._running]}

    @property
    def _running(self):
        return (self.p_return, self.e_return, self.links)

    def load_state_dict(self, state: dict) -> None:
        self._core.restore(state["snapshot"])
        for mine, saved in zip(self._running, state["running"], strict=True):
            mine[...] = saved


# -- one run ---------------------------------------------------------------------------------


def _explore_layer(experiment, group: str):
    """The last module of the group's collection policy (its exploration, where it has
    one), as BenchMARL's collection loop finds it."""
    policy = experiment.group_policies[group]
    return policy[-1] if isinstance(policy, TensorDictSequential) else policy


def _tensordict(state: dict) -> TensorDict:
    """The TensorDict whose `state_dict()` `state` is (nested TensorDicts included)."""
    items = {
        key: _tensordict(value) if isinstance(value, dict) else value
        for key, value in state.items()
        if key not in ("__batch_size", "__device")
    }
    return TensorDict(items, batch_size=state["__batch_size"], device=state["__device"])


def _rng_state() -> dict:
    state = {
        "torch": torch.get_rng_state(),
        "numpy": np.random.get_state(),  # noqa: NPY002 (seed_everything seeds this one)
        "python": random.getstate(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(tuple(state["numpy"]))  # noqa: NPY002
    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


class MemberTraining:
    """One run (`run`, with its one seed) trained by one BenchMARL experiment, an
    iteration at a time; `record(episode_columns)` is called as each training episode
    ends, `losses` holds each iteration's mean losses per side."""

    def __init__(self, run: RunConfig, record) -> None:
        (self.seed,) = run.seeds
        self.run = run
        self._folder = tempfile.TemporaryDirectory(prefix="crs-mujoco-benchmarl-")
        algorithm = algorithm_config(run)
        config = experiment_config(run, self._folder.name, algorithm.on_policy())
        with quiet():
            self.experiment = cb.experiment(
                task_of(run), algorithm, config=config, seed=self.seed, model=model_config(run)
            )
        exp = self.experiment
        self.iterations = config.get_max_n_iters(exp.on_policy)
        self.frames_per_iteration = config.collected_frames_per_batch(exp.on_policy)
        self.env = self._base_env()
        self.tap = EpisodeTap(self.env.core, record)
        self.env.core = self.tap
        self._iterator = None
        self.losses: dict[str, dict[str, float]] = {}

    def _base_env(self) -> PursuitTorchEnv:
        env = self.experiment.collector.env
        while not isinstance(env, PursuitTorchEnv):
            env = env.base_env
        return env

    @property
    def frames(self) -> int:
        return int(self.experiment.total_frames)

    def finished(self) -> bool:
        return self.experiment.n_iters_performed >= self.iterations

    def epsilon(self) -> float:
        """The ε of the ε-greedy exploration now (QMIX, VDN, IQL; the first learning
        side's), NaN for the algorithms that sample their policy instead."""
        for group in self.experiment.group_map:
            layer = _explore_layer(self.experiment, group)
            if hasattr(layer, "eps"):
                return float(layer.eps)
        return math.nan

    def iteration(self) -> None:
        """One iteration of BenchMARL 1.5.2's `Experiment._collection_loop` (without its
        evaluation, logging and checkpoints: the harness's own)."""
        exp = self.experiment
        if self._iterator is None:
            if exp.n_iters_performed == 0:
                seed_everything(self.seed)  # as Experiment.run() does
            self._iterator = iter(exp.collector)
        on = exp.on_policy
        batch = next(self._iterator)
        frames = batch.numel()
        exp.total_frames += frames
        exp._on_batch_collected(batch)
        batch = batch.detach()
        self.losses = {}
        for group in exp.train_group_map:
            group_batch = batch.exclude(*exp._get_excluded_keys(group)).to(exp.config.train_device)
            group_batch = exp.algorithm.process_batch(group, group_batch)
            if not exp.algorithm.has_rnn:
                group_batch = group_batch.reshape(-1)
            buffer = exp.replay_buffers[group]
            buffer.extend(group_batch.to(buffer.storage.device))
            steps = []
            minibatches = -(-exp.config.train_batch_size(on) // exp.config.train_minibatch_size(on))
            for _ in range(exp.config.n_optimizer_steps(on)):
                for _ in range(minibatches):
                    steps.append(exp._optimizer_loop(group))
            training = torch.stack(steps)
            exp._on_train_end(training, group)
            layer = _explore_layer(exp, group)
            if hasattr(layer, "step"):  # the exploration's annealing
                layer.step(frames)
            means = {k: float(training.get(k).float().mean()) for k in training.keys()}
            bad = [k for k, v in means.items() if k.startswith("loss") and not math.isfinite(v)]
            if bad:
                raise FloatingPointError(f"{group} {bad[0]} is not finite")
            self.losses[group] = {k: v for k, v in means.items() if k.startswith("loss")}
        exp.collector.update_policy_weights_()
        exp.n_iters_performed += 1

    def actors(self) -> dict[str, dict]:
        return {
            group: cb.actor_state(self.experiment, group) for group in self.experiment.group_map
        }

    def close(self) -> None:
        self.experiment.close()
        self._folder.cleanup()

    # -- checkpoints (between two iterations) -----------------------------------------------
    def state_dict(self) -> dict:
        exp, env = self.experiment, self.env
        collector = exp.collector
        fixed = {
            side: player.rng.bit_generator.state
            for side, player in env.fixed.items()
            if isinstance(player, RandomSide)
        }
        return {
            "experiment": exp.state_dict(),
            "optimizers": {
                group: {name: opt.state_dict() for name, opt in optimizers.items()}
                for group, optimizers in exp.optimizers.items()
            },
            "rng": _rng_state(),
            "env": {
                "core": self.tap.state_dict(),
                "restarted": env._live.restarted.copy(),
                "held": env._live.held.copy(),
                "seed": env._seed,
                "pending_seed": env._pending_seed,
                "started": env._started,
                "fixed": fixed,
            },
            "carrier": collector._carrier.state_dict(),
            "trajectories": collector._traj_pool._traj_id.clone(),
        }

    def load_state_dict(self, state: dict) -> None:
        exp, env = self.experiment, self.env
        exp.load_state_dict(state["experiment"])
        for group, optimizers in exp.optimizers.items():
            for name, opt in optimizers.items():
                opt.load_state_dict(state["optimizers"][group][name])
        saved = state["env"]
        self.tap.load_state_dict(saved["core"])
        env._live.restarted = saved["restarted"].copy()
        env._live.held = saved["held"].copy()
        env._seed, env._pending_seed, env._started = (
            saved["seed"],
            saved["pending_seed"],
            saved["started"],
        )
        for side, bits in saved["fixed"].items():
            env.fixed[side].rng.bit_generator.state = bits
        collector = exp.collector
        collector._carrier = _tensordict(state["carrier"])
        collector._traj_pool._traj_id.copy_(state["trajectories"])
        _set_rng_state(state["rng"])


# -- a Trainer's runs, one after the other ---------------------------------------------------


class MarlTraining:
    """The training phase of runs whose sides BenchMARL trains: `members` [(cell index,
    seed)] in a Trainer's run order (`Trainer.members`), `cells` the Trainer's
    RunConfigs, trained one after the other (`advance`: one iteration). `records` gains
    the lockstep trainer's training rows as episodes end, `losses` one entry per side
    and iteration (`Trainer.losses`' form, with the loss's name)."""

    def __init__(self, cells: Sequence[RunConfig], members: Sequence[tuple[int, int]]) -> None:
        self.cells = list(cells)
        self.members = list(members)
        self.K = len(self.members)
        self.records: list[dict] = []
        self.losses: list[dict] = []
        self.actors: list[dict[str, dict]] = []
        """The trained actors of the runs done, {side: actor}, in the run order."""
        self.frames: list[int] = []
        """The env steps each run done trained for."""
        self.done_count = np.zeros(self.K, dtype=np.int64)
        self.current: MemberTraining | None = None

    def run_of(self, k: int) -> RunConfig:
        cell, seed = self.members[k]
        return dataclasses.replace(self.cells[cell], seeds=(seed,))

    @property
    def k(self) -> int:
        """The run in training (K when all are done)."""
        return len(self.actors)

    def finished(self) -> bool:
        return self.k >= self.K

    def budget(self) -> int:
        """The env steps all runs train for (the budgets rounded up to whole iterations)."""
        total = 0
        for k in range(self.K):
            run = self.run_of(k)
            algorithm = algorithm_config(run)
            with tempfile.TemporaryDirectory() as folder:
                total += experiment_config(run, folder, algorithm.on_policy()).max_n_frames
        return total

    def _record(self, columns: dict) -> None:
        k = self.k
        cell, seed = self.members[k]
        self.records.append(
            {
                "run": k,
                "cell": cell,
                "seed": seed,
                "phase": "train",
                "episode": int(self.done_count[k]),
                **columns,
                "epsilon": self.current.epsilon(),
            }
        )
        self.done_count[k] += 1

    def _start(self) -> MemberTraining:
        if self.current is None:
            self.current = MemberTraining(self.run_of(self.k), self._record)
        return self.current

    def advance(self) -> bool:
        """One iteration of the run in training (its experiment built at its first);
        False once every run is trained."""
        if self.finished():
            return False
        with quiet():
            member = self._start()
            member.iteration()
        k = self.k
        for group, losses in member.losses.items():
            for name, value in losses.items():
                row: list[float | None] = [None] * self.K
                row[k] = value
                self.losses.append(
                    {"side": group, "env_step": member.frames, "loss": row, "name": name}
                )
        if member.finished():
            self.actors.append(member.actors())
            self.frames.append(member.frames)
            member.close()
            self.current = None
        return True

    def frames_done(self) -> int:
        return sum(self.frames) + (0 if self.current is None else self.current.frames)

    def policy_state(self) -> dict[str, dict]:
        """The trained sides' actors, {side: `learn.actor`'s form, one actor per run}."""
        if not self.finished():
            raise ValueError("the runs have not finished their training")
        sides = list(self.actors[0]) if self.actors else []
        return {
            side: {"format": ACTOR_FORMAT, "actors": [a[side] for a in self.actors]}
            for side in sides
        }

    def close(self) -> None:
        if self.current is not None:
            self.current.close()
            self.current = None

    def state_dict(self) -> dict:
        return {
            "members": [list(m) for m in self.members],
            "records": list(self.records),
            "losses": list(self.losses),
            "actors": list(self.actors),
            "frames": list(self.frames),
            "done_count": self.done_count.copy(),
            "current": None if self.current is None else self.current.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        if [tuple(m) for m in state["members"]] != [tuple(m) for m in self.members]:
            raise ValueError("checkpoint was written for other runs")
        self.close()
        self.records = list(state["records"])
        self.losses = list(state["losses"])
        self.actors = list(state["actors"])
        self.frames = list(state["frames"])
        self.done_count = state["done_count"].copy()
        if state["current"] is not None:
            with quiet():
                self._start().load_state_dict(state["current"])
