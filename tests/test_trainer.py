"""The lockstep trainer (`crs_mujoco.learn.trainer`): the protocol, what is stored, batching, resume.

Runs here are tiny (a 30 x 30 walled arena, episodes of at most 20 steps, a few
episodes), so that a whole train + test protocol takes about a second.
"""

from __future__ import annotations

import dataclasses
import io

import numpy as np
import pytest
import torch

from crs_mujoco.game import core
from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.metrics import summarize
from crs_mujoco.learn import trainer as trainer_module
from crs_mujoco.learn.config import DQNConfig
from crs_mujoco.learn.dqn import SideLearner
from crs_mujoco.learn.replay import ReplayBuffer
from crs_mujoco.learn.run import TEST_SEED_OFFSET, RunConfig
from crs_mujoco.learn.trainer import Trainer
from crs_mujoco.sim.batched import BatchedPursuit

SMALL_ENV = EnvConfig(
    arena_size=(30, 30),
    max_steps=20,
    boundary="wall",
    pursuer_mask="halfplane",
    evader_mask="halfplane",
)
SMALL_DQN = DQNConfig(
    hidden=(16,),
    batch_size=8,
    buffer_size=200,
    learning_starts=20,
    target_sync=10,
    eps_decay_episodes=4,
)
SMALL = RunConfig(
    env=SMALL_ENV,
    dqn=SMALL_DQN,
    pursuer_policy="crs-dqn",
    evader_policy="rule",
    train_episodes=4,
    test_episodes=3,
    seeds=(0,),
    device="cpu",
)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def run_to_end(trainer: Trainer) -> Trainer:
    while trainer.advance():
        pass
    assert trainer.finished()
    return trainer


def weights(learner: SideLearner) -> list[torch.Tensor]:
    return [p.detach().clone() for p in learner.q.online.parameters()]


def same(a: list[torch.Tensor], b: list[torch.Tensor]) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a, b))


def without_run(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "run"} for r in records]


# ---------------------------------------------------------------- RunConfig


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"pursuer_policy": "ppo"}, r"RunConfig\.pursuer_policy='ppo'"),
        ({"evader_policy": "greedy"}, r"RunConfig\.evader_policy='greedy'"),
        ({"frozen": ("referee",)}, r"RunConfig\.frozen has 'referee'"),
        ({"seeds": (1, 1)}, r"RunConfig\.seeds=.*seeds repeat"),
        ({"seeds": ()}, r"RunConfig\.seeds="),
        ({"seeds": (-1,)}, r"RunConfig\.seeds="),
        ({"seeds": (True,)}, r"RunConfig\.seeds="),
        ({"device": "tpu"}, r"RunConfig\.device='tpu'"),
        ({"train_episodes": -1}, r"RunConfig\.train_episodes=-1"),
        ({"test_episodes": 2.5}, r"RunConfig\.test_episodes=2\.5"),
        ({"checkpoint_every": 0}, r"RunConfig\.checkpoint_every=0"),
    ],
)
def test_invalid_run_configs_are_named_in_the_error(changes, match):
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(SMALL, **changes)


def test_checkpoint_every_error_states_the_allowed_range():
    with pytest.raises(
        ValueError, match=r"checkpoint_every=0 is invalid: expected an integer >= 1"
    ):
        dataclasses.replace(SMALL, checkpoint_every=0)


def test_run_config_round_trips_through_a_dict_and_lists_become_tuples():
    run = dataclasses.replace(SMALL, seeds=[3, 1], frozen=["evader"])
    assert run.seeds == (3, 1) and run.frozen == ("evader",)
    assert RunConfig.from_dict(run.to_dict()) == run
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['seed'\]"):
        RunConfig.from_dict({**run.to_dict(), "seed": 0})
    with pytest.raises(ValueError, match=r"DQNConfig: unknown field\(s\) \['alpha'\]"):
        RunConfig.from_dict({**run.to_dict(), "dqn": {"alpha": 0.1}})


def test_device_choice():
    assert SMALL.torch_device() == torch.device("cpu")
    if torch.cuda.is_available():
        assert dataclasses.replace(SMALL, device="auto").torch_device().type == "cuda"
    else:
        assert dataclasses.replace(SMALL, device="auto").torch_device() == torch.device("cpu")
        with pytest.raises(ValueError, match="device='cuda'"):
            dataclasses.replace(SMALL, device="cuda").torch_device()


@pytest.mark.parametrize(
    "pursuer, evader, masks",
    [
        ("crs-dqn", "crs-dqn", ("paper", "halfplane")),
        ("dqn", "crs-dqn", ("none", "halfplane")),
        ("crs-dqn", "dqn", ("paper", "none")),
        ("dqn", "dqn", ("none", "none")),
        ("rule", "random", ("paper", "halfplane")),
    ],
)
def test_game_plays_a_dqn_side_without_a_mask(pursuer, evader, masks):
    run = RunConfig(
        env=EnvConfig(pursuer_mask="paper", evader_mask="halfplane"),
        pursuer_policy=pursuer,
        evader_policy=evader,
    )
    assert (run.game.pursuer_mask, run.game.evader_mask) == masks
    assert run.env.pursuer_mask == "paper"  # the env config itself is left alone


def test_learns_only_for_unfrozen_learned_sides():
    run = dataclasses.replace(SMALL, evader_policy="dqn", frozen=("evader",))
    assert run.learns("pursuer") and not run.learns("evader")
    assert not dataclasses.replace(SMALL, pursuer_policy="random").learns("pursuer")
    assert not SMALL.learns("evader")  # 'rule'


def test_test_seed_is_offset():
    # imported through the module: pytest would collect a bare `test_seed` as a test
    assert trainer_module.test_seed(4) == 4 + TEST_SEED_OFFSET


# ---------------------------------------------------------------- what is stored


class StepLog:
    """Records every env step and every replay add of a Trainer, in order."""

    def __init__(self, monkeypatch, trainer: Trainer) -> None:
        self.events: list[tuple] = []
        step, add = BatchedPursuit.step, ReplayBuffer.add
        log = self.events

        def logged_step(env, pa, ea):
            before = env.obs
            result = step(env, pa, ea)
            log.append(("step", trainer.phase, before, result, np.array(pa), np.array(ea)))
            return result

        def logged_add(buf, *rows):
            # rows: member, obs, action, reward, next_obs, next_allowed, terminal
            log.append(("add", buf, *(np.array(x) for x in rows)))
            return add(buf, *rows)

        monkeypatch.setattr(BatchedPursuit, "step", logged_step)
        monkeypatch.setattr(ReplayBuffer, "add", logged_add)

        lockstep = trainer._lockstep

        def logged_lockstep():
            log.append(("lockstep", trainer.phase, trainer.done_count < trainer.target()))
            lockstep()

        trainer._lockstep = logged_lockstep


def test_stored_transitions_are_terminal_when_the_agent_left_or_the_episode_terminated(
    monkeypatch,
):
    # a tiny exit arena: agents leave, evaders are caught, and 3-step episodes truncate
    env = EnvConfig(arena_size=(8, 8), rc=2.0, rd=4.0, max_steps=3, boundary="exit")
    run = dataclasses.replace(
        SMALL, env=env, evader_policy="crs-dqn", train_episodes=40, test_episodes=5, seeds=(0, 1)
    )
    trainer = Trainer(run)
    log = StepLog(monkeypatch, trainer)
    run_to_end(trainer)

    buffers = {name: side.learner.q.buffer for name, side in trainer.sides.items()}
    seen = {"truncated": 0, "terminated": 0, "left_alone": 0, "running": 0}
    active = step = None
    for event in log.events:
        if event[0] == "lockstep":
            _, phase, active = event
            continue
        if event[0] == "step":
            step = event
            continue
        _, buf, member, obs, action, reward, next_obs, next_allowed, terminal = event
        _, phase, before, result, pa, ea = step
        assert phase == "train", "a transition was stored in the test phase"
        side = "pursuer" if buf is buffers["pursuer"] else "evader"
        info = result.info
        moved = info[f"{side}_moved"] & active[:, None]
        k, i = np.nonzero(moved)
        np.testing.assert_array_equal(member, k)  # one shared network per run
        np.testing.assert_array_equal(obs, getattr(before, side)[k, i])
        np.testing.assert_array_equal(action, (pa if side == "pursuer" else ea)[k, i])
        np.testing.assert_array_equal(reward, getattr(result, f"{side}_reward")[k, i])
        # the successor is the step's own, not the first observation of the next episode
        np.testing.assert_array_equal(next_obs, getattr(result.final_obs, side)[k, i])
        np.testing.assert_array_equal(
            next_allowed, getattr(result.final_obs, f"{side}_mask")[k, i].astype(bool)
        )
        left = info[f"{side}_left"][k, i]
        ended = result.terminated[k]
        truncated = result.truncated[k]
        for t, lft, end, trunc in zip(terminal, left, ended, truncated):
            if end:
                assert t, "a terminated episode's transition bootstraps"
                seen["terminated"] += 1
            elif lft:
                assert t, "an agent that left play bootstraps"
                seen["left_alone"] += 1
            elif trunc:
                assert not t, "truncation must bootstrap"
                seen["truncated"] += 1
            else:
                assert not t
                seen["running"] += 1
    # every case happened, so every assertion above was exercised
    assert all(n > 0 for n in seen.values()), seen


def test_fixed_policies_never_store_or_learn(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("a fixed policy stored or learned")

    monkeypatch.setattr(ReplayBuffer, "add", refuse)
    monkeypatch.setattr(SideLearner, "update", refuse)
    for pursuer, evader in (("random", "rule"), ("rule", "random")):
        run = dataclasses.replace(SMALL, pursuer_policy=pursuer, evader_policy=evader)
        trainer = run_to_end(Trainer(run))
        assert all(side.learner is None for side in trainer.sides.values())
        assert trainer.state_dict()["learners"] == {}
        assert trainer.policy_state() == {}
        assert len(trainer.records) == run.train_episodes + run.test_episodes


def test_a_fixed_opponent_of_a_learned_side_has_no_learner():
    trainer = run_to_end(Trainer(SMALL))
    assert trainer.sides["evader"].learner is None
    pursuer = trainer.sides["pursuer"].learner.q
    assert pursuer.buffer.size[0] > 0 and pursuer.updates[0] > 0
    assert set(trainer.policy_state()) == {"pursuer"}


@pytest.mark.parametrize("frozen", ["pursuer", "evader"])
def test_a_frozen_learned_side_keeps_its_weights(frozen):
    run = dataclasses.replace(SMALL, evader_policy="crs-dqn", frozen=(frozen,))
    trainer = Trainer(run)
    learner = {name: side.learner for name, side in trainer.sides.items()}
    start = {name: weights(ln) for name, ln in learner.items()}
    run_to_end(trainer)
    other = "evader" if frozen == "pursuer" else "pursuer"
    assert same(weights(learner[frozen]), start[frozen])
    assert learner[frozen].q.buffer.size.tolist() == [0]
    assert learner[frozen].q.updates.tolist() == [0]
    assert not same(weights(learner[other]), start[other]), "the learning side did not learn"


def test_test_phase_is_greedy_and_does_not_learn():
    run = dataclasses.replace(SMALL, evader_policy="crs-dqn")
    trainer = Trainer(run)
    calls = []
    for name, side in trainer.sides.items():
        act = side.act

        def logged_act(obs, eps, rngs, active, runs, act=act, name=name):
            calls.append((trainer.phase, name, eps.copy()))
            return act(obs, eps, rngs, active, runs)

        side.act = logged_act
        update = side.learner.update

        def logged_update(active, env_steps, rngs, update=update):
            calls.append((trainer.phase, "update", None))
            return update(active, env_steps, rngs)

        side.learner.update = logged_update

    snapshot = {}
    start_phase = trainer._start_phase

    def at_phase(phase):
        start_phase(phase)
        if phase == "test":
            for name, side in trainer.sides.items():
                snapshot[name] = (weights(side.learner), side.learner.q.buffer.size.copy())

    trainer._start_phase = at_phase
    run_to_end(trainer)

    train_eps = [eps for phase, who, eps in calls if phase == "train" and who != "update"]
    test_eps = [eps for phase, who, eps in calls if phase == "test" and who != "update"]
    assert max(e.max() for e in train_eps) == 1.0  # exploration in training
    assert test_eps and all((e == 0).all() for e in test_eps)
    assert any(who == "update" for phase, who, _ in calls if phase == "train")
    assert not any(who == "update" for phase, who, _ in calls if phase == "test")
    for name, side in trainer.sides.items():
        w, size = snapshot[name]
        assert same(weights(side.learner), w)
        assert side.learner.q.buffer.size.tolist() == size.tolist()


def test_records_follow_the_protocol():
    run = dataclasses.replace(SMALL, seeds=(5, 9))
    trainer = run_to_end(Trainer(run))
    records = trainer.records
    assert len(records) == 2 * (run.train_episodes + run.test_episodes)
    for k, seed in enumerate(run.seeds):
        mine = [r for r in records if r["run"] == k]
        assert all(r["seed"] == seed for r in mine)
        train = [r for r in mine if r["phase"] == "train"]
        test = [r for r in mine if r["phase"] == "test"]
        assert [r["episode"] for r in train] == list(range(run.train_episodes))
        assert [r["episode"] for r in test] == list(range(run.test_episodes))
        # the episode's ε is the schedule's at its index; the test phase has ε = 0
        assert [r["epsilon"] for r in train] == pytest.approx(
            run.dqn.epsilon(np.arange(run.train_episodes)).tolist()
        )
        assert all(r["epsilon"] == 0 for r in test)
    for r in records:
        assert r["outcome"] in core.OUTCOME_NAMES
        assert r["success"] == (r["outcome"] == "captured_all")
        assert r["steps"] == (r["length"] if r["success"] else run.env.max_steps)
        assert 1 <= r["length"] <= run.env.max_steps
    test = [r for r in records if r["phase"] == "test"]
    summary = trainer.summary("test")
    expected = summarize(
        [r["success"] for r in test], [r["steps"] for r in test], [r["evader_exit"] for r in test]
    )
    assert {k: summary[k] for k in expected} == expected
    assert [p["seed"] for p in summary["per_run"]] == [5, 9]
    assert summary["phase"] == "test"


def test_no_test_episodes_ends_after_training():
    run = dataclasses.replace(SMALL, test_episodes=0)
    trainer = run_to_end(Trainer(run))
    assert {r["phase"] for r in trainer.records} == {"train"}
    assert len(trainer.records) == run.train_episodes


def test_exploration_is_uniform_over_the_allowed_moves_and_eps_zero_is_greedy():
    run = dataclasses.replace(SMALL, seeds=(0, 1))
    trainer = Trainer(run)
    trainer.advance()  # starts the env
    side = trainer.sides["pursuer"]
    obs = trainer.env.obs
    allowed = obs.pursuer_mask.astype(bool)
    rngs = [np.random.default_rng(s) for s in (1, 2)]
    counts = np.zeros(allowed.shape, dtype=np.int64)
    draws = 3000
    for _ in range(draws):
        moves = side.act(obs, np.ones(2), rngs, np.ones(2, dtype=bool), slice(0, 2))
        np.add.at(counts, (*np.indices(moves.shape), moves), 1)
    assert (counts[~allowed] == 0).all(), "exploration chose a disallowed move"
    for k, i in np.ndindex(allowed.shape[:2]):
        n = allowed[k, i].sum()
        share = counts[k, i][allowed[k, i]] / draws
        assert np.abs(share - 1 / n).max() < 0.05, (n, share)
    greedy = side.learner.q.greedy(torch.as_tensor(obs.pursuer), torch.as_tensor(allowed)).numpy()
    for _ in range(20):
        np.testing.assert_array_equal(
            side.act(obs, np.zeros(2), rngs, np.ones(2, dtype=bool), slice(0, 2)), greedy
        )


# ---------------------------------------------------------------- batches, resume, networks


@pytest.mark.parametrize(
    "evader, share_network",
    [("rule", True), ("crs-dqn", True), ("crs-dqn", False)],
    ids=["vs-rule", "vs-crs-dqn", "vs-crs-dqn-per-agent"],
)
def test_runs_in_a_batch_equal_runs_alone(evader, share_network):
    dqn = dataclasses.replace(SMALL_DQN, share_network=share_network)
    run = dataclasses.replace(SMALL, dqn=dqn, evader_policy=evader, seeds=(0, 1, 2))
    batch = run_to_end(Trainer(run))
    for k, seed in enumerate(run.seeds):
        alone = run_to_end(Trainer(dataclasses.replace(run, seeds=(seed,))))
        mine = [r for r in batch.records if r["seed"] == seed]
        assert without_run(mine) == without_run(alone.records)
        per = 1 if share_network else run.env.n_pursuers
        a = alone.sides["pursuer"].learner.q.online.parameters()
        b = batch.sides["pursuer"].learner.q.online.parameters()
        for pa, pb in zip(a, b):
            torch.testing.assert_close(pa, pb[k * per : (k + 1) * per], rtol=0, atol=1e-6)


@pytest.mark.parametrize("pursuer, evader", [("crs-dqn", "random"), ("random", "crs-dqn")])
def test_runs_in_a_batch_equal_runs_alone_against_a_random_opponent(pursuer, evader):
    run = dataclasses.replace(SMALL, pursuer_policy=pursuer, evader_policy=evader, seeds=(0, 1, 2))
    batch = run_to_end(Trainer(run))
    for seed in run.seeds:
        alone = run_to_end(Trainer(dataclasses.replace(run, seeds=(seed,))))
        mine = [r for r in batch.records if r["seed"] == seed]
        assert without_run(mine) == without_run(alone.records)


def _teams(evader="crs-dqn", share_network=True) -> list[RunConfig]:
    """Cells of three team sizes, in an order that interleaves them."""
    dqn = dataclasses.replace(SMALL_DQN, share_network=share_network)
    base = dataclasses.replace(SMALL, dqn=dqn, evader_policy=evader)

    def cell(n_pursuers, n_evaders, seeds, **env):
        game = dataclasses.replace(SMALL_ENV, n_pursuers=n_pursuers, n_evaders=n_evaders, **env)
        return dataclasses.replace(base, env=game, seeds=seeds)

    return [cell(2, 1, (0, 1)), cell(3, 2, (0,)), cell(1, 1, (2,)), cell(2, 1, (4,), tau=3)]


def without_run_and_cell(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in ("run", "cell")} for r in records]


def test_a_trainer_groups_its_runs_by_team_size_in_order_of_first_appearance():
    trainer = Trainer(_teams())
    assert trainer.members == [(0, 0), (0, 1), (3, 4), (1, 0), (2, 2)]
    assert trainer.groups == [slice(0, 3), slice(3, 4), slice(4, 5)]
    assert [trainer.games[g.start].n_pursuers for g in trainer.groups] == [2, 3, 1]
    with pytest.raises(ValueError, match="3 team sizes: use envs"):
        _ = trainer.env
    trainer.advance()
    assert [env.num_envs for env in trainer.envs] == [3, 1, 1]


@pytest.mark.parametrize(
    "evader, share_network",
    [("rule", True), ("crs-dqn", True), ("crs-dqn", False)],
    ids=["vs-rule", "vs-crs-dqn", "vs-crs-dqn-per-agent"],
)
def test_runs_of_several_team_sizes_in_one_trainer_equal_runs_alone(evader, share_network):
    cells = _teams(evader, share_network)
    batch = run_to_end(Trainer(cells))
    side = batch.sides["pursuer"]
    for k, (c, seed) in enumerate(batch.members):
        cell = dataclasses.replace(cells[c], seeds=(seed,))
        alone = run_to_end(Trainer(cell))
        mine = [r for r in batch.records if r["run"] == k]
        assert without_run_and_cell(mine) == without_run_and_cell(alone.records)
        n = cell.env.n_pursuers
        width = cell.env.pursuer_obs_dim
        per = 1 if share_network else side.learner.n_agents
        a = list(alone.sides["pursuer"].learner.q.online.parameters())
        b = [
            p[k * per : k * per + (1 if share_network else n)]
            for p in side.learner.q.online.parameters()
        ]
        torch.testing.assert_close(a[0], b[0][:, :width], rtol=0, atol=1e-6)
        assert not b[0][:, width:].any(), "a narrower run's padding rows left zero"
        for pa, pb in zip(a[1:], b[1:]):
            torch.testing.assert_close(pa, pb, rtol=0, atol=1e-6)


def test_a_trainer_of_several_team_sizes_resumes_exactly():
    cells = _teams()
    whole = run_to_end(Trainer(cells))
    part = Trainer(cells)
    while len(part.records) < 6:
        assert part.advance()
    resumed = Trainer(cells)
    resumed.load_state_dict(_round_trip(part.state_dict()))
    run_to_end(resumed)
    assert resumed.records == whole.records


def test_a_checkpoint_of_the_one_env_format_still_resumes():
    # written before a Trainer held several team sizes: "env" and (K, N) return arrays
    run = dataclasses.replace(SMALL, evader_policy="crs-dqn", seeds=(0, 3))
    whole = run_to_end(Trainer(run))
    part = Trainer(run)
    while len(part.records) < 3:
        assert part.advance()
    state = _round_trip(part.state_dict())
    (snap,) = state.pop("envs")
    (p_return,), (e_return,) = state["p_return"], state["e_return"]
    state.update(env=snap, p_return=p_return, e_return=e_return)
    resumed = Trainer(run)
    resumed.load_state_dict(state)
    run_to_end(resumed)
    assert resumed.records == whole.records


def test_cells_differing_in_a_shape_field_other_than_the_teams_are_refused():
    other = dataclasses.replace(SMALL, env=dataclasses.replace(SMALL_ENV, arena_size=(40, 40)))
    with pytest.raises(ValueError, match=r"must share env.arena_size: cell 0 has \(30, 30\)"):
        Trainer([SMALL, other])


def test_episode_logging_needs_one_team_size():
    trainer = Trainer(_teams())
    trainer.recorder = object()  # never reached: refused before the first episode
    with pytest.raises(ValueError, match="episode logging needs a trainer of one team size"):
        trainer.advance()


def _round_trip(state: dict) -> dict:
    f = io.BytesIO()
    torch.save(state, f)
    f.seek(0)
    return torch.load(f, weights_only=False)


STOPS = {
    # before the first update (learning_starts = 20 env steps)
    "before-learning": lambda t: t.env_steps.max() >= 10,
    "while-learning": lambda t: len(t.records) >= 3,
    "while-testing": lambda t: t.phase == "test" and len(t.records) > 2 * SMALL.train_episodes,
}


@pytest.mark.parametrize("stop", STOPS)
def test_resume_from_a_state_dict_continues_exactly(stop):
    run = dataclasses.replace(SMALL, evader_policy="crs-dqn", seeds=(0, 3))
    whole = run_to_end(Trainer(run))
    part = Trainer(run)
    while not STOPS[stop](part):
        assert part.advance()
    state = _round_trip(part.state_dict())
    resumed = Trainer(run)
    resumed.load_state_dict(state)
    assert resumed.phase == part.phase
    run_to_end(resumed)
    assert resumed.records == whole.records
    assert resumed.losses == whole.losses
    for name in ("pursuer", "evader"):
        assert same(weights(resumed.sides[name].learner), weights(whole.sides[name].learner))


def test_a_trainer_loaded_in_memory_is_independent_of_its_source():
    dqn = dataclasses.replace(SMALL_DQN, buffer_size=30)  # the rings wrap
    run = dataclasses.replace(SMALL, dqn=dqn, evader_policy="crs-dqn", seeds=(0, 3))
    whole = run_to_end(Trainer(run))
    part = Trainer(run)
    while len(part.records) < 3:
        part.advance()
    resumed = Trainer(run)
    resumed.load_state_dict(part.state_dict())
    run_to_end(part)  # the source goes on first
    run_to_end(resumed)
    assert part.records == whole.records
    assert resumed.records == whole.records


def test_resume_refuses_another_configuration():
    trainer = Trainer(SMALL)
    trainer.advance()
    state = trainer.state_dict()
    other = Trainer(dataclasses.replace(SMALL, train_episodes=5))
    with pytest.raises(ValueError, match="different run configuration"):
        other.load_state_dict(state)


def test_per_agent_networks_have_one_member_per_run_and_agent():
    env = dataclasses.replace(SMALL_ENV, n_pursuers=3)
    dqn = dataclasses.replace(SMALL_DQN, share_network=False)
    run = dataclasses.replace(SMALL, env=env, dqn=dqn, evader_policy="crs-dqn", seeds=(0, 1))
    trainer = run_to_end(Trainer(run))
    pursuer = trainer.sides["pursuer"].learner.q
    evader = trainer.sides["evader"].learner.q
    assert pursuer.online.members == 2 * 3
    assert evader.online.members == 2 * 1
    assert pursuer.buffer.size.shape == (6,)
    assert (pursuer.buffer.size > 0).all() and (pursuer.updates > 0).all()
    # the members start from different weights
    w = pursuer.online.weights[0]
    assert not torch.equal(w[0], w[1]) and not torch.equal(w[0], w[3])
    assert len(trainer.records) == 2 * (run.train_episodes + run.test_episodes)
    shared = Trainer(dataclasses.replace(run, dqn=SMALL_DQN))
    assert shared.sides["pursuer"].learner.q.online.members == 2


def _test_starts(monkeypatch, run: RunConfig) -> dict:
    """{(run, test episode): (pursuer cells, evader cells, pursuer obs)} of every test episode."""
    trainer = Trainer(run)
    starts = {}
    start_phase, step = trainer._start_phase, BatchedPursuit.step

    def at_phase(phase):
        start_phase(phase)
        if phase == "test":
            env = trainer.env
            for b in range(trainer.K):
                starts[(b, 0)] = (
                    env.state.pursuer_pos[b].tolist(),
                    env.state.evader_pos[b].tolist(),
                    env.obs.pursuer[b].tolist(),
                )

    def logged_step(env, pa, ea):
        result = step(env, pa, ea)
        if trainer.phase == "test":
            for b in np.flatnonzero(result.info["done"]):
                starts[(b, int(env.episode[b]))] = (
                    env.state.pursuer_pos[b].tolist(),
                    env.state.evader_pos[b].tolist(),
                    result.obs.pursuer[b].tolist(),
                )
        return result

    trainer._start_phase = at_phase
    monkeypatch.setattr(BatchedPursuit, "step", logged_step)
    run_to_end(trainer)
    return {key: v for key, v in starts.items() if key[1] < run.test_episodes}


def test_test_episodes_of_a_seed_start_alike_whatever_the_policies(monkeypatch):
    base = dataclasses.replace(SMALL, test_episodes=4, seeds=(2, 7))
    a = _test_starts(monkeypatch, base)
    b = _test_starts(
        monkeypatch,
        dataclasses.replace(base, pursuer_policy="random", evader_policy="dqn", train_episodes=2),
    )
    assert len(a) == 2 * 4
    assert a == b
    # and they are not the training episodes' starts
    train_env = BatchedPursuit(base.game, 2)
    train_env.reset(seed=list(base.seeds))
    assert train_env.state.pursuer_pos[0].tolist() != a[(0, 0)][0]
