"""Batches split over several MuJoCo models (`sim.dynamics.Shards`): thousands of envs,
and a split that changes nothing but the models.

One model of 4,080 envs or more failed ('Could not allocate memory': MuJoCo's guess of
the arena grew with the square of the model), and building one model grows faster than
its envs; a batch beyond `ENVS_PER_MODEL` is now split over models of that many envs.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from crs_mujoco import BatchedPursuit, EnvConfig
from crs_mujoco.game.policies import uniform
from crs_mujoco.sim.dynamics import ENVS_PER_MODEL, Shards

GRID = EnvConfig(arena_size=(14, 14), n_pursuers=3, n_evaders=2, max_steps=25, scenario=2)
PHYSICAL = EnvConfig(
    dynamics="physical", arena_size=(16, 16), boundary="wall", obstacles="random:2", max_steps=20
)


def leaves(tree):
    """Every array of a nested result, in order."""
    if isinstance(tree, dict):
        for k in sorted(tree):
            yield from leaves(tree[k])
    elif isinstance(tree, tuple):
        for v in tree:
            yield from leaves(v)
    elif hasattr(tree, "__dataclass_fields__"):
        for k in tree.__dataclass_fields__:
            yield from leaves(getattr(tree, k))
    elif tree is not None:
        yield np.asarray(tree)


def play(config, num_envs, envs_per_model, seeds, steps=60, snapshot_at=30):
    """Every output of `steps` steps of seeded random masked moves, a restore of the
    snapshot at `snapshot_at` into a fresh env and its next step, start_from and
    reset_streams."""
    env = BatchedPursuit(config, num_envs, envs_per_model=envs_per_model)
    obs, info = env.reset(seed=seeds)
    out = [*leaves((obs, info))]
    rng = np.random.default_rng(3)
    snap = moves = None
    for t in range(steps):
        moves = uniform(obs.pursuer_mask.astype(bool), rng), uniform(obs.evader_mask.astype(bool), rng)
        res = env.step(*moves)
        obs = res.obs
        out += [*leaves(res), *leaves(env.state)]
        if t == snapshot_at:
            snap, after = env.snapshot(), moves
    out += [env.obstacles(b)[0]["center"] if env.obstacles(b) else 0 for b in range(num_envs)]
    fresh = BatchedPursuit(config, num_envs, envs_per_model=envs_per_model)
    fresh.restore(snap)
    out += [*leaves(fresh.step(*after))]
    s = env.state
    out += [*leaves(env.start_from(s.pursuer_pos, s.evader_pos))]
    out += [*leaves(env.step(*moves))]
    out += [*leaves(env.reset_streams([4] * num_envs, list(range(num_envs)), [1] * num_envs))]
    return out


def assert_same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize(
    "config",
    [
        GRID,
        replace(GRID, boundary="wall", packet_loss=0.3, max_report_age=2),
        [replace(GRID, boundary=("wall" if b % 3 else "exit"), rc=4 + b) for b in range(11)],
    ],
    ids=["exit", "walled-channel", "mixed-walls"],
)
def test_a_grid_batch_split_over_models_equals_one_model_exactly(config):
    seeds = list(range(10, 21))
    assert_same(play(config, 11, None, seeds), play(config, 11, 4, seeds))


def test_a_split_physical_batch_plays_each_group_as_that_batch_alone():
    """Physical results depend on the model an env shares (its solver sums over every
    arena of the model): a group of a split batch equals the batch of its envs alone."""
    seeds = [5, 6, 7, 8, 9, 10, 11]
    split = BatchedPursuit(PHYSICAL, 7, envs_per_model=3)
    assert isinstance(split.dynamics, Shards) and len(split.dynamics.parts) == 3
    alone = BatchedPursuit(PHYSICAL, 3)
    rng = np.random.default_rng(0)
    split.reset(seed=seeds)
    alone.reset(seed=seeds[3:6])
    for _ in range(45):
        pa, ea = rng.integers(0, 9, (7, 2)), rng.integers(0, 13, (7, 1))
        a, b = split.step(pa, ea), alone.step(pa[3:6], ea[3:6])
        for x, y in zip(leaves(a), leaves(b)):
            np.testing.assert_array_equal(x[3:6] if x.shape[:1] == (7,) else x, y)
    assert [split.obstacles(b) for b in range(3, 6)] == [alone.obstacles(b) for b in range(3)]


def test_a_split_physical_batch_replays_and_resumes_exactly():
    seeds = [1, 2, 3, 4, 5]
    assert_same(play(PHYSICAL, 5, 2, seeds), play(PHYSICAL, 5, 2, seeds))


def test_a_snapshot_of_another_split_is_refused_naming_both():
    one = BatchedPursuit(PHYSICAL, 4)
    one.reset(seed=0)
    split = BatchedPursuit(PHYSICAL, 4, envs_per_model=2)
    split.reset(seed=0)
    with pytest.raises(ValueError, match="models of 2 envs; this env holds its 4 envs in one"):
        one.restore(split.snapshot())
    with pytest.raises(ValueError, match="models of all envs; this env holds 2 envs a model"):
        split.restore(one.snapshot())
    other = BatchedPursuit(PHYSICAL, 4, envs_per_model=3)
    with pytest.raises(ValueError, match="models of 2 envs; this env holds 3 envs a model"):
        other.restore(split.snapshot())


@pytest.mark.parametrize("bad", [0, -3, 1.5, True, "256"])
def test_a_bad_envs_per_model_is_refused(bad):
    with pytest.raises(ValueError, match=f"envs_per_model={bad!r} is invalid"):
        BatchedPursuit(GRID, 4, envs_per_model=bad)


def test_4096_grid_envs_build_and_step():
    """4,096 envs (reported failing from 4,080) in four models of 1,024, one built and
    shared; every env steps."""
    env = BatchedPursuit(EnvConfig(), 4096)
    assert len(env.dynamics.parts) == 4096 // ENVS_PER_MODEL["grid"]
    assert len({id(m) for m, _ in env.dynamics.mj_models()}) == 1  # one model, shared
    env.reset(seed=0)
    out = env.step(*env.rule_actions())
    assert out.pursuer_reward.shape == (4096, 2) and (out.info["t"] == 1).all()
    np.testing.assert_array_equal(
        np.concatenate([part.qpos for part in env.dynamics.parts]),
        np.concatenate([env.state.pursuer_pos, env.state.evader_pos], 1),
    )
