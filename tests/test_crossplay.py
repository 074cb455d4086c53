"""Cross-play (`learn/crossplay.py`): each learned side against the fixed opponents."""

from __future__ import annotations

import dataclasses

import pytest

from crs_mujoco import EnvConfig
from crs_mujoco.learn.config import DQNConfig
from crs_mujoco.learn.crossplay import METRICS, PAIRINGS, crossplay, crossplay_records
from crs_mujoco.learn.run import RunConfig
from crs_mujoco.learn.trainer import Trainer

BOTH = RunConfig(
    env=EnvConfig(arena_size=(20, 20), rc=5.0, rd=10.0, max_steps=25, boundary="wall"),
    dqn=DQNConfig(
        hidden=(8,), buffer_size=300, batch_size=8, learning_starts=20, eps_decay_episodes=3
    ),
    pursuer_policy="crs-dqn",
    evader_policy="crs-dqn",
    train_episodes=4,
    test_episodes=5,
    seeds=(0, 1),
    torch_threads=1,
)


def _finished(run: RunConfig) -> Trainer:
    trainer = Trainer(run)
    while trainer.advance():
        pass
    return trainer


def test_both_sides_learned_gives_every_pairing_on_the_runs_test_episodes():
    trainer = _finished(BOTH)
    games = crossplay_records(trainer)
    assert set(games) == set(PAIRINGS)
    test_starts = {}
    for r in trainer.records:
        if r["phase"] == "test":
            test_starts.setdefault(r["run"], []).append(r["episode"])
    for runs in games.values():
        assert len(runs) == trainer.K
        for k, records in enumerate(runs):
            assert [r["episode"] for r in records] == test_starts[k]  # the same test episodes
            assert {r["phase"] for r in records} == {"test"}
    per_run, pooled = crossplay(trainer)
    assert len(per_run) == 2 and set(pooled) == set(PAIRINGS)
    for entry in pooled.values():
        assert set(entry) == {"episodes", *METRICS} and entry["episodes"] == 10
    # the pairings are different games (rule and random pursuers play unlike each other)
    assert pooled["rule-vs-learned"] != pooled["random-vs-learned"]


def test_the_pairing_equals_a_separate_evaluation_of_the_frozen_networks():
    """learned-vs-rule equals playing the trained pursuers, frozen, against the rule evader."""
    trainer = _finished(BOTH)
    games = crossplay_records(trainer)["learned-vs-rule"]
    alone = Trainer(
        dataclasses.replace(
            BOTH, evader_policy="rule", train_episodes=0, frozen=("pursuer", "evader")
        )
    )
    alone.sides["pursuer"].learner.load_policy_state(
        trainer.sides["pursuer"].learner.policy_state()
    )
    while alone.advance():
        pass
    for k in range(trainer.K):
        mine = [r for r in alone.records if r["run"] == k]
        assert [(r["length"], r["outcome"]) for r in mine] == [
            (r["length"], r["outcome"]) for r in games[k]
        ]


def test_a_side_that_did_not_learn_has_no_pairing_and_its_own_test_is_reused(monkeypatch):
    run = dataclasses.replace(BOTH, evader_policy="rule")
    trainer = _finished(run)
    built = []
    init = Trainer.__init__

    def counting(self, cells):
        built.append(cells)
        init(self, cells)

    monkeypatch.setattr(Trainer, "__init__", counting)
    games = crossplay_records(trainer)
    assert set(games) == {"learned-vs-rule", "learned-vs-random"}
    assert len(built) == 1  # learned-vs-rule is the run's own test: no second game
    own = [r for r in trainer.records if r["phase"] == "test" and r["run"] == 0]
    assert games["learned-vs-rule"][0] == own


def test_crossplay_needs_a_finished_trainer():
    with pytest.raises(ValueError, match="finished its test phase"):
        crossplay(Trainer(BOTH))
