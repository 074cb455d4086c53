"""`BatchedPursuit`: B envs in one MuJoCo model behave as B separate envs.

Covers batch/single equivalence across auto-resets, determinism, the lattice-exact
physics state, the auto-reset contract, ignored moves of agents out of play, action
validation, the rule policy and `autoreset=False`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from crs_mujoco import BatchedPursuit, EnvConfig
from crs_mujoco.game import core
from crs_mujoco.game.policies import uniform

B = 4
SEEDS = [11, 5, 2024, 7]

CONFIGS = {
    "default": EnvConfig(max_steps=40),
    "3v2": EnvConfig(
        arena_size=(30, 24),
        n_pursuers=3,
        n_evaders=2,
        max_steps=25,
        scenario=2,
        pursuer_mask="halfplane",
        evader_mask="none",
    ),
}


@pytest.fixture(
    params=[(name, boundary) for name in CONFIGS for boundary in ("exit", "wall")],
    ids=lambda p: f"{p[0]}-{p[1]}",
)
def cfg(request) -> EnvConfig:
    name, boundary = request.param
    return replace(CONFIGS[name], boundary=boundary)


def random_moves(obs, rng):
    return (
        uniform(obs.pursuer_mask.astype(bool), rng),
        uniform(obs.evader_mask.astype(bool), rng),
    )


def lattice(env: BatchedPursuit) -> np.ndarray:
    s = env.state
    return np.concatenate([s.pursuer_pos, s.evader_pos], axis=1)


def assert_obs_equal(a, b, rows=slice(None)):
    np.testing.assert_array_equal(a.pursuer[rows], b.pursuer)
    np.testing.assert_array_equal(a.pursuer_mask[rows], b.pursuer_mask)
    np.testing.assert_array_equal(a.evader[rows], b.evader)
    np.testing.assert_array_equal(a.evader_mask[rows], b.evader_mask)
    np.testing.assert_array_equal(a.perception.regime[rows], b.perception.regime)
    np.testing.assert_array_equal(a.perception.position[rows], b.perception.position)


INFO_KEYS = (
    "t",
    "episode",
    "pursuer_pos",
    "evader_pos",
    "pursuer_in_play",
    "evader_in_play",
    "regime",
    "perceived_pos",
    "pursuer_left",
    "evader_left",
    "captured",
    "outcome",
    "done",
    "success",
    "evader_exit",
    "episode_steps",
)


# -- batch == singles -----------------------------------------------------------------


def test_batch_equals_single_envs_step_for_step(cfg):
    batch = BatchedPursuit(cfg, B)
    singles = [BatchedPursuit(cfg, 1) for _ in range(B)]
    obs, info = batch.reset(seed=SEEDS)
    for b, env in enumerate(singles):
        o, i = env.reset(seed=SEEDS[b])
        assert_obs_equal(obs, o, slice(b, b + 1))
        for key in ("pursuer_pos", "evader_pos", "regime", "perceived_pos"):
            np.testing.assert_array_equal(info[key][b : b + 1], i[key])
    rng = np.random.default_rng(0)
    resets = 0
    for _ in range(200):
        pa, ea = random_moves(batch.obs, rng)
        res = batch.step(pa, ea)
        resets += int((res.terminated | res.truncated).sum())
        for b, env in enumerate(singles):
            r = env.step(pa[b : b + 1], ea[b : b + 1])
            row = slice(b, b + 1)
            assert_obs_equal(res.obs, r.obs, row)
            assert_obs_equal(res.final_obs, r.final_obs, row)
            np.testing.assert_array_equal(res.pursuer_reward[row], r.pursuer_reward)
            np.testing.assert_array_equal(res.evader_reward[row], r.evader_reward)
            np.testing.assert_array_equal(res.terminated[row], r.terminated)
            np.testing.assert_array_equal(res.truncated[row], r.truncated)
            for key in INFO_KEYS:
                np.testing.assert_array_equal(res.info[key][row], r.info[key], err_msg=key)
            for side in ("pursuer_terms", "evader_terms"):
                for term, value in res.info[side].items():
                    np.testing.assert_array_equal(value[row], r.info[side][term])
            np.testing.assert_array_equal(batch.state.pursuer_pos[row], env.state.pursuer_pos)
            np.testing.assert_array_equal(batch.state.evader_pos[row], env.state.evader_pos)
            np.testing.assert_array_equal(batch.state.history[row], env.state.history)
    # The run crossed several auto-resets in every configuration.
    assert resets >= B
    assert (batch.episode >= 1).all()


def test_int_seed_of_a_single_env_replays_env_0_of_a_batch_seeded_with_that_int():
    cfg = CONFIGS["default"]
    batch, single = BatchedPursuit(cfg, 3), BatchedPursuit(cfg, 1)
    _, info = batch.reset(seed=9)
    _, one = single.reset(seed=9)
    np.testing.assert_array_equal(info["pursuer_pos"][:1], one["pursuer_pos"])
    np.testing.assert_array_equal(info["evader_pos"][:1], one["evader_pos"])
    # An int seed gives every env its own stream: the envs do not all start alike.
    assert len({tuple(p.ravel()) for p in info["pursuer_pos"]}) == 3


# -- determinism ----------------------------------------------------------------------


def run_trajectory(cfg, seed, steps=120, num_envs=3):
    env = BatchedPursuit(cfg, num_envs)
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    out = [(info["pursuer_pos"].copy(), info["evader_pos"].copy())]
    for _ in range(steps):
        res = env.step(*random_moves(env.obs, rng))
        out.append(
            (
                res.info["pursuer_pos"].copy(),
                res.info["evader_pos"].copy(),
                res.pursuer_reward.copy(),
                res.evader_reward.copy(),
                res.terminated.copy(),
                res.truncated.copy(),
                res.obs.pursuer.copy(),
                res.obs.evader.copy(),
            )
        )
    return out


def test_same_seed_gives_identical_trajectories(cfg):
    a = run_trajectory(cfg, seed=[3, 4, 5])
    b = run_trajectory(cfg, seed=[3, 4, 5])
    for x, y in zip(a, b, strict=True):
        for u, v in zip(x, y, strict=True):
            np.testing.assert_array_equal(u, v)


def test_different_seeds_give_different_starts_and_trajectories():
    cfg = CONFIGS["default"]
    a = run_trajectory(cfg, seed=[3, 4, 5], steps=20)
    b = run_trajectory(cfg, seed=[6, 7, 8], steps=20)
    for env in range(3):
        assert not np.array_equal(a[0][0][env], b[0][0][env])
    assert any(not np.array_equal(x[1], y[1]) for x, y in zip(a, b))


def test_reset_without_seed_moves_on_to_the_next_episode_of_the_stream():
    cfg = CONFIGS["default"]
    env = BatchedPursuit(cfg, 2)
    env.reset(seed=[1, 2])
    _, info = env.reset()
    assert env.episode.tolist() == [1, 1]
    for b in range(2):
        p, e = env.sampler.sample(env.episode_rng(b, 1))
        np.testing.assert_array_equal(info["pursuer_pos"][b], p)
        np.testing.assert_array_equal(info["evader_pos"][b], e)
    # Re-seeding restarts the streams at episode 0.
    _, again = env.reset(seed=[1, 2])
    first = BatchedPursuit(cfg, 2).reset(seed=[1, 2])[1]
    assert env.episode.tolist() == [0, 0]
    np.testing.assert_array_equal(again["pursuer_pos"], first["pursuer_pos"])


# -- physics state --------------------------------------------------------------------


def test_qpos_equals_the_lattice_positions_after_every_step_and_reset(cfg):
    env = BatchedPursuit(cfg, 3)
    env.reset(seed=[1, 2, 3])
    qpos = env.dynamics.qpos
    assert qpos.shape == (3, cfg.n_agents, 2)
    assert np.shares_memory(qpos, env.dynamics.data.qpos)
    np.testing.assert_array_equal(qpos, lattice(env))
    rng = np.random.default_rng(1)
    resets = 0
    L, W = cfg.arena_size
    for _ in range(100):
        res = env.step(*random_moves(env.obs, rng))
        resets += int(res.info["done"].sum())
        np.testing.assert_array_equal(env.dynamics.qpos, lattice(env))
        np.testing.assert_array_equal(env.dynamics.qpos, np.rint(env.dynamics.qpos))
        if cfg.boundary == "wall":
            assert (qpos[..., 0] >= 1).all() and (qpos[..., 0] <= L - 1).all()
            assert (qpos[..., 1] >= 1).all() and (qpos[..., 1] <= W - 1).all()
    assert resets > 0
    env.reset(seed=[4, 5, 6])
    np.testing.assert_array_equal(env.dynamics.qpos, lattice(env))


def test_each_step_is_one_control_period_of_mujoco_time():
    cfg = replace(CONFIGS["default"], physics_substeps=3)
    env = BatchedPursuit(cfg, 2)
    env.reset(seed=[0, 1])
    t0 = env.dynamics.data.time
    for n in range(1, 6):
        env.step(np.full((2, 2), 1), np.full((2, 1), 8))
        assert env.dynamics.data.time == pytest.approx(t0 + n * env.dynamics.period_s, abs=1e-9)
    assert env.dynamics.period_s == pytest.approx(1.0)


# -- auto-reset -----------------------------------------------------------------------


def test_autoreset_returns_the_new_episode_and_keeps_the_final_observation():
    cfg = replace(CONFIGS["3v2"], max_steps=6, boundary="exit")
    env = BatchedPursuit(cfg, 3)
    env.reset(seed=[21, 22, 23])
    L, W = cfg.arena_size
    scale = np.array([L, W], dtype=np.float64)
    rng = np.random.default_rng(5)
    finished = 0
    for _ in range(40):
        episode_before = env.episode.copy()
        t_before = env.state.t.copy()
        res = env.step(*random_moves(env.obs, rng))
        info = res.info
        done = res.terminated | res.truncated
        np.testing.assert_array_equal(info["done"], done)
        np.testing.assert_array_equal(info["t"], t_before + 1)
        np.testing.assert_array_equal(info["episode"], episode_before)
        # The returned observations are those of the current state.
        assert_obs_equal(res.obs, core.observe(cfg, env.state))
        # final_obs shows where the step left the bodies, before any reset.
        np.testing.assert_allclose(
            res.final_obs.pursuer[..., :2], info["pursuer_pos"] / scale, rtol=1e-6
        )
        np.testing.assert_allclose(
            res.final_obs.evader[..., :2], info["evader_pos"] / scale, rtol=1e-6
        )
        for b in range(3):
            if done[b]:
                finished += 1
                assert env.episode[b] == episode_before[b] + 1
                assert env.state.t[b] == 0
                assert env.state.pursuer_in_play[b].all() and env.state.evader_in_play[b].all()
                p, e = env.sampler.sample(env.episode_rng(b, env.episode[b]))
                np.testing.assert_array_equal(env.state.pursuer_pos[b], p)
                np.testing.assert_array_equal(env.state.evader_pos[b], e)
                np.testing.assert_allclose(res.obs.pursuer[b, :, :2], p / scale, rtol=1e-6)
                assert not np.array_equal(res.obs.pursuer[b], res.final_obs.pursuer[b])
                assert info["t"][b] <= cfg.max_steps
                if res.truncated[b]:
                    assert info["t"][b] == cfg.max_steps and info["outcome"][b] == core.TRUNCATED
                assert info["episode_steps"][b] == (
                    info["t"][b] if info["success"][b] else cfg.max_steps
                )
                assert info["success"][b] == (info["outcome"][b] == core.CAPTURED_ALL)
            else:
                assert env.episode[b] == episode_before[b]
                assert env.state.t[b] == info["t"][b]
                np.testing.assert_array_equal(res.obs.pursuer[b], res.final_obs.pursuer[b])
                np.testing.assert_array_equal(res.obs.evader_mask[b], res.final_obs.evader_mask[b])
    assert finished >= 6


def test_new_episodes_start_in_the_scenario_band():
    for scenario in (1, 2):
        cfg = replace(CONFIGS["3v2"], scenario=scenario, max_steps=3)
        env = BatchedPursuit(cfg, 4)
        env.reset(seed=[0, 1, 2, 3])
        lo, hi = cfg.start_band
        L, W = cfg.arena_size
        for _ in range(9):
            s = env.state
            fresh = s.t == 0
            assigned = s.evader_pos[:, np.arange(cfg.n_pursuers) % cfg.n_evaders]
            d = np.sqrt(((s.pursuer_pos - assigned) ** 2).sum(-1))[fresh]
            assert ((d > lo) & (d <= hi)).all()
            cells = lattice(env)[fresh]
            assert (cells[..., 0] > 0).all() and (cells[..., 0] < L).all()
            assert (cells[..., 1] > 0).all() and (cells[..., 1] < W).all()
            for c in cells:
                assert len({tuple(x) for x in c.tolist()}) == cfg.n_agents
            env.step(np.full((4, 3), 8), np.full((4, 2), 8))


# -- agents out of play ---------------------------------------------------------------


def drive_out(env: BatchedPursuit, max_steps: int = 15):
    """Walk pursuer_0 and evader_0 of every env straight to their nearest x-wall, everyone
    else hovering; returns True once both are out of play everywhere with no env done."""
    L = env.config.arena_size[0]
    for _ in range(max_steps):
        s = env.state
        if not s.pursuer_in_play[:, 0].any() and not s.evader_in_play[:, 0].any():
            return True
        pa = np.full((env.num_envs, env.config.n_pursuers), 8)
        ea = np.full((env.num_envs, env.config.n_evaders), 8)
        pa[:, 0] = np.where(s.pursuer_pos[:, 0, 0] < L / 2, 3, 1)
        ea[:, 0] = np.where(s.evader_pos[:, 0, 0] < L / 2, 3, 1)
        res = env.step(pa, ea)
        if res.info["done"].any():
            return False
    s = env.state
    return not s.pursuer_in_play[:, 0].any() and not s.evader_in_play[:, 0].any()


def _drives_out(cfg, seed) -> bool:
    env = BatchedPursuit(cfg, 2, autoreset=False)
    env.reset(seed=[seed, seed + 1])
    return drive_out(env)


def test_moves_of_agents_out_of_play_are_ignored():
    cfg = EnvConfig(
        arena_size=(20, 20),
        n_pursuers=2,
        n_evaders=2,
        max_steps=60,
        pursuer_mask="none",
        evader_mask="none",
    )
    seed = next((s for s in range(50) if _drives_out(cfg, s)), None)
    assert seed is not None
    ref = BatchedPursuit(cfg, 2, autoreset=False)
    test = BatchedPursuit(cfg, 2, autoreset=False)
    for env in (ref, test):
        env.reset(seed=[seed, seed + 1])
        assert drive_out(env)
    junk_p = [0, 1, 5, 7, 9, 100, -1, -50]
    junk_e = [0, 4, 12, 13, 99, -1, -13, 11]
    steps = 0
    for j in range(8):
        # Everyone else hovers, so that the episode goes on.
        pa, ea = np.full((2, 2), 8), np.full((2, 2), 8)
        pa_junk, ea_junk = pa.copy(), ea.copy()
        pa_junk[:, 0] = junk_p[j]
        ea_junk[:, 0] = junk_e[j]
        pa[:, 0] = 8
        ea[:, 0] = 8
        before_p = test.state.pursuer_pos[:, 0].copy()
        before_e = test.state.evader_pos[:, 0].copy()
        r1 = ref.step(pa, ea)
        r2 = test.step(pa_junk, ea_junk)
        np.testing.assert_array_equal(test.state.pursuer_pos[:, 0], before_p)
        np.testing.assert_array_equal(test.state.evader_pos[:, 0], before_e)
        np.testing.assert_array_equal(test.dynamics.qpos, lattice(test))
        assert (r2.pursuer_reward[:, 0] == 0).all() and (r2.evader_reward[:, 0] == 0).all()
        for side in ("pursuer_terms", "evader_terms"):
            for value in r2.info[side].values():
                assert (value[:, 0] == 0).all()
        np.testing.assert_array_equal(r1.pursuer_reward, r2.pursuer_reward)
        np.testing.assert_array_equal(r1.evader_reward, r2.evader_reward)
        assert_obs_equal(r1.obs, r2.obs)
        np.testing.assert_array_equal(ref.state.pursuer_pos, test.state.pursuer_pos)
        np.testing.assert_array_equal(ref.state.evader_pos, test.state.evader_pos)
        steps += 1
        if r1.info["done"].any():
            break
    assert steps == 8


# -- action validation ----------------------------------------------------------------


@pytest.fixture
def env2() -> BatchedPursuit:
    env = BatchedPursuit(EnvConfig(), 2)
    env.reset(seed=[0, 1])
    return env


HOVER_P = np.full((2, 2), 8)
HOVER_E = np.full((2, 1), 8)


@pytest.mark.parametrize(
    "pa, ea, error, match",
    [
        (np.full((2,), 8), HOVER_E, ValueError, r"pursuer_actions must have shape .*\(2, 2\)"),
        (np.full((1, 2), 8), HOVER_E, ValueError, r"pursuer_actions must have shape"),
        (HOVER_P, np.full((2, 2), 8), ValueError, r"evader_actions must have shape .*\(2, 1\)"),
        (np.full((2, 2), 8.0), HOVER_E, TypeError, r"pursuer_actions must hold integers in 0\.\.8"),
        (HOVER_P, np.full((2, 1), 1.0), TypeError, r"evader_actions must hold integers in 0\.\.12"),
        (np.full((2, 2), True), HOVER_E, TypeError, r"pursuer_actions must hold integers"),
        (np.array([[8, 9], [8, 8]]), HOVER_E, ValueError, r"pursuer_1 of env 0\) = 9 .*0\.\.8"),
        (np.array([[8, 8], [-1, 8]]), HOVER_E, ValueError, r"pursuer_0 of env 1\) = -1 .*0\.\.8"),
        (HOVER_P, np.array([[8], [13]]), ValueError, r"evader_0 of env 1\) = 13 .*0\.\.12"),
        (HOVER_P, np.array([[-3], [8]]), ValueError, r"evader_0 of env 0\) = -3 .*0\.\.12"),
    ],
)
def test_bad_actions_raise_clear_errors_and_change_nothing(env2, pa, ea, error, match):
    qpos = env2.dynamics.qpos.copy()
    state = env2.state
    with pytest.raises(error, match=match):
        env2.step(pa, ea)
    assert env2.state is state
    assert (env2.state.t == 0).all()
    np.testing.assert_array_equal(env2.dynamics.qpos, qpos)
    assert env2.dynamics.data.time == 0.0


def test_in_range_actions_of_any_integer_kind_are_accepted(env2):
    env2.step([[8, 8], [8, 8]], [[8], [8]])
    env2.step(np.full((2, 2), 4, dtype=np.int8), np.full((2, 1), 12, dtype=np.uint8))
    assert (env2.state.t == 2).all()


def test_step_before_reset_raises():
    env = BatchedPursuit(EnvConfig(), 1)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.full((1, 2), 8), np.full((1, 1), 8))


@pytest.mark.parametrize("num_envs", [0, -1, 1.5, True])
def test_bad_num_envs_is_refused(num_envs):
    with pytest.raises(ValueError, match="num_envs"):
        BatchedPursuit(EnvConfig(), num_envs)


@pytest.mark.parametrize("seed", [[1, 2, 3], [1, -2], -1, [1.5, 2]])
def test_bad_seeds_are_refused(seed):
    env = BatchedPursuit(EnvConfig(), 2)
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=seed)


@pytest.mark.parametrize("seed", [1.5, 2.0, np.float64(3.0), True, "ab", b"ab", {1: 2}])
def test_a_seed_that_is_no_integer_is_refused_saying_seeds_are_integers(seed):
    """reset(seed=1.5) said "'float' object is not iterable"; b"ab" seeded 2 envs with
    97 and 98. Now one line naming seed, the value and what is allowed."""
    env = BatchedPursuit(EnvConfig(), 2)
    with pytest.raises(TypeError) as err:
        env.reset(seed=seed)
    message = str(err.value)
    assert f"seed={seed!r}" in message and "integer" in message and "2 " in message
    assert "\n" not in message


# -- rule policy ----------------------------------------------------------------------


@pytest.mark.parametrize("mask", ["paper", "halfplane", "none"])
@pytest.mark.parametrize("boundary", ["exit", "wall"])
def test_rule_actions_are_allowed_by_the_masks(mask, boundary):
    cfg = EnvConfig(
        arena_size=(40, 40),
        n_pursuers=3,
        n_evaders=2,
        max_steps=30,
        pursuer_mask=mask,
        evader_mask=mask,
        boundary=boundary,
    )
    env = BatchedPursuit(cfg, 4)
    env.reset(seed=[0, 1, 2, 3])
    for _ in range(60):
        pa, ea = env.rule_actions()
        obs = env.obs
        assert pa.shape == (4, 3) and ea.shape == (4, 2)
        assert (np.take_along_axis(obs.pursuer_mask, pa[..., None], -1) == 1).all()
        assert (np.take_along_axis(obs.evader_mask, ea[..., None], -1) == 1).all()
        # With nothing to aim at, the rule hovers.
        assert (pa[~obs.pursuer_aim.has_aim] == 8).all()
        env.step(pa, ea)


def test_rule_pursuers_capture_a_hovering_evader():
    cfg = EnvConfig(max_steps=30)
    env = BatchedPursuit(cfg, 4)
    env.reset(seed=[0, 1, 2, 3])
    success = np.zeros(4, dtype=bool)
    for _ in range(15):
        pa, _ = env.rule_actions()
        res = env.step(pa, np.full((4, 1), 8))
        success |= res.info["success"] & res.info["done"]
    # Scenario 1 starts within rc: the greedy pursuers close in within 10 steps.
    assert success.all()


# -- autoreset=False ------------------------------------------------------------------


def test_stepping_after_done_without_autoreset_raises():
    cfg = EnvConfig(max_steps=3)
    env = BatchedPursuit(cfg, 2, autoreset=False)
    env.reset(seed=[0, 1])
    for t in range(1, 4):
        res = env.step(np.full((2, 2), 8), np.full((2, 1), 8))
        assert res.truncated.tolist() == [t == 3, t == 3]
    # Without autoreset the finished state stays, and obs is its final observation.
    assert (env.state.t == 3).all()
    assert_obs_equal(res.obs, res.final_obs)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.full((2, 2), 8), np.full((2, 1), 8))
    env.reset(seed=[0, 1])
    assert (env.state.t == 0).all()
    env.step(np.full((2, 2), 8), np.full((2, 1), 8))


# -- no NaN ----------------------------------------------------------------------------


def _leaves(tree):
    """The arrays of a (nested) info dict or Observation."""
    if isinstance(tree, dict):
        for value in tree.values():
            yield from _leaves(value)
    elif isinstance(tree, tuple):
        for value in tree:
            yield from _leaves(value)
    elif tree is not None:
        yield np.asarray(tree)


@pytest.mark.parametrize(
    "config",
    [
        EnvConfig(arena_size=(30, 30), n_pursuers=3, n_evaders=2, scenario=2, max_steps=30),
        EnvConfig(packet_loss=0.5, max_report_age=4, tau_dist="geometric", rc=[10, 4]),
        EnvConfig(dynamics="physical", obstacles="random:4", boundary="wall", max_steps=30),
    ],
    ids=["grid-scenario2", "lossy-heterogeneous", "physical-obstacles"],
)
def test_observations_and_infos_hold_no_nan(config):
    """A missing evader's perceived position is the pursuer's own (as in the observation
    and the PettingZoo env's `sensor_position`); nothing the env returns is NaN."""
    env = BatchedPursuit(config, 3)
    obs, info = env.reset(seed=4)
    rng = np.random.default_rng(0)
    missing = 0
    for _ in range(60):
        for leaf in (*_leaves(info), *_leaves(obs)):
            assert not (leaf.dtype.kind == "f" and np.isnan(leaf).any())
        gone = info["regime"] == core.MISSING
        missing += np.count_nonzero(gone)
        own = np.broadcast_to(info["pursuer_pos"][:, :, None], info["perceived_pos"].shape)
        np.testing.assert_array_equal(info["perceived_pos"][gone], own[gone])
        out = env.step(*random_moves(obs, rng))
        obs, info = out.obs, out.info
    assert missing
