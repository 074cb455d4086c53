"""BenchMARL on the native TorchRL env (docs/marl.md).

BenchMARL 1.5.2 needs torchrl < 0.12 and the main env has 0.15, so these tests run in an
env of their own, `.venv-benchmarl` (scripts/setup_benchmarl.sh, the `benchmarl` extra);
scripts/test.sh runs this file there after the main suite. There (or wherever
CRS_BENCHMARL_REQUIRED=1) a missing benchmarl is an import error that fails the run; in
any other env the module is skipped, saying why.
"""

from __future__ import annotations

import importlib.metadata
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parent.parent
REQUIRED = (
    os.environ.get("CRS_BENCHMARL_REQUIRED") == "1" or Path(sys.prefix).name == ".venv-benchmarl"
)
if REQUIRED:
    import benchmarl
else:
    benchmarl = pytest.importorskip(
        "benchmarl",
        reason="benchmarl is not installed in this env: these tests run in .venv-benchmarl "
        "(bash scripts/test.sh runs them there; docs/marl.md)",
    )


def _pins() -> dict[str, str]:
    extra = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"
    ]["benchmarl"]
    pins = {}
    for requirement in extra:
        name, _, version = requirement.partition("==")
        assert version, f"the benchmarl extra pins every package exactly: {requirement!r}"
        pins[name] = version
    return pins


def test_the_env_has_the_extras_pins():
    pins = _pins()
    assert set(pins) == {"benchmarl", "torchrl", "tensordict", "torch"}
    installed = {name: importlib.metadata.version(name) for name in pins}
    # a local build tag (torch's "+cu128") is the same release
    assert {name: v.partition("+")[0] for name, v in installed.items()} == pins
    assert benchmarl.__version__ == pins["benchmarl"]


def test_torchrls_cpp_extension_loads_with_this_torch():
    """torchrl's C++ extension (prioritized replay buffers) is built against one torch; under
    another (torch 2.16) it fails to import (an undefined symbol) while `import torchrl`
    succeeds, and a prioritized replay buffer raises a RuntimeError."""
    import torchrl._torchrl  # noqa: F401  (an ImportError here is the failure)
    from torchrl.data import LazyTensorStorage, PrioritizedReplayBuffer

    buffer = PrioritizedReplayBuffer(alpha=0.7, beta=0.5, storage=LazyTensorStorage(8))
    buffer.extend(torch.arange(8.0))
    assert buffer.sample(4).shape == (4,)


def test_benchmarls_algorithms_import():
    from benchmarl.algorithms import (
        EnsembleAlgorithmConfig,
        IppoConfig,
        IqlConfig,
        MappoConfig,
        MasacConfig,
        QmixConfig,
        VdnConfig,
    )
    from benchmarl.experiment import Experiment, ExperimentConfig

    for config in (MappoConfig, IppoConfig, QmixConfig, VdnConfig, IqlConfig, MasacConfig):
        assert config.supports_discrete_actions(), config
    assert EnsembleAlgorithmConfig and Experiment
    assert ExperimentConfig.get_from_yaml().max_n_frames > 0


# -- the task and the algorithms ------------------------------------------------------------

from benchmarl.experiment.callback import Callback  # noqa: E402
from tensordict import TensorDict  # noqa: E402

import crs_mujoco.benchmarl as cb  # noqa: E402  (after the import check above)

TINY = {
    "arena_size": (12, 12),
    "max_steps": 30,
    "boundary": "wall",
    "pursuer_mask": "halfplane",
    "evader_mask": "halfplane",
    "invalid_moves": "error",  # a masked move anywhere fails the run
}
"""A walled 12 x 12 arena with half-plane masks (moves are masked often), 30-step episodes."""
NUM_ENVS, FRAMES, ITERS = 8, 240, 2
"""8 envs, 240 frames (30 steps of each env) a batch, 2 iterations."""


def tiny_config(folder: Path, **overrides):
    return cb.experiment_config(
        num_envs=NUM_ENVS,
        max_n_frames=FRAMES * ITERS,
        on_policy_collected_frames_per_batch=FRAMES,
        off_policy_collected_frames_per_batch=FRAMES,
        on_policy_n_minibatch_iters=2,
        on_policy_minibatch_size=120,
        off_policy_n_optimizer_steps=4,
        off_policy_train_batch_size=64,
        evaluation_interval=FRAMES,
        evaluation_episodes=4,
        create_json=False,
        save_folder=str(folder),
        **overrides,
    )


class Watch(Callback):
    """Records what each collected batch held: its shape, and per group how many moves
    the masks forbade and how many forbidden moves were picked."""

    def __init__(self):
        super().__init__()
        self.shapes, self.masked, self.picked_masked = [], {}, {}

    def on_batch_collected(self, batch):
        self.shapes.append(tuple(batch.batch_size))
        for group in self.experiment.group_map:
            mask = batch.get((group, "action_mask"))
            action = batch.get((group, "action"))
            allowed = mask.gather(-1, action.unsqueeze(-1)).squeeze(-1)
            self.masked[group] = self.masked.get(group, 0) + int((~mask).sum())
            self.picked_masked[group] = self.picked_masked.get(group, 0) + int((~allowed).sum())


def parameters(experiment, group):
    return torch.cat(
        [
            p.detach().flatten().clone()
            for p in experiment.algorithm.get_policy_for_loss(group).parameters()
        ]
    )


def run(tmp_path, task, algorithm, **overrides):
    watch = Watch()
    experiment = cb.experiment(
        task, algorithm, config=tiny_config(tmp_path, **overrides), callbacks=[watch]
    )
    before = {g: parameters(experiment, g) for g in experiment.group_map}
    experiment.run()
    changed = {g: not torch.equal(before[g], parameters(experiment, g)) for g in before}
    return experiment, watch, changed, cb.scalars(experiment)


def assert_logged(logs, groups):
    for group in groups:
        for stage in ("collection", "eval"):
            rewards = logs[f"{stage}_{group}_reward_episode_reward_mean"]
            assert [step for step, _ in rewards] == list(range(ITERS)), (stage, group)
            assert all(value == value for _, value in rewards)  # not NaN
    for stage in ("collection", "eval"):
        counts = logs[f"{stage}_episode_count"]
        assert [step for step, _ in counts] == list(range(ITERS))
        assert all(n > 0 for _, n in counts), stage
        rates = logs[f"{stage}_episode_success_rate"]
        assert len(rates) == ITERS and all(0.0 <= r <= 1.0 for _, r in rates), stage


@pytest.mark.parametrize("algorithm", list(cb.ALGORITHMS))
def test_each_algorithm_trains_the_pursuers_against_the_rule_evader(tmp_path, algorithm):
    experiment, watch, changed, logs = run(tmp_path, cb.task(**TINY), algorithm)
    assert experiment.group_map == {"pursuer": ["pursuer_0", "pursuer_1"]}
    assert experiment.continuous_actions is False  # MASAC runs in its discrete form
    if algorithm == "masac":
        assert type(experiment.losses["pursuer"]).__name__ == "DiscreteSACLoss"
    assert experiment.n_iters_performed == ITERS and experiment.total_frames == FRAMES * ITERS
    # a frame is one env step: each batch is NUM_ENVS envs x FRAMES / NUM_ENVS steps
    assert watch.shapes == [(NUM_ENVS, FRAMES // NUM_ENVS)] * ITERS
    assert changed == {"pursuer": True}
    assert_logged(logs, ["pursuer"])
    assert not any(key.startswith(("collection_evader", "eval_evader")) for key in logs)
    # the masks forbade moves, and none was picked (invalid_moves="error" would also raise)
    assert watch.masked["pursuer"] > 0
    assert watch.picked_masked == {"pursuer": 0}
    assert any(key.startswith("train_pursuer_loss") for key in logs), sorted(logs)


def test_the_evaders_learn_against_the_rule_pursuers(tmp_path):
    experiment, watch, changed, logs = run(tmp_path, cb.task(learn="evader", **TINY), "ippo")
    assert list(experiment.group_map) == ["evader"]
    assert changed == {"evader": True}
    assert_logged(logs, ["evader"])
    assert watch.masked["evader"] > 0 and watch.picked_masked == {"evader": 0}


@pytest.mark.parametrize(
    "algorithm",
    [{"pursuer": "mappo", "evader": "ippo"}, {"pursuer": "qmix", "evader": "iql"}, "mappo"],
    ids=["mappo+ippo", "qmix+iql", "mappo-both"],
)
def test_both_sides_learn_at_once(tmp_path, algorithm):
    experiment, watch, changed, logs = run(tmp_path, cb.task(learn="both", **TINY), algorithm)
    assert list(experiment.group_map) == ["pursuer", "evader"]
    assert changed == {"pursuer": True, "evader": True}
    assert_logged(logs, ["pursuer", "evader"])
    for group in ("pursuer", "evader"):
        assert any(key.startswith(f"train_{group}_loss") for key in logs), group
        assert watch.masked[group] > 0
    assert watch.picked_masked == {"pursuer": 0, "evader": 0}
    if isinstance(algorithm, dict):  # each group got its own algorithm
        kinds = {g: type(a).__name__ for g, a in experiment.algorithm.algorithms_map.items()}
        assert kinds == {g: name.capitalize() for g, name in algorithm.items()}
    losses = experiment.losses
    if algorithm == {"pursuer": "mappo", "evader": "ippo"}:
        # MAPPO's critic is centralised (the global state), IPPO's reads the agent's own
        assert losses["pursuer"].critic_network.in_keys == ["state"]
        assert losses["evader"].critic_network.in_keys == [("evader", "observation")]
    if algorithm == {"pursuer": "qmix", "evader": "iql"}:
        assert type(losses["pursuer"]).__name__ == "QMixerLoss"
        assert type(losses["evader"]).__name__ == "DQNLoss"


def test_physical_dynamics_the_channel_and_heterogeneous_teams_train(tmp_path):
    fields = {
        **TINY,
        "dynamics": "physical",
        "n_pursuers": 3,
        "n_evaders": 2,
        "rc": (6.0, 8.0, 10.0),
        "tau_dist": "uniform",
        "tau_max": 5,
        "packet_loss": 0.2,
    }
    experiment, watch, changed, logs = run(
        tmp_path / "new", cb.task(learn="both", **fields), "mappo"
    )
    assert experiment.group_map == {
        "pursuer": ["pursuer_0", "pursuer_1", "pursuer_2"],
        "evader": ["evader_0", "evader_1"],
    }
    assert changed == {"pursuer": True, "evader": True}
    assert_logged(logs, ["pursuer", "evader"])
    assert watch.picked_masked == {"pursuer": 0, "evader": 0}


@pytest.mark.skipif(not torch.cuda.is_available(), reason="torch sees no CUDA device")
def test_an_experiment_runs_on_cuda(tmp_path):
    config = tiny_config(
        tmp_path, sampling_device="cuda", train_device="cuda", buffer_device="cuda"
    )
    experiment = cb.experiment(cb.task(**TINY), "mappo", config=config)
    experiment.run()
    assert experiment.test_env.device.type == "cuda"
    assert cb.scalars(experiment)["eval_episode_count"][-1][1] > 0


def test_the_state_reaches_the_mixer_and_the_centralised_critic(tmp_path):
    task = cb.task(**TINY)
    env = task.env(num_envs=2)
    assert list(task.state_spec(env).keys()) == ["state"]
    assert task.state_spec(env)["state"].shape == env.full_observation_spec_unbatched["state"].shape
    assert set(task.action_mask_spec(env)["pursuer"].keys()) == {"action_mask"}
    assert set(task.observation_spec(env)["pursuer"].keys()) == {"observation"}
    experiment = cb.experiment(task, "qmix", config=tiny_config(tmp_path))
    mixer = experiment.losses["pursuer"].mixer_network
    assert "state" in mixer.in_keys, mixer.in_keys
    experiment.close()


@pytest.mark.parametrize("algorithm", list(cb.ALGORITHMS))
def test_how_each_algorithm_applies_the_masks(tmp_path, algorithm):
    """What docs/marl.md says of each algorithm's masks, read off the policies BenchMARL
    builds: the Q-learners take the argmax over the allowed moves and explore uniformly
    over them; MAPPO and IPPO sample a MaskedCategorical whose forbidden moves have
    probability 0; MASAC's forbidden logits are -18 (not -inf: its discrete loss takes
    p log p over every move), so a forbidden move keeps a probability of about e^-18
    relative to the allowed ones."""
    from torchrl.modules import EGreedyModule, MaskedCategorical, QValueModule

    experiment = cb.experiment(cb.task(**TINY), algorithm, config=tiny_config(tmp_path))
    td = experiment.test_env.reset()
    mask = td.get(("pursuer", "action_mask"))
    assert (~mask).any()
    if algorithm in ("qmix", "vdn", "iql"):
        modules = list(experiment.group_policies["pursuer"].modules())
        qvalue = [m for m in modules if isinstance(m, QValueModule)]
        explore = [m for m in modules if isinstance(m, EGreedyModule)]
        assert [m.action_mask_key for m in qvalue + explore] == [("pursuer", "action_mask")] * 2
    else:
        dist = experiment.algorithm.get_policy_for_loss("pursuer").get_dist(td)
        assert isinstance(dist, MaskedCategorical)
        forbidden = dist.probs[~mask]
        if algorithm == "masac":
            assert dist.neg_inf == -18.0
            assert (forbidden > 0).all() and (forbidden < 1e-6).all()
        else:
            assert dist.neg_inf == float("-inf")
            assert (forbidden == 0).all()
    experiment.close()


def test_outcomes_count_only_the_episodes_that_ended():
    done = torch.tensor([[[False], [True], [False]], [[True], [False], [True]]])  # (2, 3, 1)
    episode = TensorDict(
        {
            "success": torch.tensor([[[1], [1], [0]], [[0], [0], [1]]]).bool(),
            "evader_exit": torch.tensor([[[0], [0], [0]], [[1], [1], [0]]]).bool(),
            "steps": torch.tensor([[[9], [4], [9]], [[30], [9], [12]]]),
            "outcome": torch.zeros(2, 3, 1, dtype=torch.int64),
        },
        batch_size=(2, 3),
    )
    out = cb.outcomes(done, episode, "collection")
    assert out == {
        "collection/episode/count": 3.0,
        "collection/episode/success_rate": pytest.approx(2 / 3),
        "collection/episode/evader_exit_rate": pytest.approx(1 / 3),
        "collection/episode/steps_mean": pytest.approx((4 + 30 + 12) / 3),
    }
    assert cb.outcomes(torch.zeros(2, 3, 1, dtype=torch.bool), episode, "eval") == {
        "eval/episode/count": 0.0
    }


def test_bad_arguments_are_refused_naming_them(tmp_path):
    with pytest.raises(ValueError, match=r"learn='hunter' is invalid: expected one of"):
        cb.task(learn="hunter")
    with pytest.raises(ValueError, match=r"opponent='rule' with learn='both' is invalid"):
        cb.task(learn="both", opponent="rule")
    with pytest.raises(TypeError, match=r"task\(\) got unknown keyword argument\(s\) \['arena'\]"):
        cb.task(arena=(10, 10))
    with pytest.raises(ValueError, match="max_steps"):
        cb.task(max_steps=0)
    with pytest.raises(ValueError, match=r"fixed\['evader'\]='greedy' is invalid"):
        cb.task(opponent="greedy")
    with pytest.raises(ValueError, match=r"fixed\['pursuer'\]=.*there is no such file"):
        cb.task(learn="evader", opponent=tmp_path / "policy.pt")
    with pytest.raises(ValueError, match=r"algorithm='ppo' is invalid: expected one of"):
        cb.algorithm_config("ppo")
    with pytest.raises(ValueError, match="all on-policy .* or all off-policy"):
        cb.algorithm_config({"pursuer": "mappo", "evader": "qmix"})
    with pytest.raises(ValueError, match=r"unknown group\(s\) \['hunter'\]"):
        cb.algorithm_config({"hunter": "mappo"})
    with pytest.raises(
        ValueError, match="names the groups \\['evader', 'pursuer'\\], the task has"
    ):
        cb.experiment(cb.task(**TINY), {"pursuer": "mappo", "evader": "ippo"})
    with pytest.raises(TypeError, match=r"unknown field\(s\) \['frames'\]"):
        cb.experiment_config(frames=10)
    with pytest.raises(
        ValueError, match="on_policy_collected_frames_per_batch=100 is invalid with 8"
    ):
        cb.experiment_config(num_envs=8, on_policy_collected_frames_per_batch=100)
    with pytest.raises(ValueError, match="num_envs=0 is invalid"):
        cb.experiment_config(num_envs=0)
    with pytest.raises(ValueError, match="continuous_actions=True is invalid"):
        cb.task(**TINY).get_env_fun(2, True, 0, "cpu")


def test_importing_crs_mujoco_imports_no_benchmarl_and_a_missing_one_is_named():
    code = (
        "import sys, crs_mujoco, crs_mujoco.sim.torchrl\n"
        "assert 'benchmarl' not in sys.modules, 'benchmarl imported'\n"
        "sys.modules['benchmarl'] = None  # as if it were not installed\n"
        "try:\n"
        "    import crs_mujoco.benchmarl\n"
        "except ImportError as err:\n"
        "    print(err)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    ).stdout
    assert "crs_mujoco.benchmarl needs BenchMARL" in out and "setup_benchmarl.sh" in out
