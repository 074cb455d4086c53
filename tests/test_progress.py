"""Progress a user can watch: `episodes.csv` grows as episodes end; TensorBoard logs them."""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import pytest

from crs_mujoco import EnvConfig
from crs_mujoco.experiments import checkpoints, runs
from crs_mujoco.learn.config import DQNConfig
from crs_mujoco.learn.run import RunConfig
from crs_mujoco.learn.trainer import Trainer

RUN = RunConfig(
    env=EnvConfig(arena_size=(20, 20), rc=5.0, rd=10.0, max_steps=20, boundary="wall"),
    dqn=DQNConfig(
        hidden=(8,), buffer_size=200, batch_size=8, learning_starts=20, eps_decay_episodes=4
    ),
    pursuer_policy="crs-dqn",
    evader_policy="rule",
    train_episodes=6,
    test_episodes=3,
    seeds=(0, 1),
    checkpoint_every=2,
    torch_threads=1,
)


def _rows(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


def test_episodes_csv_grows_as_episodes_end(tmp_path, monkeypatch):
    out = tmp_path / "run"
    seen = []
    save = checkpoints.save

    def watching(path, obj):
        if path.name == "checkpoint.pt" and "records" in obj:
            seen.append((len(_rows(out / "episodes.csv")), len(obj["records"])))
        save(path, obj)

    monkeypatch.setattr(checkpoints, "save", watching)
    runs.train(RUN, out, {}, progress=False)
    mid = seen[:-1]  # the last save is the finished run's
    assert mid, "no checkpoint was taken during training"
    total = 2 * (RUN.train_episodes + RUN.test_episodes)
    for on_disk, done in mid:
        assert 0 < on_disk and done <= on_disk < total  # the file holds what has ended so far
    final = _rows(out / "episodes.csv")
    assert len(final) == total and final[0]["phase"] == "train"


def test_a_resumed_run_rewrites_the_rows_of_its_checkpoint_then_grows_again(tmp_path, monkeypatch):
    out = tmp_path / "run"
    whole = tmp_path / "whole"
    runs.train(RUN, whole, {}, progress=False)
    advance = Trainer.advance
    calls = {"n": 0}

    def killed_after_a_while(self):
        calls["n"] += 1
        if calls["n"] > 60:
            raise KeyboardInterrupt
        return advance(self)

    monkeypatch.setattr(Trainer, "advance", killed_after_a_while)
    with pytest.raises(KeyboardInterrupt):
        runs.train(RUN, out, {}, progress=False)
    partial = _rows(out / "episodes.csv")
    assert partial and (out / "checkpoint.pt").is_file()
    monkeypatch.setattr(Trainer, "advance", advance)
    runs.train(RUN, out, {}, progress=False)
    assert _rows(out / "episodes.csv") == _rows(whole / "episodes.csv")


def _scalars(folder: Path, tag: str) -> list[tuple[int, float]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(folder), size_guidance={"scalars": 0})
    acc.Reload()
    return [(e.step, e.value) for e in acc.Scalars(tag)] if tag in acc.Tags()["scalars"] else []


def test_tensorboard_logs_every_episode_and_the_losses(tmp_path):
    pytest.importorskip("tensorboard")
    out = tmp_path / "run"
    run = dataclasses.replace(RUN, env=dataclasses.replace(RUN.env, max_steps=40), train_episodes=8)
    runs.train(run, out, {}, progress=False, tensorboard=True)
    records = _rows(out / "episodes.csv")
    kept = checkpoints.load(out / "checkpoint.pt")["losses"]
    assert kept, "no loss sample to check"
    for k in (0, 1):
        mine = [r for r in records if int(r["run"]) == k]
        train = [r for r in mine if r["phase"] == "train"]
        success = _scalars(out / "tensorboard" / f"run{k:03d}", "train/success")
        assert [s for s, _ in success] == list(range(len(train)))
        assert [v for _, v in success] == [float(r["success"] == "True") for r in train]
        test = _scalars(out / "tensorboard" / f"run{k:03d}", "test/steps")
        assert [s for s, _ in test] == list(range(len(train), len(mine)))
        losses = _scalars(out / "tensorboard" / f"run{k:03d}" / "losses", "losses/td_pursuer")
        want = [(e["env_step"], e["loss"][k]) for e in kept if e["loss"][k] is not None]
        assert [s for s, _ in losses] == [s for s, _ in want]
        assert [v for _, v in losses] == pytest.approx([v for _, v in want], rel=1e-6)


def test_tensorboard_after_a_resume_holds_each_episode_once(tmp_path, monkeypatch):
    pytest.importorskip("tensorboard")
    out = tmp_path / "run"
    run = dataclasses.replace(RUN, seeds=(0,))
    advance = Trainer.advance
    calls = {"n": 0}

    def killed_after_a_while(self):
        calls["n"] += 1
        if calls["n"] > 70:
            raise KeyboardInterrupt
        return advance(self)

    monkeypatch.setattr(Trainer, "advance", killed_after_a_while)
    with pytest.raises(KeyboardInterrupt):
        runs.train(run, out, {}, progress=False, tensorboard=True)
    monkeypatch.setattr(Trainer, "advance", advance)
    runs.train(run, out, {}, progress=False, tensorboard=True)
    steps = [s for s, _ in _scalars(out / "tensorboard" / "run000", "train/length")]
    assert steps == list(range(run.train_episodes))


def test_tensorboard_without_the_package_is_a_clear_error(tmp_path, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_tensorboard(name, *args, **kwargs):
        if name.startswith("torch.utils.tensorboard"):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_tensorboard)
    with pytest.raises(ValueError, match=r"pip install 'crs-mujoco\[tensorboard\]'"):
        runs.train(RUN, tmp_path / "run", {}, progress=False, tensorboard=True)
    assert not (tmp_path / "run" / "config.json").exists()
