"""The PettingZoo conventions, so that the ecosystem's wrappers work with the env.

The constructors `crs_mujoco.parallel_env` / `env` / `raw_env` pass PettingZoo's own
suites with warnings as errors; TorchRL's `PettingZooWrapper` passes `check_env_specs`
and rolls out; SuperSuit's wrappers (`mask_in="info"`) and vector-env conversion run for
hundreds of steps. Every run uses `invalid_moves="error"`, so a move chosen from a mask
that is not the env's current one fails the test.
"""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest
import supersuit as ss
import torch
from gymnasium import spaces
from pettingzoo import AECEnv
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, seed_test
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import AssertOutOfBoundsWrapper, OrderEnforcingWrapper
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import check_env_specs

import crs_mujoco
from crs_mujoco import REGIMES, EnvConfig, PursuitEnv
from crs_mujoco.game.sensor import MISSING

GAME = {"n_pursuers": 3, "n_evaders": 2, "arena_size": (40, 40), "invalid_moves": "error"}
"""Pursuers and evaders of different counts, spaces and action sets; masks enforced."""
MASK_IN = ["observation", "info"]
HETEROGENEOUS_AGENTS = (
    "Agents have different action space sizes",
    "Agents have different observation space sizes",
    "Observations are different shapes",
)
"""`api_test`'s advisories for envs whose agents differ (pursuers 9 moves, evaders 13)."""


class errors_but_heterogeneity(warnings.catch_warnings):
    """Warnings are errors, except `api_test`'s advisories that agents' spaces differ."""

    def __enter__(self):
        out = super().__enter__()
        warnings.simplefilter("error")
        for message in HETEROGENEOUS_AGENTS:
            warnings.filterwarnings("ignore", message=message)
        return out


def pick(mask, rng) -> int:
    """A move the (M,) mask allows, uniformly."""
    return int(rng.choice(np.flatnonzero(mask)))


# -- constructors ---------------------------------------------------------------------


def test_parallel_env_builds_the_pursuit_env_of_the_fields_and_options():
    """parallel_env(**kwargs): EnvConfig fields plus render_mode and mask_in."""
    env = crs_mujoco.parallel_env(n_pursuers=3, rc=7.5, render_mode="rgb_array", mask_in="info")
    assert type(env) is PursuitEnv
    assert env.config == EnvConfig(n_pursuers=3, rc=7.5)
    assert env.render_mode == "rgb_array" and env.mask_in == "info"
    assert crs_mujoco.parallel_env().config == EnvConfig()


def test_aec_constructors_wrap_as_pettingzoo_wraps_its_own_envs():
    """raw_env: the converted AEC env, unwrapped; env: AssertOutOfBounds inside OrderEnforcing."""
    raw = crs_mujoco.raw_env(n_evaders=2)
    assert isinstance(raw, AECEnv) and type(raw) is parallel_to_aec_wrapper
    assert type(raw.unwrapped) is PursuitEnv and raw.unwrapped.config.n_evaders == 2
    env = crs_mujoco.env(n_evaders=2, mask_in="info")
    assert type(env) is OrderEnforcingWrapper and type(env.env) is AssertOutOfBoundsWrapper
    assert type(env.env.env) is parallel_to_aec_wrapper
    assert env.unwrapped.mask_in == "info"
    assert env.metadata["render_fps"] == 10


@pytest.mark.parametrize("constructor", ["parallel_env", "env", "raw_env"])
def test_unknown_kwargs_are_refused_naming_them_and_the_allowed_ones(constructor):
    """An unknown kwarg: TypeError naming it, the EnvConfig fields and the env options."""
    with pytest.raises(TypeError) as err:
        getattr(crs_mujoco, constructor)(n_pursuers=2, speed=3)
    msg = str(err.value)
    assert f"{constructor}()" in msg and "['speed']" in msg
    assert "'n_pursuers'" in msg and "'invalid_moves'" in msg
    assert "['render_mode', 'mask_in']" in msg


def test_bad_values_are_refused_by_the_config_and_the_env():
    """A bad field value or option fails as EnvConfig / PursuitEnv say."""
    with pytest.raises(ValueError, match="EnvConfig.tau"):
        crs_mujoco.parallel_env(tau=-1)
    with pytest.raises(ValueError, match="mask_in"):
        crs_mujoco.env(mask_in="both")


def test_package_attribute_env_is_the_aec_constructor():
    """`crs_mujoco.env` is the AEC constructor (the PettingZoo env lives in crs_mujoco.sim)."""
    from crs_mujoco.sim import pettingzoo

    assert crs_mujoco.env is pettingzoo.env and callable(crs_mujoco.env)
    assert crs_mujoco.parallel_env is pettingzoo.parallel_env
    assert crs_mujoco.raw_env is pettingzoo.raw_env


def test_constructors_without_pettingzoo_give_the_install_hint():
    """Without PettingZoo, asking for a constructor names the extra to install."""
    code = (
        "import sys; sys.modules['pettingzoo'] = None\n"
        "import crs_mujoco\n"
        "for name in ('parallel_env', 'env', 'raw_env', 'PursuitEnv'):\n"
        "    try:\n"
        "        getattr(crs_mujoco, name)\n"
        "    except ImportError as err:\n"
        "        assert f\"pip install 'crs-mujoco[pettingzoo]'\" in str(err), err\n"
        "        assert str(err).startswith(name), err\n"
        "    else:\n"
        "        raise AssertionError(name)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# -- PettingZoo's suites on the constructors ------------------------------------------


@pytest.mark.parametrize("mask_in", MASK_IN)
def test_pettingzoo_api_test_on_the_aec_env(mask_in):
    with errors_but_heterogeneity():
        api_test(crs_mujoco.env(**GAME, mask_in=mask_in), num_cycles=300)


@pytest.mark.parametrize("mask_in", MASK_IN)
def test_pettingzoo_parallel_api_test_on_the_parallel_env(mask_in):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(crs_mujoco.parallel_env(**GAME, mask_in=mask_in), num_cycles=300)


@pytest.mark.parametrize("mask_in", MASK_IN)
def test_pettingzoo_seed_tests_on_the_constructors(mask_in):
    """parallel_seed_test samples moves without the masks: there, forbidden ones hover."""
    hovering = GAME | {"invalid_moves": "hover", "mask_in": mask_in}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        seed_test(lambda: crs_mujoco.env(**GAME, mask_in=mask_in), num_cycles=200)
        parallel_seed_test(lambda: crs_mujoco.parallel_env(**hovering), num_cycles=200)


# -- TorchRL --------------------------------------------------------------------------


# TorchRL warns that it is tested with PettingZoo 1.24.3 (the env needs >= 1.24).
quiet_torchrl_version_warning = pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested")


def torchrl_env(mask_in: str, **options) -> PettingZooWrapper:
    return PettingZooWrapper(
        env=crs_mujoco.parallel_env(**GAME, mask_in=mask_in),
        use_mask=True,
        return_state=True,
        seed=0,
        **options,
    )


@quiet_torchrl_version_warning
@pytest.mark.parametrize("mask_in", MASK_IN)
def test_torchrl_wrapper_passes_check_env_specs(mask_in):
    """Agents grouped by role; masks in the standard place; infos as tensors."""
    env = torchrl_env(mask_in)
    assert env.group_map == {
        "pursuer": ["pursuer_0", "pursuer_1", "pursuer_2"],
        "evader": ["evader_0", "evader_1"],
    }
    check_env_specs(env)
    spec = env.observation_spec
    assert spec["pursuer", "action_mask"].shape == (3, 9)
    assert spec["evader", "action_mask"].shape == (2, 13)
    assert spec["state"].shape == (10,)
    info = spec["pursuer", "info"]
    assert set(info.keys()) == {
        "position", "sensor_regime", "sensor_position", "sensor_age",
        "reward/shaping", "reward/boundary", "reward/capture",
    }  # fmt: skip
    assert info["sensor_position"].shape == (3, 2, 2) and info["sensor_age"].shape == (3, 2)
    assert "action_mask" not in info.keys() and "sensor_regime" not in spec["evader", "info"].keys()


@quiet_torchrl_version_warning
@pytest.mark.parametrize("done_on_any", [True, False])
def test_torchrl_rollout_with_masked_random_moves(done_on_any):
    """200 steps of masked random moves; with done_on_any=False agents that left play are
    sent actions (ignored by the env) until every agent is done."""
    env = torchrl_env("info", done_on_any=done_on_any)
    torch.manual_seed(0)
    td = env.rollout(200, break_when_any_done=False)
    assert td.batch_size == (200,)
    nxt = td["next"]
    live = nxt["pursuer", "mask"]
    info = nxt["pursuer", "info"]
    regime = info["sensor_regime"][live]
    assert set(regime.unique().tolist()) <= set(range(len(REGIMES)))
    missing = regime == MISSING
    sensed = info["sensor_position"][live]  # (M, NE, 2)
    own = info["position"][live][:, None].expand_as(sensed)
    assert missing.any() and not torch.isnan(sensed).any()
    torch.testing.assert_close(sensed[missing], own[missing])  # own position where missing
    terms = sum(info[t] for t in ("reward/shaping", "reward/boundary", "reward/capture"))
    torch.testing.assert_close(nxt["pursuer", "reward"][..., 0][live], terms[live])
    assert nxt["done"].sum() >= 2  # episodes ended, and the wrapper reset the env
    if not done_on_any:
        assert (~nxt["pursuer", "mask"] & ~nxt["done"].expand(-1, 3)).any()  # some left early


# -- SuperSuit ------------------------------------------------------------------------

PARALLEL_WRAPPERS = {
    "black_death_v3": ss.black_death_v3,
    "pad_observations_v0": ss.pad_observations_v0,
    "frame_stack_v1": lambda e: ss.frame_stack_v1(e, 3),
    "frame_stack_v2": lambda e: ss.frame_stack_v2(e, 3),
    "dtype_v0": lambda e: ss.dtype_v0(e, np.float64),
    "flatten_v0": ss.flatten_v0,
    "normalize_obs_v0": lambda e: ss.normalize_obs_v0(e, env_min=0.0, env_max=1.0),
}
AEC_WRAPPERS = {k: v for k, v in PARALLEL_WRAPPERS.items() if k != "black_death_v3"}
"""SuperSuit's black_death is for parallel envs only."""


@pytest.mark.parametrize("name", list(PARALLEL_WRAPPERS))
def test_supersuit_wrapper_on_the_parallel_env(name):
    """300 steps of masked random moves through the wrapper, observations in its spaces."""
    env = PARALLEL_WRAPPERS[name](crs_mujoco.parallel_env(**GAME, mask_in="info"))
    rng = np.random.default_rng(0)
    obs, infos = env.reset(seed=0)
    episodes = 0
    for _ in range(300):
        for agent, o in obs.items():
            assert env.observation_space(agent).contains(o), (agent, o)
        # black_death gives agents that left play zero observations and empty infos; it
        # drops their actions before the env.
        actions = {
            a: pick(infos[a]["action_mask"], rng) if "action_mask" in infos.get(a, {}) else 0
            for a in env.agents
        }
        obs, rewards, terms, truncs, infos = env.step(actions)
        # SuperSuit 3.11's black_death never reports the end (it ANDs terminations and
        # truncations), so the end is read from the env itself.
        if not env.unwrapped.agents:
            episodes += 1
            obs, infos = env.reset()
    assert episodes >= 2
    if name == "black_death_v3":
        assert set(obs) == set(env.possible_agents)


@pytest.mark.parametrize("name", list(AEC_WRAPPERS))
def test_supersuit_wrapper_on_the_aec_env(name):
    """300 agent turns of masked random moves through the wrapper of the AEC env."""
    env = AEC_WRAPPERS[name](crs_mujoco.env(**GAME, mask_in="info"))
    rng = np.random.default_rng(1)
    env.reset(seed=1)
    turns = episodes = 0
    while turns < 300:
        for agent in env.agent_iter():
            obs, _, term, trunc, info = env.last()
            assert env.observation_space(agent).contains(obs), (agent, obs)
            env.step(None if term or trunc else pick(info["action_mask"], rng))
            turns += 1
        episodes += 1
        env.reset()
    assert episodes >= 2


def vector_env(num_cpus: int):
    """Two copies of the padded parallel env as one gymnasium vector env of 2 x 3 agents."""
    game = {"boundary": "wall", "max_steps": 25, "mask_in": "info", "invalid_moves": "error"}
    env = ss.pad_action_space_v0(ss.pad_observations_v0(crs_mujoco.parallel_env(**game)))
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    return ss.concat_vec_envs_v1(vec, num_vec_envs=2, num_cpus=num_cpus, base_class="gymnasium")


def test_supersuit_vector_env_needs_the_padding_wrappers():
    """Pursuers (9 moves, obs 4) and evaders (13, obs 6) differ: the conversion refuses them."""
    with pytest.raises(AssertionError, match="pad_observations"):
        ss.pettingzoo_env_to_vec_env_v1(crs_mujoco.parallel_env(mask_in="info"))
    padded = ss.pad_observations_v0(crs_mujoco.parallel_env(mask_in="info"))
    with pytest.raises(AssertionError, match="pad_action_space"):
        ss.pettingzoo_env_to_vec_env_v1(padded)


@pytest.mark.parametrize("num_cpus", [0, 1])
def test_supersuit_vector_env_of_the_padded_env(num_cpus):
    """60 steps of 2 envs x 3 agents with masked moves, across automatic resets."""
    vec = vector_env(num_cpus)
    assert vec.num_envs == 6
    assert vec.action_space == spaces.Discrete(13)
    assert vec.observation_space.shape == (6,)
    obs, infos = vec.reset(seed=0)
    rng = np.random.default_rng(2)
    ended = 0
    for _ in range(60):
        assert obs.shape == (6, 6) and len(infos) == 6
        actions = np.array([pick(info["action_mask"], rng) for info in infos])
        obs, rewards, terms, truncs, infos = vec.step(actions)
        assert rewards.shape == terms.shape == truncs.shape == (6,)
        ended += int((terms | truncs).any())
    assert ended >= 2
    vec.close()
