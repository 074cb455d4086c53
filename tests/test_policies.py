"""Fixed policies: the greedy rule (docs/rules.md: Target choice and the rule policy) and uniform random."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats
from hypothesis import given, settings
from hypothesis import strategies as st

from crs_mujoco.game.masks import Aim, action_mask, evader_aim, pursuer_aim
from crs_mujoco.game.moves import EVADER_MOVES, HOVER, PURSUER_MOVES
from crs_mujoco.game.policies import greedy, uniform

TABLES = {"pursuer": PURSUER_MOVES, "evader": EVADER_MOVES}


def aim_of(vectors, has_aim=None) -> Aim:
    v = np.asarray(vectors, dtype=np.int64).reshape(1, -1, 2)
    has = np.ones(v.shape[:2], dtype=bool) if has_aim is None else np.asarray(has_aim)[None]
    v = v * has[..., None]
    return Aim(v, has, np.where(has, 0, -1))


def pick(vector, side, mode, has_aim=True) -> int:
    aim = aim_of([vector], [has_aim])
    table = TABLES[side]
    mask = action_mask(aim, table, mode)
    out = greedy(aim, mask, table, flee=side == "evader")
    assert out.shape == (1, 1)
    return int(out[0, 0])


@pytest.mark.parametrize(
    "side, vector, mode, expected",
    [
        # Pursuer v = (3, 0), paper allows {1, 5}: after (2,0) 1 cell left, after (1,0) 2.
        ("pursuer", (3, 0), "paper", 1),
        # v = (1, 0): (2,0) overshoots to distance 1, (1,0) lands on it.
        ("pursuer", (1, 0), "paper", 5),
        # v = (3, 3), allowed {0,1,4,5}: (0,2) and (2,0) both leave sqrt(10); lowest index.
        ("pursuer", (3, 3), "paper", 0),
        ("pursuer", (-5, 0), "paper", 3),
        ("pursuer", (0, -1), "paper", 6),
        ("pursuer", (1, 0), "halfplane", 5),
        ("pursuer", (0, 0), "paper", HOVER),
        # 'none', v = (1, 1): (0,1) and (1,0) both leave distance 1; lowest index is 4.
        ("pursuer", (1, 1), "none", 4),
        # 'none', v = (0, 0) (on the aim point): hover leaves distance 0.
        ("pursuer", (0, 0), "none", HOVER),
        # 'none', v = (1, 0), pursuer: the (1,0) move lands exactly.
        ("pursuer", (1, 0), "none", 5),
        # Evader v = (3, 3), paper allows only (1,1).
        ("evader", (3, 3), "paper", 9),
        # Evader v = (3, 0), paper {1, 5}: (2,0) runs farther.
        ("evader", (3, 0), "paper", 1),
        # Evader v = (3, 0), halfplane {1,5,8,9,10}: (5,0) 25 > (4,+-1) 17 > (4,0) 16.
        ("evader", (3, 0), "halfplane", 1),
        # Evader v = (3, 3), 'none': (0,2) -> (3,5) and (2,0) -> (5,3), both 34; lowest index.
        ("evader", (3, 3), "none", 0),
        # Evader v = (1, 2), 'none': (0,2) -> (1,4) 17, (1,1) -> (2,3) 13: move 0.
        ("evader", (1, 2), "none", 0),
        ("evader", (0, 0), "paper", HOVER),
    ],
)
def test_greedy_hand_cases(side, vector, mode, expected):
    assert pick(vector, side, mode) == expected


@pytest.mark.parametrize("side", ["pursuer", "evader"])
@pytest.mark.parametrize("mode", ["paper", "halfplane", "none"])
def test_greedy_without_aim_hovers(side, mode):
    assert pick((0, 0), side, mode, has_aim=False) == HOVER


def test_greedy_through_aims_batched():
    # Env 0: pursuers at (0,0) and (10,0), evader perceived at (3,0) by both.
    # Env 1: pursuer 0 sees nothing; pursuer 1 sees the evader at (10, 1).
    own = np.array([[[0, 0], [10, 0]], [[0, 0], [10, 0]]])
    pos = np.array([[[[3, 0]], [[3, 0]]], [[[0, 0]], [[10, 1]]]])
    dist = np.array([[[3.0], [7.0]], [[np.inf], [1.0]]])
    aim = pursuer_aim(own, pos, dist)
    mask = action_mask(aim, PURSUER_MOVES, "paper")
    moves = greedy(aim, mask, PURSUER_MOVES, flee=False)
    assert moves.dtype == np.int64
    assert moves.tolist() == [[1, 3], [HOVER, 4]]

    evaders = np.array([[[3, 0]], [[10, 1]]])
    ea = evader_aim(evaders, own, np.array([[True, True], [False, False]]))
    emask = action_mask(ea, EVADER_MOVES, "paper")
    assert greedy(ea, emask, EVADER_MOVES, flee=True).tolist() == [[1], [HOVER]]


# ---------------------------------------------------------------- properties

PROPS = settings(max_examples=80, deadline=None)
vec = st.tuples(st.integers(-20, 20), st.integers(-20, 20))


@PROPS
@given(
    st.lists(st.tuples(vec, st.booleans()), min_size=1, max_size=6),
    st.sampled_from(["pursuer", "evader"]),
    st.sampled_from(["paper", "halfplane", "none"]),
)
def test_greedy_choice_is_allowed_and_best(agents, side, mode):
    vectors = [v for v, _ in agents]
    has = [h for _, h in agents]
    aim = aim_of(vectors, has)
    table = TABLES[side]
    flee = side == "evader"
    mask = action_mask(aim, table, mode)
    moves = greedy(aim, mask, table, flee=flee)
    for n, m in enumerate(moves[0].tolist()):
        assert mask[0, n, m], (vectors[n], mode, m)
        if not has[n]:
            assert m == HOVER
            continue
        v = np.array(vectors[n])
        after = v + table if flee else v - table
        d2 = (after * after).sum(-1).tolist()
        ok = [j for j in range(len(table)) if mask[0, n, j]]
        best = max(d2[j] for j in ok) if flee else min(d2[j] for j in ok)
        assert m == min(j for j in ok if d2[j] == best)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["paper", "halfplane", "none"]), vec)
def test_uniform_only_picks_allowed_moves(seed, mode, v):
    aim = aim_of([v, (0, 0), v], [True, True, False])
    mask = action_mask(aim, EVADER_MOVES, mode)
    rng = np.random.default_rng(seed)
    for _ in range(5):
        moves = uniform(mask, rng)
        assert moves.shape == (1, 3)
        assert all(mask[0, n, m] for n, m in enumerate(moves[0].tolist()))


def test_uniform_covers_all_allowed_moves_evenly():
    rng = np.random.default_rng(1234)
    # Rows: halfplane v = (3, 0) (5 moves), 'none' (13 moves), hover only.
    rows = [
        action_mask(aim_of([(3, 0)]), EVADER_MOVES, "halfplane")[0, 0],
        np.ones(13, dtype=bool),
        action_mask(aim_of([(0, 0)]), EVADER_MOVES, "paper")[0, 0],
    ]
    mask = np.stack(rows)[None].repeat(4000, axis=0)  # (4000, 3, 13)
    moves = uniform(mask, rng)
    for n, row in enumerate(rows):
        counts = np.bincount(moves[:, n], minlength=13)
        allowed = np.flatnonzero(row)
        assert set(np.flatnonzero(counts).tolist()) == set(allowed.tolist())
        if len(allowed) == 1:
            assert counts[allowed[0]] == 4000
            continue
        # Pearson's chi-squared against the even share, at p = 1e-4: a move drawn 20% too
        # often (of 5) gives about 40 against the bound of 23.5 at 4 degrees of freedom.
        expected = 4000 / len(allowed)
        chi2 = ((counts[allowed] - expected) ** 2 / expected).sum()
        assert chi2 < scipy.stats.chi2.ppf(1 - 1e-4, len(allowed) - 1), counts


def test_uniform_same_seed_same_moves():
    mask = np.ones((8, 3, 9), dtype=bool)
    a = uniform(mask, np.random.default_rng(7))
    b = uniform(mask, np.random.default_rng(7))
    assert a.tolist() == b.tolist()
