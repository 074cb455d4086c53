"""analysis/blind_start.py: episodes lost before the pursuers perceive anything."""

import csv

import pytest

from analysis import blind_start
from crs_mujoco.experiments.grid import expand


@pytest.fixture(scope="module")
def cells():
    """Fig. 9's cells of two pursuers, by (scenario, tau)."""
    return {
        (c.run.env.scenario, c.run.env.tau): c
        for c in expand(["delay_one_evader"], "walled-paper")
        if c.run.env.n_pursuers == 2
    }


def test_a_start_inside_rc_is_seen_and_a_long_blind_start_loses_the_evader(cells):
    """Scenario 1 starts within rc: the evader is fresh from the first step. Scenario 2
    starts between rc and rd, missing until t = tau: with tau = 10 the rule evader is
    beyond rd in most episodes before any pursuer has seen it, with tau = 1 in few."""
    (near,) = blind_start.measure_cell(cells[(1, 10)], "rule", "rule", 60, 30, 0)
    assert near["never_seen"] == 0.0 and near["success_if_seen"] == near["success_rate"]
    (short,) = blind_start.measure_cell(cells[(2, 1)], "rule", "rule", 60, 30, 0)
    (long,) = blind_start.measure_cell(cells[(2, 10)], "rule", "rule", 60, 30, 0)
    assert short["never_seen"] < 0.2 < 0.5 < long["never_seen"]
    assert long["success_rate"] < short["success_rate"]
    # the rule evader flees what it sees: an evader never perceived is never caught
    assert long["never_seen_of_failed"] == pytest.approx(
        long["never_seen"] / (1 - long["success_rate"])
    )
    assert long["success_if_seen"] == pytest.approx(long["success_rate"] / (1 - long["never_seen"]))
    assert (long["experiment"], long["axis"], long["x"], long["episodes"]) == (
        "delay",
        "tau",
        10,
        60,
    )


def test_with_the_start_known_every_episode_is_seen_and_a_short_delay_costs_nothing():
    """env.known_start: the blind window is gone (docs/rules.md, reading 5)."""
    known = {
        (c.run.env.scenario, c.run.env.tau): c
        for c in expand(["delay_one_evader"], "walled-paper", overrides=["env.known_start=true"])
        if c.run.env.n_pursuers == 2
    }
    assert known[(2, 10)].run.env.known_start is True
    (row,) = blind_start.measure_cell(known[(2, 10)], "rule", "rule", 60, 30, 0)
    assert row["never_seen"] == 0.0
    (short,) = blind_start.measure_cell(known[(2, 3)], "rule", "rule", 60, 30, 0)
    assert short["success_rate"] == 1.0


def test_a_cell_of_two_experiments_gives_a_row_in_each(cells):
    """Fig. 9's tau = 5 cells are also Figs. 11-12's rd = 20 cells."""
    (shared,) = [
        c for c in expand(["delay_one_evader", "radius"], "walled-paper") if len(c.axes) == 2
    ][:1]
    rows = blind_start.measure_cell(shared, "random", "rule", 4, 4, 0)
    assert [(r["experiment"], r["axis"], r["x"]) for r in rows] == [
        ("delay", "tau", 5),
        ("radius", "rd", 20.0),
    ]
    assert rows[0]["success_rate"] == rows[1]["success_rate"]


def test_the_command_writes_its_tables_and_refuses_bad_input(tmp_path, capsys):
    out = tmp_path / "blind"
    assert (
        blind_start.main(
            ["ratio", "--episodes", "2", "--num-envs", "2", "--quiet", "--out", str(out)]
        )
        == 0
    )
    rows = list(csv.DictReader((out / "table.csv").open()))
    assert len(rows) == 50 and {r["axis"] for r in rows} == {"rc"}
    assert "## ratio, scenario 2, 4P/2E" in (out / "table.md").read_text()
    assert (out / "meta.json").is_file()
    assert blind_start.main(["nope", "--out", str(out)]) == 2
    assert "unknown sweep preset 'nope'" in capsys.readouterr().err
    assert blind_start.main(["ratio", "--episodes", "0", "--out", str(out)]) == 2
    assert "--episodes=0 is invalid" in capsys.readouterr().err
