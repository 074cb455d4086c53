"""EnvConfig: validation of every field, the start-band fit check, dict round trip, properties."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.starts import StartSampler


def re_value(value) -> str:
    """Regex matching `repr(value)` literally, as the error message writes it."""
    return re.escape(repr(value))


def test_defaults_are_the_papers():
    cfg = EnvConfig()
    assert cfg.arena_size == (100, 100)
    assert (cfg.n_pursuers, cfg.n_evaders) == (2, 1)
    assert (cfg.rc, cfg.rd, cfg.tau) == (10.0, 20.0, 5)
    assert cfg.max_steps == 150
    assert cfg.r0 == 100.0
    assert cfg.scenario == 1
    assert (cfg.pursuer_mask, cfg.evader_mask) == ("paper", "paper")
    assert cfg.boundary == "exit"
    assert cfg.observation == "paper"


def test_frozen():
    cfg = EnvConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.rc = 5.0  # type: ignore[misc]


# ---------------------------------------------------------------- radii


@pytest.mark.parametrize("rc", [0, 0.0, -1.0, -10])
def test_rc_must_be_positive(rc):
    with pytest.raises(ValueError, match=r"rc.*" + re_value(rc)):
        EnvConfig(rc=rc, rd=20.0)


@pytest.mark.parametrize("rc", [math.inf, math.nan, "10", True, None])
def test_rc_must_be_a_finite_number(rc):
    with pytest.raises(ValueError, match="rc"):
        EnvConfig(rc=rc)


def test_rc_small_positive_is_accepted():
    # Scenario 1's band (0, 0.5] holds no lattice offset, so use scenario 2's (0.5, 20].
    assert EnvConfig(rc=0.5, rd=20.0, scenario=2).rc == 0.5
    with pytest.raises(ValueError, match="scenario 1"):
        EnvConfig(rc=0.5, rd=20.0, scenario=1)


def test_rd_below_rc_is_rejected():
    with pytest.raises(ValueError, match=r"rd=9\.99"):
        EnvConfig(rc=10.0, rd=9.99)


def test_rd_equal_rc_is_accepted():
    cfg = EnvConfig(rc=10.0, rd=10.0)
    assert cfg.rd == cfg.rc
    assert cfg.boundary_penalty == 0.0


@pytest.mark.parametrize("rd", [math.inf, math.nan, "20", False])
def test_rd_must_be_a_finite_number(rd):
    with pytest.raises(ValueError, match="rd"):
        EnvConfig(rd=rd)


@pytest.mark.parametrize("r0", [-1.0, math.nan, math.inf, "100", True])
def test_r0_invalid(r0):
    with pytest.raises(ValueError, match="r0"):
        EnvConfig(r0=r0)


def test_r0_zero_is_accepted():
    assert EnvConfig(r0=0.0).r0 == 0.0


# ---------------------------------------------------------------- tau


@pytest.mark.parametrize("tau", [0, 1, 5, 40, np.int64(3)])
def test_tau_valid(tau):
    cfg = EnvConfig(tau=tau)
    assert cfg.tau == tau
    assert cfg.history_len == int(tau) + 1


@pytest.mark.parametrize("tau", [-1, 5.0, 0.5, True, False, "5", None])
def test_tau_must_be_integer_ge_0(tau):
    with pytest.raises(ValueError, match=r"tau=" + re_value(tau)):
        EnvConfig(tau=tau)


# ---------------------------------------------------------------- counts


@pytest.mark.parametrize("name", ["n_pursuers", "n_evaders", "max_steps", "physics_substeps"])
@pytest.mark.parametrize("value", [0, -1, 1.0, 2.5, True, "2", None])
def test_counts_must_be_integers_ge_1(name, value):
    if name == "physics_substeps" and value is None:  # None: the mode's default
        assert EnvConfig(physics_substeps=None).physics_substeps == 1
        assert EnvConfig(physics_substeps=None, dynamics="physical").physics_substeps == 10
        return
    with pytest.raises(ValueError, match=rf"{name}=" + re_value(value)):
        EnvConfig(**{name: value})


@pytest.mark.parametrize("name", ["n_pursuers", "n_evaders", "max_steps", "physics_substeps"])
def test_counts_of_one_are_accepted(name):
    assert getattr(EnvConfig(**{name: 1}), name) == 1


# ---------------------------------------------------------------- scenario


@pytest.mark.parametrize("scenario", [1, 2])
def test_scenario_valid(scenario):
    assert EnvConfig(scenario=scenario).scenario == scenario


@pytest.mark.parametrize("scenario", [0, 3, -1, 1.0, 2.0, True, "1", None])
def test_scenario_invalid(scenario):
    with pytest.raises(ValueError, match=r"scenario=" + re_value(scenario)):
        EnvConfig(scenario=scenario)


# ---------------------------------------------------------------- string knobs


@pytest.mark.parametrize(
    "name, good",
    [
        ("pursuer_mask", ["paper", "halfplane", "none"]),
        ("evader_mask", ["paper", "halfplane", "none"]),
        ("boundary", ["exit", "wall"]),
        ("dynamics", ["grid", "physical"]),
        ("observation", ["paper", "paper+regime"]),  # 'paper+velocity': tests/test_physical.py
    ],
)
def test_named_modes(name, good):
    for value in good:
        assert getattr(EnvConfig(**{name: value}), name) == value
    for bad in ["Paper", "", "bogus", None, 1]:
        with pytest.raises(ValueError, match=rf"{name}=" + re_value(bad)):
            EnvConfig(**{name: bad})


# ---------------------------------------------------------------- arena size


def test_arena_size_list_becomes_tuple():
    cfg = EnvConfig(arena_size=[30, 40])
    assert cfg.arena_size == (30, 40)
    assert isinstance(cfg.arena_size, tuple)


def test_arena_size_numpy_ints_become_python_ints():
    cfg = EnvConfig(arena_size=(np.int64(30), np.int64(40)))
    assert cfg.arena_size == (30, 40)
    assert all(type(v) is int for v in cfg.arena_size)


@pytest.mark.parametrize(
    "size",
    [
        (100,),
        (100, 100, 100),
        (100.0, 100),
        (100, 100.5),
        (True, 100),
        "100x100",
        100,
        None,
        ("100", "100"),
    ],
)
def test_arena_size_shape_and_type(size):
    with pytest.raises(ValueError, match="arena_size"):
        EnvConfig(arena_size=size)


@pytest.mark.parametrize("size", [(1, 100), (100, 1), (0, 0), (-5, 10)])
def test_arena_size_needs_inside_cells(size):
    with pytest.raises(ValueError, match="arena_size"):
        EnvConfig(arena_size=size)


def test_arena_size_too_few_inside_cells_for_the_agents():
    # (3, 3) has 4 inside cells; 5 agents cannot start on distinct cells.
    with pytest.raises(ValueError, match=r"arena_size=\(3, 3\)"):
        EnvConfig(arena_size=(3, 3), n_pursuers=4, n_evaders=1, rc=1.5, rd=2.0)


def test_arena_too_small_for_scenario_2_band():
    with pytest.raises(ValueError, match=r"arena_size=\(4, 4\)") as info:
        EnvConfig(arena_size=(4, 4), scenario=2, rc=10.0, rd=20.0)
    assert "scenario 2" in str(info.value)


def test_small_arena_fits_scenario_1():
    # The same arena is fine for scenario 1: the centre (2, 2) has 8 neighbours inside.
    cfg = EnvConfig(arena_size=(4, 4), scenario=1, rc=10.0, rd=20.0)
    assert cfg.arena_size == (4, 4)


def test_band_too_thin_for_the_pursuers_of_one_evader():
    # Band (0, 1]: 4 neighbours; 5 pursuers on one evader cannot all fit.
    with pytest.raises(ValueError, match="scenario 1"):
        EnvConfig(arena_size=(50, 50), rc=1.0, rd=2.0, n_pursuers=5, n_evaders=1)
    assert EnvConfig(arena_size=(50, 50), rc=1.0, rd=2.0, n_pursuers=4, n_evaders=1)
    # Two evaders share the load: 5 pursuers -> at most 3 per evader.
    assert EnvConfig(arena_size=(50, 50), rc=1.0, rd=2.0, n_pursuers=5, n_evaders=2)


def test_placeable_off_centre_configuration_is_accepted():
    # Arena (7, 7): inside cells 1..6. Band (4.9, 5]: offsets of length exactly 5.
    # Evader (1, 1), pursuer (4, 5): distance 5, inside, so the scenario can be placed,
    # though from the centre (3, 3) every offset of length 5 leaves the arena.
    assert math.dist((1, 1), (4, 5)) == 5.0
    cfg = EnvConfig(arena_size=(7, 7), scenario=2, rc=4.9, rd=5.0, n_pursuers=1, n_evaders=1)
    # ...and the sampler then places it.
    p, e = StartSampler(cfg).sample(np.random.default_rng(0))
    assert math.dist(p[0], e[0]) == 5.0


# ---------------------------------------------------------------- dict round trip


def test_to_dict_from_dict_round_trip():
    cfg = EnvConfig(
        arena_size=(60, 40),
        n_pursuers=3,
        n_evaders=2,
        rc=7.5,
        rd=12.0,
        tau=0,
        max_steps=77,
        r0=50.0,
        scenario=2,
        pursuer_mask="halfplane",
        evader_mask="none",
        boundary="wall",
        observation="paper+regime",
        physics_substeps=3,
    )
    data = cfg.to_dict()
    assert data["arena_size"] == [60, 40]
    assert data["tau"] == 0
    assert data["pursuer_mask"] == "halfplane"
    assert set(data) == {f.name for f in dataclasses.fields(EnvConfig)}
    back = EnvConfig.from_dict(data)
    assert back == cfg
    assert back.arena_size == (60, 40)


def test_to_dict_is_json_ready():
    import json

    cfg = EnvConfig(arena_size=(30, 20))
    assert EnvConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg


def test_from_dict_partial_uses_defaults():
    assert EnvConfig.from_dict({"tau": 2}) == EnvConfig(tau=2)


def test_from_dict_unknown_key():
    with pytest.raises(ValueError, match="bogus"):
        EnvConfig.from_dict({"bogus": 1, "tau": 2})


def test_from_dict_validates():
    with pytest.raises(ValueError, match="tau"):
        EnvConfig.from_dict({"tau": -1})


def test_replace_validates():
    with pytest.raises(ValueError, match="rd"):
        dataclasses.replace(EnvConfig(), rd=5.0)


# ---------------------------------------------------------------- derived properties


def test_boundary_penalty():
    assert EnvConfig().boundary_penalty == 1.0
    assert EnvConfig(rc=10.0, rd=30.0).boundary_penalty == 2.0
    assert EnvConfig(rc=4.0, rd=5.0).boundary_penalty == 0.25


def test_history_len():
    assert EnvConfig().history_len == 6
    assert EnvConfig(tau=0).history_len == 1


def test_n_agents_and_start_band():
    cfg = EnvConfig(n_pursuers=3, n_evaders=2, rc=7.0, rd=9.0)
    assert cfg.n_agents == 5
    assert cfg.start_band == (0.0, 7.0)
    assert dataclasses.replace(cfg, scenario=2).start_band == (7.0, 9.0)


def test_obs_dims():
    cfg = EnvConfig(n_pursuers=3, n_evaders=2)
    assert cfg.pursuer_obs_dim == 2 + 2 * 2
    assert cfg.evader_obs_dim == 2 + 2 * 3
    regime = dataclasses.replace(cfg, observation="paper+regime")
    assert regime.pursuer_obs_dim == 2 + 2 * 2 + 4 * 2
    assert regime.evader_obs_dim == 2 + 2 * 3
    assert EnvConfig().pursuer_obs_dim == 4
    assert EnvConfig().evader_obs_dim == 6


# ---------------------------------------------------------------- the start-band check
def _old_most_band_cells(L: int, W: int, lo: float, hi: float) -> int:
    """`config._most_band_cells` as it was: every band offset listed (O(rd^2) memory)."""
    reach = int(math.floor(hi))
    axis = np.arange(-reach, reach + 1)
    off = np.stack(np.meshgrid(axis, axis, indexing="ij"), -1).reshape(-1, 2)
    d = np.sqrt((off * off).sum(-1))
    off = off[(d > lo) & (d <= hi)]
    if len(off) == 0:
        return 0

    def coords(n: int) -> np.ndarray:
        near = np.arange(1, n)
        keep = (near <= reach + 1) | (near >= n - 1 - reach)
        return np.concatenate([near[keep], near[~keep][:1]])

    xs, ys = coords(L), coords(W)
    ok_x = ((xs[:, None] + off[None, :, 0]) > 0) & ((xs[:, None] + off[None, :, 0]) < L)
    ok_y = ((ys[:, None] + off[None, :, 1]) > 0) & ((ys[:, None] + off[None, :, 1]) < W)
    return int((ok_x.astype(np.int64) @ ok_y.T.astype(np.int64)).max())


def test_the_start_band_check_counts_what_it_counted():
    """The interval count gives the listing count on 2000 random arenas and bands."""
    from crs_mujoco.game.config import _most_band_cells

    rng = np.random.default_rng(7)
    for _ in range(2000):
        L, W = (int(v) for v in rng.integers(2, 40, 2))
        lo = float(rng.choice([0.0, rng.uniform(0, 15), rng.integers(0, 12)]))
        hi = lo + float(rng.choice([0.0, rng.uniform(0, 15), rng.integers(0, 10), 45.0]))
        assert _most_band_cells.__wrapped__(L, W, lo, hi) == _old_most_band_cells(L, W, lo, hi)


def test_the_start_band_check_of_huge_radii_is_instant():
    import time

    from crs_mujoco.game.config import _most_band_cells

    start = time.perf_counter()
    assert _most_band_cells.__wrapped__(20, 20, 0.0, 3000.0) == 19 * 19 - 1
    assert _most_band_cells.__wrapped__(20, 20, 3000.0, 6000.0) == 0
    assert time.perf_counter() - start < 1.0
