"""BenchMARL's algorithms on the native TorchRL env (docs/marl.md).

`task(learn="pursuer", opponent=None, **fields)` is a BenchMARL task over
`crs_mujoco.torchrl_env` (the `EnvConfig` fields as keywords): the learning groups, each
with its observations, action masks and rewards, the global state for the mixers and
centralised critics, and the episodes' outcomes in the logs. `experiment(task, "mappo")`
builds BenchMARL's `Experiment` with BenchMARL's default hyperparameters, logging to CSV
files offline; `experiment(task, {"pursuer": "mappo", "evader": "ippo"})` gives each
group an algorithm of its own (BenchMARL's `EnsembleAlgorithmConfig`).

BenchMARL needs torchrl < 0.12 and the package's `test` extra has 0.15, so this module
runs in an env of its own (`.venv-benchmarl`, `bash scripts/setup_benchmarl.sh`, the
`benchmarl` extra); importing `crs_mujoco` never imports it, nor BenchMARL.

What is logged (CSV files under `<save_folder>/<name>/<name>/scalars/`, "/" written "_"):

| key                                            | what                                         |
|------------------------------------------------|----------------------------------------------|
| `collection/<group>/reward/episode_reward_*`   | BenchMARL's: the group's return (mean over its agents) of the episodes that ended in the batch |
| `eval/<group>/reward/episode_reward_*`         | the same over the evaluation episodes        |
| `collection/episode/*`, `eval/episode/*`       | this module's: `count` (episodes ended), `success_rate`, `evader_exit_rate`, `steps_mean` |
| `train/<group>/*`                              | BenchMARL's: the group's losses              |
| `collection/reward/episode_reward_*`, `eval/reward/episode_reward_*` | BenchMARL's headline: the mean over the groups, which means nothing in a game between them |
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

try:
    import benchmarl  # noqa: F401  (the error below names what is missing)
except ModuleNotFoundError as _err:
    if _err.name != "benchmarl":
        raise
    raise ImportError(
        "crs_mujoco.benchmarl needs BenchMARL, which needs torchrl < 0.12: install it into an "
        "env of its own (bash scripts/setup_benchmarl.sh, or pip install "
        "'crs-mujoco[benchmarl]' in a fresh virtualenv; docs/marl.md)"
    ) from None

import torch
from benchmarl.algorithms import (
    EnsembleAlgorithmConfig,
    IppoConfig,
    IqlConfig,
    MappoConfig,
    MasacConfig,
    QmixConfig,
    VdnConfig,
)
from benchmarl.algorithms.common import AlgorithmConfig
from benchmarl.environments import TaskClass
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.experiment.callback import Callback
from benchmarl.models import MlpConfig
from benchmarl.models.common import ModelConfig
from tensordict import TensorDictBase
from torchrl.data import Composite
from torchrl.envs import EnvBase

from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.sides import SIDES
from crs_mujoco.sim.torchrl import PursuitTorchEnv, fixed_side, torchrl_env

ALGORITHMS: dict[str, type[AlgorithmConfig]] = {
    "mappo": MappoConfig,
    "ippo": IppoConfig,
    "qmix": QmixConfig,
    "vdn": VdnConfig,
    "iql": IqlConfig,
    "masac": MasacConfig,
}
"""The algorithms by name, each from BenchMARL's default config (its yaml file)."""
ON_POLICY = tuple(name for name, cls in ALGORITHMS.items() if cls.on_policy())
OFF_POLICY = tuple(name for name, cls in ALGORITHMS.items() if not cls.on_policy())
LEARN = ("pursuer", "evader", "both")
"""Who learns: one side (the other is played inside the env by `opponent`) or both."""
ENV_NAME = "crs_mujoco"
TASK_NAME = "pursuit"
OUTCOME_KEYS = ("count", "success_rate", "evader_exit_rate", "steps_mean")
"""`collection/episode/<key>` and `eval/episode/<key>`: the episodes that ended."""


# -- the task -----------------------------------------------------------------------------


class PursuitTask(TaskClass):
    """The pursuit game as a BenchMARL task. `config` holds `learn`, `opponent` (the fixed
    side's policy, None when both learn) and `fields` (the `EnvConfig` fields); build it
    with `task(...)`, which checks them."""

    def __init__(self, name: str = TASK_NAME, config: dict[str, Any] | None = None) -> None:
        super().__init__(name=name, config=config)

    @property
    def fixed(self) -> dict[str, Any]:
        """torchrl_env's `fixed`: the side played inside the env and its policy."""
        learn, opponent = self.config["learn"], self.config["opponent"]
        if learn == "both":
            return {}
        return {next(s for s in SIDES if s != learn): opponent}

    def env(self, num_envs: int, device: Any = "cpu", seed: int | None = None) -> PursuitTorchEnv:
        """The TorchRL env of this task with `num_envs` envs (seeded if `seed` is given)."""
        env = torchrl_env(
            num_envs=num_envs,
            device=device,
            fixed=self.fixed,
            **copy.deepcopy(self.config["fields"]),
        )
        if seed is not None:
            env.set_seed(seed)
        return env

    def get_env_fun(
        self, num_envs: int, continuous_actions: bool, seed: int | None, device: Any
    ) -> Callable[[], EnvBase]:
        if continuous_actions:
            raise ValueError(
                "continuous_actions=True is invalid: the pursuit game's moves are discrete "
                "(9 pursuer / 13 evader moves)"
            )
        return lambda: self.env(num_envs, device, seed)

    def supports_continuous_actions(self) -> bool:
        return False

    def supports_discrete_actions(self) -> bool:
        return True

    def max_steps(self, env: EnvBase) -> int:
        """The episode cap: an evaluation rollout of this many steps ends every episode."""
        return int(_base(env).config.max_steps)

    def has_render(self, env: EnvBase) -> bool:
        return False  # videos come from the package's renderer (docs/videos.md)

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return dict(_base(env).group_map)

    def _group_entry(self, env: EnvBase, entry: str) -> Composite:
        spec = env.full_observation_spec_unbatched
        groups = self.group_map(env)
        return Composite(
            {
                group: Composite({entry: spec[group, entry].clone()}, shape=spec[group].shape)
                for group in groups
            }
        )

    def observation_spec(self, env: EnvBase) -> Composite:
        return self._group_entry(env, "observation")

    def action_mask_spec(self, env: EnvBase) -> Composite:
        return self._group_entry(env, "action_mask")

    def info_spec(self, env: EnvBase) -> Composite:
        return self._group_entry(env, "info")

    def state_spec(self, env: EnvBase) -> Composite:
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched.clone()

    @staticmethod
    def env_name() -> str:
        return ENV_NAME

    @staticmethod
    def log_info(batch: TensorDictBase) -> dict[str, float]:
        """`collection/episode/*` from the episodes that ended in the collected batch."""
        return outcomes(batch.get(("next", "done")), batch.get(("next", "episode")), "collection")


def _base(env: EnvBase) -> PursuitTorchEnv:
    """The `PursuitTorchEnv` under BenchMARL's transforms."""
    while not isinstance(env, PursuitTorchEnv):
        env = env.base_env
    return env


def task(
    learn: str = "pursuer", opponent: str | os.PathLike | None = None, **fields: Any
) -> PursuitTask:
    """The BenchMARL task of the pursuit game of `EnvConfig(**fields)`.

    learn: 'pursuer' (the default: the pursuers learn, the evaders are played inside the
    env by `opponent`), 'evader', or 'both' (two groups, each trained by its algorithm).
    opponent: the fixed side's policy, 'rule' (the default), 'random' or the path of a
    run's policy.pt; None when both learn. The number of envs is the experiment's
    (`experiment_config(num_envs=...)`)."""
    if learn not in LEARN:
        raise ValueError(f"learn={learn!r} is invalid: expected one of {LEARN}")
    if learn == "both":
        if opponent is not None:
            raise ValueError(
                f"opponent={opponent!r} with learn='both' is invalid: no side is fixed, "
                "leave opponent out"
            )
    else:
        opponent = "rule" if opponent is None else opponent
        if isinstance(opponent, os.PathLike):
            opponent = os.fspath(opponent)
    known = [f.name for f in dataclasses.fields(EnvConfig)]
    unknown = [k for k in fields if k not in known]
    if unknown:
        raise TypeError(
            f"task() got unknown keyword argument(s) {unknown}; allowed: learn, opponent and "
            f"the EnvConfig fields {known}"
        )
    config = EnvConfig(**fields)  # its checks of the values, without building a model
    out = PursuitTask(config={"learn": learn, "opponent": opponent, "fields": dict(fields)})
    for side, policy in out.fixed.items():
        fixed_side(side, policy, config)  # the env's check of the opponent
    return out


def outcomes(done: torch.Tensor, episode: TensorDictBase, prefix: str) -> dict[str, float]:
    """`<prefix>/episode/<key>` of the episodes that ended where `done` (the env's root
    done, any batch shape ending in 1) holds; only the count when none ended."""
    ended = done.reshape(-1).bool()
    count = int(ended.sum())
    out = {f"{prefix}/episode/count": float(count)}
    if count:
        pick = {k: episode.get(k).reshape(-1)[ended].float() for k in episode.keys()}
        out[f"{prefix}/episode/success_rate"] = pick["success"].mean().item()
        out[f"{prefix}/episode/evader_exit_rate"] = pick["evader_exit"].mean().item()
        out[f"{prefix}/episode/steps_mean"] = pick["steps"].mean().item()
    return out


class EpisodeOutcomes(Callback):
    """Logs `eval/episode/*` from BenchMARL's evaluation rollouts (one episode per env,
    cut by BenchMARL at its first done)."""

    def on_evaluation_end(self, rollouts: list[TensorDictBase]) -> None:
        dones = torch.stack([r.get(("next", "done"))[-1] for r in rollouts])
        episode = torch.stack([r.get(("next", "episode"))[-1] for r in rollouts])
        self.experiment.logger.log(
            outcomes(dones, episode, "eval"), step=self.experiment.n_iters_performed
        )


# -- algorithms and experiments -----------------------------------------------------------


def algorithm_config(spec: str | AlgorithmConfig | Mapping[str, Any]) -> AlgorithmConfig:
    """A BenchMARL algorithm config: a name of `ALGORITHMS` (BenchMARL's default config),
    a config as is, or {group: name or config}, one algorithm per group (BenchMARL's
    `EnsembleAlgorithmConfig`: all on-policy or all off-policy, one collection loop)."""
    if isinstance(spec, AlgorithmConfig):
        return spec
    if isinstance(spec, str):
        if spec not in ALGORITHMS:
            raise ValueError(f"algorithm={spec!r} is invalid: expected one of {tuple(ALGORITHMS)}")
        return ALGORITHMS[spec].get_from_yaml()
    if isinstance(spec, Mapping):
        bad = [g for g in spec if g not in SIDES]
        if bad:
            raise ValueError(f"algorithm has unknown group(s) {bad}: the groups are {list(SIDES)}")
        configs = {group: algorithm_config(value) for group, value in spec.items()}
        if len({c.on_policy() for c in configs.values()}) > 1:
            raise ValueError(
                f"algorithm={dict(spec)!r} is invalid: BenchMARL's one collection loop needs "
                f"the groups' algorithms all on-policy {ON_POLICY} or all off-policy {OFF_POLICY}"
            )
        return EnsembleAlgorithmConfig(algorithm_configs_map=configs)
    raise TypeError(
        f"algorithm={spec!r} is invalid: expected a name of {tuple(ALGORITHMS)}, an "
        "AlgorithmConfig or a dict {group: algorithm}"
    )


def experiment_config(num_envs: int | None = None, **overrides: Any) -> ExperimentConfig:
    """BenchMARL's default `ExperimentConfig` (its yaml file) with CSV logs only (no
    network here for wandb) and `overrides` (its fields). num_envs sets both
    `on_policy_n_envs_per_worker` and `off_policy_n_envs_per_worker`. Frames are env steps
    (one step of one env, all its agents); a batch's frames must be a multiple of its
    number of envs, so that every iteration collects exactly what it says."""
    config = ExperimentConfig.get_from_yaml()
    fields = {f.name for f in dataclasses.fields(ExperimentConfig)}
    unknown = sorted(k for k in overrides if k not in fields)
    if unknown:
        raise TypeError(
            f"experiment_config() got unknown field(s) {unknown}; allowed: num_envs and the "
            "ExperimentConfig fields"
        )
    config.loggers = ["csv"]
    config.render = False
    if num_envs is not None:
        if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r} is invalid: expected a positive integer")
        config.on_policy_n_envs_per_worker = config.off_policy_n_envs_per_worker = num_envs
    for key, value in overrides.items():
        setattr(config, key, value)
    for kind in ("on_policy", "off_policy"):
        frames = getattr(config, f"{kind}_collected_frames_per_batch")
        envs = getattr(config, f"{kind}_n_envs_per_worker")
        if frames % envs:
            raise ValueError(
                f"{kind}_collected_frames_per_batch={frames} is invalid with {envs} envs: "
                "expected a multiple of the number of envs"
            )
    return config


def experiment(
    task: PursuitTask,
    algorithm: str | AlgorithmConfig | Mapping[str, Any],
    *,
    config: ExperimentConfig | None = None,
    seed: int = 0,
    model: ModelConfig | None = None,
    critic_model: ModelConfig | None = None,
    callbacks: list[Callback] | tuple[Callback, ...] = (),
) -> Experiment:
    """BenchMARL's `Experiment` of `task` under `algorithm` (a name, a config, or one per
    group), `config` (default: `experiment_config()`; its save_folder is made if missing),
    BenchMARL's default MLP for the policy and the critic unless given, and
    `EpisodeOutcomes` before `callbacks`."""
    if not isinstance(task, PursuitTask):
        raise TypeError(f"task={task!r} is invalid: expected a crs_mujoco.benchmarl.task(...)")
    algo = algorithm_config(algorithm)
    if isinstance(algo, EnsembleAlgorithmConfig):
        groups = set(SIDES) if task.config["learn"] == "both" else {task.config["learn"]}
        if set(algo.algorithm_configs_map) != groups:
            raise ValueError(
                f"algorithm names the groups {sorted(algo.algorithm_configs_map)}, the task "
                f"has {sorted(groups)} (learn={task.config['learn']!r})"
            )
    config = config if config is not None else experiment_config()
    if config.save_folder is not None:  # BenchMARL makes only the experiment's own folder
        Path(config.save_folder).mkdir(parents=True, exist_ok=True)
    out = Experiment(
        task=task,
        algorithm_config=algo,
        model_config=model if model is not None else MlpConfig.get_from_yaml(),
        critic_model_config=critic_model,
        seed=seed,
        config=config,
        callbacks=[EpisodeOutcomes(), *callbacks],
    )
    share_ensemble_losses(out)
    return out


def share_ensemble_losses(experiment: Experiment) -> None:
    """Make each algorithm of an `EnsembleAlgorithm` use the experiment's loss of its group.

    In BenchMARL 1.5.2 an ensemble builds each group's loss through the ensemble, but
    MAPPO's and IPPO's `process_batch` (which computes the advantages with the critic)
    asks the group's own algorithm, which builds a second loss of its own on its first
    call: an actor and a critic that no optimiser updates. So an ensemble's PPO groups
    would learn from the advantages of an untrained critic (and a resumed run, building
    that second loss at another point of the random streams, would not continue exactly).
    This hands each algorithm the experiment's loss and target updater of its group."""
    ensemble = experiment.algorithm
    if not hasattr(ensemble, "algorithms_map"):
        return
    for group, algorithm in ensemble.algorithms_map.items():
        algorithm._losses_and_updaters[group] = ensemble.get_loss_and_updater(group)


def scalars(experiment: Experiment) -> dict[str, list[tuple[int, float]]]:
    """The CSV logs of `experiment`: {file stem (the key, "/" written "_"): [(iteration,
    value)]}."""
    folder = Path(experiment.folder_name) / experiment.name / "scalars"
    out = {}
    for path in sorted(folder.glob("*.csv")):
        with path.open(newline="") as f:
            out[path.stem] = [(int(step), float(value)) for step, value in csv.reader(f)]
    return out


# -- the trained actor as plain data ------------------------------------------------------

ACTIVATION_CLASSES: dict[type, str] = {
    torch.nn.Tanh: "tanh",
    torch.nn.ReLU: "relu",
    torch.nn.ELU: "elu",
    torch.nn.GELU: "gelu",
    torch.nn.SiLU: "silu",
    torch.nn.Sigmoid: "sigmoid",
    torch.nn.Softplus: "softplus",
    torch.nn.LeakyReLU: "leaky_relu",
    torch.nn.Identity: "identity",
}
"""The torch.nn activations an exported actor may use, by their names in `learn.actor`
(`learn.actor.ACTIVATIONS`, the same names)."""


def actor_state(experiment: Experiment, group: str) -> dict[str, Any]:
    """The policy network of `group` in `experiment` as `learn.actor`'s plain data (its
    layers' weights and biases, copied to the CPU, and its activation): what a run's
    `policy.pt` stores, played without BenchMARL (`learn.actor.ActorLearner`).

    Only BenchMARL's MLP on the agents' own observations can be written so (its default
    model; its networks read `(group, "observation")`): any other model, a layer class
    other than `torch.nn.Linear`, a norm layer or activation arguments are a ValueError."""
    from benchmarl.models.mlp import Mlp

    model_config = experiment.model_config
    if not isinstance(model_config, MlpConfig):
        raise ValueError(
            f"the policy model is {type(model_config).__name__}: only BenchMARL's MlpConfig "
            "can be stored as a policy file of this project"
        )
    problems = []
    if model_config.layer_class is not torch.nn.Linear:
        problems.append(f"layer_class {model_config.layer_class.__name__}")
    if model_config.norm_class is not None:
        problems.append(f"norm_class {model_config.norm_class.__name__}")
    if model_config.activation_kwargs:
        problems.append(f"activation_kwargs {model_config.activation_kwargs}")
    activation = ACTIVATION_CLASSES.get(model_config.activation_class)
    if activation is None:
        problems.append(f"activation_class {model_config.activation_class.__name__}")
    if problems:
        raise ValueError(
            f"the policy's MlpConfig has {', '.join(problems)}: a stored actor has torch.nn."
            f"Linear layers, no norm layers and one of the activations "
            f"{sorted(c.__name__ for c in ACTIVATION_CLASSES)} at its default arguments"
        )
    policy = experiment.algorithm.get_policy_for_loss(group)
    models = [m for m in policy.modules() if isinstance(m, Mlp)]
    if len(models) != 1:
        raise ValueError(f"the {group} policy has {len(models)} MLP models: expected one")
    model = models[0]
    if list(model.in_keys) != [(group, "observation")] or not model.input_has_agent_dim:
        raise ValueError(
            f"the {group} policy reads {list(model.in_keys)}: a stored actor reads the "
            f"agents' own observations, [({group!r}, 'observation')]"
        )
    if model.centralised:
        raise ValueError(f"the {group} policy is centralised: a stored actor is not")
    params = model.mlp.params
    layers = sorted({int(index) for index, _ in params.keys(True, True)})
    weights, biases = [], []
    for index in layers:
        w = params.get((str(index), "weight")).detach().to("cpu", torch.float32).clone()
        b = params.get((str(index), "bias")).detach().to("cpu", torch.float32).clone()
        if model.share_params:  # (out, in): one row for every agent
            w, b = w[None], b[None]
        weights.append(w.contiguous())
        biases.append(b.contiguous())
    config = experiment.algorithm_config
    if isinstance(config, EnsembleAlgorithmConfig):
        config = config.algorithm_configs_map[group]
    algorithm = type(config).__name__.removesuffix("Config").lower()
    return {"algorithm": algorithm, "activation": activation, "weights": weights, "biases": biases}


__all__ = [
    "ALGORITHMS",
    "LEARN",
    "OFF_POLICY",
    "ON_POLICY",
    "OUTCOME_KEYS",
    "EpisodeOutcomes",
    "PursuitTask",
    "actor_state",
    "algorithm_config",
    "experiment",
    "experiment_config",
    "outcomes",
    "scalars",
    "share_ensemble_losses",
    "task",
]
