"""Options that said nothing where they should: a field set twice, a log selection beyond
the run, rollout's checks in the command itself."""

from __future__ import annotations

from pathlib import Path

import pytest
from cli_helpers import error_of
from tiny import TINY_ROLLOUT, TINY_TRAIN, tiny_grid

from crs_mujoco.cli import main


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("trained") / "run"
    main([*TINY_TRAIN, "--out", str(out)])
    return out


@pytest.mark.parametrize("command", ["train", "sweep", "rollout"])
def test_the_same_field_twice_in_set_is_refused(command, tmp_path):
    """--set dqn.lr=1e-3 --set dqn.lr=1e-4 trained with the last one, without a word."""
    grid = tmp_path / "grid.toml"
    grid.write_text(tiny_grid())
    out = tmp_path / "out"
    argv, first, second = {
        "train": (TINY_TRAIN, "dqn.lr=1e-3", "lr=1e-4"),
        "sweep": (["sweep", grid, "--setting", "walled", "--quiet"], "dqn.lr=1e-3", "lr=1e-4"),
        "rollout": (TINY_ROLLOUT, "rc=3", "rc=4"),
    }[command]
    message = error_of([*argv, "--set", first, "--set", second, "--out", out])
    assert f"--set {first} and --set {second}" in message, message
    assert "different values" in message and not out.exists()


def test_the_same_value_twice_in_set_is_accepted(tmp_path):
    out = tmp_path / "ro"
    assert main([*TINY_ROLLOUT, "--set", "rc=3", "--set", "rc=3", "--out", str(out)]) == out


@pytest.mark.parametrize(
    ("selection", "named"),
    [
        ("test:99", "test episode 99, but the run has 2 test episode(s) (episodes 0-1)"),
        ("train:0-5", "train episode 5, but the run has 2 train episode(s)"),
        ("test:0,test:2", "test episode 2"),
    ],
)
def test_log_episodes_beyond_the_run_are_an_error(selection, named, tmp_path):
    """--log-episodes test:99 with 2 test episodes trained and logged nothing."""
    out = tmp_path / "run"
    message = error_of([*TINY_TRAIN, "--log-episodes", selection, "--out", out])
    assert named in message, message
    assert not out.exists(), "refused after it began"


def test_eval_log_episodes_beyond_its_episodes_are_an_error(trained, tmp_path):
    out = tmp_path / "eval"
    message = error_of(
        ["eval", "--run", trained, "--quiet", "--log-episodes", "test:2", "--out", out]
    )
    assert "test episode 2, but the run has 2 test episode(s)" in message, message
    message = error_of(
        [
            "eval",
            "--run",
            trained,
            "--quiet",
            "--episodes",
            "5",
            "--log-episodes",
            "train:0",
            "--out",
            out,
        ]
    )
    assert "train episode 0, but the run has 0 train episode(s) (none)" in message, message
    assert (
        main(
            [
                "eval",
                "--run",
                str(trained),
                "--quiet",
                "--episodes",
                "5",
                "--log-episodes",
                "test:4",
                "--out",
                str(out),
            ]
        )
        == out
    )


def test_all_and_the_default_selection_fit_any_run(tmp_path):
    """`all` names every episode there is; the default (the first test episode) logs
    nothing in a training without test episodes instead of refusing it."""
    main([*TINY_TRAIN[:-2], "--test-episodes", "0", "--out", str(tmp_path / "a")])
    assert not (tmp_path / "a" / "logs").exists()
    main([*TINY_TRAIN, "--log-episodes", "train:all,test:all", "--out", str(tmp_path / "b")])
    assert len(list((tmp_path / "b" / "logs").rglob("*.mcap"))) == 4


def test_rollout_checks_its_own_options():
    """The dispatcher (cli.main) checked rollout's options; the rollout command does."""
    from crs_mujoco.experiments.rollout import rollout
    from crs_mujoco.game.config import EnvConfig

    for kwargs, named in (
        ({"episodes": 0}, "--episodes=0 must be >= 1"),
        ({"num_envs": 0}, "--num-envs=0 must be >= 1"),
        ({"seed": -1}, "--seed=-1 is invalid: expected an integer >= 0"),
    ):
        options = {"episodes": 2, "num_envs": 2, "seed": 0, **kwargs}
        with pytest.raises(ValueError, match=named):
            rollout(EnvConfig(), "rule", "rule", **options, out=None, provenance={})


def test_a_training_whose_exploration_is_cut_short_says_so(tmp_path, capsys):
    """train --episodes 60 (the decay spans 500) ended at epsilon 0.89 without a word."""
    capsys.readouterr()
    main([*TINY_TRAIN, "--out", str(tmp_path / "short")])  # smoke decays over 100: 1 - 0.95 / 100
    (line,) = [x for x in capsys.readouterr().err.splitlines() if x.startswith("warning:")]
    assert "exploration ends at epsilon 0.991, not dqn.eps_end=0.05" in line, line
    assert "dqn.eps_decay_episodes=100" in line and "this run trains 2" in line, line
    assert line.endswith("add --set dqn.eps_decay_episodes=1"), line
    main([*TINY_TRAIN, "--set", "dqn.eps_decay_episodes=2", "--out", str(tmp_path / "whole")])
    assert "warning:" not in capsys.readouterr().err


def test_the_papers_protocol_and_fixed_policies_need_no_warning():
    import dataclasses

    from crs_mujoco.experiments.runs import exploration_warning
    from crs_mujoco.learn.run import RunConfig

    paper = RunConfig()
    assert exploration_warning(paper) is None
    short = dataclasses.replace(paper, train_episodes=60)
    assert "ends at epsilon 0.888" in exploration_warning(short)  # 1 - 0.95 * 59 / 500
    fixed = dataclasses.replace(short, pursuer_policy="rule", evader_policy="random")
    assert exploration_warning(fixed) is None


def test_a_sweep_whose_exploration_is_cut_short_says_so_once(tmp_path, capsys):
    grid = tmp_path / "grid.toml"
    grid.write_text(tiny_grid().replace("eps_decay_episodes = 2", "eps_decay_episodes = 10"))
    capsys.readouterr()
    main(["sweep", str(grid), "--setting", "walled", "--quiet", "--out", str(tmp_path / "s")])
    warnings = [x for x in capsys.readouterr().err.splitlines() if x.startswith("warning:")]
    assert len(warnings) == 1 and warnings[0].endswith("(in 2 of 2 cells)"), warnings


def test_the_sweeps_closing_hint_is_a_command_of_the_package(tmp_path, capsys):
    """The hint `python -m analysis ...` failed from an installed package (No module
    named analysis); it names `crs-mujoco analyze`, which takes those arguments."""
    import shlex

    from crs_mujoco.cli import build_parser

    grid = tmp_path / "grid.toml"
    grid.write_text(tiny_grid())
    out = tmp_path / "s"
    capsys.readouterr()
    main(["sweep", str(grid), "--setting", "walled", "--quiet", "--out", str(out)])
    (hint,) = [x for x in capsys.readouterr().out.splitlines() if "figures and verdicts" in x]
    command = hint.split("figures and verdicts: ", 1)[1]
    assert command == f"crs-mujoco analyze {out} --out {out}/analysis", hint
    args = build_parser().parse_args(shlex.split(command)[1:])
    assert args.command == "analyze"
