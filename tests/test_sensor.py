"""The sensor layer (docs/rules.md: Sensor) at its exact thresholds, plus properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from crs_mujoco.game.sensor import DELAYED, FRESH, MISSING, REGIME_NAMES, perceive

FILL = -999
"""History slots that hold no time yet (t < tau) are filled with this, to catch misuse."""


def ring(trajectory: list, t: int, tau: int) -> np.ndarray:
    """History of one env, built by hand: slot s % (tau+1) holds trajectory[s], s in [t-tau, t].

    trajectory: list indexed by time of (NE, 2) evader positions. Returns (tau+1, NE, 2).
    """
    ne = len(trajectory[t])
    hist = np.full((tau + 1, ne, 2), FILL, dtype=np.int64)
    for s in range(max(0, t - tau), t + 1):
        hist[s % (tau + 1)] = trajectory[s]
    return hist


def run_one(pursuers, trajectory, t, rc, rd, tau, in_play=None):
    """perceive for one env (B = 1); evader true positions are trajectory[t]."""
    evaders = np.asarray(trajectory[t], dtype=np.int64)
    if in_play is None:
        in_play = np.ones(len(evaders), dtype=bool)
    return perceive(
        np.asarray(pursuers, dtype=np.int64)[None],
        evaders[None],
        np.asarray(in_play, dtype=bool)[None],
        ring(trajectory, t, tau)[None],
        np.array([t], dtype=np.int64),
        rc,
        rd,
        tau,
    )


def stale_trajectory(current, t, stale, tau):
    """A trajectory ending at `current` at time t, `stale` at t - tau, junk elsewhere."""
    current = np.asarray(current, dtype=np.int64)
    traj = [current + 1000 + s for s in range(t + 1)]  # every time distinct, far away
    if t - tau >= 0:
        traj[t - tau] = np.asarray(stale, dtype=np.int64)
    traj[t] = current
    return traj


def test_regime_constants():
    """Codes stay stable: the channel's STALE came after the paper's three."""
    from crs_mujoco.game.sensor import STALE

    assert (FRESH, DELAYED, MISSING, STALE) == (0, 1, 2, 3)
    assert REGIME_NAMES == ("fresh", "delayed", "missing", "stale")


def test_thresholds_axis_and_non_axis_points():
    # Pursuer at (3, -2); evader offsets with exact lattice distances. rc = 10, rd = 20.
    own = np.array([3, -2])
    offsets = np.array(
        [
            (6, 8),  # d = 10 == rc: fresh
            (-10, 0),  # d = 10 == rc, on an axis: fresh
            (7, 8),  # d = sqrt(113), just above rc: delayed
            (12, 16),  # d = 20 == rd: delayed
            (0, -20),  # d = 20 == rd, on an axis: delayed
            (12, 17),  # d = sqrt(433), just above rd: missing
            (0, 21),  # d = 21 > rd: missing
            (0, 0),  # d = 0: fresh
        ]
    )
    tau, t = 5, 8
    current = own + offsets
    stale = current + np.array([1, -1])  # where they were at t - tau
    res = run_one([own], stale_trajectory(current, t, stale, tau), t, 10.0, 20.0, tau)

    fresh, delayed, missing = FRESH, DELAYED, MISSING
    expected_regime = [fresh, fresh, delayed, delayed, delayed, missing, missing, fresh]
    assert res.regime.dtype == np.int8
    assert res.regime.shape == (1, 1, 8)
    assert res.regime[0, 0].tolist() == expected_regime

    expected_pos = [
        current[0],
        current[1],
        stale[2],
        stale[3],
        stale[4],
        own,
        own,
        current[7],
    ]
    assert res.position.dtype == np.int64
    assert res.position[0, 0].tolist() == np.array(expected_pos).tolist()

    def dist(p):
        return math.dist(p, own)

    expected_dist = [10.0, 10.0, dist(stale[2]), dist(stale[3]), dist(stale[4])]
    expected_dist += [math.inf, math.inf, 0.0]
    assert res.distance.dtype == np.float64
    assert res.distance[0, 0].tolist() == pytest.approx(expected_dist, rel=1e-15)


def test_just_inside_radii_move_the_thresholds():
    # The same points with radii a hair below 10 and 20: d == 10 becomes delayed, 20 missing.
    own = np.array([0, 0])
    current = np.array([(6, 8), (12, 16), (0, 0)])
    t, tau = 3, 2
    traj = stale_trajectory(current, t, current + 2, tau)
    res = run_one([own], traj, t, 10.0 - 1e-9, 20.0 - 1e-9, tau)
    assert res.regime[0, 0].tolist() == [DELAYED, MISSING, FRESH]
    assert res.position[0, 0].tolist() == [[8, 10], [0, 0], [0, 0]]
    assert res.distance[0, 0, 0] == math.sqrt(8 * 8 + 10 * 10)
    assert res.distance[0, 0, 1] == math.inf


def test_irrational_radius_on_lattice_points():
    # rc = sqrt(50): (5, 5), (1, 7) and (7, -1) are exactly at rc; (5, 6) just beyond.
    rc, rd = math.sqrt(50.0), math.sqrt(50.0) + 1.0
    own = np.array([-4, 9])
    offsets = np.array([(5, 5), (1, 7), (7, -1), (5, 6), (-6, -5)])
    current = own + offsets
    t, tau = 4, 1
    res = run_one([own], stale_trajectory(current, t, current - 3, tau), t, rc, rd, tau)
    # |(5, 6)| = sqrt(61) <= sqrt(50) + 1 ~ 8.07: delayed; |(-6, -5)| also sqrt(61).
    assert res.regime[0, 0].tolist() == [FRESH, FRESH, FRESH, DELAYED, DELAYED]
    assert res.distance[0, 0, :3].tolist() == [rc, rc, rc]


def test_t_equal_tau_allows_delayed_t_below_tau_is_missing():
    own = np.array([0, 0])
    current = np.array([(12, 16), (6, 8)])  # delayed band, fresh band
    tau = 5
    traj = stale_trajectory(current, tau, [(9, 12), (0, 1)], tau)
    at_tau = run_one([own], traj, tau, 10.0, 20.0, tau)
    assert at_tau.regime[0, 0].tolist() == [DELAYED, FRESH]
    assert at_tau.position[0, 0].tolist() == [[9, 12], [6, 8]]  # time 0 sits in slot 0
    assert at_tau.distance[0, 0].tolist() == [15.0, 10.0]

    before = stale_trajectory(current, tau - 1, [(9, 12), (0, 1)], tau)
    below = run_one([own], before, tau - 1, 10.0, 20.0, tau)
    # t = tau - 1: nothing is old enough to be delayed; fresh still works.
    assert below.regime[0, 0].tolist() == [MISSING, FRESH]
    assert below.position[0, 0].tolist() == [[0, 0], [6, 8]]
    assert below.distance[0, 0].tolist() == [math.inf, 10.0]


@pytest.mark.parametrize("t", [0, 1, 4, 5, 6])
def test_a_known_start_is_reported_before_t_equals_tau_and_nothing_else_changes(t):
    """known_start: before t = tau the delayed band reports the start (time 0, age t);
    from t = tau on it is the paper's sensor; the fresh band and beyond rd unchanged."""
    own = np.array([0, 0])
    tau = 5
    current = np.array([(12, 16), (6, 8), (0, 21)])  # delayed band, fresh band, beyond rd
    traj = [current + 100 * (s + 1) for s in range(t + 1)]  # every time distinct
    traj[0] = np.array([(3, 4), (1, 1), (2, 2)])  # the start
    traj[t] = current
    args = (
        own[None, None].astype(np.int64),
        current[None].astype(np.int64),
        np.ones((1, 3), bool),
        ring(traj, t, tau)[None],
        np.array([t]),
        10.0,
        20.0,
        tau,
    )
    known = perceive(*args, known_start=True)
    plain = perceive(*args)
    assert known.regime[0, 0].tolist() == [DELAYED, FRESH, MISSING]
    then = traj[max(t - tau, 0)][0].tolist()
    assert known.position[0, 0, 0].tolist() == then
    assert known.age[0, 0].tolist() == [min(t, tau), 0, -1]
    assert known.distance[0, 0, 0] == pytest.approx(math.dist(then, (0, 0)))
    if t >= tau:
        for name in ("regime", "position", "distance", "age"):
            assert np.array_equal(getattr(known, name), getattr(plain, name))
    else:
        assert plain.regime[0, 0].tolist() == [MISSING, FRESH, MISSING]


def test_a_known_start_per_env_applies_only_where_set():
    own = np.zeros((2, 1, 2), np.int64)
    current = np.array([[(12, 16)], [(12, 16)]], np.int64)
    hist = np.zeros((2, 6, 1, 2), np.int64)
    hist[:, 0] = (3, 4)  # the start, time 0
    res = perceive(
        own,
        current,
        np.ones((2, 1), bool),
        hist,
        np.array([2, 2]),
        10.0,
        20.0,
        5,
        known_start=np.array([True, False]),
    )
    assert res.regime[:, 0, 0].tolist() == [DELAYED, MISSING]
    assert res.age[:, 0, 0].tolist() == [2, -1]
    assert res.position[0, 0, 0].tolist() == [3, 4]


def test_t_zero_with_tau_positive():
    current = np.array([(15, 0), (0, 3)])
    res = run_one([(0, 0)], [current], 0, 10.0, 20.0, 3)
    assert res.regime[0, 0].tolist() == [MISSING, FRESH]


def test_tau_zero_delayed_sees_the_current_position():
    own = np.array([2, 2])
    current = own + np.array([(0, 15), (-8, -6), (20, 1)])
    for t in (0, 1, 7):
        traj = [current - 50 for _ in range(t)] + [current]
        res = run_one([own], traj, t, 10.0, 20.0, 0)
        assert res.regime[0, 0].tolist() == [DELAYED, FRESH, MISSING]
        assert res.position[0, 0].tolist() == [current[0].tolist(), current[1].tolist(), [2, 2]]
        assert res.distance[0, 0].tolist() == [15.0, 10.0, math.inf]


def test_delayed_position_is_the_one_at_t_minus_tau():
    # tau = 3, t = 9: the stale slot is (9 - 3) % 4 = 2; every other slot holds other times.
    tau, t = 3, 9
    own = np.array([0, 0])
    traj = [np.array([(11 + s, 0)]) for s in range(t + 1)]  # at time s the evader is at x = 11+s
    res = run_one([own], traj, t, 10.0, 30.0, tau)
    assert res.regime[0, 0].tolist() == [DELAYED]
    assert res.position[0, 0].tolist() == [[17, 0]]  # time 6
    assert res.distance[0, 0].tolist() == [17.0]


def test_delayed_distance_is_to_the_stale_position():
    # True distance 20 (delayed band) but the stale position is within rc: still delayed,
    # and the perceived distance is the stale one (5), not the true one (20).
    own = np.array([1, 1])
    current = own + np.array([(12, 16)])
    stale = own + np.array([(3, -4)])
    t, tau = 6, 2
    res = run_one([own], stale_trajectory(current, t, stale, tau), t, 10.0, 20.0, tau)
    assert res.regime[0, 0].tolist() == [DELAYED]
    assert res.position[0, 0].tolist() == stale.tolist()
    assert res.distance[0, 0].tolist() == [5.0]


def test_evader_out_of_play_is_missing():
    own = np.array([0, 0])
    current = np.array([(0, 0), (6, 8), (12, 16), (3, 4)])
    t, tau = 5, 1
    in_play = [False, False, False, True]
    res = run_one([own], stale_trajectory(current, t, current, tau), t, 10.0, 20.0, tau, in_play)
    assert res.regime[0, 0].tolist() == [MISSING, MISSING, MISSING, FRESH]
    assert res.position[0, 0].tolist() == [[0, 0], [0, 0], [0, 0], [3, 4]]
    assert res.distance[0, 0].tolist() == [math.inf, math.inf, math.inf, 5.0]


def test_several_pursuers_and_envs_with_different_times():
    # Env 0 at t = 2 < tau, env 1 at t = 4 >= tau; two pursuers each, one evader.
    tau = 3
    pursuers = np.array([[(0, 0), (30, 0)], [(0, 0), (30, 0)]])
    evaders = np.array([[(15, 0)], [(15, 0)]])
    hist = np.full((2, tau + 1, 1, 2), FILL, dtype=np.int64)
    hist[0, 0:3, 0] = [(13, 0), (14, 0), (15, 0)]  # env 0: times 0, 1, 2
    hist[1, 1, 0] = (11, 0)  # env 1: time 1 = 4 - tau
    hist[1, 0, 0] = (15, 0)  # env 1: time 4
    res = perceive(
        pursuers,
        evaders,
        np.ones((2, 1), dtype=bool),
        hist,
        np.array([2, 4]),
        10.0,
        20.0,
        tau,
    )
    assert res.regime[..., 0].tolist() == [[MISSING, MISSING], [DELAYED, DELAYED]]
    assert res.position[..., 0, :].tolist() == [[[0, 0], [30, 0]], [[11, 0], [11, 0]]]
    assert res.distance[..., 0].tolist() == [[math.inf, math.inf], [11.0, 19.0]]


# ---------------------------------------------------------------- properties


def reference(pursuers, evaders, in_play, hist, t, rc, rd, tau):
    """The sensor rules, one pair at a time, in plain Python."""
    B, NP, NE = pursuers.shape[0], pursuers.shape[1], evaders.shape[1]
    regime = np.empty((B, NP, NE), dtype=np.int64)
    position = np.empty((B, NP, NE, 2), dtype=np.int64)
    dist = np.empty((B, NP, NE))
    for b in range(B):
        for i in range(NP):
            p = tuple(int(v) for v in pursuers[b, i])
            for k in range(NE):
                e = tuple(int(v) for v in evaders[b, k])
                d = math.sqrt((p[0] - e[0]) ** 2 + (p[1] - e[1]) ** 2)
                if in_play[b, k] and d <= rc:
                    regime[b, i, k], seen = FRESH, e
                elif in_play[b, k] and d <= rd and t[b] >= tau:
                    old = tuple(int(v) for v in hist[b, (t[b] - tau) % (tau + 1), k])
                    regime[b, i, k], seen = DELAYED, old
                else:
                    regime[b, i, k], seen = MISSING, None
                position[b, i, k] = p if seen is None else seen
                dist[b, i, k] = (
                    math.inf
                    if seen is None
                    else math.sqrt((p[0] - seen[0]) ** 2 + (p[1] - seen[1]) ** 2)
                )
    return regime, position, dist


@st.composite
def sensor_cases(draw):
    B = draw(st.integers(1, 4))
    NP = draw(st.integers(1, 3))
    NE = draw(st.integers(1, 3))
    tau = draw(st.integers(0, 4))
    rc = draw(st.sampled_from([1.0, 5.0, 10.0, math.sqrt(50.0), 2.5]))
    rd = rc + draw(st.sampled_from([0.0, 1.0, 5.0, 10.0]))
    coord = st.integers(-15, 15)

    def cells(*shape):
        n = int(np.prod(shape))
        flat = draw(st.lists(coord, min_size=n, max_size=n))
        return np.array(flat, dtype=np.int64).reshape(shape)

    pursuers = cells(B, NP, 2)
    evaders = cells(B, NE, 2)
    hist = cells(B, tau + 1, NE, 2)
    t = np.array(draw(st.lists(st.integers(0, 10), min_size=B, max_size=B)), dtype=np.int64)
    # The current positions sit in slot t % (tau + 1), as the contract says.
    hist[np.arange(B), t % (tau + 1)] = evaders
    flags = draw(st.lists(st.booleans(), min_size=B * NE, max_size=B * NE))
    in_play = np.array(flags, dtype=bool).reshape(B, NE)
    return pursuers, evaders, in_play, hist, t, rc, rd, tau


PROPS = settings(max_examples=80, deadline=None)


@PROPS
@given(sensor_cases())
def test_matches_plain_python_reference(case):
    res = perceive(*case)
    regime, position, dist = reference(*case)
    assert res.regime.tolist() == regime.tolist()
    assert res.position.tolist() == position.tolist()
    np.testing.assert_allclose(res.distance, dist, rtol=1e-15)


@PROPS
@given(sensor_cases(), st.integers(-40, 40), st.integers(-40, 40))
def test_translation_invariance(case, dx, dy):
    pursuers, evaders, in_play, hist, t, rc, rd, tau = case
    shift = np.array([dx, dy], dtype=np.int64)
    base = perceive(*case)
    moved = perceive(pursuers + shift, evaders + shift, in_play, hist + shift, t, rc, rd, tau)
    assert moved.regime.tolist() == base.regime.tolist()
    assert moved.position.tolist() == (base.position + shift).tolist()
    assert moved.distance.tolist() == base.distance.tolist()


@PROPS
@given(sensor_cases())
def test_batched_equals_loop(case):
    pursuers, evaders, in_play, hist, t, rc, rd, tau = case
    res = perceive(*case)
    for b in range(len(t)):
        one = perceive(
            pursuers[b : b + 1],
            evaders[b : b + 1],
            in_play[b : b + 1],
            hist[b : b + 1],
            t[b : b + 1],
            rc,
            rd,
            tau,
        )
        assert one.regime[0].tolist() == res.regime[b].tolist()
        assert one.position[0].tolist() == res.position[b].tolist()
        assert one.distance[0].tolist() == res.distance[b].tolist()
