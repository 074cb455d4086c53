"""The benchmark scripts import cleanly, run nothing at import, and parse their options."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


def load(name: str):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", BENCH / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    "name",
    [
        "env_throughput",
        "train_throughput",
        "learning_checks",
        "log_throughput",
        "sweep_throughput",
        "physics_layout",
        "render_throughput",
        "update_tiling",
        "torchrl_throughput",
    ],
)
def test_benchmark_scripts_are_importable(name):
    module = load(name)
    assert callable(module.main)


def test_benchmark_options_parse(capsys):
    assert load("env_throughput").parse_args(["--quick", "--no-sisl"]).quick
    assert load("train_throughput").parse_args(["--threads", "1"]).threads == 1
    assert load("render_throughput").parse_args(["--quick"]).quick
    assert load("sweep_throughput").parse_args(["--seconds", "3"]).seconds == 3.0
    assert load("sweep_throughput").parse_args(["--end-to-end", "4,2"]).end_to_end == "4,2"
    args = load("sweep_throughput").parse_args(["--seeds", "3", "--max-runs", "100"])
    assert (args.seeds, args.max_runs) == (3, 100)
    assert load("sweep_throughput").parse_args([]).max_runs == 220  # the sweep's default
    assert load("update_tiling").parse_args(["--tiles", "1,5"]).tile_counts == [1, 5]
    for bad in (["--tiles", "3"], ["--tiles", "a"], ["--rounds", "0"]):
        with pytest.raises(SystemExit):
            load("update_tiling").parse_args(bad)
        assert bad[0] in capsys.readouterr().err
    for bad in (
        ["--end-to-end", "4"],
        ["--end-to-end", "4,0"],
        ["--end-to-end-only"],
        ["--seeds", "0"],
        ["--max-runs", "0"],
    ):
        with pytest.raises(SystemExit):
            load("sweep_throughput").parse_args(bad)
        assert bad[0] in capsys.readouterr().err  # the refusal names the option


def test_the_physics_layout_benchmark_steps_both_layouts_alike(capsys):
    """The tiled model and the rollout of one arena's states give the same positions."""
    bench = load("physics_layout")
    assert bench.parse_args(["--envs", "8", "--obstacles", "0"]).envs == 8
    for bad in (["--envs", "0"], ["--obstacles", "-1"], ["--substeps", "0"]):
        with pytest.raises(SystemExit):
            bench.parse_args(bad)
        assert bad[0] in capsys.readouterr().err
    tiled = bench.run_tiled(4, 2, 5, 3)
    rolled = bench.run_rollout(4, 2, 5, 3, threads=1)
    assert tiled["qpos"].shape == rolled["qpos"].shape == (4 * bench.AGENTS * 2,)
    assert abs(tiled["qpos"]).max() > 1.0  # the agents moved
    np.testing.assert_allclose(tiled["qpos"], rolled["qpos"], atol=1e-6)


def test_the_shared_helpers_format_figures_and_verdicts():
    common = load("bench_common")
    assert common.fmt_rate(None) == "n/a" and common.fmt_rate(1234.4) == "1,234"
    assert [common.verdict(x) for x in (True, False, None)] == ["PASS", "FAIL", "SKIP"]
    assert "ncalls" in common.profile_top(lambda: sum(range(1000)))


def test_log_benchmark_times_the_logging_inside_a_training_run(tmp_path):
    bench = load("log_throughput")
    out = bench.train_once(1, "train:all", tmp_path)
    assert out["files"] == bench.RUNS and out["logged_steps"] == out["env_steps"]
    assert 0 < out["logging_seconds"] < out["seconds"]
    assert bench.train_once(1, "none", tmp_path / "none")["logging_seconds"] == 0


def test_sweep_benchmark_reads_episode_lengths_of_one_setting(tmp_path):
    import gzip
    import json

    def row(setting, train, test):
        return {
            "setting": setting,
            "env_steps": {"train": train, "test": test},
            "train": {"episodes": 10},
            "test": {"episodes": 5},
        }

    rows = [row("walled", 1000, 600), row("walled", 2000, 400), row("literal", 50, 50)]
    source = tmp_path / "rows.jsonl.gz"
    with gzip.open(source, "wt") as f:
        f.writelines(json.dumps(r) + "\n" for r in rows)
    folder = tmp_path / "sweep"
    (folder / "rows").mkdir(parents=True)
    for i, r in enumerate(rows):
        (folder / "rows" / f"r{i}.json").write_text(json.dumps(r))
    bench = load("sweep_throughput")
    for where in (source, folder):
        assert bench.lengths_from(where, "walled") == (150.0, 100.0)
        assert bench.lengths_from(where, "literal") == (5.0, 10.0)
    assert bench.lengths_from(source, "other") is None


def test_the_sweep_benchmarks_floor_counts_the_learners_multiply_adds():
    """About 2.6 M multiply-adds a training env step at the paper's defaults (both sides
    learning, batch 64, (64, 64) hidden layers), less with one side fixed."""
    import dataclasses

    from crs_mujoco.learn.run import RunConfig

    sweep_throughput = load("sweep_throughput")
    both = RunConfig()
    pursuer = 4 * 64 + 64 * 64 + 64 * 9  # own + 1 evader in; 9 moves out
    evader = 6 * 64 + 64 * 64 + 64 * 13  # own + 2 pursuers in; 13 moves out
    want = 4 * 64 * (pursuer + evader) + 2 * pursuer + evader
    assert sweep_throughput.update_macs(both) == want == 2_636_608
    alone = dataclasses.replace(both, evader_policy="rule")
    assert sweep_throughput.update_macs(alone) == 4 * 64 * pursuer + 2 * pursuer
    assert sweep_throughput.matmul_rate(4, 16, 1, seconds=0.05) > 0


def test_the_scale_section_probes_a_size_and_reports_it():
    """env_throughput.py --scale-only: a size probe measures rate and memory and the
    report prints it; the probe's option is DYNAMICS:ENVS:REPEATS."""
    throughput = load("env_throughput")
    args = throughput.parse_args(["--scale-only", "--quick"])
    assert args.scale_only and not throughput.parse_args(["--no-scale"]).scale_only
    assert throughput.parse_args(["--scale-probe", "grid:256:1"]).scale_probe == ("grid", 256, 1)
    scale = load("env_scale")
    probe = scale.size_probe("grid", 256, 1)
    assert probe["models"] == 1 and probe["median_env_steps_per_s"] > 0
    assert probe["after_steps"]["VmRSS"] > 0 and probe["arena_reserved_mb"] > 0
    text = "\n".join(scale.report({"envs_per_model": {"grid": 1024}, "sizes": [probe], "layouts": []}))
    assert "| grid | 256 | 1 |" in text
