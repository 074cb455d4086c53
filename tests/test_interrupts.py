"""SIGINT (Ctrl-C) and SIGTERM end a command with one line and 130 / 143, no traceback;
a training or sweep first ends the lockstep in flight and writes a checkpoint, and the
same command resumes to exactly what an uninterrupted run writes.

Ctrl-C printed a 40-line KeyboardInterrupt traceback. Here the command runs in this
process (`crs_mujoco.cli.main`) and sends itself the signal from inside the work, at a
chosen point: in a training lockstep, in the test phase, during the cross-play games
after the test phase. Real processes signalled from outside are in
`test_kill_resume.py`.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import signal
from pathlib import Path

import pytest
import torch
from tiny import TINY

from crs_mujoco.cli import main
from crs_mujoco.experiments import runs
from crs_mujoco.learn.trainer import Trainer

TRAIN = ["train", *TINY, "--episodes", "6", "--test-episodes", "3", "--seeds", "2"]
TRAIN += ["--set", "run.checkpoint_every=2", "--log-episodes", "train:all,test:all"]
TRAIN += ["--set", "dqn.eps_decay_episodes=3"]  # no warning that exploration is cut short
GRID = """\
[grid]
experiment = "delay"
tau = [1, 3]
team = [{ n_pursuers = 1, n_evaders = 1 }, { n_pursuers = 2, n_evaders = 1 }]

[env]
arena_size = [20, 20]
max_steps = 12

[dqn]
learning_starts = 8
eps_decay_episodes = 2
batch_size = 8
hidden = [16]

[run]
train_episodes = 4
test_episodes = 3
torch_threads = 1
device = "cpu"
"""
"""Four cells in two chunks (one per team size)."""
STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}


def argv_of(out: Path, *extra) -> list[str]:
    return [*map(str, TRAIN), *extra, "--out", str(out)]


@pytest.fixture(scope="module")
def whole(tmp_path_factory) -> Path:
    """An uninterrupted training. Read only."""
    out = tmp_path_factory.mktemp("whole") / "run"
    main(argv_of(out))
    return out


@pytest.fixture(scope="module")
def batch_whole(tmp_path_factory) -> Path:
    """An uninterrupted training logging one MCAP file per phase. Read only."""
    out = tmp_path_factory.mktemp("batch") / "run"
    main(argv_of(out, "--log-layout", "batch"))
    return out


def stopped(argv: list[str], capsys) -> tuple[int, list[str]]:
    """(exit status, stderr lines) of a command that must end with SystemExit."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as stop:
        main(argv)
    return stop.value.code, capsys.readouterr().err.strip().splitlines()


def signal_after(monkeypatch, obj, name: str, calls: int, signum: int) -> None:
    """Make `obj.name` send this process `signum` on its `calls`-th call (then go on)."""
    original = getattr(obj, name)
    count = {"n": 0}

    def wrapped(*args, **kwargs):
        count["n"] += 1
        if count["n"] == calls:
            os.kill(os.getpid(), signum)
        return original(*args, **kwargs)

    monkeypatch.setattr(obj, name, wrapped)


def logs_of(run: Path) -> dict[str, dict]:
    from test_kill_resume import decoded, mcap_files

    return {name: decoded(run / "logs" / name, run) for name in mcap_files(run)}


def assert_same_results(a: Path, b: Path) -> None:
    for name in ("episodes.csv", "summary.json"):
        assert (a / name).read_text() == (b / name).read_text(), name
    pa, pb = (torch.load(run / "policy.pt", weights_only=True) for run in (a, b))
    assert all(
        torch.equal(pa["networks"]["pursuer"][k], v) for k, v in pb["networks"]["pursuer"].items()
    )
    assert logs_of(a) == logs_of(b)
    index = [json.loads((run / "logs" / "index.json").read_text()) for run in (a, b)]
    assert [e["file"] for e in index[0]["files"]] == [e["file"] for e in index[1]["files"]]


@pytest.mark.parametrize(
    ("signum", "where"),
    [
        (signal.SIGINT, "train"),
        (signal.SIGTERM, "train"),
        (signal.SIGINT, "test"),
        (signal.SIGTERM, "crossplay"),
        (signal.SIGINT, "train, batch logs"),
    ],
)
def test_an_interrupted_training_checkpoints_and_resumes_exactly(
    signum, where, whole, batch_whole, tmp_path, capsys, monkeypatch
):
    extra = ["--log-layout", "batch"] if "batch" in where else []
    where, whole = where.split(",")[0], batch_whole if extra else whole
    out = tmp_path / "run"
    if where == "crossplay":
        signal_after(monkeypatch, runs, "crossplay", 1, signum)
    else:
        original, sent = Trainer.advance, []

        def advance(self):
            # mid-phase: after the checkpoint at 2 training episodes, or in the test phase
            due = self.phase == where and self.done_count.min() >= (3 if where == "train" else 1)
            if due and not sent and self.run.train_episodes:
                sent.append(os.kill(os.getpid(), signum))
            return original(self)

        monkeypatch.setattr(Trainer, "advance", advance)
    status, said = stopped(argv_of(out, *extra), capsys)
    monkeypatch.undo()
    assert status == STATUS[signum]
    assert len(said) == 1 and "Traceback" not in said[0], said
    assert said[0] == (
        f"interrupted by {signal.Signals(signum).name}: checkpoint written to "
        f"{out / 'checkpoint.pt'}; resume with: {shlex.join(['crs-mujoco', *argv_of(out, *extra)])}"
    ), said
    assert not (out / "summary.json").exists()
    from crs_mujoco.experiments import checkpoints

    phase = checkpoints.load(out / "checkpoint.pt")["phase"]
    assert phase == {"train": "train", "test": "test", "crossplay": "done"}[where]
    assert main(argv_of(out, *extra)) == out  # the same command resumes
    assert_same_results(out, whole)


def test_a_second_signal_stops_at_once_and_the_last_checkpoint_still_resumes(
    whole, tmp_path, capsys, monkeypatch
):
    """Ctrl-C twice: the second does not wait for the lockstep; what was saved before
    still resumes exactly."""
    out = tmp_path / "run"
    original = Trainer.advance
    count = {"n": 0}

    def twice(self):
        count["n"] += 1
        if count["n"] == 30:
            os.kill(os.getpid(), signal.SIGINT)
            os.kill(os.getpid(), signal.SIGINT)
        return original(self)

    monkeypatch.setattr(Trainer, "advance", twice)
    status, said = stopped(argv_of(out), capsys)
    monkeypatch.undo()
    assert status == 130 and len(said) == 1, said
    assert main(argv_of(out)) == out
    assert_same_results(out, whole)


def test_a_training_with_nothing_to_save_yet_says_so(tmp_path, capsys, monkeypatch):
    """Stopped before its first lockstep (building the trainer): no checkpoint to name."""
    out = tmp_path / "run"
    signal_after(monkeypatch, runs, "Trainer", 1, signal.SIGTERM)
    status, said = stopped(argv_of(out), capsys)
    assert status == 143 and len(said) == 1, said
    assert said[0].startswith(
        "interrupted by SIGTERM: nothing more saved; to go on, run it again: "
    ), said


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_eval_and_rollout_stop_with_one_line(signum, whole, tmp_path, capsys, monkeypatch):
    """Commands with nothing to checkpoint end at once, with one line and 130 / 143."""
    from crs_mujoco.experiments import rollout

    run = tmp_path / "run"
    shutil.copytree(whole, run)
    signal_after(monkeypatch, Trainer, "advance", 5, signum)
    status, said = stopped(["eval", "--run", str(run), "--quiet"], capsys)
    assert status == STATUS[signum] and len(said) == 1, said
    assert "nothing more saved" in said[0], said
    signal_after(monkeypatch, rollout, "play", 1, signum)
    status, said = stopped(["rollout", "--episodes", "2", "--quiet"], capsys)
    assert status == STATUS[signum] and len(said) == 1, said


def rows_of(out: Path) -> dict[str, dict]:
    return {p.name: json.loads(p.read_text()) for p in sorted((out / "rows").glob("*.json"))}


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_sweep_checkpoints_its_chunk_and_resumes_exactly(
    signum, tmp_path, capsys, monkeypatch
):
    """Stopped in its second chunk: the chunk's checkpoint is written at the lockstep,
    and the rerun writes the rows of an uninterrupted sweep."""
    from crs_mujoco.experiments.sweep import result_part

    grid = tmp_path / "grid.toml"
    grid.write_text(GRID)
    argv = ["sweep", str(grid), "--setting", "walled", "--quiet", "--checkpoint-minutes", "60"]
    main([*argv, "--out", str(tmp_path / "whole")])
    out = tmp_path / "stopped"
    original, trained, sent = Trainer.advance, [], []

    def second_chunk(self):
        if self.run.train_episodes and id(self) not in trained:  # a chunk (not cross-play)
            trained.append(id(self))
        if len(trained) == 2 and self.done_count.min() >= 2 and not sent:
            sent.append(os.kill(os.getpid(), signum))
        return original(self)

    monkeypatch.setattr(Trainer, "advance", second_chunk)
    status, said = stopped([*argv, "--out", str(out)], capsys)
    monkeypatch.undo()
    assert status == STATUS[signum] and len(said) == 1, said
    saved = list((out / "checkpoints").glob("*.pt"))
    assert len(saved) == 1 and f"checkpoint written to {saved[0]}" in said[0], said
    assert len(rows_of(out)) == 2
    main([*argv, "--out", str(out)])
    got, want = rows_of(out), rows_of(tmp_path / "whole")
    assert sorted(got) == sorted(want)
    assert all(result_part(got[n]) == result_part(want[n]) for n in want)
    assert list((out / "checkpoints").glob("*")) == []
