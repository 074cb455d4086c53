"""Heterogeneous teams (docs/rules.md: Heterogeneous teams): per-pursuer rc and rd, and
in the physical mode per-agent force limits and body radii, through the config, the
sensor, the starts, the rewards, the batch, the logs and the physical bodies."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from crs_mujoco import BatchedPursuit, EnvConfig
from crs_mujoco.game import core
from crs_mujoco.game.motion import on_lattice
from crs_mujoco.game.params import Params, as_params, batch_params
from crs_mujoco.game.sensor import DELAYED, FRESH, MISSING

MIXED = EnvConfig(
    arena_size=(60, 60),
    n_pursuers=3,
    rc=[20, 5, 5],
    rd=[40, 10, 10],
    tau=2,
    max_steps=40,
    boundary="wall",
)


# -- config -------------------------------------------------------------------------------
def test_per_pursuer_radii_are_kept_as_tuples_and_one_value_for_all_stays_a_number():
    assert MIXED.rc == (20.0, 5.0, 5.0) and MIXED.rd == (40.0, 10.0, 10.0)
    assert MIXED.heterogeneous and not EnvConfig().heterogeneous
    assert EnvConfig(rc=[10, 10]).rc == 10.0 and not EnvConfig(rc=[10, 10]).heterogeneous
    assert MIXED.pursuer_rc == (20.0, 5.0, 5.0) and EnvConfig().pursuer_rd == (20.0, 20.0)
    assert MIXED.boundary_penalty == (1.0, 1.0, 1.0)
    assert dataclasses.replace(MIXED, scenario=2).start_bands == ((20, 40), (5, 10), (5, 10))
    assert MIXED.start_bands == ((0, 20), (0, 5), (0, 5))
    with pytest.raises(ValueError, match="start_bands"):
        _ = MIXED.start_band
    assert EnvConfig.from_dict(MIXED.to_dict()) == MIXED
    assert MIXED.to_dict()["rc"] == [20.0, 5.0, 5.0]  # JSON-ready


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_pursuers": 3, "rc": [10, 10]}, "EnvConfig.rc="),
        ({"n_pursuers": 2, "rc": [10, float("inf")]}, "EnvConfig.rc="),
        ({"n_pursuers": 2, "rc": [10, "x"]}, "EnvConfig.rc="),
        ({"n_pursuers": 2, "rc": [10, 0]}, "rc > 0"),
        ({"n_pursuers": 2, "rc": [10, 30], "rd": 20}, "pursuer by pursuer"),
        ({"n_pursuers": 2, "rd": [20, 40, 50]}, "EnvConfig.rd="),
        ({"pursuer_max_force": [4, 5]}, "physical-mode knob"),  # grid mode refuses it
        ({"dynamics": "physical", "pursuer_max_force": [4, 5, 6]}, "one per pursuer"),
        (
            {"dynamics": "physical", "evader_max_force": [0, 4][:1] * 1},
            "EnvConfig.evader_max_force=",
        ),
        ({"dynamics": "physical", "body_radius": [0.4, 0.4]}, "one per agent"),
        ({"dynamics": "physical", "body_radius": [0.4, 0.4, 0.6]}, "<= 0.5"),
        ({"dynamics": "physical", "body_radius": [0.15, 0.4, 0.4]}, "physics_substeps"),
        (
            {"dynamics": "physical", "body_radius": [0.4, 0.45, 0.5], "capture_radius": 0.9},
            "capture_radius",
        ),
    ],
)
def test_bad_per_agent_values_name_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        EnvConfig(**kwargs)


# -- the rules ----------------------------------------------------------------------------
def test_each_pursuer_perceives_through_its_own_radii():
    """Three pursuers at 15 cells from the evader: the long-range one (rc 20) sees it
    fresh; a short-range one (rc 5, rd 10) misses it. At 8 cells, a short-range one has
    it delayed (5 < 8 <= 10) and the long-range one fresh."""
    params = as_params(MIXED)
    evader = np.array([[[30, 30]]])
    pursuers = np.array([[[15, 30], [30, 15], [38, 30]]])  # 15, 15 and 8 cells away
    history = np.zeros((1, params.history_len, 1, 2), dtype=np.int64) + 1
    state = core.initial_state(params, pursuers, evader)
    seen = core.perceive_state(
        params, dataclasses.replace(state, history=history, t=np.array([5])), state.evader_in_play
    )
    assert seen.regime[0, :, 0].tolist() == [FRESH, MISSING, DELAYED]
    assert seen.age[0, :, 0].tolist() == [0, -1, 2]


def test_each_pursuer_starts_in_its_own_band():
    for scenario in (1, 2):
        config = dataclasses.replace(MIXED, scenario=scenario)
        env = BatchedPursuit(config, 256)
        _, info = env.reset(seed=3)
        d = np.sqrt(((info["pursuer_pos"] - info["evader_pos"][:, :1]) ** 2).sum(-1))  # (B, NP)
        for i, (lo, hi) in enumerate(config.start_bands):
            assert (d[:, i] > lo).all() and (d[:, i] <= hi).all(), (scenario, i)


def test_shaping_and_the_boundary_penalty_use_each_pursuers_radii_and_the_evaders_the_mean():
    """One step of a heterogeneous team, every term computed here by hand: a pursuer's
    shaping from its own rc and rd (eq. 8), the evader's from the pursuers' mean radii
    (eq. 13), a blocked pursuer's penalty from its own radii."""
    config = EnvConfig(
        arena_size=(60, 60), n_pursuers=2, rc=[4, 10], rd=[8, 30], tau=0, boundary="wall"
    )
    params = as_params(config)
    state = core.initial_state(params, np.array([[[1, 20], [30, 20]]]), np.array([[[36, 20]]]))
    # pursuer 0 pushes into the west wall (stopped: penalty); pursuer 1 moves to 33
    new, tr, _ = core.transition(
        params, state, on_lattice(params, np.array([[[0, 20], [33, 20], [36, 20]]]), 2)
    )
    # pursuer 0 at (1, 20) is 35 cells from the evader: beyond its rd = 8 -> far shaping
    assert tr.pursuer_terms["reward/shaping"][0, 0] == pytest.approx(-(8 - 4) / 4)
    assert tr.pursuer_terms["reward/boundary"][0, 0] == pytest.approx(-(8 - 4) / 4)
    # pursuer 1 at 3 cells: fresh (rc = 10): (rc - d) / rc
    assert tr.pursuer_terms["reward/shaping"][0, 1] == pytest.approx((10 - 3) / 10)
    # the evader: mean true distance (35 + 3) / 2 = 19, mean radii rc 7, rd 19: middle band
    de, rc, rd = 19.0, 7.0, 19.0
    assert tr.evader_terms["reward/shaping"][0, 0] == pytest.approx((de - rc) / (rd - rc))
    assert Params.per_agent(params.rc, 1).tolist() == [[4.0, 10.0, 7.0]]


def test_a_heterogeneous_batch_equals_its_envs_alone_and_uniform_envs_are_unchanged():
    uniform = dataclasses.replace(MIXED, rc=10.0, rd=20.0)
    configs = [MIXED, uniform, dataclasses.replace(MIXED, scenario=2)]
    params = batch_params(configs, 3)
    assert params.rc.shape == (3, 3) and params.rc[1].tolist() == [10.0, 10.0, 10.0]
    rng = np.random.default_rng(0)
    moves = [(rng.integers(0, 9, (3, 3)), rng.integers(0, 13, (3, 1))) for _ in range(80)]
    batch = BatchedPursuit(configs, 3)
    batch.reset(seed=[1, 2, 3])
    together = [batch.step(pa, ea) for pa, ea in moves]
    for b, config in enumerate(configs):
        alone = BatchedPursuit(config, 1)
        alone.reset(seed=b + 1)
        for step, (pa, ea) in enumerate(moves):
            r = alone.step(pa[b : b + 1], ea[b : b + 1])
            t = together[step]
            for key in ("pursuer_pos", "evader_pos", "regime", "perceived_pos", "age"):
                np.testing.assert_array_equal(
                    r.info[key][0], t.info[key][b], err_msg=f"{key} {step}"
                )
            np.testing.assert_array_equal(r.pursuer_reward[0], t.pursuer_reward[b])
            np.testing.assert_array_equal(r.evader_reward[0], t.evader_reward[b])


def test_a_heterogeneous_episode_replays_from_its_log_and_draws_each_pursuers_rings(tmp_path):
    from crs_mujoco.record.caption import radii_caption
    from crs_mujoco.record.mcap.reader import read_log
    from crs_mujoco.record.mcap.scene import _scene_parts
    from crs_mujoco.record.mcap.verify import verify_log
    from crs_mujoco.record.mcap.writer import write_log
    from crs_mujoco.record.trace import EpisodeRecorder

    env = BatchedPursuit(MIXED, 2)
    env.reset(seed=4)
    recorder = EpisodeRecorder(lambda b, ep: ep == 0)
    recorder.start(env)
    while len(recorder.finished) < 2:
        obs = env.obs
        pa, ea = env.rule_actions()
        recorder.record(env, obs, pa, ea, env.step(pa, ea))
    path = tmp_path / "mixed.mcap"
    write_log(path, recorder.pop_finished(), {}, {"versions": {}, "git_revision": "x"})
    contents = read_log(path)
    assert contents.traces[0].config == MIXED
    assert verify_log(contents) == []
    parts = _scene_parts(MIXED)
    rings = [[np.hypot(ln.points[0].x, ln.points[0].y) for ln in s.lines[:2]] for s in parts.sensor]
    assert np.allclose(rings, [[20, 40], [5, 10], [5, 10]])
    assert radii_caption(MIXED) == "rc = 20/5/5   rd = 40/10/10"
    assert radii_caption(EnvConfig()) == "rc = 10   rd = 20"


# -- physical mode ------------------------------------------------------------------------
def test_per_agent_force_limits_and_radii_shape_each_body():
    from crs_mujoco.sim.physical import PhysicalArenas

    config = EnvConfig(
        dynamics="physical",
        boundary="wall",
        n_pursuers=2,
        pursuer_max_force=[8.0, 2.0],
        evader_max_force=4.0,
        body_radius=[0.3, 0.45, 0.4],
    )
    arenas = PhysicalArenas(config, 1)
    arenas.set_positions(np.array([[[20.0, 20.0], [20.0, 60.0], [60.0, 60.0]]]))
    moves = np.zeros((1, 3, 2), dtype=np.int64)
    moves[0, :2] = (2, 0)
    pos, _, _ = arenas.step(moves)
    first = pos[0, :2, 0] - 20.0
    assert first[0] > first[1]  # the stronger pursuer covers more from rest
    assert arenas.max_force[0, :, 0].tolist() == [8.0, 2.0, 4.0]
    sphere = arenas.model.geom_size[arenas._geom_of_agent[0], 0]
    assert np.allclose(sphere, np.array([0.3, 0.45, 0.4]) - arenas.margin)
    # each body meets the west wall at its own radius: held against it, its centre stops
    # there (within the soft contact's few centimetres)
    arenas.set_positions(np.array([[[3.0, 20.0], [3.0, 60.0], [60.0, 60.0]]]))
    moves[0, :2] = (-2, 0)
    for _ in range(6):
        pos, _, touched = arenas.step(moves)
    assert np.allclose(pos[0, :2, 0], [0.3, 0.45], atol=0.03)
    assert touched[0].tolist() == [True, True, False]
