"""The reward-curve verdicts (Figs. 5-8) on synthetic curves with known answers, and rows
of one experiment counting in another whose grid holds their configuration."""

import numpy as np
import pytest

from analysis import aggregate
from analysis import reward_curves as rewards
from analysis.rows import _tag_shared_cells
from analysis.stats import CONTRADICTED, INCONCLUSIVE, SUPPORTED

EPISODES = 1000
RNG = np.random.default_rng(7)


def settles_at(start: float, end: float, at: int, noise: float = 2.0) -> list[float]:
    """A curve moving linearly from `start` to `end` over the first `at` episodes, then flat."""
    ep = np.arange(EPISODES)
    y = np.where(ep < at, start + (end - start) * ep / at, end)
    return list(y + RNG.normal(0, noise, EPISODES))


def point(curves, evader_curves=None, experiment="effectiveness", n_evaders=1, x=None, scenario=1):
    evader_curves = evader_curves or [[-v for v in c] for c in curves]
    rows = [
        {
            "seed": s,
            "train": {"pursuer_reward": p, "evader_reward": e},
        }
        for s, (p, e) in enumerate(zip(curves, evader_curves))
    ]
    return aggregate.Point(experiment, "walled-paper", scenario, 2, n_evaders, x, "c", rows)


def test_blocks_cut_a_curve_into_tenths_and_share_after_measures_what_is_left():
    assert rewards.blocks(range(100)).tolist() == [4.5 + 10 * i for i in range(10)]
    assert rewards.blocks(list(range(105)))[-1] == 94.5  # a remainder is dropped
    with pytest.raises(ValueError, match="cannot be cut into 10 blocks"):
        rewards.blocks(range(9))
    ramp = np.arange(1000.0)
    assert rewards.change(ramp) == 900.0
    assert rewards.share_after(ramp, 0.4) == pytest.approx(5 / 9)
    flat_after = np.minimum(np.arange(1000.0), 300)
    assert rewards.share_after(flat_after, 0.4) == 0.0
    assert rewards.share_after(np.ones(1000), 0.4) == 1.0  # never moved: not converged


def test_rising_pursuers_and_falling_evaders_that_settle_early_support_both_claims():
    p = point([settles_at(-50, 50, 300) for _ in range(3)])
    assert rewards.rise(p.rows)["verdict"] == SUPPORTED
    settle = rewards.settle(p.rows, 1)
    assert settle["after_episode"] == 400 and settle["share_left"] < 0.2
    assert settle["verdict"] == SUPPORTED


def test_falling_pursuer_reward_contradicts_the_rise_and_late_moves_the_settling():
    falling = point([settles_at(40, -40, 300) for _ in range(3)])
    assert rewards.rise(falling.rows)["verdict"] == CONTRADICTED
    # the evaders' reward rising is the same contradiction from the other side
    evader_up = point(
        [settles_at(-50, 50, 300) for _ in range(3)], [settles_at(-50, 50, 300) for _ in range(3)]
    )
    assert rewards.rise(evader_up.rows)["verdict"] == CONTRADICTED
    still_moving = point([settles_at(-50, 50, 1000) for _ in range(3)])
    assert rewards.settle(still_moving.rows, 1)["verdict"] == CONTRADICTED
    # two evaders: the paper's T is 600, so a curve that jumps at 500 passes there only
    ep = np.arange(EPISODES)
    jump = [list(np.where(ep < 500, -50.0, 50.0) + RNG.normal(0, 2, EPISODES)) for _ in range(3)]
    assert rewards.settle(point(jump, n_evaders=2).rows, 2)["verdict"] == SUPPORTED
    assert rewards.settle(point(jump).rows, 1)["verdict"] == CONTRADICTED


def test_one_seed_or_noise_alone_is_inconclusive():
    one = point([settles_at(-50, 50, 300)])
    assert rewards.rise(one.rows)["verdict"] == INCONCLUSIVE
    noise = point([list(RNG.normal(0, 5, EPISODES)) for _ in range(3)])
    assert rewards.rise(noise.rows)["verdict"] == INCONCLUSIVE


def r0_points(converging_from: int, scenario: int, below: str = "falling", above: str = "rising"):
    """R0 = 10..120: from `converging_from` on curves that rise and settle (or `above`),
    below it curves that fall ('falling': shown not to converge) or seeds that disagree
    ('mixed': one settles early, one still rises at the end, one is noise: nothing is
    shown either way)."""
    shapes = {
        "rising": lambda: [settles_at(-50, 50, 300) for _ in range(3)],
        "falling": lambda: [settles_at(50, -50, 300) for _ in range(3)],
        "mixed": lambda: [
            settles_at(-50, 50, 300),
            settles_at(-50, 50, 1000),
            list(RNG.normal(0, 5, EPISODES)),
        ],
    }
    pts = []
    for r0 in range(10, 130, 10):
        curves = shapes[above if r0 >= converging_from else below]()
        pts.append(point(curves, experiment="r0", x=r0, scenario=scenario))
    return pts


@pytest.mark.parametrize(
    "scenario, converging_from, verdict",
    [
        (1, 50, SUPPORTED),
        (1, 60, SUPPORTED),
        (1, 90, CONTRADICTED),
        (2, 70, SUPPORTED),
        (2, 10, CONTRADICTED),
    ],
)
def test_the_r0_threshold_is_the_smallest_r0_from_which_every_larger_converges(
    scenario, converging_from, verdict
):
    out = rewards.reward_verdicts(r0_points(converging_from, scenario))["r0_threshold"]
    (panel,) = out["panels"]
    assert panel["threshold"] == converging_from
    assert panel["thresholds_allowed"] == [converging_from]
    assert panel["paper_threshold"] == {1: 50, 2: 70}[scenario]
    assert panel["verdict"] == verdict


def test_an_r0_not_shown_to_converge_is_not_shown_not_to():
    """Seeds that disagree at every R0: neither rule is supported nor contradicted
    anywhere, so any threshold (or none) is allowed: inconclusive, not contradicted (the
    rule before made it 'contradicted: no R0 converges')."""
    pts = r0_points(130, 1, below="mixed")
    assert [rewards._converges(p) for p in pts] == [None] * 12
    (panel,) = rewards.reward_verdicts(pts)["r0_threshold"]["panels"]
    assert panel["converged_r0"] == [] and panel["not_converged_r0"] == []
    assert panel["threshold"] is None
    assert panel["thresholds_allowed"] == [*range(10, 130, 10), None]
    assert panel["verdict"] == INCONCLUSIVE
    # undetermined below the paper's R0 and converging from it: a lower threshold is
    # still possible, so not supported either
    (panel,) = rewards.reward_verdicts(r0_points(50, 1, below="mixed"))["r0_threshold"]["panels"]
    assert panel["converged_r0"] == list(range(50, 130, 10))
    assert panel["thresholds_allowed"] == [10, 20, 30, 40, 50]
    assert panel["verdict"] == INCONCLUSIVE
    # shown not to converge above the paper's R0 (70 in scenario 2), whatever the rest:
    # contradicted
    pts = r0_points(80, 2, below="mixed", above="falling")
    (panel,) = rewards.reward_verdicts(pts)["r0_threshold"]["panels"]
    assert panel["not_converged_r0"] == list(range(80, 130, 10))
    assert panel["thresholds_allowed"] == [None]
    assert panel["verdict"] == CONTRADICTED


def test_thresholds_allowed_by_undetermined_r0():
    t = rewards._thresholds
    assert t([10, 20, 30], [False, True, True]) == [20]
    assert t([10, 20, 30], [False, False, False]) == [None]
    assert t([10, 20, 30], [None, True, True]) == [10, 20]
    assert t([10, 20, 30], [True, None, True]) == [10, 30]
    assert t([10, 20, 30], [None, None, None]) == [10, 20, 30, None]
    assert t([10, 20, 30], [True, True, False]) == [None]


def test_too_few_r0_values_are_not_judged():
    pts = [p for p in r0_points(50, 1) if p.x in (90, 100)]
    assert "r0_threshold" not in rewards.reward_verdicts(pts)


def test_a_delay_row_of_an_effectiveness_cell_counts_in_both_experiments():
    from crs_mujoco.experiments import grid

    cells = {c.cell_id: c for c in grid.expand(["delay"], "walled-paper")}
    shared = {c.cell_id for c in grid.expand(["effectiveness"], "walled-paper")}
    r0_cell = {c.cell_id for c in grid.expand(["r0"], "walled-paper")} & set(cells)
    assert len(shared) == 12 and shared <= set(cells) and len(r0_cell) == 2  # R0 = 100
    tau5 = next(i for i in shared if i in r0_cell)
    tau3 = next(i for i, c in cells.items() if c.run.env.tau == 3)
    rows = []
    for cid in (tau5, tau3):
        rows.append(
            {
                "cell_id": cid,
                "seed": 0,
                "setting": "walled-paper",
                "experiments": ["delay"],
                "axes": dict(cells[cid].axes),
                "run": cells[cid].run.to_dict(),
            }
        )
    other = dict(rows[0], cell_id="not-a-grid-cell", experiments=["delay"])
    _tag_shared_cells([*rows, other])
    # (the 2P/1E tau = 5 cell is also the radius grid's rd = 20)
    assert rows[0]["experiments"] == ["delay", "effectiveness", "r0", "radius"]
    assert set(rows[0]["axes"]) == {"delay", "effectiveness", "r0", "radius"}
    assert rows[1]["experiments"] == ["delay"]
    assert other["experiments"] == ["delay"]
    assert {p.experiment for p in aggregate.points(rows[:1])} == {
        "delay",
        "effectiveness",
        "r0",
        "radius",
    }


def test_training_blocks_pool_success_per_tenth_beside_test_and_crossplay():
    from analysis import blocks

    def row(seed, boundary, lengths, xp):
        return {
            "seed": seed,
            "run": {"env": {"boundary": boundary, "max_steps": 150}},
            "train": {"length": lengths},
            "test": {"success_rate": 0.5 + 0.1 * seed},
            "crossplay": {k: {"success_rate": xp} for k in blocks.PAIRINGS},
        }

    # seed 0 catches in the first half of training only, seed 1 in every episode
    half = [20] * 500 + [150] * 500
    walled = [row(0, "wall", half, 0.2), row(1, "wall", [30] * 1000, 0.4)]
    (line,) = blocks.training_blocks(
        [aggregate.Point("delay", "walled-paper", 1, 2, 1, 3, "a", walled)]
    )
    assert line["blocks"] == [1.0] * 5 + [0.5] * 5
    assert line["test"] == 0.55 and line["rule-vs-learned"] == 0.3 and line["runs"] == 2
    exits = [row(0, "exit", half, 0.2)]
    exits[0].pop("crossplay")
    (line,) = blocks.training_blocks(
        [aggregate.Point("delay", "exit-paper", 1, 2, 1, 3, "b", exits)]
    )
    assert line["blocks"] is None and line["learned-vs-rule"] is None
    text = blocks.markdown([line])
    assert "| delay | exit-paper | 1 | 2P/1E | 1 | - |" in text and text.count(" - |") == 14
