"""`BatchedPursuit.reset_envs`: chosen envs start their next episode, as autoreset would.

The TorchRL env (tests/test_torchrl_env.py) restarts envs this way; these tests need no
TorchRL: stepping with `autoreset=False` and restarting the finished envs plays exactly
the episodes of `autoreset=True`, a running env restarted starts episode e + 1 of its own
stream, and bad masks are refused.
"""

from __future__ import annotations

import numpy as np
import pytest

from crs_mujoco import BatchedPursuit, EnvConfig
from crs_mujoco.game.sides import EVADER, PURSUER

SMALL = EnvConfig(arena_size=(8, 8), max_steps=12)
CONFIGS = {
    "grid": SMALL,
    "lossy": EnvConfig(
        arena_size=(10, 10), max_steps=12, tau=2, rc=2.0, rd=5.0, packet_loss=0.4, max_report_age=2
    ),
    "physical-random-obstacles": EnvConfig(
        arena_size=(12, 12), max_steps=10, dynamics="physical", obstacles="random:2"
    ),
}


def _same(a, b) -> bool:
    """Two observations (nested tuples of arrays, None for unused fields) are equal."""
    if a is None or b is None:
        return a is b
    if isinstance(a, tuple):
        return all(_same(x, y) for x, y in zip(a, b))
    return np.array_equal(a, b)


def _random_moves(env: BatchedPursuit, rng: np.random.Generator):
    return PURSUER.random_moves(env.obs, rng), EVADER.random_moves(env.obs, rng)


@pytest.mark.parametrize("name", list(CONFIGS))
def test_restarting_the_finished_envs_plays_the_episodes_of_autoreset(name):
    cfg, B = CONFIGS[name], 5
    auto = BatchedPursuit(cfg, B)
    manual = BatchedPursuit(cfg, B, autoreset=False)
    seeds = [3, 1, 4, 1, 5]
    auto.reset(seed=seeds)
    manual.reset(seed=seeds)
    rng = np.random.default_rng(0)
    restarts = 0
    for _ in range(40):
        p, e = _random_moves(auto, rng)
        a = auto.step(p, e)
        m = manual.step(p, e)
        assert _same(a.final_obs, m.final_obs)
        np.testing.assert_array_equal(a.pursuer_reward, m.pursuer_reward)
        np.testing.assert_array_equal(a.evader_reward, m.evader_reward)
        np.testing.assert_array_equal(a.info["outcome"], m.info["outcome"])
        done = m.info["done"]
        obs, info = manual.reset_envs(done)
        restarts += int(done.sum())
        assert _same(a.obs, obs) and _same(auto.obs, manual.obs)
        np.testing.assert_array_equal(auto.episode, manual.episode)
        np.testing.assert_array_equal(info["episode"], manual.episode)
        for field in ("t", "pursuer_pos", "evader_pos", "pursuer_in_play", "history", "key"):
            np.testing.assert_array_equal(
                getattr(auto.state, field), getattr(manual.state, field), err_msg=field
            )
    assert restarts >= B  # every configuration crossed several episodes


def test_a_running_env_restarted_starts_the_next_episode_of_its_own_stream():
    cfg, B = EnvConfig(arena_size=(30, 30), boundary="wall"), 4
    env = BatchedPursuit(cfg, B)
    env.reset(seed=11)
    hover = np.full((B, 2), 8), np.full((B, 1), 8)
    for _ in range(3):
        env.step(*hover)
    before = env.obs
    where = np.array([False, True, False, True])
    obs, _ = env.reset_envs(where)
    np.testing.assert_array_equal(env.episode, [0, 1, 0, 1])
    np.testing.assert_array_equal(env.state.t, [3, 0, 3, 0])
    # the restarted envs start episode 1 of their streams (entropy 11, key b) ...
    replay = BatchedPursuit(cfg, B)
    fresh, _ = replay.reset_streams([11] * B, list(range(B)), [1] * B)
    np.testing.assert_array_equal(obs.pursuer[where], fresh.pursuer[where])
    np.testing.assert_array_equal(obs.evader_mask[where], fresh.evader_mask[where])
    # ... and the others go on untouched
    np.testing.assert_array_equal(obs.pursuer[~where], before.pursuer[~where])
    np.testing.assert_array_equal(obs.evader[~where], before.evader[~where])
    env.step(*hover)  # and the batch steps on
    np.testing.assert_array_equal(env.state.t, [4, 1, 4, 1])


def test_restarting_no_env_changes_nothing():
    env = BatchedPursuit(SMALL, 3)
    obs, _ = env.reset(seed=2)
    again, _ = env.reset_envs(np.zeros(3, dtype=bool))
    assert _same(obs, again)
    np.testing.assert_array_equal(env.episode, [0, 0, 0])


@pytest.mark.parametrize(
    "where, match",
    [
        (np.ones(2, dtype=bool), r"shape \(3,\)"),
        (np.ones((3, 1), dtype=bool), r"shape \(3,\)"),
        (np.ones(3, dtype=np.int64), "bool array"),
        ([1, 0, 1], "bool array"),
    ],
)
def test_bad_masks_are_refused_with_what_is_expected(where, match):
    env = BatchedPursuit(SMALL, 3)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.reset_envs(where)


def test_restarting_before_any_reset_says_to_reset():
    with pytest.raises(RuntimeError, match="reset"):
        BatchedPursuit(SMALL, 2).reset_envs(np.ones(2, dtype=bool))
