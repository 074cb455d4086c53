"""Analysis: statistics, verdicts on synthetic data with known answers, tables, figures."""

import json
from pathlib import Path

import numpy as np
import pytest

from analysis import aggregate, channel, stats, verdicts, verdicts_md
from analysis.rows import check_row

RNG = np.random.default_rng(0)


def make_row(
    experiment, x_field, x, success, seed, team=(2, 1), scenario=1, setting="walled-halfplane"
):
    env = {
        "n_pursuers": team[0],
        "n_evaders": team[1],
        "scenario": scenario,
        "max_steps": 150,
        "rc": 10.0,
        "rd": 20.0,
        "tau": 5,
        "r0": 100.0,
    }
    run = {"env": env, "pursuer_policy": "crs-dqn"}
    if x_field in env:
        env[x_field] = x
    elif x_field:
        run[x_field] = x
    n = 500
    steps = 150 - 100 * success
    curve = list(np.linspace(-1, 1, 40) + RNG.normal(0, 0.1, 40))
    return {
        "cell_id": f"{experiment}-{setting}-{scenario}-{team}-{x}",
        "seed": seed,
        "setting": setting,
        "experiments": [experiment],
        "axes": {experiment: {"x": x}},
        "run": run,
        "test": {
            "episodes": n,
            "success_rate": success,
            "mean_steps": steps,
            "steps_sd": 30.0,
            "exit_rate": 0.0,
        },
        "train": {"episodes": 40, "pursuer_reward": curve, "evader_reward": [-v for v in curve]},
    }


def curve_rows(experiment, x_field, xs, values, seeds=3, jitter=0.0, **kw):
    rows = []
    for x, v in zip(xs, values):
        for s in range(seeds):
            p = float(np.clip(v + RNG.normal(0, jitter), 0, 1))
            rows.append(make_row(experiment, x_field, x, p, s, **kw))
    return rows


def boot(rows, replicates=1000):
    pts = aggregate.points(rows)
    aggregate.bootstrap(pts, replicates, 1)
    return pts


TAUS = list(range(1, 11))


# -- statistics -----------------------------------------------------------------------
def test_ranks_average_ties_and_spearman():
    assert stats.ranks(np.array([3.0, 1.0, 3.0, 2.0])).tolist() == [3.5, 1.0, 3.5, 2.0]
    x = np.arange(5)
    assert stats.spearman(x, -x[None].astype(float))[0] == pytest.approx(-1.0)
    assert stats.spearman(x, (x**3)[None].astype(float))[0] == pytest.approx(1.0)
    assert np.isnan(stats.spearman(x, np.ones((1, 5)))[0])
    assert stats.slope([0, 1, 2], np.array([[1.0, 3.0, 5.0]]))[0] == pytest.approx(2.0)


def test_a_strictly_decreasing_curve_supports_the_delay_claim():
    pts = boot(curve_rows("delay", "tau", TAUS, np.linspace(0.9, 0.1, 10)))
    claim = verdicts.all_verdicts(pts)["delay_monotone"]
    (panel,) = claim["panels"]
    assert panel["rho"] == pytest.approx(-1.0)
    assert panel["rho_ci95"][1] < 0 and panel["verdict"] == "supported"
    assert claim["per_setting"]["walled-halfplane"]["verdict"] == "supported"
    pooled = verdicts.all_verdicts(pts)["delay_monotone_pooled"]["panels"][0]
    assert pooled["rho"] == pytest.approx(-1.0) and pooled["verdict"] == "supported"


def test_flat_noisy_or_rising_curves_do_not_support_it():
    flat = boot(curve_rows("delay", "tau", TAUS, [0.5] * 10, jitter=0.01))
    assert verdicts.all_verdicts(flat)["delay_monotone"]["panels"][0]["verdict"] == "inconclusive"
    assert (
        verdicts.all_verdicts(flat)["delay_monotone_pooled"]["panels"][0]["verdict"]
        == "inconclusive"
    )
    zero = boot(curve_rows("delay", "tau", TAUS, [0.0] * 10))
    panel = verdicts.all_verdicts(zero)["delay_monotone"]["panels"][0]
    assert panel["rho"] == 0.0 and panel["verdict"] == "inconclusive"
    # zeros with one success at one tau: no trend either
    rows = curve_rows("delay", "tau", TAUS, [0.0] * 9 + [0.002])
    panel = verdicts.all_verdicts(boot(rows))["delay_monotone"]["panels"][0]
    assert panel["rho_ci95"][0] <= 0 and panel["verdict"] == "inconclusive"
    rising = boot(curve_rows("delay", "tau", TAUS, np.linspace(0.1, 0.9, 10)))
    assert verdicts.all_verdicts(rising)["delay_monotone"]["panels"][0]["verdict"] == "contradicted"


def test_more_pursuers_soften_delay_when_the_big_team_declines_less():
    rows = curve_rows("delay", "tau", TAUS, np.linspace(0.9, 0.1, 10), team=(1, 1))
    rows += curve_rows("delay", "tau", TAUS, np.linspace(0.95, 0.8, 10), team=(3, 1))
    claim = verdicts.all_verdicts(boot(rows))["pursuers_soften_delay"]
    (panel,) = claim["panels"]
    assert panel["difference"] == pytest.approx(0.8 / 9 - 0.15 / 9, abs=1e-9)
    assert panel["verdict"] == "supported"
    rows = curve_rows("delay", "tau", TAUS, np.linspace(0.95, 0.8, 10), team=(1, 1))
    rows += curve_rows("delay", "tau", TAUS, np.linspace(0.9, 0.1, 10), team=(3, 1))
    claim = verdicts.all_verdicts(boot(rows))["pursuers_soften_delay"]
    assert claim["panels"][0]["verdict"] == "contradicted"


RD = [10, 20, 30, 40, 50]


@pytest.mark.parametrize(
    "values, verdict, peak",
    [
        ([0.2, 0.6, 0.9, 0.5, 0.1], "supported", 30),
        ([0.1, 0.3, 0.5, 0.7, 0.9], "contradicted", None),
        ([0.5, 0.5, 0.5, 0.5, 0.5], "inconclusive", None),
    ],
)
def test_interior_radius_peak(values, verdict, peak):
    pts = boot(curve_rows("radius", "rd", RD, values))
    (panel,) = verdicts.all_verdicts(pts)["radius_interior_peak"]["panels"]
    assert panel["verdict"] == verdict and panel["peak_x"] == peak


@pytest.mark.parametrize(
    "values, verdict",
    [
        ([0.2, 0.8, 0.3, 0.9, 0.9], "supported"),
        ([0.1, 0.3, 0.5, 0.7, 0.9], "contradicted"),
        ([0.9, 0.7, 0.5, 0.3, 0.1], "contradicted"),
        ([0.5, 0.5, 0.5, 0.5, 0.5], "inconclusive"),
    ],
)
def test_ratio_increase_decrease_increase(values, verdict):
    pts = boot(curve_rows("ratio", "rc", [6, 10, 15, 20, 24], values))
    (panel,) = verdicts.all_verdicts(pts)["ratio_up_down_up"]["panels"]
    assert panel["verdict"] == verdict


def test_combining_panels():
    assert stats.combine(["supported", "supported", "inconclusive"]) == "supported"
    assert stats.combine(["supported", "contradicted"]) == "mixed"
    assert stats.combine(["contradicted", "inconclusive"]) == "contradicted"
    assert stats.combine(["inconclusive", "inconclusive", "supported"]) == "inconclusive"


def test_bootstrap_intervals_cover_the_estimate_and_shrink_with_episodes():
    (p,) = boot([make_row("delay", "tau", 1, 0.5, s) for s in range(3)])
    lo, hi = p.ci("success")
    assert lo < 0.5 < hi and hi - lo < 0.15
    slo, shi = p.ci("steps")
    assert slo < p.steps < shi
    # four times the episodes (same rates): the binomial part of the width halves
    more = [make_row("delay", "tau", 1, 0.5, s) for s in range(3)]
    for row in more:
        row["test"]["episodes"] *= 4
    (q,) = boot(more)
    qlo, qhi = q.ci("success")
    assert qlo < 0.5 < qhi and qhi - qlo < 0.7 * (hi - lo)
    # a cell's replicates do not depend on the other rows analysed with it
    other = [make_row("delay", "tau", 2, 0.3, s) for s in range(3)]
    together = {
        q.cell_id: q for q in boot(other + [make_row("delay", "tau", 1, 0.5, s) for s in range(3)])
    }
    assert np.array_equal(together[p.cell_id].success_reps, p.success_reps)


# -- the whole analysis ---------------------------------------------------------------
def synthetic_sweep():
    rows = []
    for setting in (
        "exit-paper",
        "walled-halfplane",
    ):  # exit-paper: one delay curve only (fewer figures)
        for scenario in (1, 2):
            teams = ((1, 1), (2, 1), (2, 2), (3, 2)) if setting == "walled-halfplane" else ((2, 2),)
            for team in teams:
                rows += curve_rows(
                    "delay",
                    "tau",
                    TAUS,
                    np.linspace(0.9, 0.3, 10),
                    team=team,
                    scenario=scenario,
                    setting=setting,
                    seeds=2,
                )
            if setting == "exit-paper":
                continue
            rows += curve_rows(
                "radius",
                "rd",
                RD,
                [0.2, 0.6, 0.9, 0.5, 0.1],
                scenario=scenario,
                seeds=2,
                setting=setting,
            )
            rows += curve_rows(
                "ratio",
                "rc",
                [6, 10, 15, 20, 24],
                [0.2, 0.8, 0.3, 0.9, 0.9],
                scenario=scenario,
                setting=setting,
            )
            rows += curve_rows(
                "r0", "r0", [10, 50, 100], [0.5, 0.6, 0.7], scenario=scenario, setting=setting
            )
            rows += curve_rows(
                "effectiveness",
                None,
                [None],
                [0.5],
                scenario=scenario,
                team=(3, 2),
                seeds=2,
                setting=setting,
            )
            rows += curve_rows(
                "baselines",
                "pursuer_policy",
                ["crs-dqn", "dqn", "random", "rule"],
                [0.8, 0.4, 0.3, 0.9],
                scenario=scenario,
                setting=setting,
            )
    return rows


def test_analyze_writes_table_verdicts_and_figures_and_rebuilds_from_its_rows(tmp_path):
    src = tmp_path / "sweep.jsonl.gz"
    rows = synthetic_sweep()
    aggregate.write_rows(src, rows)
    out = tmp_path / "out"
    result = aggregate.analyze([src], out, replicates=300, seed=0)
    assert result["rows"] == len(rows)
    for name in ("rows.jsonl.gz", "table.csv", "table.md", "verdicts.json", "verdicts.md"):
        assert (out / name).stat().st_size > 0
    claims = json.loads((out / "verdicts.json").read_text())["claims"]
    assert claims["delay_monotone"]["per_setting"]["walled-halfplane"]["verdict"] == "supported"
    assert (
        claims["radius_interior_peak"]["per_setting"]["walled-halfplane"]["verdict"] == "supported"
    )
    assert claims["ratio_up_down_up"]["per_setting"]["walled-halfplane"]["verdict"] == "supported"
    base = {
        (r["setting"], r["scenario"], r["pursuer_policy"]): r for r in claims["baselines"]["rows"]
    }
    assert base[("walled-halfplane", 1, "random")]["crs_dqn_is"] == "better"
    assert base[("walled-halfplane", 1, "rule")]["crs_dqn_is"] == "worse"
    assert len(result["figures"]) == len(set(result["figures"]))
    for stem in (
        "fig05_r0_walled-halfplane",
        "fig08_effectiveness_walled-halfplane",
        "fig09_delay_walled-halfplane",
        "fig10_delay_exit-paper",
        "fig11_radius_walled-halfplane",
        "fig13_ratio_walled-halfplane",
        "baselines",
    ):
        for fmt in ("png", "svg"):
            assert (out / "figures" / f"{stem}.{fmt}").stat().st_size > 1000
    table = (out / "table.csv").read_text().splitlines()
    assert len(table) == 1 + len(aggregate.points(rows))
    assert "| scenario | team (P/E) | tau |" in (out / "table.md").read_text()
    # figures and verdicts rebuild from the committed rows alone, identically
    again = tmp_path / "again"
    aggregate.main(
        [str(out / "rows.jsonl.gz"), "--out", str(again), "--bootstrap", "300", "--no-figures"]
    )
    assert (again / "table.csv").read_text() == (out / "table.csv").read_text()
    assert (again / "verdicts.md").read_text() == (out / "verdicts.md").read_text()
    # the steps claims' tables say that they hold minus the steps, under their own heading
    text = (out / "verdicts.md").read_text()
    for claim in ("delay_steps_rise", "radius_steps_valley"):
        section = text.split(f"## {verdicts.CLAIMS[claim]}\n")[1].split("\n## ")[0]
        assert verdicts_md.TABLE_NOTES[claim] in section
    from analysis import figures

    pts = aggregate.points(aggregate.load_rows([out / "rows.jsonl.gz"]))
    aggregate.bootstrap(pts, 300, 0)
    delay = [p for p in pts if p.experiment == "delay"]
    figures.metric_panels(delay, again / "figures", "walled-halfplane", "delay", bars=False)
    assert (again / "figures" / "fig09_delay_walled-halfplane.svg").read_bytes() == (
        out / "figures" / "fig09_delay_walled-halfplane.svg"
    ).read_bytes()


def test_missing_sources_are_clear_errors(tmp_path):
    with pytest.raises(SystemExit, match="no such sweep folder"):
        aggregate.main([str(tmp_path / "nothing"), "--out", str(tmp_path / "o")])
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit, match="neither a sweep folder"):
        aggregate.main([str(tmp_path / "empty"), "--out", str(tmp_path / "o")])


def test_one_experiment_alone_and_claims_without_panels(tmp_path):
    src = tmp_path / "sweep.jsonl.gz"
    rows = synthetic_sweep()
    aggregate.write_rows(src, rows)
    out = tmp_path / "delay"
    aggregate.main([str(src), "--out", str(out), "--bootstrap", "200", "--experiments", "delay"])
    table = (out / "table.csv").read_text().splitlines()
    assert len(table) == 1 + len([p for p in aggregate.points(rows) if p.experiment == "delay"])
    claims = json.loads((out / "verdicts.json").read_text())["claims"]
    assert claims["delay_monotone"]["per_setting"]["walled-halfplane"]["verdict"] == "supported"
    assert "radius_interior_peak" not in claims and "baselines" not in claims
    # a claim whose experiment has points but no whole panel (two rd only) says so
    two_rd = [
        r
        for r in rows
        if "delay" in r["experiments"] or r["axes"].get("radius", {}).get("x") in (10, 20)
    ]
    part = tmp_path / "part.jsonl.gz"
    aggregate.write_rows(part, two_rd)
    result = aggregate.analyze([part], tmp_path / "part", 200, 0, False, ["delay", "radius"])
    assert result["claims"]["radius_interior_peak"]["panels"] == []
    text = (tmp_path / "part" / "verdicts.md").read_text()
    assert "No panel: the rows hold none of this claim's experiment." in text
    figs = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert "fig09_delay_walled-halfplane.png" in figs
    assert all(name.startswith(("fig09_delay_", "fig10_delay_")) for name in figs), figs
    with pytest.raises(SystemExit, match=r"unknown experiment\(s\) \['dealy'\]"):
        aggregate.main([str(src), "--out", str(out), "--experiments", "dealy"])


def test_crossplay_reaches_the_table_and_a_figure(tmp_path):
    """Rows with cross-play games: per-cell columns (means over the seeds) and a figure."""
    from analysis import figures

    rows = []
    for seed in (0, 1, 2):
        for tau in (1, 5, 10):
            row = make_row("delay", "tau", tau, 0.5, seed)
            row["crossplay"] = {
                "learned-vs-rule": {"success_rate": 0.8 - 0.01 * tau + 0.01 * seed},
                "rule-vs-learned": {"success_rate": 0.3},
            }
            rows.append(row)
    pts = aggregate.points(rows)
    aggregate.bootstrap(pts, 50)
    table = aggregate.table(pts)
    first = next(r for r in table if r["x"] == 1)
    assert first["xp_learned_vs_rule"] == pytest.approx(0.8 - 0.01 + 0.01)  # mean of the seeds
    assert first["xp_rule_vs_learned"] == pytest.approx(0.3)
    assert first["xp_learned_vs_random"] == ""  # no such games
    md = aggregate.table_markdown(table)
    assert "| learned-vs-rule | rule-vs-learned |" in md and "learned-vs-random" not in md
    written = figures.crossplay_panels(pts, tmp_path, "walled-halfplane", "delay")
    assert [p.name for p in written] == [
        "fig09_delay_walled-halfplane_crossplay.png",
        "fig09_delay_walled-halfplane_crossplay.svg",
    ]
    # rows of earlier versions have no cross-play: no column, no figure
    old = [make_row("delay", "tau", tau, 0.5, 0) for tau in (1, 5)]
    pts = aggregate.points(old)
    aggregate.bootstrap(pts, 10)
    assert "learned-vs-rule" not in aggregate.table_markdown(aggregate.table(pts))
    assert figures.crossplay_panels(pts, tmp_path / "none", "walled-halfplane", "delay") == []


def test_a_pooled_verdict_has_an_interval_over_the_seed_means_and_says_when_they_disagree():
    # seeds whose own curves fall: both intervals agree on 'supported'
    rows = [
        make_row("delay", "tau", tau, max(0.0, 0.9 - 0.08 * tau + 0.02 * seed), seed, team=team)
        for seed in (0, 1, 2)
        for tau in range(1, 9)
        for team in ((1, 1), (2, 1))
    ]
    pts = aggregate.points(rows)
    aggregate.bootstrap(pts, 200)
    (panel,) = verdicts.all_verdicts(pts)["delay_monotone_pooled"]["panels"]
    means = panel["seed_means"]
    assert means["seeds"] == [0, 1, 2] and len(means["rho"]) == 3
    assert means["rho_ci95"][1] < 0 and means["verdict"] == "supported"
    assert panel["intervals_agree"] is True
    # one seed falls, two rise a little: the seeds disagree, and the claim says so
    rows = [
        make_row(
            "delay", "tau", tau, [0.9 - 0.1 * tau, 0.2 + 0.01 * tau, 0.3 + 0.01 * tau][seed], seed
        )
        for seed in (0, 1, 2)
        for tau in range(1, 9)
    ]
    pts = aggregate.points(rows)
    aggregate.bootstrap(pts, 200)
    (panel,) = verdicts.all_verdicts(pts)["delay_monotone_pooled"]["panels"]
    assert panel["seed_means"]["verdict"] == "inconclusive"
    assert panel["intervals_agree"] == (panel["verdict"] == "inconclusive")
    assert stats.t_interval([1.0]) is None
    lo, hi = stats.t_interval([1.0, 2.0, 3.0])
    assert lo == pytest.approx(2 - 4.302652729911275 / np.sqrt(3)) and hi > lo


def test_rebuild_remakes_every_result_folder_from_its_rows_with_its_own_options(tmp_path):
    from analysis import rebuild

    src = tmp_path / "sweep.jsonl.gz"
    aggregate.write_rows(src, synthetic_sweep())
    root = tmp_path / "results"
    aggregate.analyze([src], root / "all", replicates=200, seed=3, figures=False)
    aggregate.analyze(
        [src], root / "delay", replicates=200, seed=0, figures=False, experiments=["delay"]
    )
    (root / "notes").mkdir()  # not a result folder: skipped
    before = {d: (root / d / "table.csv").read_text() for d in ("all", "delay")}
    claims = {d: json.loads((root / d / "verdicts.json").read_text())["claims"] for d in before}
    assert before["all"] != before["delay"]
    for d in before:
        (root / d / "table.csv").unlink()
    done = rebuild.rebuild(root)
    assert [r["folder"].name for r in done] == ["all", "delay"]
    for d in before:  # each with its own options: seed 3 for one, delay only for the other
        assert (root / d / "table.csv").read_text() == before[d]
        assert json.loads((root / d / "verdicts.json").read_text())["claims"] == claims[d]
    assert not (root / "all" / "figures").exists()
    assert [r["folder"].name for r in rebuild.rebuild(root, ["delay"])] == ["delay"]
    with pytest.raises(SystemExit, match=r"no result folder \['nope'\].*'all', 'delay'"):
        rebuild.main([str(root), "--only", "nope"])
    with pytest.raises(SystemExit, match="holds no result folder"):
        rebuild.main([str(root / "notes")])
    with pytest.raises(SystemExit, match="is not a folder of results"):
        rebuild.main([str(tmp_path / "missing")])


def test_the_committed_results_record_how_to_rebuild_them():
    from analysis import rebuild

    for folder in rebuild.result_folders(Path(__file__).parents[1] / "analysis" / "results"):
        opts = rebuild.options(folder)
        assert opts["replicates"] >= 1000, folder
        experiments = opts["experiments"]
        assert experiments is None or set(experiments) <= set(aggregate.EXPERIMENTS), folder


def test_a_grid_still_running_is_analysed_on_the_cells_it_has(tmp_path):
    """One team at 10 taus, the other at 3 (a sweep half done): the softening claim
    compares the shared taus, the rest runs as usual."""
    rows = curve_rows("delay", "tau", TAUS, np.linspace(0.9, 0.3, 10), team=(1, 1), seeds=2)
    rows += curve_rows("delay", "tau", TAUS[:3], [0.9, 0.8, 0.7], team=(3, 1), seeds=2)
    src = tmp_path / "rows.jsonl.gz"
    aggregate.write_rows(src, rows)
    result = aggregate.analyze([src], tmp_path / "out", replicates=200, figures=False)
    (panel,) = result["claims"]["pursuers_soften_delay"]["panels"]
    assert panel["team"] == "1P vs 3P against 1E"
    assert panel["slope_small"] == pytest.approx(-0.6 / 9, abs=1e-9)  # over tau 1-3 only
    assert panel["slope_large"] == pytest.approx(-0.1, abs=1e-9)


def test_a_delay_panel_of_fewer_than_three_taus_is_not_judged_and_pooling_says_why(tmp_path):
    """A team holding only cells another grid shares (tau = 5, say) is no curve: it gets
    no verdict rather than rho = 0 and 'inconclusive'. Panels of different taus do not
    pool, and verdicts.md says that a grid still running is why."""
    rows = curve_rows("delay", "tau", TAUS, np.linspace(0.9, 0.3, 10), team=(1, 1), seeds=2)
    rows += curve_rows("delay", "tau", [4, 5], [0.8, 0.7], team=(2, 2), seeds=2)
    claims = verdicts.all_verdicts(boot(rows, 200))
    for name in ("delay_monotone", "delay_steps_rise"):
        assert [p["team"] for p in claims[name]["panels"]] == ["1P/1E"]
    rows += curve_rows("delay", "tau", TAUS[:3], [0.9, 0.8, 0.7], team=(3, 1), seeds=2)
    src = tmp_path / "rows.jsonl.gz"
    aggregate.write_rows(src, rows)
    result = aggregate.analyze([src], tmp_path / "out", replicates=200, figures=False)
    assert sorted(p["team"] for p in result["claims"]["delay_monotone"]["panels"]) == [
        "1P/1E",
        "3P/1E",
    ]
    assert result["claims"]["delay_monotone_pooled"]["panels"] == []
    text = (tmp_path / "out" / "verdicts.md").read_text()
    assert "do not share their x values yet (a grid still running)" in text


def test_a_damaged_row_file_is_a_clear_error(tmp_path):
    bad = tmp_path / "rows.jsonl.gz"
    bad.write_text("not gzip")
    with pytest.raises(SystemExit, match=r"rows.jsonl.gz: not a gzip file of JSON rows"):
        aggregate.main([str(bad), "--out", str(tmp_path / "o")])
    plain = tmp_path / "rows.jsonl"
    plain.write_text('{"a": 1}\n{oops\n')
    with pytest.raises(SystemExit, match=r"rows.jsonl: line 2 is not valid JSON"):
        aggregate.main([str(plain), "--out", str(tmp_path / "o")])


# -- the channel's experiments (analysis/channel.py) ----------------------------------------
LOSSES = [0.0, 0.1, 0.2, 0.3, 0.5]


@pytest.mark.parametrize(
    ("kept", "verdict"),
    [
        ([0.85, 0.8, 0.75, 0.7, 0.6], "supported"),  # keeping reports adds 0.1 everywhere
        ([0.65, 0.6, 0.55, 0.5, 0.4], "contradicted"),  # and here takes 0.1 away
        ([0.75, 0.7, 0.65, 0.6, 0.5], "inconclusive"),  # the same curve
    ],
)
def test_stale_reports_help_when_the_kept_curve_lies_above(kept, verdict):
    plain = [0.75, 0.7, 0.65, 0.6, 0.5]
    rows = curve_rows("loss", "packet_loss", LOSSES, plain) + curve_rows(
        "loss_stale", "packet_loss", LOSSES, kept
    )
    claims = channel.channel_verdicts(boot(rows))
    (panel,) = claims["stale_helps"]["panels"]
    assert panel["verdict"] == verdict
    assert panel["difference"] == pytest.approx(np.mean(kept) - np.mean(plain))
    assert claims["loss_monotone"]["panels"][0]["verdict"] == "supported"  # both fall
    assert claims["loss_stale_monotone"]["panels"][0]["verdict"] == "supported"


def test_jitter_hurts_when_a_jittery_delay_loses_success_against_the_fixed_one():
    models = ["fixed", "uniform", "geometric"]
    rows = curve_rows("jitter", "tau_dist", models, [0.8, 0.6, 0.81])
    claim = channel.channel_verdicts(boot(rows))["jitter_hurts"]
    by = {p["delay"]: p for p in claim["panels"]}
    assert by["uniform - fixed"]["verdict"] == "supported"
    assert by["uniform - fixed"]["difference"] == pytest.approx(-0.2)
    assert by["geometric - fixed"]["verdict"] == "inconclusive"
    better = curve_rows("jitter", "tau_dist", models, [0.6, 0.8, 0.6])
    by = {p["delay"]: p for p in channel.channel_verdicts(boot(better))["jitter_hurts"]["panels"]}
    assert by["uniform - fixed"]["verdict"] == "contradicted"
    assert by["geometric - fixed"]["verdict"] == "inconclusive"


def test_compare_tells_a_steeper_decline_in_one_setting_from_the_same_one(tmp_path):
    from analysis import compare
    from crs_mujoco.files import write_json

    def folder(name, values, setting):
        out = tmp_path / name / "rows"
        out.mkdir(parents=True)
        for i, row in enumerate(curve_rows("delay", "tau", TAUS, values, setting=setting)):
            write_json(out / f"{i}.json", row)
        return tmp_path / name

    grid = folder("grid", np.linspace(0.9, 0.1, 10), "walled-paper")
    gentle = folder("gentle", np.linspace(0.9, 0.5, 10), "physical")
    same = folder("same", np.linspace(0.9, 0.1, 10), "physical")
    (row,) = compare.compare([grid], [gentle], "delay", 500)
    assert row["says"] == "physical less steep" and row["difference_ci95"][0] > 0
    assert row["slope_a"] == pytest.approx(-0.8 / 9) and row["slope_b"] == pytest.approx(-0.4 / 9)
    (row,) = compare.compare([grid], [same], "delay", 500)
    assert row["says"] == "not told apart" and row["difference"] == pytest.approx(0, abs=1e-12)
    assert compare.main([str(grid), str(tmp_path / "none")]) == 2  # a clear error, no traceback


def test_a_mixed_team_against_the_uniform_one_of_the_same_mean_radii():
    rows = curve_rows("mixed_team", "rd", [20, [40, 10, 10]], [0.5, 0.8], team=(3, 1))
    pts = boot(rows)
    assert sorted(p.x for p in pts if isinstance(p.x, str)) == ["40/10/10"]
    (panel,) = channel.channel_verdicts(pts)["mixed_team_better"]["panels"]
    assert panel["rd"] == "40/10/10 against 20" and panel["verdict"] == "supported"
    assert panel["difference"] == pytest.approx(0.3)
    worse = curve_rows("mixed_team", "rd", [20, [40, 10, 10]], [0.8, 0.5], team=(3, 1))
    (panel,) = channel.channel_verdicts(boot(worse))["mixed_team_better"]["panels"]
    assert panel["verdict"] == "contradicted"


def test_analyze_draws_and_judges_the_section_6_experiments(tmp_path):
    """`python -m analysis` on rows of the channel's and the mixed-team presets writes
    their verdicts and one figure per experiment family and setting."""
    from crs_mujoco.files import write_json

    rows = (
        curve_rows("loss", "packet_loss", LOSSES, [0.7, 0.6, 0.5, 0.4, 0.3], setting="physical")
        + curve_rows(
            "loss_stale", "packet_loss", LOSSES, [0.8, 0.7, 0.6, 0.5, 0.4], setting="physical"
        )
        + curve_rows(
            "jitter",
            "tau_dist",
            ["fixed", "uniform", "geometric"],
            [0.7, 0.6, 0.7],
            setting="physical",
        )
        + curve_rows(
            "mixed_team", "rd", [20, [40, 10, 10]], [0.6, 0.7], team=(3, 1), setting="physical"
        )
    )
    folder = tmp_path / "sweep" / "rows"
    folder.mkdir(parents=True)
    for i, row in enumerate(rows):
        write_json(folder / f"{i}.json", row)
    aggregate.analyze([tmp_path / "sweep"], tmp_path / "out", replicates=200)
    claims = json.loads((tmp_path / "out" / "verdicts.json").read_text())["claims"]
    assert {"loss_monotone", "stale_helps", "jitter_hurts", "mixed_team_better"} <= set(claims)
    figures = {p.name for p in (tmp_path / "out" / "figures").iterdir()}
    for stem in ("loss_physical", "jitter_physical", "mixed_team_physical"):
        assert f"{stem}.png" in figures


def test_two_cells_at_one_point_of_a_figure_are_refused_naming_what_differs():
    """Rows of one cell at two protocols (80 + 50 and 1000 + 500), analysed together,
    were drawn and judged as one curve holding each tau twice."""
    import copy

    rows = synthetic_sweep()
    other = copy.deepcopy(rows[0])
    other["cell_id"] = "another-protocol"
    other["run"]["train_episodes"] = 1000  # the synthetic rows leave it out
    with pytest.raises(ValueError, match=r"one point of the .* figure .*run\.train_episodes"):
        aggregate.points([*rows, other])


# -- rows that say no more than they hold ------------------------------------------------
def _sweep_folder(path: Path, rows) -> Path:
    (path / "rows").mkdir(parents=True)
    for row in rows:
        name = f"{row['cell_id']}-s{row['seed']}.json".replace(" ", "").replace(",", "_")
        (path / "rows" / name).write_text(json.dumps(row))
    return path


def test_a_row_missing_a_field_or_holding_nan_names_its_file_and_field(tmp_path):
    rows = curve_rows("delay", "tau", TAUS[:3], [0.9, 0.8, 0.7], seeds=1)
    del rows[1]["test"]
    sweep = _sweep_folder(tmp_path / "sweep", rows)
    (bad,) = [p for p in (sweep / "rows").iterdir() if "test" not in json.loads(p.read_text())]
    with pytest.raises(SystemExit) as err:
        aggregate.main([str(sweep), "--out", str(tmp_path / "o")])
    message = str(err.value)
    assert message.startswith(f"error: {bad}: no field 'test'") and "\n" not in message
    rows = curve_rows("delay", "tau", TAUS[:3], [0.9, 0.8, 0.7], seeds=1)
    rows[2]["test"]["success_rate"] = float("nan")
    src = tmp_path / "rows.jsonl.gz"
    aggregate.write_rows(src, rows)
    with pytest.raises(SystemExit, match=rf"error: {src}: row 3: test.success_rate is NaN: "):
        aggregate.main([str(src), "--out", str(tmp_path / "o2")])
    for path, value, said in (
        ("test.mean_steps", None, "test.mean_steps is None: expected a number >= 0"),
        ("test.episodes", 0, "test.episodes is 0: expected an integer >= 1"),
        ("run.env", None, r"no field 'run.env' \(the analysis reads run.env.scenario\)"),
        ("train.pursuer_reward", [1.0, float("nan")], "train.pursuer_reward is a list of 2"),
    ):
        row = make_row("delay", "tau", 1, 0.5, 0)
        *parents, name = path.split(".")
        where = row
        for key in parents:
            where = where[key]
        if value is None and name == "env":
            del where[name]
        else:
            where[name] = value
        with pytest.raises(ValueError, match=f"here: {said}"):
            check_row(row, "here")


def test_no_interval_of_mean_steps_goes_below_one_step():
    """Short episodes with a wide spread: a normal draw of the mean would go below 0; the
    bootstrap draws lie in [1, max_steps], so the interval does too."""
    rows = [make_row("delay", "tau", 1, 0.9, s) for s in range(3)]
    for row in rows:
        row["test"].update(episodes=4, mean_steps=3.0, steps_sd=60.0)
    (p,) = boot(rows)
    lo, hi = p.ci("steps")
    assert 1.0 <= lo < p.steps < hi <= 150
    assert aggregate.table([p])[0]["steps_lo"] >= 1.0


def test_softening_is_not_supported_when_a_middle_team_steepens_the_decline():
    """1 and 3 pursuers soften (3 declines less than 1) but 2 declines more steeply than
    both: an added pursuer steepened the decline, so the claim is not supported."""
    rows = curve_rows("delay", "tau", TAUS, np.linspace(0.9, 0.4, 10), team=(1, 1))
    rows += curve_rows("delay", "tau", TAUS, np.linspace(0.95, 0.2, 10), team=(2, 1))
    rows += curve_rows("delay", "tau", TAUS, np.linspace(0.98, 0.6, 10), team=(3, 1))
    (panel,) = verdicts.all_verdicts(boot(rows))["pursuers_soften_delay"]["panels"]
    assert panel["teams"] == "1P/2P/3P" and panel["difference_ci95"][0] > 0
    assert panel["slopes"] == pytest.approx([-0.5 / 9, -0.75 / 9, -0.38 / 9], abs=1e-4)
    first, second = panel["next_team"]
    assert first["difference_ci95"][1] < 0 < second["difference_ci95"][0]
    assert panel["verdict"] == "inconclusive"
    # every added pursuer softens: supported
    rows = curve_rows("delay", "tau", TAUS, np.linspace(0.9, 0.2, 10), team=(1, 1))
    rows += curve_rows("delay", "tau", TAUS, np.linspace(0.95, 0.5, 10), team=(2, 1))
    rows += curve_rows("delay", "tau", TAUS, np.linspace(0.98, 0.8, 10), team=(3, 1))
    (panel,) = verdicts.all_verdicts(boot(rows))["pursuers_soften_delay"]["panels"]
    assert panel["verdict"] == "supported" and not panel["floored"]


def test_a_shallower_curve_at_the_floor_neither_supports_nor_contradicts_softening():
    """Two pursuers start low and reach 0 (the floor), four start high and fall further:
    the larger team loses more per step of tau, but the small team's slope is bounded by
    how little it had to lose, so that is not a contradiction."""
    rows = curve_rows("delay", "tau", TAUS, np.linspace(0.45, 0.0, 10), team=(2, 2))
    rows += curve_rows("delay", "tau", TAUS, np.linspace(0.9, 0.1, 10), team=(4, 2))
    (panel,) = verdicts.all_verdicts(boot(rows))["pursuers_soften_delay"]["panels"]
    assert panel["difference_ci95"][1] < 0 and panel["lowest"][0] <= verdicts.FLOOR
    assert panel["floored"] and panel["verdict"] == "inconclusive"
    # the same slopes off the floor: contradicted
    rows = curve_rows("delay", "tau", TAUS, np.linspace(0.95, 0.5, 10), team=(2, 2))
    rows += curve_rows("delay", "tau", TAUS, np.linspace(0.95, 0.15, 10), team=(4, 2))
    (panel,) = verdicts.all_verdicts(boot(rows))["pursuers_soften_delay"]["panels"]
    assert not panel["floored"] and panel["verdict"] == "contradicted"


def test_crossplay_games_get_paired_intervals_and_a_comparison_with_the_rule_pursuers(tmp_path):
    rows = []
    for seed in (0, 1, 2):
        for tau in (1, 5, 10):
            row = make_row("delay", "tau", tau, 0.5, seed)
            row["crossplay"] = {
                "learned-vs-rule": {"success_rate": 0.5, "episodes": 500},
                "rule-vs-learned": {"success_rate": 0.7, "episodes": 500},
            }
            rows.append(row)
    pts = boot(rows, 500)
    for p in pts:
        assert sorted(p.crossplay_reps) == ["learned-vs-rule", "rule-vs-learned"]
        lo, hi = p.ci("rule-vs-learned")
        assert lo < 0.7 < hi and hi - lo < 0.2
    # the test's replicates are those of rows without cross-play
    plain = boot([{**r, "crossplay": {}} for r in rows], 500)
    assert all(np.array_equal(a.success_reps, b.success_reps) for a, b in zip(pts, plain))
    claims = verdicts.all_verdicts(pts)
    (entry,) = claims["crossplay"]["rows"]
    assert entry["pursuers"]["mean"] == pytest.approx(-0.2)
    assert entry["pursuers"]["mean_ci95"][1] < 0 and entry["pursuers"]["points_below_0"] == 3
    assert entry["evader"]["mean"] == pytest.approx(0.0) and entry["evader"]["points_below_0"] == 0
    text = verdicts_md.markdown(claims, {"rows": 9, "bootstrap_replicates": 500, "bootstrap_seed": 1})
    assert "## What the learning adds over the rule policy (cross-play)" in text
    assert "| delay | walled-halfplane | 1 | 2P/1E | -0.200 [" in text
    assert not any(line.startswith("crossplay") for line in verdicts_md.short_lines(claims))
    # every game of the cross-play figure has its own line style and marker
    from analysis import figures

    styles = [(style, marker) for _, style, marker, _ in figures.CROSSPLAY_STYLE.values()]
    assert len(set(styles)) == len(styles)
    assert figures._offsets([1, 5, 10], 3).tolist() == pytest.approx([-0.4, 0.0, 0.4])


def test_a_verdicts_table_left_empty_says_why(tmp_path):
    """A quick sweep's rows: two tau values a panel, 4-episode training curves."""
    rows = curve_rows("delay", "tau", [1, 10], [0.9, 0.5], seeds=1)
    short = curve_rows("effectiveness", None, [None], [0.5], seeds=2, team=(3, 2))
    for row in short:
        row["train"].update(episodes=4, pursuer_reward=[0.0] * 4, evader_reward=[0.0] * 4)
    src = tmp_path / "rows.jsonl.gz"
    aggregate.write_rows(src, rows + short)
    aggregate.main([str(src), "--out", str(tmp_path / "out"), "--bootstrap", "100", "--no-figures"])
    text = (tmp_path / "out" / "verdicts.md").read_text()
    assert "No verdict: no claim has a panel in these rows: " in text
    assert "delay: no panel has the 3 tau values its rule needs" in text
    assert "tau = 1, 10" in text
    assert "effectiveness: training curves of 4 episode(s), fewer than the 10 blocks" in text
    meta = json.loads((tmp_path / "out" / "verdicts.json").read_text())["meta"]
    assert len(meta["not_judged"]) == 2
    # judged rows list nothing there
    aggregate.write_rows(src, curve_rows("delay", "tau", TAUS[:3], [0.9, 0.8, 0.7], seeds=1))
    aggregate.main([str(src), "--out", str(tmp_path / "ok"), "--bootstrap", "100", "--no-figures"])
    assert "No verdict" not in (tmp_path / "ok" / "verdicts.md").read_text()
    assert json.loads((tmp_path / "ok" / "verdicts.json").read_text())["meta"]["not_judged"] == []


# -- crs-mujoco analyze -----------------------------------------------------------------------
def _analyze_parser():
    import argparse

    from crs_mujoco.cli import analyze

    parser = argparse.ArgumentParser(prog="crs-mujoco")
    analyze.add_parser(parser.add_subparsers(dest="command", required=True))
    return parser


def test_crs_mujoco_analyze_takes_the_arguments_of_python_m_analysis(tmp_path, capsys):
    src = tmp_path / "rows.jsonl.gz"
    aggregate.write_rows(src, curve_rows("delay", "tau", TAUS[:3], [0.9, 0.8, 0.7], seeds=1))
    argv = [str(src), "--out", str(tmp_path / "a"), "--bootstrap", "150", "--seed", "2"]
    args = _analyze_parser().parse_args(["analyze", *argv, "--no-figures"])
    assert args.func(args) == tmp_path / "a"
    assert "3 rows, 3 cells x experiments" in capsys.readouterr().out
    aggregate.main([*argv[:1], "--out", str(tmp_path / "b"), *argv[3:], "--no-figures"])
    for name in ("table.csv", "verdicts.md"):
        assert (tmp_path / "a" / name).read_text() == (tmp_path / "b" / name).read_text()
    args = _analyze_parser().parse_args(["analyze", str(src), "--out", "x", "--bootstrap", "5"])
    with pytest.raises(SystemExit, match="error: --bootstrap=5 must be >= 100"):
        args.func(args)


def test_an_install_without_the_analysis_package_says_how_to_get_it(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "crs_mujoco.analysis", None)
    args = _analyze_parser().parse_args(["analyze", "runs", "--out", "x"])
    with pytest.raises(SystemExit, match="the analysis is not installed.*pip install -e ."):
        args.func(args)


def test_the_analysis_imports_itself_relatively():
    """The same modules run as `analysis` (a clone) and `crs_mujoco.analysis` (the wheel)."""
    import importlib
    import re

    for path in sorted((Path(__file__).parents[1] / "analysis").glob("*.py")):
        text = path.read_text()
        assert not re.search(r"^\s*(from|import) analysis\b", text, re.M), path.name
        if path.stem != "__main__":
            importlib.import_module(f"crs_mujoco.analysis.{path.stem}")
