"""A real training and a real sweep killed with SIGKILL, then rerun: nothing lost.

Each command runs in a process of its own (a session of its own, so that the kill
takes its children too, the episode-log writer among them), is killed once it has
checkpointed and gone on for a while, and is rerun with the same command to the end.
Its folder must then hold what an uninterrupted run of the same command writes in
another folder: the same results, and for the training the same episode logs (decoded,
and record by record: the logs name their run folder, and their CRCs cover that name,
which is all that differs).
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from cli_helpers import command, environment, start
from tiny import TINY

from crs_mujoco.record.mcap.reader import read_log

pytestmark = pytest.mark.slow

TRAIN = [
    "train",
    *[item for item in TINY if item != "--quiet"],
    "--set",
    "run.checkpoint_every=2",
    "--set",
    "dqn.eps_decay_episodes=25",
    "--episodes",
    "50",
    "--test-episodes",
    "4",
    "--log-episodes",
    "train:all,test:all",
    "--quiet",
]
"""About 6 s uninterrupted: a checkpoint every 2 episodes, every episode logged."""
GRID = """\
[grid]
experiment = "delay"
tau = [1, 3]
team = [{ n_pursuers = 1, n_evaders = 1 }, { n_pursuers = 2, n_evaders = 1 }]

[env]
arena_size = [20, 20]
max_steps = 20

[dqn]
learning_starts = 10
eps_decay_episodes = 10
batch_size = 8
hidden = [16]

[run]
train_episodes = 40
test_episodes = 4
torch_threads = 1
device = "cpu"
"""
"""Four cells in two chunks (one per team size), about 3 s each."""
DEADLINE_S = 300
"""Catches a hang; generous, since the suite's workers share the cores with each other."""


def run_to_end(args: list, log: Path) -> str:
    with log.open("w") as err:
        done = subprocess.run(
            command(*args),
            stdout=subprocess.PIPE,
            stderr=err,
            text=True,
            env=environment(),
            timeout=DEADLINE_S,
        )
    assert "Traceback" not in log.read_text(), log.read_text()[-2000:]
    assert done.returncode == 0, log.read_text()[-2000:]
    return done.stdout


def wait_until(ready, proc: subprocess.Popen, log: Path, point: str, deadline: float) -> None:
    """Until `ready()`; the test fails where the command `proc` (its stderr in `log`) ends
    first, or time.monotonic() passes `deadline` first."""
    while not ready():
        if proc.poll() is not None:
            pytest.fail(f"it ended before {point}:\n{log.read_text()[-2000:]}")
        if time.monotonic() > deadline:
            pytest.fail(f"{point} was not reached in time")
        time.sleep(0.01)


def run_until_killed(args: list, ready, log: Path) -> None:
    """Start the command, SIGKILL its whole process group once `ready()`, wait until
    every process of the group is gone."""
    proc = start(args, log)
    deadline = time.monotonic() + DEADLINE_S
    try:
        wait_until(ready, proc, log, "the kill point", deadline)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
    while time.monotonic() < deadline:
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.01)
    pytest.fail("processes of the killed command are still running")


def checkpointed_and_went_on(out: Path, logs: int):
    """A `ready` for the training into `out`: true once `out` holds a checkpoint and
    `logs` more episode logs than at the first call that saw it."""
    seen: dict[str, int] = {}

    def ready() -> bool:
        if not (out / "checkpoint.pt").is_file():
            return False
        logged = len(list((out / "logs").rglob("*.mcap")))
        seen.setdefault("at_checkpoint", logged)
        return logged >= seen["at_checkpoint"] + logs

    return ready


def plain(value):
    """Nested lists / dicts of a decoded log, arrays as (dtype, values)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, np.ndarray):
        return (str(value.dtype), value.tolist())
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    return value


def decoded(path: Path, run_dir: Path) -> dict:
    """Everything `read_log` finds in a log, with its run folder's name made neutral."""
    contents = read_log(path)
    text = json.dumps(
        {
            "meta": contents.meta,
            "episodes": contents.episodes,
            "attachments": {k: (m, d.decode()) for k, (m, d) in contents.attachments.items()},
            "events": contents.events,
            "schemas": contents.schemas,
            "messages": contents.message_count,
        },
        sort_keys=True,
    ).replace(str(run_dir), "RUN")
    return {
        "described": json.loads(text),
        "traces": plain(contents.traces),
        "tf": plain(contents.tf_positions),
    }


def mcap_records(path: Path, run_dir: Path) -> list:
    """Every MCAP record of a log, field by field, its run folder's name made neutral and
    its CRCs (which cover that name) left out."""
    from mcap.stream_reader import StreamReader

    name, out = os.fsencode(run_dir), []
    with path.open("rb") as f:
        for record in StreamReader(f, emit_chunks=False).records:
            fields = {}
            for key, value in vars(record).items():
                if "crc" in key:
                    continue
                if isinstance(value, (bytes, bytearray, memoryview)):
                    value = bytes(value).replace(name, b"RUN")
                elif isinstance(value, dict):
                    value = {
                        k: v.replace(str(run_dir), "RUN") if isinstance(v, str) else v
                        for k, v in value.items()
                    }
                fields[key] = value
            out.append((type(record).__name__, fields))
    return out


def mcap_files(run: Path) -> list[str]:
    return sorted(str(p.relative_to(run / "logs")) for p in (run / "logs").rglob("*.mcap"))


# -- a training -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def trainings(tmp_path_factory) -> tuple[Path, Path, str]:
    """(uninterrupted run, killed and rerun run, the rerun's output)."""
    root = tmp_path_factory.mktemp("kill-train")
    whole, killed = root / "run-a", root / "run-b"  # names of one length: see the logs' bytes
    run_to_end([*TRAIN, "--out", whole], root / "whole.err")
    went_on = checkpointed_and_went_on(killed, 4)
    run_until_killed([*TRAIN, "--out", killed], went_on, root / "killed.err")
    assert not (killed / "summary.json").exists(), "killed too late: it had finished"
    assert len(mcap_files(killed)) < len(mcap_files(whole))
    rerun = run_to_end([*TRAIN, "--out", killed], root / "rerun.err")
    return whole, killed, rerun


def test_a_killed_training_resumes_to_the_results_of_an_uninterrupted_one(trainings):
    """A training killed with SIGKILL and rerun writes the files of an uninterrupted one."""
    whole, killed, rerun = trainings
    assert "resuming from" in rerun
    for name in ("episodes.csv", "summary.json"):
        assert (killed / name).read_text() == (whole / name).read_text(), name
    config = [json.loads((run / "config.json").read_text()) for run in (whole, killed)]
    assert config[0] == config[1]
    a, b = (torch.load(run / "policy.pt", weights_only=False) for run in (whole, killed))
    assert a["run"] == b["run"] and a["networks"].keys() == b["networks"].keys()
    for side in a["networks"]:
        net_a, net_b = a["networks"][side], b["networks"][side]
        assert net_a.keys() == net_b.keys()
        assert all(torch.equal(net_a[k], net_b[k]) for k in net_a), side


def test_a_killed_training_loses_no_episode_log(trainings):
    """Episode logs were lost across a resume: the episode in flight at the checkpoint was
    never logged, and index.json missed files written just before the kill."""
    whole, killed, _ = trainings
    index = [json.loads((run / "logs" / "index.json").read_text()) for run in (whole, killed)]
    indexed = {e["file"] for e in index[1]["files"]}
    problems = {
        "never written": sorted(set(mcap_files(whole)) - set(mcap_files(killed))),
        "written but not in index.json": sorted(set(mcap_files(killed)) - indexed),
    }
    assert not any(problems.values()), problems
    assert index[1] == index[0]


def test_a_killed_training_logs_the_episodes_an_uninterrupted_one_logs(trainings):
    """Each log of the rerun holds the uninterrupted run's: decoded (positions, actions,
    rewards, events, metadata) and record by record, its run folder aside."""
    whole, killed, _ = trainings
    for name in sorted(set(mcap_files(whole)) & set(mcap_files(killed))):
        a = decoded(whole / "logs" / name, whole)
        b = decoded(killed / "logs" / name, killed)
        assert a == b, name
        assert mcap_records(whole / "logs" / name, whole) == mcap_records(
            killed / "logs" / name, killed
        ), name


# -- a sweep --------------------------------------------------------------------------
def rows_of(out: Path) -> dict[str, dict]:
    return {p.name: json.loads(p.read_text()) for p in sorted((out / "rows").glob("*.json"))}


def test_a_killed_sweep_resumes_to_the_rows_of_an_uninterrupted_one(tmp_path):
    """A sweep killed with SIGKILL in its second chunk, after that chunk's checkpoint, and
    rerun writes the rows of an uninterrupted sweep and leaves no checkpoint behind."""
    from crs_mujoco.experiments.sweep import result_part

    grid = tmp_path / "grid.toml"
    grid.write_text(GRID)
    sweep = ["sweep", grid, "--setting", "walled", "--quiet", "--checkpoint-minutes", "0.01"]
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    run_to_end([*sweep, "--out", whole], tmp_path / "whole.err")
    expected = rows_of(whole)
    assert len(expected) == 4

    def second_chunk_checkpointed() -> bool:
        rows = [p for p in (killed / "rows").glob("*.json")] if (killed / "rows").is_dir() else []
        if len(rows) < 2:
            return False
        first = {json.loads(p.read_text())["chunk"]["id"] for p in rows}
        saved = (killed / "checkpoints").glob("*.pt") if (killed / "checkpoints").is_dir() else []
        return any(p.stem not in first for p in saved)

    run_until_killed([*sweep, "--out", killed], second_chunk_checkpointed, tmp_path / "k.err")
    assert len(rows_of(killed)) < 4, "killed too late: every row was written"
    said = run_to_end([*sweep, "--out", killed], tmp_path / "rerun.err")
    assert "already done" in said
    got = rows_of(killed)
    assert sorted(got) == sorted(expected)
    for name in expected:
        assert result_part(got[name]) == result_part(expected[name]), name
    assert list((killed / "checkpoints").glob("*")) == []
    grids = [json.loads((out / "grid.json").read_text()) for out in (whole, killed)]
    for g in grids:
        g.pop("provenance")
    assert grids[0] == grids[1]


# -- SIGINT (Ctrl-C) and SIGTERM --------------------------------------------------------
def run_until_signalled(args: list, ready, log: Path, signum: int, group: bool) -> int:
    """Start the command, send `signum` once `ready()` (to its whole process group, as a
    terminal's Ctrl-C does, or to the command's process alone, as a scheduler may), and
    return its exit status."""
    proc = start(args, log)
    deadline = time.monotonic() + DEADLINE_S
    try:
        wait_until(ready, proc, log, "the signal point", deadline)
        (os.killpg if group else os.kill)(proc.pid, signum)
        return proc.wait(timeout=DEADLINE_S)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def assert_one_line(log: Path, signum: int, saved: Path) -> None:
    lines = log.read_text().strip().splitlines()
    name = signal.Signals(signum).name
    assert len(lines) == 1, lines[-40:]
    assert lines[0].startswith(f"interrupted by {name}: checkpoint written to {saved}; "), lines
    assert "resume with: crs-mujoco " in lines[0], lines


@pytest.mark.parametrize(
    ("signum", "group", "name"),
    [(signal.SIGINT, True, "run-c"), (signal.SIGTERM, False, "run-d")],
)
def test_a_training_stopped_by_a_signal_checkpoints_and_resumes_exactly(
    signum, group, name, trainings
):
    """Ctrl-C (SIGINT to the process group: the episode-log writer gets it too) and a
    scheduler's SIGTERM: the training ends the lockstep in flight, writes its checkpoint,
    says so in one line and exits 130 / 143; the same command then finishes with the
    files of an uninterrupted run."""
    whole = trainings[0]
    out = whole.parent / name
    log = whole.parent / f"{name}.err"
    status = run_until_signalled(
        [*TRAIN, "--out", out], checkpointed_and_went_on(out, 2), log, signum, group
    )
    assert status == 128 + signum, log.read_text()[-2000:]
    assert_one_line(log, signum, out / "checkpoint.pt")
    assert not (out / "summary.json").exists(), "signalled too late: it had finished"
    assert "resuming from" in run_to_end([*TRAIN, "--out", out], whole.parent / f"{name}.rerun")
    for file in ("episodes.csv", "summary.json"):
        assert (out / file).read_text() == (whole / file).read_text(), file
    assert mcap_files(out) == mcap_files(whole)
    index = [json.loads((run / "logs" / "index.json").read_text()) for run in (whole, out)]
    assert index[1] == index[0]
    for log_name in mcap_files(whole):
        assert decoded(out / "logs" / log_name, out) == decoded(whole / "logs" / log_name, whole)
        assert mcap_records(out / "logs" / log_name, out) == mcap_records(
            whole / "logs" / log_name, whole
        ), log_name


def test_a_sweep_stopped_by_ctrl_c_checkpoints_its_chunk_and_resumes_exactly(tmp_path):
    """Ctrl-C in the second chunk of a sweep: the chunk's checkpoint is written at the
    lockstep in flight (not 10 minutes earlier), and the rerun writes the rows of an
    uninterrupted sweep."""
    from crs_mujoco.experiments.sweep import result_part

    grid = tmp_path / "grid.toml"
    grid.write_text(GRID)
    sweep = ["sweep", grid, "--setting", "walled", "--quiet"]  # checkpoints every 10 minutes
    whole, stopped = tmp_path / "whole", tmp_path / "stopped"
    run_to_end([*sweep, "--out", whole], tmp_path / "whole.err")

    def in_second_chunk() -> bool:
        rows = list((stopped / "rows").glob("*.json")) if (stopped / "rows").is_dir() else []
        if len(rows) < 2:
            return False
        seen = in_second_chunk.__dict__.setdefault("at", time.monotonic())
        return time.monotonic() > seen + 1.0  # a second into the second chunk

    log = tmp_path / "stopped.err"
    status = run_until_signalled(
        [*sweep, "--out", stopped], in_second_chunk, log, signal.SIGINT, True
    )
    assert status == 130, log.read_text()[-2000:]
    saved = list((stopped / "checkpoints").glob("*.pt"))
    assert len(saved) == 1, "no chunk checkpoint: stopped too late?"
    assert_one_line(log, signal.SIGINT, saved[0])
    assert len(rows_of(stopped)) < 4
    run_to_end([*sweep, "--out", stopped], tmp_path / "rerun.err")
    got, expected = rows_of(stopped), rows_of(whole)
    assert sorted(got) == sorted(expected)
    for name in expected:
        assert result_part(got[name]) == result_part(expected[name]), name
