"""The metrics and their confidence intervals (crs_mujoco.game.metrics)."""

import math

import pytest

from crs_mujoco.game.metrics import Z95, mean_interval, summarize, wilson_interval


def test_wilson_matches_hand_computed_values():
    # p = 0.5, n = 100: centre 0.5, half = z*sqrt(0.25/100 + z^2/40000)/(1 + z^2/100)
    lo, hi = wilson_interval(50, 100)
    half = Z95 * math.sqrt(0.25 / 100 + Z95**2 / 40000) / (1 + Z95**2 / 100)
    assert lo == pytest.approx(0.5 - half, abs=1e-12)
    assert hi == pytest.approx(0.5 + half, abs=1e-12)
    assert (round(lo, 4), round(hi, 4)) == (0.4038, 0.5962)


def test_wilson_at_the_ends_stays_inside_zero_one_and_is_not_degenerate():
    lo, hi = wilson_interval(0, 20)
    assert lo == 0.0 and 0.1 < hi < 0.2  # 0.1611 by hand
    lo, hi = wilson_interval(20, 20)
    assert hi == 1.0 and 0.8 < lo < 0.9
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_mean_interval_uses_the_sample_standard_deviation():
    m, lo, hi = mean_interval([1.0, 2.0, 3.0, 4.0])
    sd = math.sqrt(((1.5**2) * 2 + (0.5**2) * 2) / 3)
    assert m == 2.5
    assert hi - m == pytest.approx(Z95 * sd / 2)
    assert m - lo == pytest.approx(Z95 * sd / 2)
    assert mean_interval([7.0]) == (7.0, 7.0, 7.0)
    assert all(math.isnan(v) for v in mean_interval([]))


def test_the_mean_steps_interval_never_goes_below_zero():
    """A skewed sample's normal interval reaches below 0 (steps 1, 1, 1, 150: about
    -35); no mean of step counts can, so the summary's low end stops at 0."""
    steps = [1, 1, 1, 150]
    m, lo, hi = mean_interval(steps)
    assert lo < 0  # what the unclipped interval gives
    s = summarize([True] * 4, steps, [False] * 4)
    assert s["mean_steps"] == m
    assert s["mean_steps_ci95"] == [0.0, hi]
    assert mean_interval([1.0, 2.0, 3.0, 4.0], floor=0.0) == mean_interval([1.0, 2.0, 3.0, 4.0])


def test_summarize_reports_the_spec_metrics():
    s = summarize([True, False, True, True], [10, 150, 20, 30], [False, True, False, False])
    assert s["episodes"] == 4
    assert s["success_rate"] == 0.75
    assert s["mean_steps"] == pytest.approx(52.5)
    assert s["exit_rate"] == 0.25
    lo, hi = s["success_ci95"]
    assert lo < 0.75 < hi
    assert s["mean_steps_ci95"][0] < 52.5 < s["mean_steps_ci95"][1]


def test_summarize_of_no_episodes_leaves_the_undefined_metrics_undefined(tmp_path):
    """No NaN: a rate or mean of no episodes is None, written as JSON null."""
    import json

    from crs_mujoco.files import format_summary, write_json

    s = summarize([], [], [])
    assert s["episodes"] == 0
    assert s["success_rate"] is None and s["mean_steps"] is None and s["exit_rate"] is None
    write_json(tmp_path / "s.json", {**s, "inf": math.inf, "nested": [math.nan, 1.5]})
    text = (tmp_path / "s.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text)["nested"] == [None, 1.5] and json.loads(text)["inf"] is None
    assert "nan" not in format_summary({**s, "phase": "test"}).lower()
