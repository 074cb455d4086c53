"""The pure step `core.transition` against hand-built scenarios (docs/rules.md: One control step).

Most scenarios use a 20 x 16 arena (L != W, so that a swapped axis shows), rc = 4, rd = 10,
tau = 2 and R0 = 50, so that the boundary penalty (rd - rc)/rc = 1.5 and every expected
reward below is a small exact number worked out by hand in the comments.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from crs_mujoco.game import core
from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.motion import on_lattice
from crs_mujoco.game.moves import EVADER_MOVES, PURSUER_MOVES
from crs_mujoco.game.sensor import DELAYED, FRESH, MISSING

PENALTY = 1.5
"""(rd - rc) / rc for rc = 4, rd = 10."""
HOVER = (0, 0)
N, E, S, W_ = (0, 1), (1, 0), (0, -1), (-1, 0)


def config(**overrides) -> EnvConfig:
    base = dict(
        arena_size=(20, 16),
        n_pursuers=2,
        n_evaders=1,
        rc=4.0,
        rd=10.0,
        tau=2,
        r0=50.0,
        max_steps=10,
    )
    base.update(overrides)
    return EnvConfig(**base)


def lattice(cfg, pursuer_moved_to, evader_moved_to):
    """What the lattice measures of moves that took the bodies to these cells."""
    both = np.concatenate([pursuer_moved_to, evader_moved_to], 1)
    return on_lattice(cfg, both, pursuer_moved_to.shape[1])


def make_state(cfg, pursuers, evaders, pursuer_in_play=None, evader_in_play=None):
    """A one-env State at t = 0; agents marked out of play are flagged as having left."""
    state = core.initial_state(
        cfg, np.array([pursuers], dtype=np.int64), np.array([evaders], dtype=np.int64)
    )
    if pursuer_in_play is not None:
        pin = np.array([pursuer_in_play], dtype=bool)
        state = replace(state, pursuer_in_play=pin, pursuer_exited=~pin)
    if evader_in_play is not None:
        ein = np.array([evader_in_play], dtype=bool)
        state = replace(state, evader_in_play=ein, evader_captured=~ein)
    return state


def step(cfg, state, pursuer_moves, evader_moves):
    """Apply moves ((dx, dy) per agent) the way the shell does: old position + move, for
    agents in play only."""
    pm = np.array([pursuer_moves], dtype=np.int64) * state.pursuer_in_play[..., None]
    em = np.array([evader_moves], dtype=np.int64) * state.evader_in_play[..., None]
    return core.transition(cfg, state, lattice(cfg, state.pursuer_pos + pm, state.evader_pos + em))


def ref_pursuer_shaping(dp, rc=4.0, rd=10.0):
    """docs/rules.md: Rewards, pursuer; dp None where every evader is missing."""
    if dp is None or dp > rd:
        return -(rd - rc) / rc
    if dp <= rc:
        return (rc - dp) / rc
    return -(dp - rc) / (rd - rc)


def ref_evader_shaping(de, rc=4.0, rd=10.0):
    """docs/rules.md: Rewards, evader; de None where no pursuer moved."""
    if de is None or de > rd:
        return (rd - rc) / rc
    if de <= rc:
        return -(rc - de) / rc
    return (de - rc) / (rd - rc)


def assert_rewards(tr, pursuer, evader):
    np.testing.assert_allclose(tr.pursuer_reward[0], pursuer, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tr.evader_reward[0], evader, rtol=0, atol=1e-12)


def assert_terms(terms, shaping, boundary, capture):
    np.testing.assert_allclose(terms["reward/shaping"][0], shaping, rtol=0, atol=1e-12)
    np.testing.assert_allclose(terms["reward/boundary"][0], boundary, rtol=0, atol=1e-12)
    np.testing.assert_allclose(terms["reward/capture"][0], capture, rtol=0, atol=1e-12)


# -- capture --------------------------------------------------------------------------


def test_evader_moving_onto_a_hovering_pursuer_is_captured():
    cfg = config()
    # P1 is at distance 10 == rd of the capture cell, but t = 1 < tau: missing.
    state = make_state(cfg, [(5, 5), (11, 13)], [(6, 5)])
    new, tr, _ = step(cfg, state, [HOVER, HOVER], [W_])
    assert new.evader_pos[0].tolist() == [[5, 5]]
    assert tr.captured[0].tolist() == [True]
    assert new.evader_in_play[0].tolist() == [False]
    assert new.evader_captured[0].tolist() == [True]
    assert tr.evader_left[0].tolist() == [True]
    assert new.pursuer_in_play[0].tolist() == [True, True]
    # P0: DP = 0 -> (4 - 0)/4 = 1, + R0.  P1: all missing -> -1.5.
    assert_terms(tr.pursuer_terms, [1.0, -PENALTY], [0.0, 0.0], [50.0, 0.0])
    # E: DE = (0 + 10)/2 = 5 -> (5 - 4)/6 = 1/6, - R0.
    assert_terms(tr.evader_terms, [1 / 6], [0.0], [-50.0])
    assert_rewards(tr, [51.0, -PENALTY], [1 / 6 - 50.0])
    assert tr.terminated[0] and not tr.truncated[0]
    assert tr.outcome[0] == core.CAPTURED_ALL


@pytest.mark.parametrize("start, move", [((5, 5), E), ((4, 5), (2, 0)), ((6, 7), (0, -2))])
def test_pursuer_moving_onto_an_evader_captures_it(start, move):
    cfg = config()
    state = make_state(cfg, [start, (12, 13)], [(6, 5)])
    new, tr, _ = step(cfg, state, [move, HOVER], [HOVER])
    assert new.pursuer_pos[0, 0].tolist() == [6, 5]
    assert tr.captured[0].tolist() == [True]
    assert not new.evader_in_play[0, 0]
    # P1 is at distance 10 from (6, 5) at t = 1 < tau: missing.
    assert_rewards(tr, [51.0, -PENALTY], [1 / 6 - 50.0])
    assert tr.terminated[0] and tr.outcome[0] == core.CAPTURED_ALL


def test_crossing_paths_inside_one_step_is_not_a_capture():
    cfg = config()
    state = make_state(cfg, [(5, 5), (11, 13)], [(6, 5)])
    new, tr, _ = step(cfg, state, [E, HOVER], [W_])
    assert new.pursuer_pos[0, 0].tolist() == [6, 5]
    assert new.evader_pos[0, 0].tolist() == [5, 5]
    assert tr.captured[0].tolist() == [False]
    assert new.evader_in_play[0].tolist() == [True]
    assert not tr.terminated[0] and tr.outcome[0] == core.RUNNING
    # P0: DP = 1 -> 0.75.  P1: d = 10 at t = 1 < tau, missing.  E: DE = (1 + 10)/2 = 5.5 -> 0.25.
    assert_rewards(tr, [0.75, -PENALTY], [0.25])
    assert_terms(tr.pursuer_terms, [0.75, -PENALTY], [0.0, 0.0], [0.0, 0.0])


def test_jumping_over_an_evader_is_not_a_capture():
    cfg = config()
    state = make_state(cfg, [(5, 5), (15, 15)], [(6, 5)])
    new, tr, _ = step(cfg, state, [(2, 0), HOVER], [HOVER])
    assert new.pursuer_pos[0, 0].tolist() == [7, 5]
    assert not tr.captured[0, 0] and new.evader_in_play[0, 0]


def test_two_pursuers_on_the_capture_cell_both_get_r0():
    cfg = config()
    state = make_state(cfg, [(5, 5), (7, 5)], [(6, 5)])
    new, tr, _ = step(cfg, state, [E, W_], [HOVER])
    assert new.pursuer_pos[0].tolist() == [[6, 5], [6, 5]]
    assert tr.captured[0].tolist() == [True]
    # Each pursuer: DP = 0 -> 1, + R0.  The evader pays R0 once; DE = 0 -> -(4 - 0)/4 = -1.
    assert_terms(tr.pursuer_terms, [1.0, 1.0], [0.0, 0.0], [50.0, 50.0])
    assert_terms(tr.evader_terms, [-1.0], [0.0], [-50.0])
    assert_rewards(tr, [51.0, 51.0], [-51.0])


def test_only_the_pursuers_on_the_cell_get_r0():
    cfg = config(n_pursuers=3)
    state = make_state(cfg, [(5, 5), (7, 5), (6, 7)], [(6, 5)])
    _, tr, _ = step(cfg, state, [E, W_, HOVER], [HOVER])
    # P2 hovers 2 cells away: DP = 2 -> 0.5, no capture term.
    assert_terms(tr.pursuer_terms, [1.0, 1.0, 0.5], [0.0] * 3, [50.0, 50.0, 0.0])


def test_capture_of_one_of_two_evaders_leaves_the_episode_running():
    cfg = config(n_evaders=2)
    state = make_state(cfg, [(5, 5), (15, 12)], [(6, 5), (15, 3)])
    new, tr, _ = step(cfg, state, [E, HOVER], [HOVER, HOVER])
    assert tr.captured[0].tolist() == [True, False]
    assert new.evader_in_play[0].tolist() == [False, True]
    assert tr.pursuer_terms["reward/capture"][0].tolist() == [50.0, 0.0]
    assert tr.evader_terms["reward/capture"][0].tolist() == [-50.0, 0.0]
    assert not tr.terminated[0] and tr.outcome[0] == core.RUNNING


def test_agents_leaving_the_arena_onto_one_cell_are_not_captured():
    cfg = config()
    state = make_state(cfg, [(1, 5), (10, 8)], [(2, 5)])
    new, tr, _ = step(cfg, state, [W_, HOVER], [(-2, 0)])
    assert new.pursuer_pos[0, 0].tolist() == new.evader_pos[0, 0].tolist() == [0, 5]
    assert tr.captured[0].tolist() == [False]
    assert tr.pursuer_terms["reward/capture"][0].tolist() == [0.0, 0.0]
    assert tr.evader_terms["reward/capture"][0].tolist() == [0.0]
    assert tr.evader_terms["reward/boundary"][0].tolist() == [-PENALTY]
    assert new.evader_exited[0, 0] and not new.evader_captured[0, 0]
    assert tr.terminated[0] and tr.outcome[0] == core.EVADERS_GONE


# -- boundary: exit -------------------------------------------------------------------

# Arena 20 x 16: inside is 0 < x < 20, 0 < y < 16.
EDGE_CASES = [
    ((1, 8), W_, (0, 8), False),
    ((1, 8), (-2, 0), (-1, 8), False),
    ((19, 8), E, (20, 8), False),
    ((18, 8), (2, 0), (20, 8), False),
    ((10, 1), S, (10, 0), False),
    ((10, 2), (0, -2), (10, 0), False),
    ((10, 15), N, (10, 16), False),
    ((10, 15), (0, 2), (10, 17), False),
    ((2, 8), W_, (1, 8), True),
    ((18, 8), E, (19, 8), True),
    ((10, 2), S, (10, 1), True),
    ((10, 14), N, (10, 15), True),
    ((17, 8), (2, 0), (19, 8), True),
]


@pytest.mark.parametrize("start, move, end, stays", EDGE_CASES)
def test_pursuer_leaving_the_arena_leaves_play_with_the_penalty(start, move, end, stays):
    cfg = config()
    # The evader and P1 sit in the middle; P0's perception is missing in all these cases
    # (every d > rc and t = 1 < tau), so its shaping is -1.5.
    evader, p1 = (10, 8), (10, 9)
    assert math.dist(end, evader) > 4
    state = make_state(cfg, [start, p1], [evader])
    new, tr, _ = step(cfg, state, [move, HOVER], [HOVER])
    assert new.pursuer_pos[0, 0].tolist() == list(end)
    assert new.pursuer_in_play[0].tolist() == [stays, True]
    assert tr.pursuer_left[0].tolist() == [not stays, False]
    assert tr.pursuer_blocked[0].tolist() == [not stays, False]
    assert new.pursuer_exited[0].tolist() == [not stays, False]
    boundary = 0.0 if stays else -PENALTY
    # P1: DP = 1 -> 0.75.
    assert_terms(tr.pursuer_terms, [-PENALTY, 0.75], [boundary, 0.0], [0.0, 0.0])
    assert_rewards(
        tr, [-PENALTY + boundary, 0.75], [ref_evader_shaping((math.dist(end, evader) + 1) / 2)]
    )
    assert not tr.terminated[0]


@pytest.mark.parametrize("start, move, end, stays", EDGE_CASES)
def test_evader_leaving_the_arena_leaves_play_with_the_penalty(start, move, end, stays):
    cfg = config()
    pursuers = [(10, 8), (11, 8)]
    state = make_state(cfg, pursuers, [start])
    new, tr, _ = step(cfg, state, [HOVER, HOVER], [move])
    assert new.evader_pos[0, 0].tolist() == list(end)
    assert new.evader_in_play[0].tolist() == [stays]
    assert tr.evader_left[0].tolist() == [not stays]
    assert new.evader_exited[0].tolist() == [not stays]
    assert not new.evader_captured[0, 0]
    de = (math.dist(end, pursuers[0]) + math.dist(end, pursuers[1])) / 2
    boundary = 0.0 if stays else -PENALTY
    assert_terms(tr.evader_terms, [ref_evader_shaping(de)], [boundary], [0.0])
    assert tr.terminated[0] == (not stays)
    assert tr.outcome[0] == (core.RUNNING if stays else core.EVADERS_GONE)


def test_last_pursuer_leaving_terminates_the_episode():
    cfg = config(n_pursuers=1)
    state = make_state(cfg, [(1, 8)], [(10, 8)])
    new, tr, _ = step(cfg, state, [(-2, 0)], [HOVER])
    assert not new.pursuer_in_play[0, 0] and new.evader_in_play[0, 0]
    assert tr.terminated[0] and not tr.truncated[0]
    assert tr.outcome[0] == core.PURSUERS_GONE
    # P: d = 11 > rd -> -1.5, plus the penalty.  E: DE = 11 > rd -> +1.5.
    assert_rewards(tr, [-2 * PENALTY], [PENALTY])


def test_both_pursuers_leaving_in_one_step_terminates():
    cfg = config()
    state = make_state(cfg, [(1, 8), (19, 8)], [(10, 8)])
    new, tr, _ = step(cfg, state, [W_, E], [HOVER])
    assert new.pursuer_in_play[0].tolist() == [False, False]
    assert tr.terminated[0] and tr.outcome[0] == core.PURSUERS_GONE


# -- boundary: wall -------------------------------------------------------------------

WALL_CASES = [
    # start, move, clipped end, stopped by the wall
    ((1, 8), (-2, 0), (1, 8), True),
    ((1, 8), W_, (1, 8), True),
    ((2, 8), (-2, 0), (1, 8), True),
    ((19, 8), E, (19, 8), True),
    ((18, 8), (2, 0), (19, 8), True),
    ((10, 1), S, (10, 1), True),
    ((10, 2), (0, -2), (10, 1), True),
    ((10, 15), N, (10, 15), True),
    ((10, 14), (0, 2), (10, 15), True),
    ((1, 8), HOVER, (1, 8), False),
    ((2, 8), W_, (1, 8), False),
    ((10, 14), N, (10, 15), False),
    ((19, 15), HOVER, (19, 15), False),
]


@pytest.mark.parametrize("start, move, end, stopped", WALL_CASES)
def test_wall_clips_the_move_and_charges_the_penalty(start, move, end, stopped):
    cfg = config(boundary="wall")
    evader, p1 = (10, 8), (10, 9)
    state = make_state(cfg, [start, p1], [evader])
    new, tr, _ = step(cfg, state, [move, HOVER], [HOVER])
    assert new.pursuer_pos[0, 0].tolist() == list(end)
    assert new.pursuer_in_play[0].tolist() == [True, True]
    assert tr.pursuer_left[0].tolist() == [False, False]
    assert tr.pursuer_blocked[0].tolist() == [stopped, False]
    assert not new.pursuer_exited[0].any()
    boundary = -PENALTY if stopped else 0.0
    assert_terms(tr.pursuer_terms, [-PENALTY, 0.75], [boundary, 0.0], [0.0, 0.0])
    de = (math.dist(end, evader) + 1) / 2
    assert_rewards(tr, [-PENALTY + boundary, 0.75], [ref_evader_shaping(de)])
    assert not tr.terminated[0]


@pytest.mark.parametrize(
    "start, move, end",
    [
        ((19, 15), (1, 1), (19, 15)),
        ((1, 1), (-1, -1), (1, 1)),
        ((19, 1), (1, -1), (19, 1)),
        ((1, 15), (-1, 1), (1, 15)),
        ((10, 15), (1, 1), (11, 15)),
    ],
)
def test_wall_stops_an_evader_once_per_step_even_on_a_corner(start, move, end):
    cfg = config(boundary="wall")
    pursuers = [(10, 8), (11, 8)]
    state = make_state(cfg, pursuers, [start])
    new, tr, _ = step(cfg, state, [HOVER, HOVER], [move])
    assert new.evader_pos[0, 0].tolist() == list(end)
    assert new.evader_in_play[0].tolist() == [True]
    assert tr.evader_terms["reward/boundary"][0].tolist() == [-PENALTY]
    de = (math.dist(end, pursuers[0]) + math.dist(end, pursuers[1])) / 2
    np.testing.assert_allclose(
        tr.evader_reward[0], [ref_evader_shaping(de) - PENALTY], rtol=0, atol=1e-12
    )
    assert not tr.terminated[0]


def test_wall_penalty_is_paid_in_every_step_the_wall_stops_the_agent():
    cfg = config(n_pursuers=1, boundary="wall")
    state = make_state(cfg, [(1, 8)], [(15, 8)])
    for t in range(1, 5):
        state, tr, _ = step(cfg, state, [(-2, 0)], [HOVER])
        assert state.t[0] == t
        assert state.pursuer_pos[0, 0].tolist() == [1, 8]
        assert state.pursuer_in_play[0, 0]
        assert tr.pursuer_terms["reward/boundary"][0].tolist() == [-PENALTY]
        # d = 14 > rd: missing -> -1.5.
        assert_rewards(tr, [-2 * PENALTY], [PENALTY])
        assert not tr.terminated[0]
    # Hovering against the wall costs nothing.
    state, tr, _ = step(cfg, state, [HOVER], [HOVER])
    assert tr.pursuer_terms["reward/boundary"][0].tolist() == [0.0]


def test_wall_clipped_cell_is_used_for_capture():
    cfg = config(boundary="wall")
    state = make_state(cfg, [(2, 8), (15, 8)], [(1, 8)])
    new, tr, _ = step(cfg, state, [(-2, 0), HOVER], [HOVER])
    assert new.pursuer_pos[0, 0].tolist() == [1, 8]
    assert tr.captured[0].tolist() == [True]
    # DP = 0 -> 1, wall -1.5, capture +50.
    assert_terms(tr.pursuer_terms, [1.0, -PENALTY], [-PENALTY, 0.0], [50.0, 0.0])
    assert tr.pursuer_reward[0, 0] == pytest.approx(49.5, abs=1e-12)
    assert tr.terminated[0] and tr.outcome[0] == core.CAPTURED_ALL


def test_wall_clipped_cells_of_both_sides_meet_in_a_capture():
    cfg = config(boundary="wall")
    # Both are pushed into the corner (1, 1) by the walls.
    state = make_state(cfg, [(2, 1), (15, 8)], [(2, 2)])
    new, tr, _ = step(cfg, state, [(-2, 0), HOVER], [(-1, -1)])
    assert new.pursuer_pos[0, 0].tolist() == new.evader_pos[0, 0].tolist() == [1, 1]
    assert tr.captured[0, 0]
    assert tr.evader_terms["reward/boundary"][0].tolist() == [0.0]  # (2, 2) + (-1, -1), inside
    assert tr.pursuer_terms["reward/boundary"][0].tolist() == [-PENALTY, 0.0]


def test_wall_evader_blocked_at_the_west_wall():
    cfg = config(boundary="wall")
    state = make_state(cfg, [(5, 5), (15, 8)], [(1, 2)])
    new, tr, _ = step(cfg, state, [HOVER, HOVER], [(-1, -1)])
    # (1, 2) + (-1, -1) = (0, 1): x clipped back to 1, so the wall stopped it.
    assert new.evader_pos[0, 0].tolist() == [1, 1]
    assert tr.evader_blocked[0].tolist() == [True]
    assert tr.evader_terms["reward/boundary"][0].tolist() == [-PENALTY]


def test_wall_clipped_cell_is_used_for_shaping():
    cfg = config(n_pursuers=1, boundary="wall")
    state = make_state(cfg, [(1, 8)], [(4, 8)])
    _, tr, _ = step(cfg, state, [(-2, 0)], [HOVER])
    # Clipped: DP = 3 -> 0.25 (unclipped it would be 5 -> -1/6); minus the penalty.
    assert_terms(tr.pursuer_terms, [0.25], [-PENALTY], [0.0])
    # DE = 3 -> -(4 - 3)/4.
    assert_terms(tr.evader_terms, [-0.25], [0.0], [0.0])


def test_wall_clipped_cell_enters_the_history():
    cfg = config(n_pursuers=1, boundary="wall", tau=2)
    state = make_state(cfg, [(2, 3)], [(2, 10)])
    for _ in range(3):
        state, tr, perception = step(cfg, state, [HOVER], [(-2, 0)])
        assert state.evader_pos[0, 0].tolist() == [1, 10]
        assert tr.evader_terms["reward/boundary"][0].tolist() == [-PENALTY]
    # Slots hold t = 3, 1, 2 (ring of tau + 1 = 3); all clipped cells, never x = 0 or -1.
    assert state.history[0, :, 0].tolist() == [[1, 10], [1, 10], [1, 10]]
    # At t = 3 the pursuer (d = sqrt(50) in (rc, rd]) sees the evader as it was at t = 1.
    assert perception.regime[0, 0, 0] == DELAYED
    assert perception.position[0, 0, 0].tolist() == [1, 10]
    obs = core.observe(cfg, state)
    assert obs.perception.position[0, 0, 0].tolist() == [1, 10]


# -- shaping --------------------------------------------------------------------------


def test_shaping_uses_the_positions_after_the_move():
    cfg = config(n_pursuers=1)
    state = make_state(cfg, [(10, 10)], [(14, 10)])
    _, tr, perception = step(cfg, state, [(2, 0)], [E])
    # After: P (12, 10), E (15, 10): d = 3.  (Before: 4; mixed: 2 or 5.)
    assert perception.distance[0, 0, 0] == 3.0
    assert_rewards(tr, [0.25], [-0.25])


def test_captured_evader_still_counts_in_dp_of_its_step_only():
    cfg = config(n_evaders=2, tau=1)
    state = make_state(cfg, [(5, 5), (6, 8)], [(6, 5), (6, 12)])
    state, tr, _ = step(cfg, state, [E, HOVER], [HOVER, HOVER])
    assert tr.captured[0].tolist() == [True, False]
    # P0: E0 at 0 (fresh), E1 at 7 (delayed, t = 1 >= tau = 1, stale cell (6, 12)):
    # DP = 3.5 -> 0.125, + R0.  P1: E0 at 3, E1 at 4 == rc (fresh): DP = 3.5 -> 0.125
    # (without the captured E0 it would be 4 -> 0).
    assert_terms(tr.pursuer_terms, [0.125, 0.125], [0.0, 0.0], [50.0, 0.0])
    # E0: DE = (0 + 3)/2 = 1.5 -> -(4 - 1.5)/4 = -0.625, - R0.  E1: DE = (7 + 4)/2 -> 0.25.
    assert_rewards(tr, [50.125, 0.125], [-50.625, 0.25])
    assert not tr.terminated[0]
    # The next step no longer counts E0: P1 DP = 4 -> 0; P0 DP = 7 -> -0.5.
    state, tr, _ = step(cfg, state, [HOVER, HOVER], [HOVER, HOVER])
    assert_terms(tr.pursuer_terms, [-0.5, 0.0], [0.0, 0.0], [0.0, 0.0])
    # E0 is out of play: no reward at all.
    assert_terms(tr.evader_terms, [0.0, 0.25], [0.0, 0.0], [0.0, 0.0])


def test_exiting_evader_still_counts_in_dp_of_its_step():
    cfg = config()
    state = make_state(cfg, [(3, 8), (4, 11)], [(1, 8)])
    _, tr, _ = step(cfg, state, [HOVER, HOVER], [W_])
    assert tr.evader_left[0, 0] and tr.evader_blocked[0, 0]
    # P0 sees the exited evader at (0, 8), d = 3: DP = 3 -> 0.25.  P1: d = 5, t < tau: missing.
    assert_terms(tr.pursuer_terms, [0.25, -PENALTY], [0.0, 0.0], [0.0, 0.0])
    # E: DE = (3 + 5)/2 = 4 == rc -> -0; penalty.
    assert_terms(tr.evader_terms, [0.0], [-PENALTY], [0.0])
    assert tr.terminated[0] and tr.outcome[0] == core.EVADERS_GONE


def test_de_averages_over_the_pursuers_that_moved_including_one_that_exits():
    cfg = config(arena_size=(20, 20), n_pursuers=3)
    # P2 left play earlier (it sits outside, at (-1, 18)).
    state = make_state(
        cfg, [(1, 10), (6, 13), (-1, 18)], [(6, 18)], pursuer_in_play=[True, True, False]
    )
    new, tr, _ = step(cfg, state, [W_, HOVER, (2, 0)], [HOVER])
    assert new.pursuer_pos[0].tolist() == [[0, 10], [6, 13], [-1, 18]]
    assert new.pursuer_in_play[0].tolist() == [False, True, False]
    assert tr.pursuer_moved[0].tolist() == [True, True, False]
    # DE over P0 (exits, d = 10) and P1 (d = 5): 7.5 -> (7.5 - 4)/6 = 7/12.
    # (With P2 it would be 22/3 -> 5/9; without P0, 5 -> 1/6.)
    assert_terms(tr.evader_terms, [7 / 12], [0.0], [0.0])
    # P0: missing (t < tau) -1.5, penalty -1.5.  P1: missing -1.5.  P2: out of play, 0.
    assert_terms(tr.pursuer_terms, [-PENALTY, -PENALTY, 0.0], [-PENALTY, 0.0, 0.0], [0.0] * 3)
    assert_rewards(tr, [-3.0, -PENALTY, 0.0], [7 / 12])
    assert not tr.terminated[0]


def test_evader_shaping_when_no_pursuer_moved():
    cfg = config()
    state = make_state(cfg, [(-1, 5), (21, 5)], [(10, 10)], pursuer_in_play=[False, False])
    _, tr, _ = step(cfg, state, [HOVER, HOVER], [HOVER])
    assert_rewards(tr, [0.0, 0.0], [PENALTY])
    assert tr.terminated[0] and tr.outcome[0] == core.PURSUERS_GONE


@pytest.mark.parametrize(
    "evaders",
    [
        [(15, 15), (19, 1)],  # both beyond rd
        [(9, 9), (3, 12)],  # both in (rc, rd], but t = 1 < tau
        [(19, 15), (3, 12)],  # one beyond rd, one delayed before tau
    ],
)
def test_pursuer_shaping_when_every_evader_is_missing(evaders):
    cfg = config(n_pursuers=1, n_evaders=2)
    state = make_state(cfg, [(3, 3)], evaders)
    _, tr, perception = step(cfg, state, [HOVER], [HOVER, HOVER])
    assert (perception.regime[0, 0] == MISSING).all()
    np.testing.assert_allclose(tr.pursuer_reward[0], [-PENALTY], rtol=0, atol=1e-12)


def test_pursuer_shaping_with_evader_out_of_play_and_the_other_far():
    cfg = config(n_pursuers=1, n_evaders=2)
    # E0 was captured earlier on (4, 3), right next to P; E1 is beyond rd.
    state = make_state(cfg, [(3, 3)], [(4, 3), (19, 15)], evader_in_play=[False, True])
    _, tr, perception = step(cfg, state, [HOVER], [HOVER, HOVER])
    assert perception.regime[0, 0].tolist() == [MISSING, MISSING]
    assert_rewards(tr, [-PENALTY], [0.0, PENALTY])


@pytest.mark.parametrize(
    "start, shaping",
    [
        ((13, 3), -1.0),  # perceived DP = 10 == rd -> -(10 - 4)/6
        ((13, 4), -PENALTY),  # perceived DP = sqrt(101) > rd -> -(rd - rc)/rc
    ],
)
def test_pursuer_shaping_from_the_delayed_perceived_distance(start, shaping):
    cfg = config(n_pursuers=1, tau=1)
    # The evader runs one cell closer; its true distance is within rd, so the pursuer
    # perceives it delayed, at its start cell.
    state = make_state(cfg, [(3, 3)], [start])
    _, tr, perception = step(cfg, state, [HOVER], [W_])
    assert perception.regime[0, 0, 0] == DELAYED
    assert perception.position[0, 0, 0].tolist() == list(start)
    assert perception.distance[0, 0, 0] == pytest.approx(math.dist((3, 3), start), abs=1e-12)
    assert tr.pursuer_reward[0, 0] == pytest.approx(shaping, abs=1e-12)


@pytest.mark.parametrize(
    "evader, regime, shaping",
    [
        ((7, 3), FRESH, 0.0),  # d == rc
        ((7, 4), DELAYED, -(math.sqrt(17) - 4) / 6),  # just beyond rc
        ((6, 3), FRESH, 0.25),  # just inside rc
        ((6, 7), DELAYED, -(5 - 4) / 6),  # d = 5
        ((11, 9), DELAYED, -1.0),  # d == rd
        ((13, 4), MISSING, -PENALTY),  # d = sqrt(101), just beyond rd
    ],
)
def test_pursuer_shaping_at_the_band_edges(evader, regime, shaping):
    cfg = config(n_pursuers=1, tau=0)
    state = make_state(cfg, [(3, 3)], [evader])
    _, tr, perception = step(cfg, state, [HOVER], [HOVER])
    assert perception.regime[0, 0, 0] == regime
    assert tr.pursuer_terms["reward/shaping"][0, 0] == pytest.approx(shaping, abs=1e-12)


# -- termination and truncation -------------------------------------------------------


def test_truncation_exactly_at_max_steps():
    cfg = config(max_steps=3)
    state = make_state(cfg, [(3, 3), (5, 3)], [(15, 12)])
    for t in range(1, 4):
        state, tr, _ = step(cfg, state, [HOVER, HOVER], [HOVER])
        assert state.t[0] == t
        assert not tr.terminated[0]
        assert tr.truncated[0] == (t == 3)
        assert tr.outcome[0] == (core.TRUNCATED if t == 3 else core.RUNNING)


def test_no_truncation_when_the_episode_terminates_at_max_steps():
    cfg = config(max_steps=3)
    state = make_state(cfg, [(4, 3), (15, 3)], [(6, 3)])
    state, tr, _ = step(cfg, state, [HOVER, HOVER], [HOVER])
    state, tr, _ = step(cfg, state, [E, HOVER], [HOVER])
    assert not tr.terminated[0] and not tr.truncated[0]
    state, tr, _ = step(cfg, state, [E, HOVER], [HOVER])
    assert state.t[0] == 3
    assert tr.captured[0, 0]
    assert tr.terminated[0] and not tr.truncated[0]
    assert tr.outcome[0] == core.CAPTURED_ALL


def test_truncation_when_a_pursuer_exits_at_max_steps():
    cfg = config(max_steps=2)
    state = make_state(cfg, [(2, 3), (15, 3)], [(10, 10)])
    state, tr, _ = step(cfg, state, [W_, HOVER], [HOVER])
    state, tr, _ = step(cfg, state, [W_, HOVER], [HOVER])
    assert tr.pursuer_left[0].tolist() == [True, False]
    assert not tr.terminated[0] and tr.truncated[0]


def test_terminations_and_truncations_are_per_env_in_a_batch():
    cfg = config(max_steps=1)
    state = core.initial_state(
        cfg,
        np.array([[(5, 5), (15, 3)], [(5, 5), (15, 3)]], dtype=np.int64),
        np.array([[(6, 5)], [(10, 10)]], dtype=np.int64),
    )
    moved_p = state.pursuer_pos + np.array([[E, HOVER], [E, HOVER]])
    _, tr, _ = core.transition(cfg, state, lattice(cfg, moved_p, state.evader_pos))
    assert tr.terminated.tolist() == [True, False]
    assert tr.truncated.tolist() == [False, True]
    assert tr.outcome.tolist() == [core.CAPTURED_ALL, core.TRUNCATED]


# -- delayed perception ---------------------------------------------------------------


@pytest.mark.parametrize("tau", [0, 1, 2, 3])
def test_delayed_perception_reads_the_history_at_t_minus_tau(tau):
    cfg = config(arena_size=(20, 24), n_pursuers=1, tau=tau)
    pursuer = (5, 10)
    state = make_state(cfg, [pursuer], [(5, 16)])
    # The evader runs east one cell a step: at t it is at (5 + t, 16), d = sqrt(t^2 + 36),
    # in (rc, rd] up to t = 8 (d == rd), beyond rd at t = 9.  The ring (tau + 1 slots)
    # wraps several times.
    for t in range(1, 10):
        state, tr, perception = step(cfg, state, [HOVER], [E])
        obs = core.observe(cfg, state)
        assert state.evader_pos[0, 0].tolist() == [5 + t, 16]
        for p in (perception, obs.perception):
            if t <= 8 and t >= tau:
                stale = (5 + t - tau, 16)
                assert p.regime[0, 0, 0] == DELAYED
                assert p.position[0, 0, 0].tolist() == list(stale)
                assert p.distance[0, 0, 0] == pytest.approx(math.dist(pursuer, stale), abs=1e-12)
            else:
                assert p.regime[0, 0, 0] == MISSING
                assert p.position[0, 0, 0].tolist() == list(pursuer)  # padded with own
        seen = t <= 8 and t >= tau
        dp = math.dist(pursuer, (5 + t - tau, 16)) if seen else None
        assert tr.pursuer_terms["reward/shaping"][0, 0] == pytest.approx(
            ref_pursuer_shaping(dp), abs=1e-12
        )
        expected_obs = [5 / 20, 10 / 24] + (
            [(5 + t - tau) / 20, 16 / 24] if seen else [5 / 20, 10 / 24]
        )
        np.testing.assert_allclose(obs.pursuer[0, 0], expected_obs, rtol=0, atol=1e-7)


def test_fresh_perception_is_the_current_position():
    cfg = config(n_pursuers=1, tau=3)
    state = make_state(cfg, [(5, 5)], [(7, 5)])
    for t in range(1, 5):
        state, _, perception = step(cfg, state, [E], [E])
        assert perception.regime[0, 0, 0] == FRESH
        assert perception.position[0, 0, 0].tolist() == [7 + t, 5]


# -- agents out of play ---------------------------------------------------------------


def test_agents_out_of_play_get_zero_reward_and_do_not_move():
    cfg = config(n_pursuers=2, n_evaders=2)
    state = make_state(
        cfg,
        [(-1, 5), (10, 8)],
        [(12, 8), (10, 9)],
        pursuer_in_play=[False, True],
        evader_in_play=[True, False],
    )
    for _ in range(3):
        state, tr, _ = step(cfg, state, [(2, 0), HOVER], [HOVER, W_])
        assert state.pursuer_pos[0, 0].tolist() == [-1, 5]
        assert state.evader_pos[0, 1].tolist() == [10, 9]
        assert tr.pursuer_reward[0, 0] == 0.0 and tr.evader_reward[0, 1] == 0.0
        for terms, i in ((tr.pursuer_terms, 0), (tr.evader_terms, 1)):
            assert all(v[0, i] == 0.0 for v in terms.values())
        assert tr.pursuer_moved[0].tolist() == [False, True]
        assert tr.evader_moved[0].tolist() == [True, False]
        assert tr.pursuer_left[0].tolist() == [False, False]
        assert tr.evader_left[0].tolist() == [False, False]
        assert state.pursuer_in_play[0].tolist() == [False, True]
        assert state.evader_in_play[0].tolist() == [True, False]


def test_pursuer_on_the_cell_of_an_evader_out_of_play_captures_nothing():
    cfg = config(n_evaders=2, boundary="wall")
    state = make_state(cfg, [(5, 5), (15, 12)], [(6, 5), (15, 3)], evader_in_play=[False, True])
    _, tr, _ = step(cfg, state, [E, HOVER], [HOVER, HOVER])
    assert tr.captured[0].tolist() == [False, False]
    assert tr.pursuer_terms["reward/capture"][0].tolist() == [0.0, 0.0]


# -- property: the step equals a plain per-agent reading of the rules---------------


def oracle(cfg, pursuers, evaders, p_actions, e_actions):
    """The rules' control step, written agent by agent in plain Python, for a whole episode.

    Yields per step (pursuer_rewards, evader_rewards, p_pos, e_pos, p_in, e_in, term, trunc).
    """
    L, W = cfg.arena_size
    rc, rd, tau, r0 = cfg.rc, cfg.rd, cfg.tau, cfg.r0
    pen = (rd - rc) / rc
    P = [tuple(p) for p in pursuers]
    E = [tuple(e) for e in evaders]
    p_in = [True] * len(P)
    e_in = [True] * len(E)
    history = [list(E)]
    for t, (pa, ea) in enumerate(zip(p_actions, e_actions), start=1):
        p_moved, e_moved = list(p_in), list(e_in)
        newP, newE, p_hit, e_hit = [], [], [], []
        for pos, a, moving, table, out, hit in (
            *((P[i], pa[i], p_in[i], PURSUER_MOVES, newP, p_hit) for i in range(len(P))),
            *((E[k], ea[k], e_in[k], EVADER_MOVES, newE, e_hit) for k in range(len(E))),
        ):
            dx, dy = table[a] if moving else (0, 0)
            x, y = pos[0] + int(dx), pos[1] + int(dy)
            if cfg.boundary == "wall" and moving:
                cx, cy = min(max(x, 1), L - 1), min(max(y, 1), W - 1)
                hit.append((cx, cy) != (x, y))
                x, y = cx, cy
            else:
                hit.append(moving and not (0 < x < L and 0 < y < W))
            out.append((x, y))
        P, E = newP, newE
        history.append(list(E))
        pr, er = [], []
        for i in range(len(P)):
            if not p_moved[i]:
                pr.append(0.0)
                continue
            ds = []
            for k in range(len(E)):
                if not e_moved[k]:
                    continue
                d = math.dist(P[i], E[k])
                if d <= rc:
                    ds.append(d)
                elif d <= rd and t >= tau:
                    ds.append(math.dist(P[i], history[t - tau][k]))
            dp = sum(ds) / len(ds) if ds else None
            pr.append(ref_pursuer_shaping(dp, rc, rd))
        for k in range(len(E)):
            if not e_moved[k]:
                er.append(0.0)
                continue
            ds = [math.dist(E[k], P[i]) for i in range(len(P)) if p_moved[i]]
            de = sum(ds) / len(ds) if ds else None
            er.append(ref_evader_shaping(de, rc, rd))
        for i in range(len(P)):
            if p_hit[i]:
                pr[i] -= pen
                if cfg.boundary == "exit":
                    p_in[i] = False
        for k in range(len(E)):
            if e_hit[k]:
                er[k] -= pen
                if cfg.boundary == "exit":
                    e_in[k] = False
        for k in range(len(E)):
            if not e_in[k]:
                continue
            on_cell = [i for i in range(len(P)) if p_in[i] and P[i] == E[k]]
            if on_cell:
                er[k] -= r0
                for i in on_cell:
                    pr[i] += r0
                e_in[k] = False
        term = not any(e_in) or not any(p_in)
        trunc = not term and t == cfg.max_steps
        yield pr, er, list(P), list(E), list(p_in), list(e_in), term, trunc
        if term or trunc:
            return


@st.composite
def episodes(draw):
    L = draw(st.integers(4, 9))
    W = draw(st.integers(4, 9))
    NP = draw(st.integers(1, 3))
    NE = draw(st.integers(1, 2))
    rc = draw(st.sampled_from([1.0, 1.5, 2.0, 3.0]))
    rd = rc + draw(st.sampled_from([0.0, 1.0, 2.5]))
    cfg = EnvConfig(
        arena_size=(L, W),
        n_pursuers=NP,
        n_evaders=NE,
        rc=rc,
        rd=rd,
        tau=draw(st.integers(0, 3)),
        r0=10.0,
        max_steps=draw(st.integers(1, 8)),
        boundary=draw(st.sampled_from(["exit", "wall"])),
    )
    cell = st.tuples(st.integers(1, L - 1), st.integers(1, W - 1))
    pursuers = draw(st.lists(cell, min_size=NP, max_size=NP))
    evaders = draw(st.lists(cell, min_size=NE, max_size=NE))
    K = cfg.max_steps
    pa = draw(
        st.lists(st.lists(st.integers(0, 8), min_size=NP, max_size=NP), min_size=K, max_size=K)
    )
    ea = draw(
        st.lists(st.lists(st.integers(0, 12), min_size=NE, max_size=NE), min_size=K, max_size=K)
    )
    return cfg, pursuers, evaders, pa, ea


@settings(max_examples=200, deadline=None)
@given(episodes())
def test_transition_equals_the_spec_written_agent_by_agent(episode):
    cfg, pursuers, evaders, pa, ea = episode
    state = core.initial_state(
        cfg, np.array([pursuers], dtype=np.int64), np.array([evaders], dtype=np.int64)
    )
    steps = 0
    for (pr, er, P, E, p_in, e_in, term, trunc), a_p, a_e in zip(
        oracle(cfg, pursuers, evaders, pa, ea), pa, ea
    ):
        before_p, before_e = state.pursuer_pos.copy(), state.evader_pos.copy()
        was_p, was_e = state.pursuer_in_play.copy(), state.evader_in_play.copy()
        moved_p = state.pursuer_pos + PURSUER_MOVES[np.array([a_p])] * was_p[..., None]
        moved_e = state.evader_pos + EVADER_MOVES[np.array([a_e])] * was_e[..., None]
        state, tr, _ = core.transition(cfg, state, lattice(cfg, moved_p, moved_e))
        steps += 1
        np.testing.assert_allclose(tr.pursuer_reward[0], pr, rtol=0, atol=1e-9)
        np.testing.assert_allclose(tr.evader_reward[0], er, rtol=0, atol=1e-9)
        assert state.pursuer_pos[0].tolist() == [list(p) for p in P]
        assert state.evader_pos[0].tolist() == [list(e) for e in E]
        assert state.pursuer_in_play[0].tolist() == p_in
        assert state.evader_in_play[0].tolist() == e_in
        assert bool(tr.terminated[0]) == term and bool(tr.truncated[0]) == trunc
        # The reward is the sum of its three logged terms, for every agent.
        for reward, terms in (
            (tr.pursuer_reward, tr.pursuer_terms),
            (tr.evader_reward, tr.evader_terms),
        ):
            assert set(terms) == {"reward/shaping", "reward/boundary", "reward/capture"}
            total = terms["reward/shaping"] + terms["reward/boundary"] + terms["reward/capture"]
            np.testing.assert_array_equal(reward, total)
        # Agents out of play at the start of the step: zero reward, no move.
        assert (tr.pursuer_reward[~was_p] == 0).all() and (tr.evader_reward[~was_e] == 0).all()
        assert (state.pursuer_pos[~was_p] == before_p[~was_p]).all()
        assert (state.evader_pos[~was_e] == before_e[~was_e]).all()
        assert state.t[0] == steps
    assert steps >= 1
