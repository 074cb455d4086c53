"""Run folders (`crs_mujoco.experiments.runs`) and the `crs-mujoco train` / `eval` commands.

Every training here uses a tiny preset written to a temporary folder: a 30 x 30 walled
arena, episodes of at most 20 steps, 4 training and 3 test episodes per run.
"""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import pytest
import torch
from tiny import tiny_preset

from crs_mujoco.cli import main
from crs_mujoco.experiments import checkpoints, lock, runs
from crs_mujoco.experiments import presets as preset_files
from crs_mujoco.files import provenance, write_json
from crs_mujoco.game.metrics import summarize
from crs_mujoco.learn.dqn import DQNLearner, SideLearner
from crs_mujoco.learn.run import RunConfig
from crs_mujoco.learn.trainer import Trainer

TINY_ENV = """\
arena_size = [30, 30]
max_steps = 20
boundary = "wall"
pursuer_mask = "halfplane"
evader_mask = "halfplane"
n_pursuers = {n_pursuers}
"""
SUMMARY_KEYS = ("success_rate", "success_ci95", "mean_steps", "mean_steps_ci95", "exit_rate")


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def write_preset(folder: Path, n_pursuers: int = 2, evader: str = "rule") -> Path:
    path = folder / f"tiny-{n_pursuers}p-{evader}.toml"
    path.write_text(tiny_preset(TINY_ENV.format(n_pursuers=n_pursuers), evader))
    return path


def run_of(preset: Path, *overrides: str) -> RunConfig:
    sections = preset_files.load_preset(str(preset))
    for item in overrides:
        preset_files.apply_override(sections, item)
    return preset_files.build_run(sections)


def train_cli(preset: Path, out: Path, *extra: str) -> Path:
    return main(["train", "--preset", str(preset), "--out", str(out), "--quiet", *extra])


def read_csv(path: Path) -> list[dict]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def presets(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("presets")


@pytest.fixture(scope="module")
def trained(presets, tmp_path_factory) -> Path:
    """A finished run folder (2 seeds, crs-dqn pursuers vs the rule evader). Read only."""
    out = tmp_path_factory.mktemp("trained") / "run"
    assert train_cli(write_preset(presets), out) == out
    return out


# ---------------------------------------------------------------- train


def test_train_writes_a_self_describing_run_folder(trained, presets):
    names = {p.name for p in trained.iterdir()}
    assert {"config.json", "checkpoint.pt", "policy.pt", "episodes.csv", "summary.json"} <= names
    # the folder's lock files (`experiments.lock`) stay, free; no temporary may
    left = {n for n in names if n.startswith(".")} - {lock.LOCK_NAME, lock.GATE_NAME}
    assert not left, f"a temporary file was left behind: {left}"

    run = run_of(write_preset(presets))
    config = json.loads((trained / "config.json").read_text())
    assert config["run"] == run.to_dict()
    assert config["run"]["seeds"] == [0, 1]
    assert config["versions"]["torch"] == version("torch")
    assert config["versions"]["crs-mujoco"] == version("crs-mujoco")
    assert "python" in config
    if (Path(runs.__file__).parent.parent / ".git").exists():
        assert re.fullmatch(r"[0-9a-f]{40}", config["git_revision"])
    else:
        assert "git_revision" in config

    rows = read_csv(trained / "episodes.csv")
    assert len(rows) == 2 * (4 + 3)
    assert sorted(r["phase"] for r in rows).count("test") == 2 * 3
    assert {r["seed"] for r in rows} == {"0", "1"}

    summary = json.loads((trained / "summary.json").read_text())
    test = [r for r in rows if r["phase"] == "test"]
    expected = summarize(
        [r["success"] == "True" for r in test],
        [int(r["steps"]) for r in test],
        [r["evader_exit"] == "True" for r in test],
    )
    for key in SUMMARY_KEYS:
        assert summary[key] == pytest.approx(expected[key])
    assert summary["episodes"] == 6
    assert [p["seed"] for p in summary["per_run"]] == [0, 1]

    policy = torch.load(trained / "policy.pt", weights_only=False)
    assert policy["run"] == run.to_dict()
    assert set(policy["networks"]) == {"pursuer"}  # the rule evader has no network
    checkpoint = torch.load(trained / "checkpoint.pt", weights_only=False)
    assert checkpoint["phase"] == "done"
    assert len(checkpoint["records"]) == len(rows)


def test_train_options_override_the_preset(presets, tmp_path, capsys):
    out = tmp_path / "run"
    train_cli(
        write_preset(presets),
        out,
        "--episodes",
        "2",
        "--test-episodes",
        "1",
        "--seeds",
        "3",
        "--evader-policy",
        "random",
        "--set",
        "dqn.lr=3e-4",
        "--set",
        "max_steps=15",
        "--set",
        "hidden=[8, 8]",
    )
    run = RunConfig.from_dict(json.loads((out / "config.json").read_text())["run"])
    assert (run.train_episodes, run.test_episodes, run.seeds) == (2, 1, (0, 1, 2))
    assert run.evader_policy == "random" and run.pursuer_policy == "crs-dqn"
    assert (run.dqn.lr, run.env.max_steps, run.dqn.hidden) == (3e-4, 15, (8, 8))
    assert len(read_csv(out / "episodes.csv")) == 3 * (2 + 1)
    printed = capsys.readouterr().out
    assert "success rate" in printed and "training 3 run(s)" in printed


def test_rerun_into_the_same_folder_resumes_without_redoing_work(
    trained, presets, tmp_path, monkeypatch, capsys
):
    out = tmp_path / "run"
    shutil.copytree(trained, out)
    before = (out / "episodes.csv").read_bytes()

    def refuse(self):
        raise AssertionError("a finished run was stepped again")

    monkeypatch.setattr(Trainer, "_lockstep", refuse)
    train_cli(write_preset(presets), out)
    assert "resuming" in capsys.readouterr().out
    assert (out / "episodes.csv").read_bytes() == before
    assert json.loads((out / "summary.json").read_text()) == json.loads(
        (trained / "summary.json").read_text()
    )


def test_another_configuration_into_the_same_folder_is_refused(trained, presets, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(trained, out)
    config = (out / "config.json").read_bytes()
    with pytest.raises(SystemExit, match="different configuration"):
        train_cli(write_preset(presets), out, "--episodes", "5")
    with pytest.raises(SystemExit, match="different configuration"):
        train_cli(write_preset(presets), out, "--set", "dqn.gamma=0.9")
    assert (out / "config.json").read_bytes() == config


def test_a_killed_training_finishes_exactly_as_an_uninterrupted_one(trained, presets, tmp_path):
    run = run_of(write_preset(presets))
    for stop in (3, 2 * 4 + 1):  # in the training phase, then in the test phase
        out = tmp_path / f"killed-{stop}"
        trainer = Trainer(run)
        while len(trainer.records) < stop:
            assert trainer.advance()
        # what a killed `train` leaves: its config and its last checkpoint
        write_json(out / "config.json", {"run": run.to_dict(), **provenance()})
        checkpoints.save(out / "checkpoint.pt", trainer.state_dict())
        summary = runs.train(run, out, provenance(), progress=False)
        assert (out / "episodes.csv").read_text() == (trained / "episodes.csv").read_text()
        assert summary == json.loads((trained / "summary.json").read_text())
        a = torch.load(out / "policy.pt", weights_only=False)["networks"]["pursuer"]
        b = torch.load(trained / "policy.pt", weights_only=False)["networks"]["pursuer"]
        assert all(torch.equal(a[k], b[k]) for k in b)


def test_an_interrupted_train_command_resumes_from_its_own_checkpoint(
    trained, presets, tmp_path, monkeypatch, capsys
):
    out = tmp_path / "run"
    calls = {"n": 0}
    advance = Trainer.advance

    def killed_after_a_while(self):
        calls["n"] += 1
        if calls["n"] == 60:
            raise KeyboardInterrupt
        return advance(self)

    monkeypatch.setattr(Trainer, "advance", killed_after_a_while)
    with pytest.raises(KeyboardInterrupt):
        train_cli(write_preset(presets), out)
    assert (out / "checkpoint.pt").is_file() and not (out / "summary.json").exists()
    monkeypatch.setattr(Trainer, "advance", advance)
    train_cli(write_preset(presets), out)
    assert "resuming" in capsys.readouterr().out
    assert (out / "episodes.csv").read_text() == (trained / "episodes.csv").read_text()


# ---------------------------------------------------------------- eval


def test_eval_of_a_trained_run_replays_its_test_phase(trained, tmp_path):
    out = main(["eval", "--run", str(trained), "--out", str(tmp_path / "eval"), "--quiet"])
    assert out == tmp_path / "eval"
    trained_test = [r for r in read_csv(trained / "episodes.csv") if r["phase"] == "test"]
    evaluated = read_csv(out / "episodes.csv")
    key = lambda r: (r["run"], r["episode"])  # noqa: E731
    assert sorted(evaluated, key=key) == sorted(trained_test, key=key)
    config = json.loads((out / "config.json").read_text())
    assert config["source"] == str(trained) and "versions" in config
    summary = json.loads((out / "summary.json").read_text())
    assert {k: summary[k] for k in SUMMARY_KEYS} == {
        k: json.loads((trained / "summary.json").read_text())[k] for k in SUMMARY_KEYS
    }


@pytest.mark.parametrize(
    "options, folder",
    [
        (["--pursuer-policy", "random"], "eval-random-vs-rule"),
        (["--pursuer-policy", "rule"], "eval-rule-vs-rule"),
        (["--evader-policy", "random"], "eval-crs-dqn-vs-random"),
    ],
)
def test_eval_of_fixed_policies_on_a_run(trained, tmp_path, options, folder):
    run = tmp_path / "run"
    shutil.copytree(trained, run)
    out = main(["eval", "--run", str(run), "--episodes", "5", "--quiet", *options])
    assert out == run / folder
    rows = read_csv(out / "episodes.csv")
    assert len(rows) == 2 * 5 and {r["phase"] for r in rows} == {"test"}
    summary = json.loads((out / "summary.json").read_text())
    assert all(k in summary for k in SUMMARY_KEYS) and summary["episodes"] == 10


@pytest.mark.parametrize(
    "options, match",
    [
        (["--evader-policy", "crs-dqn"], "evader policy 'crs-dqn' was not trained"),
        (["--pursuer-policy", "dqn"], "pursuer policy 'dqn' was not trained"),
        (["--pursuer-policy", "ppo"], r"RunConfig\.pursuer_policy='ppo'"),
    ],
)
def test_eval_refuses_a_policy_the_run_did_not_train(trained, tmp_path, options, match):
    with pytest.raises(SystemExit, match=match):
        main(["eval", "--run", str(trained), "--out", str(tmp_path / "e"), "--quiet", *options])
    assert not (tmp_path / "e").exists()


def test_eval_refuses_a_folder_that_is_not_a_finished_run(trained, tmp_path):
    with pytest.raises(SystemExit, match="not a run folder"):
        main(["eval", "--run", str(tmp_path), "--quiet"])
    unfinished = tmp_path / "unfinished"
    unfinished.mkdir()
    shutil.copy(trained / "config.json", unfinished / "config.json")
    with pytest.raises(SystemExit, match="no policy.pt"):
        main(["eval", "--run", str(unfinished), "--quiet"])
    # fixed policies need no networks
    main(
        ["eval", "--run", str(unfinished), "--pursuer-policy", "rule", "--episodes", "1", "--quiet"]
    )


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "options, match",
    [
        (["--preset", "no-such-preset"], "unknown preset 'no-such-preset'"),
        (["--set", "nope=1"], "'nope' is not a field"),
        (["--set", "env.lr=1"], "'env.lr' is not a field"),
        (["--set", "lr"], "--set expects field=value"),
        (["--set", "dqn.lr=-1"], r"DQNConfig\.lr=-1"),
        (["--set", "env.rc=0"], r"EnvConfig\.rc=0"),
        (["--pursuer-policy", "ppo"], r"RunConfig\.pursuer_policy='ppo'"),
        (["--evader-policy", "greedy"], r"RunConfig\.evader_policy='greedy'"),
        (["--seeds", "0"], "--seeds=0 must be >= 1"),
        (["--episodes", "-1"], r"RunConfig\.train_episodes=-1"),
    ],
)
def test_bad_train_input_is_a_clear_error(presets, tmp_path, options, match):
    argv = ["train", "--preset", str(write_preset(presets)), "--out", str(tmp_path / "r")]
    with pytest.raises(SystemExit, match=match):
        main([*argv, "--quiet", *options])
    assert not (tmp_path / "r").exists()


def test_a_preset_with_an_unknown_field_or_section_is_refused(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[dqn]\nalpha = 0.1\n")
    with pytest.raises(SystemExit, match=r"DQNConfig: unknown field\(s\) \['alpha'\]"):
        main(["train", "--preset", str(bad), "--out", str(tmp_path / "r"), "--quiet"])
    bad.write_text("[learner]\nlr = 0.1\n")
    with pytest.raises(SystemExit, match=r"unknown section\(s\) \['learner'\]"):
        main(["train", "--preset", str(bad), "--out", str(tmp_path / "r"), "--quiet"])


def test_shipped_presets_build():
    assert {"paper", "smoke", "walled"} <= set(preset_files.preset_names())
    for name in preset_files.preset_names():
        run = preset_files.build_run(preset_files.load_preset(name))
        assert run.pursuer_policy in ("crs-dqn", "dqn")
    assert preset_files.build_run(preset_files.load_preset("paper")) == RunConfig()


def test_a_sweep_grid_is_not_a_training_preset():
    assert "delay" not in preset_files.preset_names()
    with pytest.raises(ValueError, match="experiment grid .*crs-mujoco sweep delay"):
        preset_files.load_preset("delay")


def test_bad_input_through_the_command_line_prints_a_message_not_a_traceback(presets, tmp_path):
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    for args, message in (
        (["train", "--preset", "no-such-preset"], "error: unknown preset 'no-such-preset'"),
        (
            ["train", "--preset", str(write_preset(presets)), "--seeds", "0"],
            "error: --seeds=0 must be >= 1",
        ),
    ):
        done = subprocess.run(
            [sys.executable, "-m", "crs_mujoco.cli", *args, "--out", str(tmp_path / "r")],
            capture_output=True,
            text=True,
            env=env,
            timeout=120,
        )
        assert done.returncode != 0
        assert message in done.stderr
        assert "Traceback" not in done.stderr


# ---------------------------------------------------------------- networks that do not fit


@pytest.fixture(scope="module")
def two_and_three_pursuers(presets, tmp_path_factory) -> tuple[Path, Path]:
    """Finished runs with 2 and with 3 pursuers, both sides learning CRS-DQN."""
    root = tmp_path_factory.mktemp("agents")
    folders = []
    for n in (2, 3):
        out = root / f"{n}p"
        train_cli(
            write_preset(presets, n, "crs-dqn"), out, "--episodes", "1", "--test-episodes", "1"
        )
        folders.append(out)
    return folders[0], folders[1]


def test_eval_with_a_policy_from_a_run_with_other_agent_counts_is_a_clear_error(
    two_and_three_pursuers, tmp_path
):
    two, three = two_and_three_pursuers
    run = tmp_path / "3p"
    shutil.copytree(three, run)
    shutil.copy(two / "policy.pt", run / "policy.pt")
    # policy.pt records the run it came from: 2 pursuers, where this folder's config has 3
    with pytest.raises(SystemExit, match="n_pursuers=2.*networks do not fit"):
        main(["eval", "--run", str(run), "--quiet"])


def test_eval_refuses_a_shared_pursuer_network_from_a_run_with_other_agent_counts(
    presets, tmp_path
):
    two, three = tmp_path / "2p", tmp_path / "3p"
    train_cli(write_preset(presets, 2, "rule"), two, "--episodes", "1", "--test-episodes", "1")
    train_cli(write_preset(presets, 3, "rule"), three, "--episodes", "1", "--test-episodes", "1")
    shutil.copy(two / "policy.pt", three / "policy.pt")
    with pytest.raises(SystemExit) as err:
        main(["eval", "--run", str(three), "--quiet"])
    message = str(err.value.code)
    assert message.startswith("error: ") and "policy.pt" in message
    assert "n_pursuers=2" in message and "n_pursuers=3" in message


def test_resuming_from_a_checkpoint_of_another_run_is_a_clear_error(
    two_and_three_pursuers, presets, tmp_path
):
    two, three = two_and_three_pursuers
    preset = write_preset(presets, 3, "crs-dqn")
    options = ("--episodes", "1", "--test-episodes", "1")
    run = tmp_path / "3p"
    shutil.copytree(three, run)
    shutil.copy(two / "checkpoint.pt", run / "checkpoint.pt")
    with pytest.raises(SystemExit, match="checkpoint was written by a different run configuration"):
        train_cli(preset, run, *options)
    # the right configuration around networks of the wrong size
    state = torch.load(three / "checkpoint.pt", weights_only=False)
    state["learners"]["evader"] = torch.load(two / "checkpoint.pt", weights_only=False)["learners"][
        "evader"
    ]
    checkpoints.save(run / "checkpoint.pt", state)
    with pytest.raises(SystemExit, match="checkpoint's evader networks do not fit"):
        train_cli(preset, run, *options)


# ---------------------------------------------------------------- a loss that is not finite


def _record_checkpoints(monkeypatch, out: Path) -> list[tuple[bytes, int]]:
    """(bytes, mtime_ns) of out/checkpoint.pt at the moment the bad loss is detected."""
    seen = []
    learn = DQNLearner.update

    def recording(self, active, env_steps, rngs):
        try:
            return learn(self, active, env_steps, rngs)
        except FloatingPointError:
            ckpt = out / "checkpoint.pt"
            if ckpt.is_file():
                seen.append((ckpt.read_bytes(), os.stat(ckpt).st_mtime_ns))
            raise

    monkeypatch.setattr(DQNLearner, "update", recording)
    return seen


def _check_kept(out: Path, seen: list) -> None:
    assert len(seen) == 1, "no checkpoint was written before the failure"
    ckpt = out / "checkpoint.pt"
    assert (ckpt.read_bytes(), os.stat(ckpt).st_mtime_ns) == seen[0]
    assert not (out / "policy.pt").exists() and not (out / "summary.json").exists()
    state = torch.load(ckpt, weights_only=False)
    assert state["phase"] == "train" and 0 < len(state["records"]) < 2 * 4


def test_a_nan_loss_stops_training_and_keeps_the_last_good_checkpoint(
    presets, tmp_path, monkeypatch
):
    out = tmp_path / "run"
    seen = _record_checkpoints(monkeypatch, out)
    update = SideLearner.update
    calls = {"n": 0}

    def nan_after_a_while(self, active, uniforms):
        calls["n"] += 1
        loss = update(self, active, uniforms)
        return loss * float("nan") if calls["n"] >= 40 else loss

    monkeypatch.setattr(SideLearner, "update", nan_after_a_while)
    with pytest.raises(SystemExit, match="not finite") as err:
        train_cli(write_preset(presets), out)
    assert "last good checkpoint is kept" in str(err.value)
    assert str(out / "checkpoint.pt") in str(err.value)
    _check_kept(out, seen)


def test_a_diverging_learning_rate_stops_training_with_a_message(presets, tmp_path, monkeypatch):
    out = tmp_path / "run"
    seen = _record_checkpoints(monkeypatch, out)
    with pytest.raises(SystemExit, match="pursuer loss is not finite"):
        train_cli(write_preset(presets), out, "--set", "dqn.lr=1e30")
    _check_kept(out, seen)


def test_a_nan_loss_before_the_first_checkpoint_says_so(presets, tmp_path, monkeypatch):
    monkeypatch.setattr(
        SideLearner, "update", lambda self, active, uniforms: torch.full((2,), float("nan"))
    )
    with pytest.raises(SystemExit, match="not finite .*before the first checkpoint"):
        train_cli(write_preset(presets), tmp_path / "run")
    assert not (tmp_path / "run" / "checkpoint.pt").exists()


def test_the_train_script_is_importable_and_returns_the_run_folder(tmp_path):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "train" / "train.py"
    spec = importlib.util.spec_from_file_location("train_script", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # importing runs nothing
    out = module.main(
        [
            "--preset",
            "smoke",
            "--episodes",
            "2",
            "--test-episodes",
            "1",
            "--set",
            "env.arena_size=[20, 20]",
            "--set",
            "dqn.learning_starts=10",
            "--quiet",
            "--out",
            str(tmp_path / "run"),
        ]
    )
    assert out == tmp_path / "run"
    assert (out / "summary.json").is_file() and (out / "policy.pt").is_file()


# ---------------------------------------------------------------- episode logs across a resume


class _Killed(Exception):
    """Stands for a SIGKILL right after a checkpoint."""


def _train_killed_after_checkpoint(monkeypatch, run, out, log, layout, drop_log_state=False):
    """`runs.train` stopped right after its first checkpoint as a kill would stop it: the
    log writer process dies with it (whatever it had not written is lost)."""
    from crs_mujoco.record.mcap.logger import EpisodeLogger

    save = checkpoints.save

    def save_then_die(path, state):
        if drop_log_state:
            state.pop("log", None)  # a checkpoint of the format before logs were saved
        save(path, state)
        if Path(path).name == "checkpoint.pt":
            raise _Killed

    def killed_close(self):
        if self._writer is not None:
            self._writer.proc.kill()
            self._writer.proc.wait()
            self._writer = None

    with monkeypatch.context() as m:
        m.setattr(checkpoints, "save", save_then_die)
        m.setattr(EpisodeLogger, "close", killed_close)
        with pytest.raises(_Killed):
            runs.train(run, out, provenance(), False, log, layout)


def _logged(out: Path) -> dict[str, list]:
    from crs_mujoco.record.mcap.reader import read_log

    return {
        str(p.relative_to(out / "logs")): [
            (t.labels, t.episode, [f.pursuer_pos.tolist() for f in t.frames], t.outcome)
            for t in read_log(p).traces
        ]
        for p in sorted((out / "logs").rglob("*.mcap"))
    }


@pytest.mark.parametrize("layout", ["episode", "batch"])
def test_a_training_killed_after_a_checkpoint_resumes_its_episode_logs(
    presets, tmp_path, monkeypatch, layout
):
    """The episodes in flight at the checkpoint are logged after the resume (their traces
    are in the checkpoint), and the logs and index equal an uninterrupted run's."""
    from crs_mujoco.record.mcap.selection import LogSelection

    run = run_of(write_preset(presets))
    log = LogSelection.parse("train:all,test:all")
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    runs.train(run, whole, provenance(), False, log, layout)
    _train_killed_after_checkpoint(monkeypatch, run, killed, log, layout)
    state = checkpoints.load(killed / "checkpoint.pt")
    assert state["log"]["open"], "no episode was in flight at the checkpoint"
    assert len(_logged(killed)) < len(_logged(whole))
    runs.train(run, killed, provenance(), False, log, layout)
    assert _logged(killed) == _logged(whole)
    index = [json.loads((out / "logs" / "index.json").read_text()) for out in (whole, killed)]
    assert index[0] == index[1]


def test_a_checkpoint_without_log_state_still_resumes_and_the_index_is_repaired(
    presets, tmp_path, monkeypatch
):
    """A checkpoint written before logs were checkpointed (no "log") resumes; files on
    disk that index.json misses are added to it from their own metadata."""
    from crs_mujoco.record.mcap.selection import LogSelection

    run = run_of(write_preset(presets))
    log = LogSelection.parse("train:all,test:all")
    out = tmp_path / "run"
    _train_killed_after_checkpoint(monkeypatch, run, out, log, "episode", drop_log_state=True)
    assert "log" not in checkpoints.load(out / "checkpoint.pt")
    index_path = out / "logs" / "index.json"
    index = json.loads(index_path.read_text())
    dropped = index["files"].pop(0)
    index_path.write_text(json.dumps(index))
    runs.train(run, out, provenance(), False, log, "episode")
    files = {e["file"]: e for e in json.loads(index_path.read_text())["files"]}
    assert files[dropped["file"]] == dropped
    on_disk = {str(p.relative_to(out / "logs")) for p in (out / "logs").rglob("*.mcap")}
    assert set(files) == on_disk


@pytest.mark.parametrize(
    ("option", "item"),
    [
        (["--seeds", "2"], "run.seeds=[3,4]"),
        (["--episodes", "5"], "train_episodes=10"),
        (["--pursuer-policy", "rule"], "run.pursuer_policy=random"),
    ],
)
def test_train_refuses_an_option_and_a_set_item_that_disagree(option, item, tmp_path):
    """`train --seeds 2 --set run.seeds=[3,4]` trained seeds 0-1 without a word: the
    option silently beat the --set item."""
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as stop:
        main(["train", *option, "--set", item, "--out", str(out)])
    message = str(stop.value.code)
    assert message.startswith("error: ") and option[0] in message and item in message
    assert "give one of them" in message and not out.exists()
