"""The TorchRL env over `BatchedPursuit` (`crs_mujoco.torchrl_env`, sim/torchrl.py).

TorchRL's `check_env_specs` as shipped, on both dynamics, the channel, heterogeneous
teams and fixed sides; rollouts equal `BatchedPursuit`'s with autoreset, step for step,
through the env's own `step_and_maybe_reset` and through TorchRL's generic path (a
`TransformedEnv`); masks under `invalid_moves="error"`; partial resets; the `fixed`
argument's errors and policy files; seeding; devices.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from tensordict import TensorDict  # noqa: E402
from torchrl.envs import Compose, TransformedEnv  # noqa: E402
from torchrl.envs.transforms import ActionMask  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

import crs_mujoco  # noqa: E402
from crs_mujoco import BatchedPursuit, EnvConfig  # noqa: E402
from crs_mujoco.game.moves import HOVER  # noqa: E402
from crs_mujoco.game.sides import SIDES  # noqa: E402
from crs_mujoco.sim.torchrl import INFO_KEYS, state_layout  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SMALL = {"arena_size": (8, 8), "max_steps": 12}
CONFIGS = {
    "grid": {},
    "grid-walled-small": {**SMALL, "boundary": "wall"},
    "physical-obstacles": {"dynamics": "physical", "obstacles": "pillars"},
    "physical-random-obstacles": {
        "dynamics": "physical",
        "arena_size": (14, 14),
        "max_steps": 10,
        "obstacles": "random:2",
    },
    "lossy": {"packet_loss": 0.3, "max_report_age": 3, "tau_dist": "uniform", "tau_min": 1},
    "heterogeneous": {"n_pursuers": 3, "rc": (6.0, 10.0, 14.0), "rd": (12.0, 20.0, 28.0)},
    "paper+regime": {"observation": "paper+regime", "n_evaders": 2},
}
FIXED = {
    "evader-rule": {"evader": "rule"},
    "evader-random": {"evader": "random"},
    "pursuer-rule": {"pursuer": "rule"},
    "pursuer-random": {"pursuer": "random"},
}


# -- specs ------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(CONFIGS))
def test_check_env_specs_passes(name):
    check_env_specs(crs_mujoco.torchrl_env(num_envs=4, **CONFIGS[name]), seed=0)


def test_check_env_specs_passes_when_rollouts_stop_at_a_done_and_when_they_go_on():
    check_env_specs(crs_mujoco.torchrl_env(num_envs=4, **SMALL), seed=0, break_when_any_done="both")


def test_torchrls_action_mask_transform_keeps_random_moves_legal_under_invalid_moves_error():
    """TorchRL's `ActionMask` on each group's keys: `check_env_specs` and random rollouts
    of the action specs then never make a move the masks forbid."""
    base = crs_mujoco.torchrl_env(num_envs=4, invalid_moves="error", **SMALL)
    masks = [ActionMask(action_key=(g, "action"), mask_key=(g, "action_mask")) for g in SIDES]
    env = TransformedEnv(base, Compose(*masks))
    check_env_specs(env, seed=0)
    td = env.rollout(60, break_when_any_done=False)
    assert td["next", "done"].sum() > 4


@pytest.mark.parametrize("name", list(FIXED))
def test_check_env_specs_passes_with_a_fixed_side(name):
    fixed = FIXED[name]
    env = crs_mujoco.torchrl_env(num_envs=3, fixed=fixed, **SMALL)
    check_env_specs(env, seed=1)
    (exposed,) = [s for s in SIDES if s not in fixed]
    assert env.groups == [exposed] and list(env.group_map) == [exposed]
    assert set(env.action_keys) == {(exposed, "action")}
    assert set(env.reward_keys) == {(exposed, "reward")}


def test_the_keys_shapes_and_dtypes_are_the_documented_ones():
    B, cfg = 5, EnvConfig(n_pursuers=3, n_evaders=2)
    env = crs_mujoco.torchrl_env(num_envs=B, n_pursuers=3, n_evaders=2)
    assert env.batch_size == torch.Size([B])
    td = env.rollout(2, break_when_any_done=False)
    step = td[:, 0]
    for group, N, M, D in (
        ("pursuer", 3, 9, cfg.pursuer_obs_dim),
        ("evader", 2, 13, cfg.evader_obs_dim),
    ):
        assert step[group].batch_size == torch.Size([B, N])
        assert step[group, "observation"].shape == (B, N, D)
        assert step[group, "observation"].dtype == torch.float32
        assert step[group, "action_mask"].shape == (B, N, M)
        assert step[group, "action_mask"].dtype == torch.bool
        assert step[group, "action"].shape == (B, N)
        assert step[group, "action"].dtype == torch.int64
        assert step["next", group, "reward"].shape == (B, N, 1)
        assert step["next", group, "reward"].dtype == torch.float32
        for key in INFO_KEYS:
            assert step[group, "info", key].shape == (B, N)
            assert step[group, "info", key].dtype == torch.float32
        spec = env.full_action_spec[group, "action"]
        assert type(spec).__name__ == "Categorical" and spec.space.n == M
    for key in ("done", "terminated", "truncated"):
        assert step["next", key].shape == (B, 1) and step["next", key].dtype == torch.bool
    assert step["state"].shape == (B, state_layout(cfg)[-1][2]) == (B, 16)
    assert step["state"].dtype == torch.float32
    assert step["episode", "outcome"].dtype == torch.int64
    assert step["episode", "steps"].dtype == torch.int64
    assert step["episode", "success"].dtype == torch.bool
    assert step["episode", "evader_exit"].shape == (B, 1)


def test_the_state_layout_is_the_documented_one():
    cfg = EnvConfig(dynamics="physical", n_pursuers=2, n_evaders=1)
    names = [(name, stop - start) for name, start, stop in state_layout(cfg)]
    assert names == [
        ("pursuer_pos", 4),
        ("evader_pos", 2),
        ("pursuer_in_play", 2),
        ("evader_in_play", 1),
        ("t", 1),
        ("pursuer_vel", 4),
        ("evader_vel", 2),
    ]
    assert state_layout(EnvConfig())[-1] == ("t", 9, 10)  # the grid has no velocities


# -- rollouts against BatchedPursuit -----------------------------------------------------
def _legal(mask: torch.Tensor, rng: np.random.Generator) -> torch.Tensor:
    """A uniformly random allowed move per agent of (B, N, M) bool masks."""
    m = mask.cpu().numpy()
    return torch.from_numpy((rng.random(m.shape) * m).argmax(-1))


def _expected_state(cfg: EnvConfig, info: dict) -> np.ndarray:
    """The documented state of `info` (positions, in-play flags, t), computed apart."""
    scale = np.asarray(cfg.arena_size, dtype=np.float64)
    B = len(info["t"])
    parts = [
        (info["pursuer_pos"] / scale).reshape(B, -1),
        (info["evader_pos"] / scale).reshape(B, -1),
        info["pursuer_in_play"],
        info["evader_in_play"],
        (info["t"] / cfg.max_steps)[:, None],
    ]
    return np.concatenate(parts, 1).astype(np.float32)


def _play_both(cfg_fields: dict, B: int, steps: int, seed, generic: bool, fixed=None):
    """A TorchRL rollout of random legal moves, checked step by step against a
    `BatchedPursuit` with autoreset given the same seeds and moves. Returns the episodes
    that ended."""
    cfg = EnvConfig(**cfg_fields)
    base = crs_mujoco.torchrl_env(num_envs=B, fixed=fixed, **cfg_fields)
    env = TransformedEnv(base) if generic else base
    ref = BatchedPursuit(cfg, B)
    ref.reset(seed=seed)
    td = env.reset(seed=seed)
    rng = np.random.default_rng(0)
    width = state_layout(cfg)[4][2]  # positions, flags, t
    held = np.zeros((B, len(INFO_KEYS)), dtype=np.float32)
    ended = 0
    for t in range(steps):
        moves = {}
        for side in SIDES.values():
            ours = side.name in base.groups
            assert (side.name in td.keys()) == ours
            if ours:
                np.testing.assert_array_equal(
                    td[side.name, "observation"], side.observation(ref.obs)
                )
                np.testing.assert_array_equal(td[side.name, "action_mask"], side.allowed(ref.obs))
                td.set((side.name, "action"), _legal(td[side.name, "action_mask"], rng))
                moves[side.name] = td[side.name, "action"].numpy()
            else:
                moves[side.name] = side.rule_moves(ref.obs)  # fixed='rule' in these rollouts
        np.testing.assert_array_equal(
            td["state"][:, :width], _expected_state(cfg, ref.current_info())
        )
        res = ref.step(moves["pursuer"], moves["evader"])
        step, td = env.step_and_maybe_reset(td)
        nxt = step["next"]
        info = res.info
        done = info["done"]
        for side in SIDES.values():
            if side.name not in base.groups:
                continue
            np.testing.assert_array_equal(
                nxt[side.name, "observation"], side.observation(res.final_obs), err_msg=f"t={t}"
            )
            np.testing.assert_array_equal(
                nxt[side.name, "action_mask"], side.allowed(res.final_obs)
            )
            reward = getattr(res, side.key("reward")).astype(np.float32)[..., None]
            np.testing.assert_array_equal(nxt[side.name, "reward"], reward)
        np.testing.assert_array_equal(nxt["terminated"][:, 0], res.terminated)
        np.testing.assert_array_equal(nxt["truncated"][:, 0], res.truncated)
        np.testing.assert_array_equal(nxt["done"][:, 0], done)
        np.testing.assert_array_equal(nxt["state"][:, :width], _expected_state(cfg, info))
        if cfg.physical:  # the velocities, where no env restarted
            vel = nxt["state"][:, width:].numpy()
            np.testing.assert_allclose(
                vel[~done, : 2 * cfg.n_pursuers],
                (ref.state.pursuer_vel[~done] / 2).reshape((~done).sum(), -1),
                rtol=1e-6,
            )
        # the episodes that ended, where done (0 elsewhere)
        episode = nxt["episode"]
        np.testing.assert_array_equal(episode["outcome"][:, 0], np.where(done, info["outcome"], 0))
        np.testing.assert_array_equal(
            episode["steps"][:, 0], np.where(done, info["episode_steps"], 0)
        )
        np.testing.assert_array_equal(episode["success"][:, 0], info["success"] & done)
        np.testing.assert_array_equal(episode["evader_exit"][:, 0], info["evader_exit"] & done)
        # the groups' info hold each env's last finished episode
        held[done, 0] = info["success"][done]
        held[done, 1] = info["episode_steps"][done]
        held[done, 2] = info["evader_exit"][done]
        held[done, 3] += 1
        for group in base.groups:
            for j, key in enumerate(INFO_KEYS):
                want = np.repeat(held[:, None, j], nxt[group].batch_size[1], 1)
                np.testing.assert_array_equal(nxt[group, "info", key], want)
                np.testing.assert_array_equal(td[group, "info", key], want)
        # the next root: the new episodes' starts where done, not done
        assert not td["done"].any()
        ended += int(done.sum())
    return ended


@pytest.mark.parametrize("generic", [False, True], ids=["own-step-and-reset", "transformed"])
@pytest.mark.parametrize(
    "name", ["grid-walled-small", "physical-random-obstacles", "lossy-small", "exit-small"]
)
def test_a_rollout_equals_batched_pursuits_step_for_step(name, generic):
    fields = {
        "grid-walled-small": CONFIGS["grid-walled-small"],
        "physical-random-obstacles": CONFIGS["physical-random-obstacles"],
        "lossy-small": {**SMALL, "tau": 2, "rc": 2.0, "rd": 5.0, "packet_loss": 0.4},
        "exit-small": {**SMALL, "n_pursuers": 3, "rc": (2.0, 3.0, 4.0), "rd": (4.0, 5.0, 6.0)},
    }[name]
    B = 6
    ended = _play_both(fields, B, 40, seed=[5, 4, 3, 2, 1, 0], generic=generic)
    assert ended >= 2 * B  # several autoresets in every env, on average


def test_a_rollout_with_a_fixed_rule_evader_equals_batched_pursuits():
    assert _play_both(SMALL, 4, 30, seed=9, generic=False, fixed={"evader": "rule"}) >= 4


def test_the_own_step_and_reset_gives_what_torchrls_generic_path_gives():
    """`PursuitTorchEnv.step_and_maybe_reset` skips TorchRL's partial reset; both paths
    return the same keys and values (actions of restarted envs zeroed, as TorchRL pads)."""
    a = crs_mujoco.torchrl_env(num_envs=5, **SMALL)
    b = TransformedEnv(crs_mujoco.torchrl_env(num_envs=5, **SMALL))
    ta, tb = a.reset(seed=3), b.reset(seed=3)
    rng = np.random.default_rng(1)
    restarted = 0
    for _ in range(30):
        for group in ("pursuer", "evader"):
            move = _legal(ta[group, "action_mask"], rng)
            ta.set((group, "action"), move)
            tb.set((group, "action"), move.clone())
        sa, ta = a.step_and_maybe_reset(ta)
        sb, tb = b.step_and_maybe_reset(tb)
        assert set(ta.keys(True, True)) == set(tb.keys(True, True))
        assert (ta == tb).all() and (sa == sb).all()
        restarted += int(sa["next", "done"].sum())
    assert restarted >= 5


def test_agents_out_of_play_stay_with_a_hover_only_mask_and_reward_0():
    env = crs_mujoco.torchrl_env(num_envs=8, **SMALL)  # the exit rule: agents leave play
    cfg = EnvConfig(**SMALL)
    (_, p0, p1), (_, e0, e1) = state_layout(cfg)[2], state_layout(cfg)[3]
    td = env.rollout(40, break_when_any_done=False)
    seen = 0
    for group, (a, z) in (("pursuer", (p0, p1)), ("evader", (e0, e1))):
        out = td["state"][..., a:z] == 0  # (B, T, N) out of play where the step starts
        assert td[group, "observation"].shape[2] == z - a  # every agent stays in the tensors
        mask = td[group, "action_mask"][out]
        hover_only = torch.zeros(mask.shape[-1], dtype=torch.bool)
        hover_only[HOVER] = True
        assert (mask == hover_only).all()
        assert (td["next", group, "reward"][out] == 0).all()
        seen += int(out.sum())
    assert seen > 0


# -- masks ------------------------------------------------------------------------------
def test_a_masked_move_raises_under_invalid_moves_error_and_nothing_moves():
    env = crs_mujoco.torchrl_env(num_envs=4, invalid_moves="error", boundary="wall")
    td = env.reset(seed=2)
    mask = td["pursuer", "action_mask"]
    b, i, m = (int(x) for x in torch.nonzero(~mask)[0])
    action = torch.full((4, 2), HOVER)
    action[b, i] = m
    rng = np.random.default_rng(0)
    td.set(("pursuer", "action"), action)
    td.set(("evader", "action"), _legal(td["evader", "action_mask"], rng))
    t_before = env.core.state.t.copy()
    with pytest.raises(ValueError, match=r"forbidden by its action mask") as err:
        env.step(td)
    assert "('pursuer', 'action')" in str(err.value)
    assert f"pursuer_{i} of env {b}" in str(err.value)
    np.testing.assert_array_equal(env.core.state.t, t_before)
    td.set(("pursuer", "action"), _legal(mask, rng))  # the allowed moves go on
    env.step(td)
    np.testing.assert_array_equal(env.core.state.t, t_before + 1)


@pytest.mark.parametrize("fixed", [None, {"evader": "rule"}, {"pursuer": "random"}])
def test_moves_drawn_from_the_masks_never_raise_under_invalid_moves_error(fixed):
    env = crs_mujoco.torchrl_env(num_envs=6, fixed=fixed, invalid_moves="error", **SMALL)
    td = env.reset(seed=4)
    rng = np.random.default_rng(2)
    for _ in range(40):
        for group in env.groups:
            td.set((group, "action"), _legal(td[group, "action_mask"], rng))
        _, td = env.step_and_maybe_reset(td)


def test_a_partial_step_is_refused():
    env = crs_mujoco.torchrl_env(num_envs=2)
    td = env.reset(seed=0)
    td.set(("pursuer", "action"), torch.full((2, 2), HOVER))
    td.set(("evader", "action"), torch.full((2, 1), HOVER))
    td.set("_step", torch.tensor([[True], [False]]))
    with pytest.raises(ValueError, match="partial step"):
        env.step(td)


def test_an_out_of_range_action_names_the_key():
    env = crs_mujoco.torchrl_env(num_envs=2)
    td = env.reset(seed=0)
    td.set(("pursuer", "action"), torch.full((2, 2), HOVER))
    td.set(("evader", "action"), torch.full((2, 1), 13))
    with pytest.raises(ValueError, match=r"allowed moves are 0..12.*\('evader', 'action'\)"):
        env.step(td)


# -- resets -----------------------------------------------------------------------------
def test_a_partial_reset_restarts_the_chosen_envs_only():
    fields = {"arena_size": (30, 30), "boundary": "wall"}
    B = 4
    env = crs_mujoco.torchrl_env(num_envs=B, **fields)
    td = env.reset(seed=6)
    hover = {"pursuer": torch.full((B, 2), HOVER), "evader": torch.full((B, 1), HOVER)}
    for _ in range(3):
        for group, a in hover.items():
            td.set((group, "action"), a)
        _, td = env.step_and_maybe_reset(td)
    before = td.clone()
    where = torch.tensor([True, False, False, True])
    td.set("_reset", where[:, None])
    after = env.reset(td)
    np.testing.assert_array_equal(env.core.episode, [1, 0, 0, 1])
    np.testing.assert_array_equal(env.core.state.t, [0, 3, 3, 0])
    # the chosen envs start episode 1 of their own streams (entropy 6, key b)
    replay = BatchedPursuit(EnvConfig(**fields), B)
    fresh, _ = replay.reset_streams([6] * B, list(range(B)), [1] * B)
    w = where.numpy()
    np.testing.assert_array_equal(after["pursuer", "observation"][w], fresh.pursuer[w])
    np.testing.assert_array_equal(
        after["evader", "action_mask"][w], fresh.evader_mask[w].astype(bool)
    )
    assert (after["state"][w, -1] == 0).all()
    # the others go on as they were
    for key in (("pursuer", "observation"), ("evader", "observation"), ("state",)):
        assert (after[key][~where] == before[key][~where]).all()


def test_stepping_past_an_ended_episode_without_its_reset_is_refused():
    env = crs_mujoco.torchrl_env(num_envs=4, **SMALL)
    td = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(100):
        for group in env.groups:
            td.set((group, "action"), _legal(td[group, "action_mask"], rng))
        td = env.step(td)["next"]
        if td["done"].any():
            break
    assert td["done"].any()
    for group in env.groups:
        td.set((group, "action"), _legal(td[group, "action_mask"], rng))
    with pytest.raises(RuntimeError, match="reset it"):
        env.step(td)


# -- seeds ------------------------------------------------------------------------------
def _actions_rollout(env, steps=25):
    rng = np.random.default_rng(0)

    def policy(td):
        for group in env.groups:
            td.set((group, "action"), _legal(td[group, "action_mask"], rng))
        return td

    return env.rollout(steps, policy, break_when_any_done=False)


@pytest.mark.parametrize("fixed", [None, {"evader": "random"}])
def test_set_seed_makes_rollouts_reproducible_and_seeds_differ(fixed):
    env = crs_mujoco.torchrl_env(num_envs=4, fixed=fixed, **SMALL)
    env.set_seed(3)
    a = _actions_rollout(env)
    env.set_seed(3)
    b = _actions_rollout(env)
    assert (a == b).all()
    env.set_seed(4)
    c = _actions_rollout(env)
    assert not (a["pursuer", "observation"] == c["pursuer", "observation"]).all()


def test_a_fixed_random_side_draws_from_the_seed():
    env = crs_mujoco.torchrl_env(num_envs=16, fixed={"evader": "random"}, **SMALL)
    moves = []
    for seed in (1, 1, 2):
        env.reset(seed=seed)
        moves.append(env.fixed["evader"].moves(env.core.obs))
    np.testing.assert_array_equal(moves[0], moves[1])
    assert not np.array_equal(moves[0], moves[2])


def test_seeds_map_to_batched_pursuits_streams():
    B = 4
    env = crs_mujoco.torchrl_env(num_envs=B)
    ref = BatchedPursuit(EnvConfig(), B)
    want = ref.reset(seed=7)[0].pursuer
    np.testing.assert_array_equal(env.reset(seed=7)["pursuer", "observation"], want)
    env.set_seed(7)  # the next full reset starts the streams of 7 at episode 0
    np.testing.assert_array_equal(env.reset()["pursuer", "observation"], want)
    env.reset()  # no seed: every env's next episode
    np.testing.assert_array_equal(env.core.episode, [1] * B)
    per_env = [9, 8, 7, 6]
    np.testing.assert_array_equal(
        env.reset(seed=per_env)["evader", "observation"], ref.reset(seed=per_env)[0].evader
    )


@pytest.mark.parametrize("seed", [-1, 1.5, True])
def test_bad_seeds_are_refused(seed):
    env = crs_mujoco.torchrl_env(num_envs=2)
    with pytest.raises(ValueError, match="seed"):
        env.set_seed(seed)


def test_a_seed_with_a_partial_reset_is_refused():
    env = crs_mujoco.torchrl_env(num_envs=2)
    td = env.reset(seed=0)
    td.set("_reset", torch.tensor([[True], [False]]))
    with pytest.raises(ValueError, match="partial '_reset' mask"):
        env.reset(td, seed=1)


# -- construction -------------------------------------------------------------------------
def test_importing_crs_mujoco_does_not_import_torchrl():
    code = "import sys, crs_mujoco; print(sorted({'torchrl', 'tensordict'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_an_unknown_keyword_names_it_and_the_allowed_ones():
    with pytest.raises(TypeError, match=r"\['colour'\].*EnvConfig fields"):
        crs_mujoco.torchrl_env(num_envs=2, colour="red")


def test_a_bad_config_field_is_the_configs_error():
    with pytest.raises(ValueError, match="boundary"):
        crs_mujoco.torchrl_env(num_envs=2, boundary="bouncy")


@pytest.mark.parametrize(
    "fixed, error, match",
    [
        ({"hunter": "rule"}, ValueError, r"unknown side\(s\) \['hunter'\].*'pursuer', 'evader'"),
        (
            {"evader": "greedy"},
            ValueError,
            r"fixed\['evader'\]='greedy'.*'rule', 'random'.*no such file",
        ),
        ({"evader": 3}, TypeError, r"fixed\['evader'\]=3 is invalid"),
        ({"evader": "rule", "pursuer": "rule"}, ValueError, "both sides"),
        ("rule", TypeError, "expected a dict"),
    ],
)
def test_bad_fixed_values_are_refused_clearly(fixed, error, match):
    with pytest.raises(error, match=match):
        crs_mujoco.torchrl_env(num_envs=2, fixed=fixed)


def test_a_missing_policy_file_is_refused(tmp_path):
    with pytest.raises(ValueError, match="no such file"):
        crs_mujoco.torchrl_env(num_envs=2, fixed={"evader": tmp_path / "policy.pt"})


def test_a_corrupt_policy_file_is_refused(tmp_path):
    path = tmp_path / "policy.pt"
    path.write_bytes(b"not a checkpoint at all")
    with pytest.raises(
        ValueError, match=r"fixed\['evader'\].*cannot play here.*not a readable policy"
    ):
        crs_mujoco.torchrl_env(num_envs=2, fixed={"evader": path})


def test_cuda_is_refused_without_a_cuda_device():
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    with pytest.raises(ValueError, match="no CUDA device"):
        crs_mujoco.torchrl_env(num_envs=2, device="cuda")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_on_cuda_the_tensors_are_on_the_device_and_the_specs_hold():
    env = crs_mujoco.torchrl_env(num_envs=8, device="cuda", fixed={"evader": "rule"}, **SMALL)
    check_env_specs(env, seed=0)
    td = env.rollout(20, break_when_any_done=False)
    assert td.device.type == "cuda"
    assert td["next", "pursuer", "reward"].device.type == "cuda"
    cpu = crs_mujoco.torchrl_env(num_envs=8, fixed={"evader": "rule"}, **SMALL)
    env.set_seed(5)
    cpu.set_seed(5)
    policy = lambda td: td.set(("pursuer", "action"), torch.full((8, 2), HOVER, device=td.device))  # noqa: E731
    a = env.rollout(20, policy, break_when_any_done=False).cpu()
    b = cpu.rollout(20, policy, break_when_any_done=False)
    assert (a == b).all()


# -- fixed sides from policy files --------------------------------------------------------
def _train(out, share_network=True, **run_fields):
    from crs_mujoco.experiments.runs import train
    from crs_mujoco.learn.config import DQNConfig
    from crs_mujoco.learn.run import RunConfig

    env = run_fields.pop("env")
    run = RunConfig(
        env=env,
        dqn=DQNConfig(
            hidden=(16,),
            batch_size=4,
            buffer_size=100,
            learning_starts=5,
            share_network=share_network,
        ),
        train_episodes=2,
        test_episodes=1,
        seeds=(0, 1),
        device="cpu",
        torch_threads=1,
        **run_fields,
    )
    train(run, out, provenance={}, progress=False)
    return out / "policy.pt"


GAME = EnvConfig(arena_size=(10, 10), max_steps=8, boundary="wall", n_evaders=2)


@pytest.fixture(scope="module")
def policies(tmp_path_factory):
    """Two policy files: learned pursuers (one shared network) against the rule evaders,
    and the rule pursuers against learned 'dqn' evaders (a network per evader)."""
    root = tmp_path_factory.mktemp("policies")
    pursuers = _train(root / "p", env=GAME, pursuer_policy="crs-dqn", evader_policy="rule")
    evaders = _train(
        root / "e", share_network=False, env=GAME, pursuer_policy="rule", evader_policy="dqn"
    )
    return {"pursuer": pursuers, "evader": evaders}


def _greedy_of_run_0(path, side: str, obs) -> np.ndarray:
    """The moves the file's first run plays, through the learner's own `greedy`, env by env."""
    from crs_mujoco.experiments import checkpoints
    from crs_mujoco.learn.run import RunConfig
    from crs_mujoco.learn.trainer import make_learner

    stored = checkpoints.load(path, "cpu", "policy")
    run = RunConfig.from_dict(stored["run"])
    spec = SIDES[side]
    learner = make_learner(run, spec, [0, 0], [run.game] * 2, torch.device("cpu"))
    learner.load_policy_state(stored["networks"][side])
    vec, allowed = spec.observation(obs), spec.allowed(obs)
    return np.concatenate(
        [learner.greedy(vec[b : b + 1], allowed[b : b + 1], slice(0, 1)) for b in range(len(vec))]
    )


@pytest.mark.parametrize("side", ["pursuer", "evader"])
def test_a_policy_file_plays_its_first_runs_greedy_moves(policies, side):
    fields = {k: getattr(GAME, k) for k in ("arena_size", "max_steps", "boundary", "n_evaders")}
    env = crs_mujoco.torchrl_env(num_envs=6, fixed={side: policies[side]}, **fields)
    check_env_specs(env, seed=0)
    (exposed,) = env.groups
    assert exposed != side
    td = env.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(12):
        moves = env.fixed[side].moves(env.core.obs)
        np.testing.assert_array_equal(moves, _greedy_of_run_0(policies[side], side, env.core.obs))
        assert np.take_along_axis(SIDES[side].allowed(env.core.obs), moves[..., None], -1).all()
        td.set((exposed, "action"), _legal(td[exposed, "action_mask"], rng))
        _, td = env.step_and_maybe_reset(td)


def test_a_policy_file_without_the_sides_networks_is_refused(policies):
    fields = {"arena_size": (10, 10), "boundary": "wall", "n_evaders": 2}
    with pytest.raises(ValueError, match=r"no learned evader networks.*'rule'"):
        crs_mujoco.torchrl_env(num_envs=2, fixed={"evader": policies["pursuer"]}, **fields)


@pytest.mark.parametrize(
    "fields, name",
    [
        ({"arena_size": (10, 10), "n_evaders": 1}, "n_evaders"),
        ({"arena_size": (10, 10), "n_evaders": 2, "n_pursuers": 3}, "n_pursuers"),
        ({"arena_size": (12, 12), "n_evaders": 2}, "arena_size"),
        ({"arena_size": (10, 10), "n_evaders": 2, "observation": "paper+regime"}, "observation"),
    ],
)
def test_a_policy_file_of_another_team_shape_is_refused(policies, fields, name):
    with pytest.raises(ValueError, match=rf"trained with {name}=.*do not fit"):
        crs_mujoco.torchrl_env(num_envs=2, fixed={"pursuer": policies["pursuer"]}, **fields)


def test_a_missing_action_is_named():
    env = crs_mujoco.torchrl_env(num_envs=2)
    td = env.reset(seed=0)
    td.set(("pursuer", "action"), torch.full((2, 2), HOVER))
    with pytest.raises(KeyError, match=r"\('evader', 'action'\) is missing"):
        env.step(td)


def test_a_torchrl_env_is_a_tensordict_consumer():
    """The reset output is a TensorDict whose batch is the envs (what collectors need)."""
    env = crs_mujoco.torchrl_env(num_envs=3)
    td = env.reset(seed=0)
    assert isinstance(td, TensorDict) and td.batch_size == torch.Size([3])
    assert "_reset" not in td.keys()


def test_the_throughput_benchmark_runs_the_same_moves_and_reports_the_ratio(capsys):
    """benchmarks/torchrl_throughput.py at a tiny size: every benchmark measured, the
    ratio to BatchedPursuit's rate reported (the figures themselves are docs/performance.md's)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "benchmarks" / "torchrl_throughput.py"
    spec = importlib.util.spec_from_file_location("bench_torchrl_throughput", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    with pytest.raises(SystemExit):
        bench.parse_args(["--envs", "0"])
    assert "--envs" in capsys.readouterr().err
    data = bench.main(["--quick", "--envs", "8", "--moves", "rule", "--no-pettingzoo"])
    assert set(data["median"]) == {"batched", "torchrl", "torchrl_transformed"}
    assert data["ratio_to_batched"]["torchrl"]["of_medians"] > 0
    assert "| the TorchRL env >= 0.8x" in capsys.readouterr().out
