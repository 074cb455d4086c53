"""Observation encodings (docs/rules.md: Observations and action masks)."""

from __future__ import annotations

import numpy as np
import pytest

from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.observations import evader_observation, pursuer_observation
from crs_mujoco.game.sensor import DELAYED, FRESH, MISSING, STALE, perceive


def f32(values) -> list[float]:
    """What the encoder should give: values / size in float64, stored as float32."""
    return np.asarray(values, dtype=np.float64).astype(np.float32).tolist()


def test_pursuer_paper_square_arena():
    own = np.array([[[10, 20], [50, 50]]])  # (1, 2, 2)
    # Pursuer 0 perceives evader 0 at (30, 40), evader 1 missing (padded with own).
    # Pursuer 1 perceives both.
    perceived = np.array([[[[30, 40], [10, 20]], [[30, 40], [55, 45]]]])
    regime = np.array([[[FRESH, MISSING], [DELAYED, FRESH]]], dtype=np.int8)
    obs = pursuer_observation(own, perceived, regime, (100, 100), "paper")
    assert obs.dtype == np.float32
    assert obs.shape == (1, 2, 6)
    assert obs[0, 0].tolist() == f32([0.10, 0.20, 0.30, 0.40, 0.10, 0.20])
    assert obs[0, 1].tolist() == f32([0.50, 0.50, 0.30, 0.40, 0.55, 0.45])


def test_pursuer_paper_non_square_arena_divides_x_by_L_and_y_by_W():
    own = np.array([[[10, 10]]])
    perceived = np.array([[[[25, 4], [40, 19]]]])
    regime = np.array([[[FRESH, FRESH]]], dtype=np.int8)
    obs = pursuer_observation(own, perceived, regime, (50, 20), "paper")
    assert obs.tolist() == [[f32([10 / 50, 10 / 20, 25 / 50, 4 / 20, 40 / 50, 19 / 20])]]
    # Swapping L and W must change the result (x and y are not divided by the same size).
    swapped = pursuer_observation(own, perceived, regime, (20, 50), "paper")
    assert swapped.tolist() == [[f32([10 / 20, 10 / 50, 25 / 20, 4 / 50, 40 / 20, 19 / 50])]]


def test_pursuer_paper_regime_appends_flags_per_evader():
    own = np.array([[[10, 10]]])
    perceived = np.array([[[[20, 10], [10, 10], [12, 14]]]])
    regime = np.array([[[DELAYED, MISSING, FRESH]]], dtype=np.int8)
    age = np.array([[[5, -1, 0]]])
    obs = pursuer_observation(own, perceived, regime, (40, 20), "paper+regime", age=age)
    assert obs.dtype == np.float32
    positions = [10 / 40, 10 / 20, 20 / 40, 10 / 20, 10 / 40, 10 / 20, 12 / 40, 14 / 20]
    # (fresh, delayed, stale, age / 10) for delayed (age 5), missing, fresh
    flags = [0, 1, 0, 0.5, 0, 0, 0, 0, 1, 0, 0, 0]
    assert obs.tolist() == [[f32(positions + flags)]]
    stale = pursuer_observation(
        own,
        perceived,
        np.array([[[STALE, MISSING, FRESH]]], np.int8),
        (40, 20),
        "paper+regime",
        age=np.array([[[7, -1, 0]]]),
    )
    assert stale.tolist()[0][0][8:12] == f32([0, 0, 1, 0.7])
    old = pursuer_observation(
        own,
        perceived,
        np.array([[[STALE, MISSING, FRESH]]], np.int8),
        (40, 20),
        "paper+regime",
        age=np.array([[[35, -1, 0]]]),
    )
    assert old.tolist()[0][0][11] == 2.0  # capped at 20 steps: within the Box's bound
    with pytest.raises(ValueError, match="age"):
        pursuer_observation(own, perceived, regime, (40, 20), "paper+regime")
    plain = pursuer_observation(own, perceived, regime, (40, 20), "paper")
    assert plain.tolist() == [[f32(positions)]]


def test_pursuer_observation_through_the_sensor_pads_missing_with_own():
    # The sensor puts the pursuer's own cell where an evader is missing; the encoding
    # then shows own twice. rc = 10, rd = 20, tau = 1, t = 3.
    pursuers = np.array([[[10, 10], [30, 10]]])
    # e0: d = 10 from p0 (fresh), sqrt(260) ~ 16.1 from p1 (delayed); e1: > 20 from both.
    evaders = np.array([[[16, 18], [10, 35]]])
    hist = np.zeros((1, 2, 2, 2), dtype=np.int64)
    hist[0, 3 % 2] = evaders[0]  # time 3
    hist[0, 2 % 2] = [[18, 18], [10, 33]]  # time 2 = t - tau
    res = perceive(pursuers, evaders, np.ones((1, 2), bool), hist, np.array([3]), 10.0, 20.0, 1)
    assert res.regime.tolist() == [[[FRESH, MISSING], [DELAYED, MISSING]]]
    obs = pursuer_observation(
        pursuers, res.position, res.regime, (50, 40), "paper+regime", age=res.age
    )
    assert res.age.tolist() == [[[0, -1], [1, -1]]]
    assert obs[0, 0].tolist() == f32(
        [10 / 50, 10 / 40, 16 / 50, 18 / 40, 10 / 50, 10 / 40, 1, 0, 0, 0, 0, 0, 0, 0]
    )
    assert obs[0, 1].tolist() == f32(
        [30 / 50, 10 / 40, 18 / 50, 18 / 40, 30 / 50, 10 / 40, 0, 1, 0, 0.1, 0, 0, 0, 0]
    )


def test_evader_paper_pads_pursuers_out_of_play_with_own():
    own = np.array([[[5, 6], [30, 12]]])  # (1, NE=2, 2)
    pursuers = np.array([[[10, 2], [1, 19], [25, 5]]])  # (1, NP=3, 2)
    in_play = np.array([[True, False, True]])
    obs = evader_observation(own, pursuers, in_play, (40, 20))
    assert obs.dtype == np.float32
    assert obs.shape == (1, 2, 8)
    assert obs[0, 0].tolist() == f32(
        [5 / 40, 6 / 20, 10 / 40, 2 / 20, 5 / 40, 6 / 20, 25 / 40, 5 / 20]
    )
    assert obs[0, 1].tolist() == f32(
        [30 / 40, 12 / 20, 10 / 40, 2 / 20, 30 / 40, 12 / 20, 25 / 40, 5 / 20]
    )


def test_evader_observation_batched():
    own = np.array([[[1, 1]], [[2, 3]]])
    pursuers = np.array([[[4, 4]], [[9, 9]]])
    in_play = np.array([[True], [False]])
    obs = evader_observation(own, pursuers, in_play, (10, 10))
    assert obs.tolist() == [[f32([0.1, 0.1, 0.4, 0.4])], [f32([0.2, 0.3, 0.2, 0.3])]]


def test_lengths_match_config_obs_dims():
    for observation in ("paper", "paper+regime"):
        cfg = EnvConfig(n_pursuers=3, n_evaders=2, observation=observation)
        own_p = np.ones((2, 3, 2), dtype=np.int64)
        perceived = np.ones((2, 3, 2, 2), dtype=np.int64)
        regime = np.zeros((2, 3, 2), dtype=np.int8)
        age = np.zeros((2, 3, 2), dtype=np.int64)
        p = pursuer_observation(own_p, perceived, regime, cfg.arena_size, cfg.observation, age=age)
        e = evader_observation(
            np.ones((2, 2, 2), np.int64), own_p, np.ones((2, 3), bool), cfg.arena_size
        )
        assert p.shape == (2, 3, cfg.pursuer_obs_dim)
        assert e.shape == (2, 2, cfg.evader_obs_dim)
