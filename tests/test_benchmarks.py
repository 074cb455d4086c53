"""The benchmark scripts import cleanly, run nothing at import, and parse their options."""

import importlib.util
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


def load(name: str):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", BENCH / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("name", ["env_throughput", "train_throughput", "learning_checks"])
def test_benchmark_scripts_are_importable(name):
    module = load(name)
    assert callable(module.main)


def test_benchmark_options_parse():
    assert load("env_throughput").parse_args(["--quick", "--no-sisl"]).quick
    assert load("train_throughput").parse_args(["--threads", "1"]).threads == 1


def test_the_shared_helpers_format_figures_and_verdicts():
    common = load("bench_common")
    assert common.fmt_rate(None) == "n/a" and common.fmt_rate(1234.4) == "1,234"
    assert [common.verdict(x) for x in (True, False, None)] == ["PASS", "FAIL", "SKIP"]
    assert "ncalls" in common.profile_top(lambda: sum(range(1000)))
