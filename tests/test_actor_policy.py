"""A BenchMARL side's policy file without BenchMARL (docs/marl.md: the harness).

What a run trained through BenchMARL stores (`learn.actor`: the actor's layers as plain
tensors) plays in this env: the Trainer's test phase, `eval --run`, cross-play, a fixed
side of the TorchRL env. These tests write such files by hand (tests/test_marl_runs.py
makes them with BenchMARL, in .venv-benchmarl). Also here: the run configurations a
BenchMARL side may be part of, its `[marl]` section, and this env's one-line refusal.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from cli_helpers import error_of

from crs_mujoco.experiments import checkpoints, presets
from crs_mujoco.experiments.grid import cell_id
from crs_mujoco.experiments.policy_side import PolicySide
from crs_mujoco.files import provenance, write_json
from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.moves import HOVER
from crs_mujoco.game.sides import SIDES
from crs_mujoco.learn.actor import ACTOR_FORMAT, ActorLearner, check_actor
from crs_mujoco.learn.config import MarlConfig
from crs_mujoco.learn.run import RunConfig
from crs_mujoco.learn.trainer import Trainer
from crs_mujoco.sim.batched import BatchedPursuit

pytestmark = pytest.mark.usefixtures("one_torch_thread")

GAME = EnvConfig(
    arena_size=(20, 20), max_steps=12, boundary="wall", pursuer_mask="halfplane",
    evader_mask="halfplane",
)  # fmt: skip
SPEC = SIDES["pursuer"]
D, N, M = SPEC.obs_dim(GAME), SPEC.count(GAME), SPEC.n_moves


def actor(seed: int, agents: int = 1, hidden=(8, 8), activation: str = "tanh") -> dict:
    g = torch.Generator().manual_seed(seed)
    sizes = [D, *hidden, M]
    return {
        "algorithm": "mappo",
        "activation": activation,
        "weights": [torch.randn(agents, o, i, generator=g) for i, o in zip(sizes, sizes[1:])],
        "biases": [torch.randn(agents, o, generator=g) for o in sizes[1:]],
    }


def reference(actor: dict, x: torch.Tensor, allowed: torch.Tensor) -> torch.Tensor:
    """torch.nn's MLP of each agent (its own row, or the shared one) and the best allowed
    move: what BenchMARL's deterministic policy computes."""
    act = {"tanh": torch.nn.Tanh(), "relu": torch.nn.ReLU()}[actor["activation"]]
    moves = []
    for i in range(x.shape[-2]):
        row = i if actor["weights"][0].shape[0] > 1 else 0
        layers = []
        for w, b in zip(actor["weights"], actor["biases"]):
            linear = torch.nn.Linear(w.shape[2], w.shape[1])
            linear.weight.data, linear.bias.data = w[row].clone(), b[row].clone()
            layers += [linear, act]
        out = torch.nn.Sequential(*layers[:-1])(x[..., i, :])
        moves.append(out.masked_fill(~allowed[..., i, :], -torch.inf).argmax(-1))
    return torch.stack(moves, -1)


def observations(seed: int, envs: int = 6):
    env = BatchedPursuit(GAME, envs)
    obs, _ = env.reset(seed=seed)
    for _ in range(3):
        obs = env.step(SPEC.rule_moves(obs), SIDES["evader"].rule_moves(obs)).obs
    return SPEC.observation(obs).astype(np.float32), SPEC.allowed(obs)


@pytest.mark.parametrize("agents", [1, N], ids=["shared", "per-agent"])
def test_the_actor_plays_the_best_allowed_move_of_its_mlp(agents):
    actors = [actor(1, agents), actor(2, agents, activation="relu")]
    learner = ActorLearner("mappo", [D, D], [N, N], M, torch.device("cpu"))
    learner.load_policy_state({"format": ACTOR_FORMAT, "actors": actors})
    vec, allowed = observations(0, envs=2)
    got = learner.act(vec, allowed, slice(0, 2), np.array([True, True]), None, np.zeros(2))
    for k in range(2):
        want = reference(actors[k], torch.from_numpy(vec[k]), torch.from_numpy(allowed[k]))
        assert got[k].tolist() == want.tolist()
        assert allowed[k][np.arange(N), got[k]].all()
    idle = learner.act(vec, allowed, slice(0, 2), np.array([True, False]), None, np.zeros(2))
    assert (idle[1] == HOVER).all() and (idle[0] == got[0]).all()  # an idle run hovers
    # one run's actor in many games (a fixed side of the TorchRL env)
    many, ok = observations(3)
    want = reference(actors[1], torch.from_numpy(many), torch.from_numpy(ok))
    assert learner.moves_of(1, many, ok).tolist() == want.tolist()


def test_actors_that_do_not_fit_are_refused_naming_what():
    good = actor(0)
    check_actor(good, D, N, M)
    bad = {
        "activation": ({**good, "activation": "swish"}, "activation 'swish' is unknown"),
        "width": (actor(0) | {"weights": [w[:, :, :2] for w in good["weights"]]}, "inputs"),
        "agents": (actor(0, agents=N + 1), f"parameters for {N + 1} agents"),
        "moves": (
            {
                **good,
                "weights": [*good["weights"][:-1], good["weights"][-1][:, :4]],
                "biases": [*good["biases"][:-1], good["biases"][-1][:, :4]],
            },
            f"4 outputs: expected one per move, {M}",
        ),  # fmt: skip
        "lists": ({**good, "biases": good["biases"][:1]}, "3 weight matrices and 1 biases"),
    }
    for data, words in bad.values():
        with pytest.raises(ValueError, match=words):
            check_actor(data, D, N, M)
        learner = ActorLearner("mappo", [D], [N], M, torch.device("cpu"))
        with pytest.raises(ValueError, match="networks do not fit"):
            learner.load_policy_state({"format": ACTOR_FORMAT, "actors": [data]})
    learner = ActorLearner("qmix", [D], [N], M, torch.device("cpu"))
    with pytest.raises(ValueError, match="not qmix actors"):
        learner.load_policy_state({"weights.0": torch.zeros(1)})  # a CRS-DQN side's
    with pytest.raises(ValueError, match="2 actors for 1 runs"):
        learner.load_policy_state({"format": ACTOR_FORMAT, "actors": [good, good]})
    with pytest.raises(ValueError, match="has no weights"):
        learner.act(*observations(0, 1), slice(0, 1), np.array([True]), None, np.zeros(1))
    with pytest.raises(RuntimeError, match="learns through BenchMARL"):
        learner.update(np.array([True]), np.zeros(1), [])


# -- a run folder written by hand, played in this env ---------------------------------------

RUN = RunConfig(
    env=GAME, pursuer_policy="mappo", evader_policy="rule", train_episodes=5, test_episodes=3,
    seeds=(0, 1), device="cpu", torch_threads=1,
)  # fmt: skip


@pytest.fixture(scope="module")
def marl_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("marl-run")
    write_json(out / "config.json", {"run": RUN.to_dict(), **provenance()})
    networks = {"pursuer": {"format": ACTOR_FORMAT, "actors": [actor(10), actor(11, agents=N)]}}
    checkpoints.save(out / "policy.pt", {"run": RUN.to_dict(), "networks": networks})
    return out


def test_eval_plays_a_benchmarl_run_and_its_baselines_on_the_test_episodes(marl_run, tmp_path):
    from crs_mujoco.cli import main

    out = main(["eval", "--run", str(marl_run), "--quiet", "--log-episodes", "test:all"])
    rows = (out / "episodes.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * RUN.test_episodes
    summary = json.loads((out / "summary.json").read_text())
    assert summary["episodes"] == 2 * RUN.test_episodes
    # what the Trainer's test phase of the run plays: the actors frozen on the test seeds
    import dataclasses

    from crs_mujoco.learn.crossplay import crossplay

    test = dataclasses.replace(RUN, train_episodes=0, frozen=("pursuer", "evader"))
    trainer = Trainer(test)
    stored = checkpoints.load(marl_run / "policy.pt")
    trainer.sides["pursuer"].learner.load_policy_state(stored["networks"]["pursuer"])
    while trainer.advance():
        pass
    assert summary == json.loads(json.dumps(trainer.summary("test")))
    per_run, pooled = crossplay(trainer)
    assert set(pooled) == {"learned-vs-rule", "learned-vs-random"}
    assert pooled["learned-vs-rule"]["success_rate"] == summary["success_rate"]
    # the baseline on the same test episodes, and the logged episodes re-simulate
    base = main(["eval", "--run", str(marl_run), "--pursuer-policy", "random", "--quiet"])
    assert json.loads((base / "summary.json").read_text())["episodes"] == 2 * RUN.test_episodes
    logs = sorted((out / "logs").rglob("*.mcap"))
    assert len(logs) == 2 * RUN.test_episodes
    assert main(["replay", *map(str, logs), "--verify"]) == 0  # 1 where a file diverges


def test_a_benchmarl_actor_is_a_fixed_side(marl_run):
    side = PolicySide(marl_run / "policy.pt", "pursuer", GAME, run_index=1)
    env = BatchedPursuit(GAME, 5)
    obs, _ = env.reset(seed=4)
    stored = checkpoints.load(marl_run / "policy.pt")["networks"]["pursuer"]["actors"][1]
    want = reference(
        stored, torch.from_numpy(SPEC.observation(obs)), torch.from_numpy(SPEC.allowed(obs))
    )
    assert side.moves(obs).tolist() == want.tolist()


# -- the configurations ----------------------------------------------------------------------


def test_which_sides_may_learn_together():
    RunConfig(pursuer_policy="mappo", evader_policy="ippo")  # one on-policy experiment
    RunConfig(pursuer_policy="qmix", evader_policy="masac")  # one off-policy experiment
    RunConfig(pursuer_policy="mappo", evader_policy="crs-dqn", train_episodes=0)  # no training
    refused = {
        ("mappo", "crs-dqn", ()): "a BenchMARL algorithm and CRS-DQN cannot learn in one run",
        ("qmix", "dqn", ()): "a BenchMARL algorithm and CRS-DQN cannot learn in one run",
        ("mappo", "qmix", ()): "on-policy .* or off-policy",
        ("iql", "crs-dqn", ("evader",)): "the frozen evaders have no trained networks",
        ("mappo", "ippo", ("evader",)): "the frozen evaders have no trained networks",
    }
    for (p, e, frozen), words in refused.items():
        with pytest.raises(ValueError, match=words):
            RunConfig(pursuer_policy=p, evader_policy=e, frozen=frozen)
    with pytest.raises(ValueError, match="learns through BenchMARL"):
        Trainer(RunConfig(pursuer_policy="vdn", evader_policy="rule", train_episodes=2))


def test_the_marl_section_is_left_out_at_its_defaults():
    run = RunConfig(pursuer_policy="mappo", evader_policy="rule")
    assert "marl" not in run.to_dict() and "marl" not in RunConfig().to_dict()
    assert run.marl_budget() == run.train_episodes * run.env.max_steps
    tuned = RunConfig(marl=MarlConfig(episode_frames=60, experiment={"lr": 1e-4}))
    assert tuned.marl_budget() == 60 * tuned.train_episodes
    assert RunConfig(marl=MarlConfig(frames=5000)).marl_budget() == 5000
    assert RunConfig.from_dict(tuned.to_dict()) == tuned
    assert hash(tuned) == hash(RunConfig.from_dict(tuned.to_dict()))
    assert cell_id(tuned) != cell_id(RunConfig())  # a changed section changes the cell
    for bad, words in (
        ({"frames": -1}, "MarlConfig.frames=-1"),
        ({"experiment": [1]}, "MarlConfig.experiment"),
        ({"model": {"num_cells": {1, 2}}}, "MarlConfig.model.num_cells"),
        ({"budget": 3}, "unknown field"),
    ):
        with pytest.raises(ValueError, match=words):
            MarlConfig.from_dict(bad)


def test_a_marl_table_key_is_set_by_its_dotted_name():
    sections = presets.load_preset("smoke")
    presets.apply_override(sections, "marl.experiment.lr=0.001")
    presets.apply_override(sections, "marl.experiment.on_policy_n_envs_per_worker=20")
    presets.apply_override(sections, "marl.model.num_cells=[64,64]")
    presets.apply_override(sections, "run.pursuer_policy=qmix")
    run = presets.build_run(sections)
    assert run.marl.experiment == {"lr": 0.001, "on_policy_n_envs_per_worker": 20}
    assert run.marl.model == {"num_cells": [64, 64]}
    with pytest.raises(ValueError, match="is not a field"):
        presets.owner("marl.budget.x")


NO_BENCHMARL = importlib.util.find_spec("benchmarl") is None


@pytest.mark.skipif(not NO_BENCHMARL, reason="this env has BenchMARL")
def test_this_env_refuses_a_benchmarl_run_in_one_line_before_any_work(tmp_path):
    out = tmp_path / "run"
    message = error_of(["train", "--preset", "smoke", "--pursuer-policy", "mappo", "--out", out])
    assert "pursuer_policy='mappo' trains through BenchMARL" in message
    assert "`bash scripts/setup_benchmarl.sh`" in message
    assert "`.venv-benchmarl/bin/crs-mujoco train ...`" in message
    assert not out.exists() or not any(out.iterdir())
    grid = tmp_path / "grid.toml"
    grid.write_text(
        '[grid]\nexperiment = "learners"\npursuer_policy = ["crs-dqn", "qmix"]\n'
        '[run]\nevader_policy = "rule"\n'
    )
    message = error_of(["sweep", grid, "--out", tmp_path / "sweep"])
    assert "`.venv-benchmarl/bin/crs-mujoco sweep ...`" in message
    assert not (tmp_path / "sweep").exists() or not any((tmp_path / "sweep").iterdir())
