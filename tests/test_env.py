"""`PursuitEnv`, the PettingZoo parallel env (docs/rules.md: One control step, step 6).

PettingZoo's own conformance suites run with warnings turned into errors; the rest pins
the agents, spaces, infos, the life cycle of an agent that leaves play, truncation,
action validation (moves the mask forbids included, batched and here) and rendering.
The ecosystem's wrappers and the constructors are tested in test_ecosystem.py.
"""

from __future__ import annotations

import gc
import re
import warnings
import weakref
from dataclasses import replace

import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import data_equivalence
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, seed_test
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import AssertOutOfBoundsWrapper, OrderEnforcingWrapper

from crs_mujoco import EVADER_MOVES, PURSUER_MOVES, REGIMES, BatchedPursuit, EnvConfig, PursuitEnv
from crs_mujoco.game.sensor import DELAYED, FRESH, MISSING

CONFIGS = {
    "default": EnvConfig(),
    "wall-halfplane": EnvConfig(boundary="wall", pursuer_mask="halfplane", evader_mask="halfplane"),
    "3v2": EnvConfig(n_pursuers=3, n_evaders=2),
    "scenario2-3v2": EnvConfig(n_pursuers=3, n_evaders=2, scenario=2),
    "walled-1v1-none": EnvConfig(
        n_pursuers=1, boundary="wall", pursuer_mask="none", evader_mask="none"
    ),
    "walled-1v1-halfplane": EnvConfig(
        n_pursuers=1, boundary="wall", pursuer_mask="halfplane", evader_mask="halfplane"
    ),
    "lossy-channel": EnvConfig(packet_loss=0.5, tau_dist="uniform", tau_min=1, tau_max=6),
    # the channel (lossy, jittery, stale reports, ages in the observation) and a
    # heterogeneous team (docs/rules.md: Communication channel, Heterogeneous teams)
    "channel-mixed-team": EnvConfig(
        n_pursuers=3,
        rc=[15, 5, 5],
        rd=[30, 10, 10],
        tau=8,
        tau_dist="geometric",
        packet_loss=0.3,
        max_report_age=6,
        observation="paper+regime",
        boundary="wall",
    ),
}
PHYSICAL = {
    "physical-pillars": EnvConfig(dynamics="physical", obstacles="pillars", scenario=2),
    "physical-random-3v2": EnvConfig(
        dynamics="physical",
        boundary="wall",
        obstacles="random:6",
        n_pursuers=3,
        n_evaders=2,
        observation="paper+velocity",
    ),
}
"""Physical-mode configs for the conformance tests (docs/rules.md: Physical mode)."""
TERMS = {"reward/shaping", "reward/boundary", "reward/capture"}
SENSOR_KEYS = ("sensor_regime", "sensor_position", "sensor_age")
HOVER_ONLY_P = [0] * 8 + [1]
HOVER_ONLY_E = [0] * 8 + [1] + [0] * 4


def hover(env: PursuitEnv) -> dict:
    return {a: 8 for a in env.agents}


HETEROGENEOUS_AGENTS = (
    "Agents have different action space sizes",
    "Agents have different observation space sizes",
    "Observations are different shapes",
)
"""`api_test`'s advisories for envs whose agents differ (pursuers 9 moves, evaders 13)."""


def aec(cfg: EnvConfig):
    """The AEC env of `cfg`, wrapped as `crs_mujoco.env` wraps it."""
    return OrderEnforcingWrapper(AssertOutOfBoundsWrapper(parallel_to_aec_wrapper(PursuitEnv(cfg))))


# -- conformance ----------------------------------------------------------------------
# PettingZoo's four suites exactly as PettingZoo ships them (no comparison patched),
# warnings as errors: observations and infos must hold no NaN, since the seed tests
# compare them with `np.allclose`, for which NaN differs from NaN.

SUITES = {**CONFIGS, **PHYSICAL}


@pytest.mark.parametrize("name", list(SUITES))
def test_pettingzoo_parallel_api(name):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(PursuitEnv(SUITES[name]), num_cycles=500)


@pytest.mark.parametrize("name", list(SUITES))
def test_pettingzoo_parallel_seed(name):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_seed_test(lambda: PursuitEnv(SUITES[name]), num_cycles=300)


@pytest.mark.parametrize("name", list(SUITES))
def test_pettingzoo_aec_api_and_seed(name):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for message in HETEROGENEOUS_AGENTS:
            warnings.filterwarnings("ignore", message=message)
        api_test(aec(SUITES[name]), num_cycles=300)
        seed_test(lambda: aec(SUITES[name]), num_cycles=200)


def test_the_suites_meet_missing_evaders():
    """Under random moves, as the seed tests play, these configs lose sight of evaders
    (what made the seed tests fail while a missing evader's sensor_position was NaN)."""
    rng = np.random.default_rng(0)
    for name in ("scenario2-3v2", "walled-1v1-none", "walled-1v1-halfplane"):
        env = PursuitEnv(SUITES[name])
        _, infos = env.reset(seed=0)
        missing = 0
        for _ in range(300):
            if not env.agents:
                _, infos = env.reset()
            missing += sum(
                int((info["sensor_regime"] == MISSING).sum())
                for a, info in infos.items()
                if a.startswith("pursuer")
            )
            actions = {a: int(rng.integers(env.action_space(a).n)) for a in env.agents}
            _, _, _, _, infos = env.step(actions)
        assert missing, name


def test_env_is_a_thin_shell_over_one_batched_env():
    cfg = CONFIGS["3v2"]
    env, core = PursuitEnv(cfg), BatchedPursuit(cfg, 1, autoreset=False)
    obs, _ = env.reset(seed=17)
    core_obs, _ = core.reset(seed=17)
    rng = np.random.default_rng(0)
    for _ in range(40):
        for a in env.agents:
            role, k = a.split("_")
            vec = (core_obs.pursuer if role == "pursuer" else core_obs.evader)[0, int(k)]
            np.testing.assert_array_equal(obs[a]["observation"], vec)
        if not env.agents:
            break
        pa = rng.integers(0, 9, (1, cfg.n_pursuers))
        ea = rng.integers(0, 13, (1, cfg.n_evaders))
        actions = {
            a: int((pa if a.startswith("pursuer") else ea)[0, int(a.split("_")[1])])
            for a in env.agents
        }
        obs, rewards, *_ = env.step(actions)
        res = core.step(pa, ea)
        core_obs = res.final_obs
        for a, r in rewards.items():
            role, k = a.split("_")
            ref = res.pursuer_reward if role == "pursuer" else res.evader_reward
            assert r == ref[0, int(k)]


# -- agents and spaces ----------------------------------------------------------------


def test_agents_and_spaces():
    cfg = CONFIGS["3v2"]
    env = PursuitEnv(cfg)
    assert env.possible_agents == ["pursuer_0", "pursuer_1", "pursuer_2", "evader_0", "evader_1"]
    obs, infos = env.reset(seed=0)
    assert env.agents == env.possible_agents
    assert set(obs) == set(infos) == set(env.possible_agents)
    for agent in env.possible_agents:
        pursuer = agent.startswith("pursuer")
        n_moves = 9 if pursuer else 13
        dim = 2 + 2 * (cfg.n_evaders if pursuer else cfg.n_pursuers)
        assert env.action_space(agent) == spaces.Discrete(n_moves)
        space = env.observation_space(agent)
        assert isinstance(space, spaces.Dict)
        assert set(space.spaces) == {"observation", "action_mask"}
        assert space["observation"].shape == (dim,) and space["observation"].dtype == np.float32
        assert space["action_mask"].shape == (n_moves,) and space["action_mask"].dtype == np.int8
        o = obs[agent]
        assert set(o) == {"observation", "action_mask"}
        assert o["observation"].dtype == np.float32 and o["observation"].shape == (dim,)
        assert o["action_mask"].dtype == np.int8 and o["action_mask"].shape == (n_moves,)
        assert set(np.unique(o["action_mask"])) <= {0, 1}
        assert space.contains(o)
    with pytest.raises(ValueError, match="pursuer_3"):
        env.action_space("pursuer_3")
    with pytest.raises(ValueError, match="pursuer_3"):
        env.observation_space("pursuer_3")


def test_spaces_are_built_once_and_do_not_keep_the_env_alive():
    """The same space objects every call, and a discarded env is garbage-collected."""
    env = PursuitEnv(CONFIGS["3v2"])
    for agent in env.possible_agents:
        assert env.observation_space(agent) is env.observation_space(agent)
        assert env.action_space(agent) is env.action_space(agent)
        assert env.observation_space(agent) is env.observation_spaces[agent]
    env.reset(seed=0)
    env.step(hover(env))
    ref = weakref.ref(env)
    del env
    gc.collect()
    assert ref() is None


def test_mask_in_info_gives_box_observations_and_the_mask_in_the_infos():
    """mask_in="info": Box spaces, vector observations, int8 masks in reset's and step's infos."""
    cfg = CONFIGS["3v2"]
    env, ref = PursuitEnv(cfg, mask_in="info"), PursuitEnv(cfg)
    obs, infos = env.reset(seed=5)
    ref_obs, _ = ref.reset(seed=5)
    for _ in range(2):
        for agent in env.agents:
            space = env.observation_space(agent)
            assert isinstance(space, spaces.Box)
            assert space == ref.observation_space(agent)["observation"]
            assert space.contains(obs[agent])
            np.testing.assert_array_equal(obs[agent], ref_obs[agent]["observation"])
            mask = infos[agent]["action_mask"]
            assert mask.dtype == np.int8 and mask.shape == (env.action_space(agent).n,)
            np.testing.assert_array_equal(mask, ref_obs[agent]["action_mask"])
        obs, _, _, _, infos = env.step(hover(env))
        ref_obs, *_ = ref.step(hover(ref))
    assert "action_mask" not in ref.reset(seed=0)[1]["pursuer_0"]
    with pytest.raises(ValueError, match=r"mask_in='obs'.*'observation', 'info'"):
        PursuitEnv(cfg, mask_in="obs")


def test_state_space_holds_the_state_and_metadata_names_the_video_fps():
    """`state_space` is a Box of `state()`'s shape and dtype; render_fps is the videos' 10."""
    env = PursuitEnv(CONFIGS["3v2"])
    env.reset(seed=1)
    state = env.state()
    assert isinstance(env.state_space, spaces.Box)
    assert env.state_space.shape == state.shape == (10,) and state.dtype == np.float32
    assert env.state_space.contains(state)
    assert PursuitEnv.metadata["render_fps"] == 10


def test_observation_is_own_position_then_the_others_over_the_arena_size():
    cfg = EnvConfig(arena_size=(50, 40), n_pursuers=2, n_evaders=1)
    env = PursuitEnv(cfg)
    obs, infos = env.reset(seed=4)
    scale = np.array([50, 40])
    e = np.array(infos["evader_0"]["position"])
    p = [np.array(infos[f"pursuer_{i}"]["position"]) for i in range(2)]
    # Scenario 1 starts within rc: both pursuers see the evader fresh.
    for i in range(2):
        np.testing.assert_allclose(
            obs[f"pursuer_{i}"]["observation"],
            np.concatenate([p[i], e]) / np.tile(scale, 2),
            rtol=1e-6,
        )
    np.testing.assert_allclose(
        obs["evader_0"]["observation"],
        np.concatenate([e, p[0], p[1]]) / np.tile(scale, 3),
        rtol=1e-6,
    )


# -- infos ----------------------------------------------------------------------------


def check_infos(env, infos, rewards=None):
    """Check dtypes, shapes and values of `infos`; yield each pursuer's regimes."""
    core = env.core.state
    NE, tau = env.config.n_evaders, env.config.tau
    for agent in env.agents if rewards is None else rewards:
        info = infos[agent]
        role, k = agent.split("_")
        assert set(info) == {"position"} | TERMS | (
            set(SENSOR_KEYS) if role == "pursuer" else set()
        )
        pos = (core.pursuer_pos if role == "pursuer" else core.evader_pos)[0, int(k)]
        assert info["position"].dtype == np.float64 and info["position"].shape == (2,)
        np.testing.assert_array_equal(info["position"], pos)
        assert all(type(info[t]) is float for t in TERMS)
        if rewards is None:
            assert all(info[t] == 0.0 for t in TERMS)
        else:
            assert rewards[agent] == pytest.approx(sum(info[t] for t in TERMS), abs=1e-12)
        if role == "pursuer":
            regime, position, age = (info[k] for k in SENSOR_KEYS)
            assert regime.dtype == np.int8 and regime.shape == (NE,)
            assert position.dtype == np.float64 and position.shape == (NE, 2)
            assert age.dtype == np.int64 and age.shape == (NE,)
            assert set(regime.tolist()) <= set(range(len(REGIMES)))
            missing = regime == MISSING
            assert not np.isnan(position).any()
            own = np.broadcast_to(info["position"], position.shape)
            np.testing.assert_array_equal(position[missing], own[missing])  # own where missing
            expected_age = np.select([regime == FRESH, regime == DELAYED], [0, tau], -1)
            np.testing.assert_array_equal(age, expected_age)
            fresh = regime == FRESH
            np.testing.assert_array_equal(position[fresh], core.evader_pos[0][fresh])
            yield from (REGIMES[r] for r in regime.tolist())


def test_infos_after_reset_and_step():
    cfg = EnvConfig(arena_size=(40, 40), n_pursuers=3, n_evaders=2, scenario=2, max_steps=60)
    env = PursuitEnv(cfg)
    _, infos = env.reset(seed=3)
    seen = set(check_infos(env, infos))
    rng = np.random.default_rng(1)
    for _ in range(60):
        if not env.agents:
            env.reset()
        actions = {a: int(rng.integers(env.action_space(a).n)) for a in env.agents}
        _, rewards, _, _, infos = env.step(actions)
        assert set(infos) == set(rewards)
        seen |= set(check_infos(env, infos, rewards))
    assert seen == {"fresh", "delayed", "missing"}


def test_sensor_infos_of_a_missing_then_delayed_evader():
    """Scenario 2 starts beyond rc: missing (own position, age -1) until t = tau, then
    delayed (age tau)."""
    cfg = EnvConfig(arena_size=(40, 40), scenario=2, tau=3, boundary="wall")
    env = PursuitEnv(cfg)
    _, infos = env.reset(seed=0)
    evader_track = [infos["evader_0"]["position"]]
    assert (infos["pursuer_0"]["sensor_regime"] == MISSING).all()
    delayed_seen = set()
    for t in range(1, 6):
        _, rewards, _, _, infos = env.step(hover(env) | {"evader_0": 4})  # evader one cell north
        list(check_infos(env, infos, rewards))
        evader_track.append(infos["evader_0"]["position"])
        for p in ("pursuer_0", "pursuer_1"):
            info = infos[p]
            if t < cfg.tau:
                assert info["sensor_regime"].tolist() == [MISSING]
                np.testing.assert_array_equal(info["sensor_position"][0], info["position"])
                assert info["sensor_age"].tolist() == [-1]
            else:  # the band of the true distance now, the report tau steps old
                d = np.linalg.norm(info["position"] - evader_track[t])
                band = FRESH if d <= cfg.rc else DELAYED if d <= cfg.rd else MISSING
                assert info["sensor_regime"].tolist() == [band]
                if band == DELAYED:
                    delayed_seen.add(p)
                    assert info["sensor_age"].tolist() == [cfg.tau]
                    np.testing.assert_array_equal(
                        info["sensor_position"][0], evader_track[t - cfg.tau]
                    )
                    assert not np.array_equal(info["sensor_position"][0], evader_track[t])
    assert "pursuer_0" in delayed_seen, "seed 0 should keep pursuer_0 between rc and rd"


# -- agents leaving play --------------------------------------------------------------


def walk_pursuer_0_out(env: PursuitEnv, seed: int):
    """Reset with `seed`, then walk pursuer_0 to its nearest x-wall, everyone else hovering.

    Returns (step index, step outputs) of the step in which it left, or None if the
    episode ended otherwise first.
    """
    env.reset(seed=seed)
    L = env.config.arena_size[0]
    for n in range(1, 30):
        x = env.core.state.pursuer_pos[0, 0, 0]
        actions = hover(env) | {"pursuer_0": 3 if x < L / 2 else 1}
        out = env.step(actions)
        if "pursuer_0" not in env.agents:
            return n, out
        if not env.agents:
            return None
    return None


def first_seed(predicate, limit=50):
    seed = next((s for s in range(limit) if predicate(s)), None)
    assert seed is not None
    return seed


CFG_SMALL = EnvConfig(arena_size=(20, 20), max_steps=60)


def leaves_alone(s):
    out = walk_pursuer_0_out(PursuitEnv(CFG_SMALL), s)
    return out is not None and out[1][2] == {
        "pursuer_0": True,
        "pursuer_1": False,
        "evader_0": False,
    }


def test_agent_leaving_play_gets_final_obs_then_disappears():
    env = PursuitEnv(CFG_SMALL)
    seed = first_seed(leaves_alone)
    _, (obs, rewards, terms, truncs, infos) = walk_pursuer_0_out(env, seed)
    assert (
        set(obs)
        == set(rewards)
        == set(terms)
        == set(truncs)
        == set(infos)
        == {
            "pursuer_0",
            "pursuer_1",
            "evader_0",
        }
    )
    assert terms == {"pursuer_0": True, "pursuer_1": False, "evader_0": False}
    assert truncs == {"pursuer_0": False, "pursuer_1": False, "evader_0": False}
    assert obs["pursuer_0"]["action_mask"].tolist() == HOVER_ONLY_P
    assert env.observation_space("pursuer_0").contains(obs["pursuer_0"])
    x, y = infos["pursuer_0"]["position"]
    assert x in (0, -1, 20, 21)
    list(check_infos(env, infos, rewards))
    # rc = 10, rd = 20: the boundary penalty is (20 - 10)/10.
    assert infos["pursuer_0"]["reward/boundary"] == -1.0
    assert rewards["pursuer_0"] == pytest.approx(sum(infos["pursuer_0"][t] for t in TERMS))
    assert env.agents == ["pursuer_1", "evader_0"]
    # No observation after it: the next step returns nothing for it.
    obs, rewards, terms, truncs, infos = env.step(hover(env))
    for d in (obs, rewards, terms, truncs, infos):
        assert set(d) == {"pursuer_1", "evader_0"}
    # The evader no longer observes it: it is padded with the evader's own position.
    o = obs["evader_0"]["observation"]
    np.testing.assert_array_equal(o[2:4], o[0:2])


def test_capture_terminates_every_agent():
    env = PursuitEnv(EnvConfig())
    env.reset(seed=0)
    for _ in range(20):
        pa, _ = env.core.rule_actions()
        actions = {"pursuer_0": int(pa[0, 0]), "pursuer_1": int(pa[0, 1]), "evader_0": 8}
        obs, rewards, terms, truncs, infos = env.step(actions)
        if not env.agents:
            break
    assert env.agents == []
    assert terms == dict.fromkeys(["pursuer_0", "pursuer_1", "evader_0"], True)
    assert truncs == dict.fromkeys(["pursuer_0", "pursuer_1", "evader_0"], False)
    assert infos["evader_0"]["reward/capture"] == -100.0
    capturers = [
        a
        for a in ("pursuer_0", "pursuer_1")
        if np.array_equal(infos[a]["position"], infos["evader_0"]["position"])
    ]
    assert capturers
    for a in capturers:
        assert infos[a]["reward/capture"] == 100.0
    list(check_infos(env, infos, rewards))
    # The captured evader is out of play: every pursuer now misses it.
    for a in ("pursuer_0", "pursuer_1"):
        assert infos[a]["sensor_regime"].tolist() == [MISSING]
        np.testing.assert_array_equal(infos[a]["sensor_position"][0], infos[a]["position"])
        assert infos[a]["sensor_age"].tolist() == [-1]
    assert obs["evader_0"]["action_mask"].tolist() == HOVER_ONLY_E
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def test_truncation_at_max_steps():
    env = PursuitEnv(EnvConfig(max_steps=5))
    env.reset(seed=2)
    for t in range(1, 6):
        assert len(env.agents) == 3
        _, _, terms, truncs, _ = env.step(hover(env))
        assert terms == dict.fromkeys(env.possible_agents, False)
        assert truncs == dict.fromkeys(env.possible_agents, t == 5)
    assert env.agents == []
    env.reset()
    assert env.agents == env.possible_agents


def test_agent_leaving_in_the_truncation_step_is_terminated_not_truncated():
    seed = first_seed(leaves_alone)
    n, _ = walk_pursuer_0_out(PursuitEnv(CFG_SMALL), seed)
    env = PursuitEnv(replace(CFG_SMALL, max_steps=n))
    n_again, (_, _, terms, truncs, _) = walk_pursuer_0_out(env, seed)
    assert n_again == n
    assert terms == {"pursuer_0": True, "pursuer_1": False, "evader_0": False}
    assert truncs == {"pursuer_0": False, "pursuer_1": True, "evader_0": True}
    assert env.agents == []


# -- bad actions ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "change, error, match",
    [
        ({"pursuer_1": None}, ValueError, r"pursuer_1"),
        ({"evader_0": None}, ValueError, r"evader_0"),
        ({"pursuer_0": 9}, ValueError, r"pursuer_0 = 9 .*0\.\.8"),
        ({"pursuer_1": -1}, ValueError, r"pursuer_1 = -1 .*0\.\.8"),
        ({"evader_0": 13}, ValueError, r"evader_0 = 13 .*0\.\.12"),
        ({"evader_0": -2}, ValueError, r"evader_0 = -2 .*0\.\.12"),
        ({"pursuer_0": 1.0}, TypeError, r"pursuer_0 must be an integer in 0\.\.8"),
        ({"pursuer_0": True}, TypeError, r"pursuer_0"),
        ({"evader_0": "3"}, TypeError, r"evader_0 must be an integer in 0\.\.12"),
        ({"evader_0": np.float32(2)}, TypeError, r"evader_0"),
        ({"pursuer_7": 0}, ValueError, r"pursuer_7"),
        ({"agent_x": 0}, ValueError, r"agent_x"),
    ],
)
def test_bad_actions_raise_naming_the_agent(change, error, match):
    env = PursuitEnv(EnvConfig())
    env.reset(seed=0)
    actions = hover(env)
    for agent, value in change.items():
        if value is None:
            del actions[agent]
        else:
            actions[agent] = value
    with pytest.raises(error, match=match):
        env.step(actions)
    assert env.core.state.t[0] == 0
    assert env.agents == env.possible_agents


def test_actions_for_agents_that_left_play_are_ignored_whatever_their_value():
    """After pursuer_0 leaves, any value sent for it changes nothing; unknown names still fail."""
    seed = first_seed(leaves_alone)
    runs = []
    for junk in (None, 8, 99, "north", 1.5):
        env = PursuitEnv(CFG_SMALL)
        walk_pursuer_0_out(env, seed)
        assert "pursuer_0" not in env.agents
        out = [env.step(hover(env) | {"pursuer_0": junk}) for _ in range(3)]
        runs.append((out, env.core.state.pursuer_pos.copy(), env.core.state.t.copy()))
    for out, pos, t in runs[1:]:
        np.testing.assert_array_equal(pos, runs[0][1])
        np.testing.assert_array_equal(t, runs[0][2])
        assert data_equivalence(out[-1][1], runs[0][0][-1][1])  # rewards
        assert all("pursuer_0" not in part for step in out for part in step)
    with pytest.raises(ValueError, match=r"unknown agents \['pursuer_9'\]"):
        env.step(hover(env) | {"pursuer_9": 8})


@pytest.mark.parametrize("seed", [1.5, 2.0, np.float64(3.0), True, "7", [3], -1])
def test_a_seed_that_is_no_non_negative_integer_is_refused(seed):
    """PettingZoo's reset takes None or an int: anything else is one line naming seed,
    the value and what is allowed, before anything changes."""
    env = PursuitEnv(EnvConfig())
    with pytest.raises((TypeError, ValueError)) as err:
        env.reset(seed=seed)
    message = str(err.value)
    assert f"seed={seed!r}" in message and "non-negative integer" in message
    assert err.type is (ValueError if seed == -1 else TypeError)
    assert not env.agents
    env.reset(seed=np.int64(3))  # numpy integers are integers
    assert env.agents


def test_numpy_integer_actions_are_accepted():
    env = PursuitEnv(EnvConfig())
    env.reset(seed=0)
    env.step({"pursuer_0": np.int64(8), "pursuer_1": np.array(8), "evader_0": np.uint8(12)})
    assert env.core.state.t[0] == 1


# -- rendering ------------------------------------------------------------------------

RENDER_CFG = EnvConfig(arena_size=(20, 20))


def distinct_colours(frame: np.ndarray) -> int:
    return len(np.unique(frame.reshape(-1, 3), axis=0))


def test_render_mode_none_returns_none_and_bad_modes_are_refused():
    env = PursuitEnv(EnvConfig())
    env.reset(seed=0)
    assert env.render() is None
    with pytest.raises(ValueError, match="render_mode"):
        PursuitEnv(EnvConfig(), render_mode="human")


def test_render_returns_a_frame_that_is_not_blank():
    env = PursuitEnv(RENDER_CFG, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(hover(env))
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.shape[0] > 0 and frame.shape[1] > 0
    assert distinct_colours(frame) > 1
    env.close()


def test_render_right_after_reset_is_not_blank():
    env = PursuitEnv(RENDER_CFG, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape[2] == 3 and frame.dtype == np.uint8
    assert distinct_colours(frame) > 1
    env.close()


def blob_cell(frame: np.ndarray, config: EnvConfig, colour: str) -> tuple[float, float]:
    """Lattice cell of the centroid of the evader-blue / pursuer-red pixels of a top view."""
    f = frame.astype(np.int64)
    if colour == "blue":
        hit = f[..., 2] - f[..., 0] > 60
    else:
        hit = f[..., 0] - f[..., 1] > 60
    ys, xs = np.nonzero(hit)
    assert len(xs) > 0
    h, w = frame.shape[:2]
    L, W = config.arena_size
    # The top camera is orthographic, centred on the arena, its vertical extent
    # fovy = max(L, W) * margin; models/arena.xml and mjcf.compose_env_mjcf. The view
    # lies between the caption band and the legend band (record/video.py), at the
    # frame's width.
    from crs_mujoco.record.caption import caption_rows
    from crs_mujoco.record.legend import legend_rows

    band = caption_rows(w, h)
    view = h - band - legend_rows(w, h)
    extent = max(L, W) * 1.06
    px_per_cell = view / extent
    x = L / 2 + (xs.mean() + 0.5 - w / 2) / px_per_cell
    y = W / 2 - (ys.mean() + 0.5 - band - view / 2) / px_per_cell
    return x, y


def test_render_shows_the_evader_at_its_start_cell_after_a_hover_step():
    # The frame shows the evader sphere at a lattice position of the episode.
    env = PursuitEnv(RENDER_CFG, render_mode="rgb_array")
    env.reset(seed=0)
    start = env.core.state.evader_pos[0, 0].tolist()
    env.step(hover(env))
    x, y = blob_cell(env.render(), RENDER_CFG, "blue")
    assert abs(x - start[0]) < 0.3 and abs(y - start[1]) < 0.3


def test_render_shows_the_current_positions():
    env = PursuitEnv(RENDER_CFG, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(hover(env))
    e = env.core.state.evader_pos[0, 0]
    move = 1 if e[0] < 10 else 3  # two cells towards the middle
    env.step(hover(env) | {"evader_0": move})
    e = env.core.state.evader_pos[0, 0].tolist()
    assert "evader_0" in env.agents
    x, y = blob_cell(env.render(), RENDER_CFG, "blue")
    assert abs(x - e[0]) < 0.3 and abs(y - e[1]) < 0.3


# -- moves the mask forbids (EnvConfig.invalid_moves) ---------------------------------

MASKED = EnvConfig(arena_size=(30, 30), n_pursuers=2, n_evaders=1)


def forbidden_move(mask: np.ndarray) -> int:
    """A move the (M,) mask forbids (the paper's mask always forbids some)."""
    return int(np.flatnonzero(mask == 0)[0])


def test_invalid_moves_is_validated():
    """EnvConfig.invalid_moves accepts execute / hover / error only, and defaults to execute."""
    assert EnvConfig().invalid_moves == "execute"
    with pytest.raises(ValueError, match=r"invalid_moves='skip'.*'execute', 'hover', 'error'"):
        EnvConfig(invalid_moves="skip")


def test_mixed_batches_must_share_invalid_moves():
    """One batch applies one invalid_moves choice."""
    with pytest.raises(ValueError, match="must share invalid_moves"):
        BatchedPursuit([MASKED, replace(MASKED, invalid_moves="hover")], 2)


@pytest.mark.parametrize("mode", ["execute", "hover"])
def test_batched_forbidden_moves_are_executed_or_replaced_by_hover(mode):
    """execute: the forbidden move is made (today's behaviour); hover: the agent stays."""
    core = BatchedPursuit(replace(MASKED, invalid_moves=mode), 2, autoreset=False)
    obs, _ = core.reset(seed=7)
    pa, ea = core.rule_actions()
    pa[1, 0] = forbidden_move(obs.pursuer_mask[1, 0])
    ea[0, 0] = forbidden_move(obs.evader_mask[0, 0])
    before_p, before_e = core.state.pursuer_pos.copy(), core.state.evader_pos.copy()
    res = core.step(pa, ea)
    moved_p = res.info["pursuer_pos"][1, 0] - before_p[1, 0]
    moved_e = res.info["evader_pos"][0, 0] - before_e[0, 0]
    if mode == "execute":
        np.testing.assert_array_equal(moved_p, PURSUER_MOVES[pa[1, 0]])
        np.testing.assert_array_equal(moved_e, EVADER_MOVES[ea[0, 0]])
    else:
        assert not moved_p.any() and not moved_e.any()
    # The allowed moves of the other agents are made either way.
    np.testing.assert_array_equal(
        res.info["pursuer_pos"][0, 0] - before_p[0, 0], PURSUER_MOVES[pa[0, 0]]
    )


def test_batched_error_names_agent_env_move_and_allowed_moves_and_moves_nothing():
    """error: ValueError naming the agent, env, move and allowed moves; nothing moved."""
    core = BatchedPursuit(replace(MASKED, invalid_moves="error"), 2)
    obs, _ = core.reset(seed=7)
    pa, ea = core.rule_actions()
    core.step(pa, ea)  # allowed moves pass
    obs = core.obs
    pa, ea = core.rule_actions()
    bad = forbidden_move(obs.pursuer_mask[1, 1])
    pa[1, 1] = bad
    allowed = np.flatnonzero(obs.pursuer_mask[1, 1]).tolist()
    t, pos = core.state.t.copy(), core.state.pursuer_pos.copy()
    with pytest.raises(ValueError) as err:
        core.step(pa, ea)
    msg = str(err.value)
    assert "pursuer_1 of env 1" in msg and f"= {bad} " in msg
    assert f"allowed moves are {allowed}" in msg
    np.testing.assert_array_equal(core.state.t, t)
    np.testing.assert_array_equal(core.state.pursuer_pos, pos)
    ea[0, 0] = forbidden_move(obs.evader_mask[0, 0])
    pa, _ = core.rule_actions()
    with pytest.raises(ValueError, match="evader_0 of env 0"):
        core.step(pa, ea)


def test_batched_agents_out_of_play_are_not_checked_against_their_masks():
    """error: the action of an agent out of play is ignored, allowed by its mask or not."""
    walked = PursuitEnv(CFG_SMALL)
    walk_pursuer_0_out(walked, first_seed(leaves_alone))
    core = BatchedPursuit(replace(CFG_SMALL, invalid_moves="error"), 1, autoreset=False)
    core.restore(walked.core.snapshot())
    assert not core.state.pursuer_in_play[0, 0]
    assert core.obs.pursuer_mask[0, 0].tolist() == HOVER_ONLY_P
    pa, ea = core.rule_actions()
    for junk in (0, 99, -5):
        pa[0, 0] = junk
        core.restore(walked.core.snapshot())
        core.step(pa, ea)


def allowed_moves(obs: dict) -> dict:
    """The first move each agent's mask allows."""
    return {a: int(np.flatnonzero(o["action_mask"])[0]) for a, o in obs.items()}


@pytest.mark.parametrize("mode", ["execute", "hover", "error"])
def test_pettingzoo_env_follows_invalid_moves(mode):
    """The PettingZoo shell behaves as the batched core: execute, hover, or a clear error."""
    env = PursuitEnv(replace(MASKED, invalid_moves=mode))
    obs, infos = env.reset(seed=7)
    bad = forbidden_move(obs["pursuer_1"]["action_mask"])
    before = np.asarray(infos["pursuer_1"]["position"])
    actions = allowed_moves(obs) | {"pursuer_1": bad}
    if mode == "error":
        allowed = np.flatnonzero(obs["pursuer_1"]["action_mask"]).tolist()
        match = re.escape(f"pursuer_1 of env 0) = {bad} is forbidden by its action mask: ")
        match += re.escape(f"allowed moves are {allowed}")
        with pytest.raises(ValueError, match=match):
            env.step(actions)
        assert env.core.state.t[0] == 0 and env.agents == env.possible_agents
        env.step(allowed_moves(obs))  # the env goes on with allowed moves
        return
    _, _, _, _, infos = env.step(actions)
    expected = PURSUER_MOVES[bad] if mode == "execute" else np.zeros(2)
    np.testing.assert_array_equal(np.asarray(infos["pursuer_1"]["position"]) - before, expected)


def test_step_before_reset_and_after_the_end_say_which():
    """step() before any reset() said 'the episode has ended', of an episode never begun."""
    env = PursuitEnv(EnvConfig(n_pursuers=1, boundary="wall", max_steps=1))
    with pytest.raises(RuntimeError, match=r"no episode has begun: call reset\(\) before step\(\)"):
        env.step({})
    env.reset(seed=0)
    env.step({a: 0 for a in env.agents})  # max_steps = 1: truncated
    assert env.agents == []
    with pytest.raises(RuntimeError, match=r"the episode has ended; call reset\(\)"):
        env.step({})
