"""A batch whose envs have different params (per-env rc, rd, tau, R0, max_steps, scenario,
boundary, masks) equals each env run alone with its own config, step for step."""

import dataclasses

import numpy as np
import pytest

from crs_mujoco import BatchedPursuit, EnvConfig
from crs_mujoco.game.params import batch_params

BASE = EnvConfig(arena_size=(40, 30), n_pursuers=2, n_evaders=2, max_steps=60)
MIXED = [
    BASE,
    dataclasses.replace(BASE, rc=4.0, rd=9.5, tau=0, boundary="wall"),
    dataclasses.replace(BASE, rc=6.0, rd=6.0, tau=3, pursuer_mask="halfplane"),
    dataclasses.replace(BASE, rc=7.5, rd=15.0, tau=8, r0=10.0, evader_mask="none", max_steps=25),
    dataclasses.replace(
        BASE, boundary="wall", pursuer_mask="none", evader_mask="halfplane", scenario=2
    ),
    dataclasses.replace(BASE, tau=1, max_steps=40),
]
SEEDS = [11, 12, 13, 14, 15, 16]


def _compare(a, b, what):
    np.testing.assert_array_equal(a, b, err_msg=what)


def test_mixed_batch_equals_each_env_alone():
    batch = BatchedPursuit(MIXED, len(MIXED))
    singles = [BatchedPursuit(cfg, 1) for cfg in MIXED]
    obs, info = batch.reset(seed=SEEDS)
    single_obs = [s.reset(seed=[seed])[0] for s, seed in zip(singles, SEEDS)]
    rng = np.random.default_rng(0)
    resets = 0
    for step in range(150):
        for b, o in enumerate(single_obs):
            for field in ("pursuer", "pursuer_mask", "evader", "evader_mask"):
                _compare(
                    getattr(obs, field)[b], getattr(o, field)[0], f"step {step} env {b} {field}"
                )
        pm = obs.pursuer_mask.astype(bool)
        em = obs.evader_mask.astype(bool)
        pa = (rng.random(pm.shape) * pm).argmax(-1)
        ea = (rng.random(em.shape) * em).argmax(-1)
        r = batch.step(pa, ea)
        for b, s in enumerate(singles):
            rs = s.step(pa[b : b + 1], ea[b : b + 1])
            where = f"step {step} env {b}"
            _compare(r.pursuer_reward[b], rs.pursuer_reward[0], where + " pursuer reward")
            _compare(r.evader_reward[b], rs.evader_reward[0], where + " evader reward")
            _compare(r.terminated[b], rs.terminated[0], where + " terminated")
            _compare(r.truncated[b], rs.truncated[0], where + " truncated")
            for key in ("pursuer_pos", "evader_pos", "regime", "outcome", "episode_steps", "t"):
                _compare(r.info[key][b], rs.info[key][0], f"{where} {key}")
            for term, value in r.info["pursuer_terms"].items():
                _compare(value[b], rs.info["pursuer_terms"][term][0], f"{where} {term}")
            single_obs[b] = rs.obs
        resets += int(r.info["done"].sum())
        obs = r.obs
    assert resets >= 6  # episodes ended and restarted, with each env's own max_steps
    np.testing.assert_array_equal(
        batch.dynamics.qpos, np.concatenate([batch.state.pursuer_pos, batch.state.evader_pos], 1)
    )


def test_truncation_follows_each_envs_own_max_steps():
    cfgs = [dataclasses.replace(BASE, boundary="wall", max_steps=m) for m in (5, 9)]
    env = BatchedPursuit(cfgs, 2)
    env.reset(seed=[1, 2])
    hover = (np.full((2, 2), 8), np.full((2, 2), 8))
    ends = {0: [], 1: []}
    for _ in range(18):
        r = env.step(*hover)
        for b in (0, 1):
            if r.info["done"][b]:
                ends[b].append(int(r.info["t"][b]))
    # Nobody moves, so nothing is captured and nobody leaves: every episode is truncated
    # exactly at its env's own max_steps.
    assert ends == {0: [5, 5, 5], 1: [9, 9]}


def test_walls_are_built_only_in_the_walled_tiles():
    env = BatchedPursuit([BASE, dataclasses.replace(BASE, boundary="wall")], 2)
    names = [env.dynamics.model.geom(i).name for i in range(env.dynamics.model.ngeom)]
    assert not any(n.startswith("block_0/env_0/wall") for n in names)
    assert sum(n.startswith("block_0/env_1/wall") for n in names) == 4


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("arena_size", (50, 30)),
        ("n_pursuers", 3),
        ("n_evaders", 1),
        ("observation", "paper+regime"),
    ],
)
def test_envs_of_one_batch_must_share_the_shape_fields(field, value):
    other = dataclasses.replace(BASE, **{field: value})
    with pytest.raises(ValueError, match=f"must share {field}"):
        BatchedPursuit([BASE, other], 2)


def test_config_list_must_have_one_config_per_env():
    with pytest.raises(ValueError, match="one per env"):
        batch_params([BASE, BASE], 3)
    with pytest.raises(TypeError, match="EnvConfig"):
        BatchedPursuit([BASE, "wall"], 2)


def test_a_list_of_equal_configs_is_the_uniform_fast_path():
    params = batch_params([BASE, BASE, BASE], 3)
    assert params.uniform and params.rc == BASE.rc
