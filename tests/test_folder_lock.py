"""One writer per folder (`experiments.lock`): a second command into a folder in use is
refused, whatever it is; the sweeps of one grid share it.

Two `train` processes with different learning rates into one `--out` both exited 0 and
left the config of one beside the episodes, summary and policy of the other; two sweeps
of different grids left rows of both, which a later resume accepted. The processes here
are real (`python -m crs_mujoco.cli`), each started once the other holds the folder.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from cli_helpers import command, environment, start
from tiny import TINY, TINY_ROLLOUT, tiny_grid

from crs_mujoco.cli import main
from crs_mujoco.experiments import lock

LONG_TRAIN = [
    "train",
    *TINY,
    "--episodes",
    "3000",
    "--test-episodes",
    "2",
    "--log-episodes",
    "none",
]
"""A training that runs far longer than a test waits (it is stopped by the test)."""
SHORT_TRAIN = ["train", *TINY, "--episodes", "3", "--test-episodes", "2", "--log-episodes", "none"]
DEADLINE_S = 180


def run(args: list) -> subprocess.CompletedProcess:
    return subprocess.run(
        command(*args), capture_output=True, text=True, env=environment(), timeout=DEADLINE_S
    )


def holder_of(folder: Path) -> dict:
    try:
        return json.loads((folder / lock.LOCK_NAME).read_text() or "{}")
    except (OSError, ValueError):
        return {}


def wait_until_held(proc: subprocess.Popen, folder: Path, log: Path) -> None:
    """Until `proc` holds `folder` (its lock file names it)."""
    deadline = time.monotonic() + DEADLINE_S
    while holder_of(folder).get("pid") != proc.pid:
        if proc.poll() is not None:
            pytest.fail(f"it ended before holding the folder:\n{log.read_text()[-2000:]}")
        if time.monotonic() > deadline:
            pytest.fail("the folder was not taken in time")
        time.sleep(0.02)


def stop(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait()


def assert_refused(done: subprocess.CompletedProcess, folder: Path, holder: str) -> None:
    message = done.stderr.strip().splitlines()
    assert done.returncode != 0, done.stdout
    assert "Traceback" not in done.stderr, done.stderr[-2000:]
    assert len(message) == 1 and message[0].startswith("error: "), done.stderr
    assert str(folder) in message[0] and f"in use by crs-mujoco {holder}" in message[0], message
    assert "choose another --out" in message[0], message


def test_a_second_training_into_a_folder_in_use_is_refused(tmp_path):
    """Two trainings with different learning rates into one --out at once: the second is
    refused with one line naming the folder and the training that holds it, and the
    folder holds the first one's configuration only."""
    out = tmp_path / "run"
    first = start([*LONG_TRAIN, "--set", "dqn.lr=1e-3", "--out", out], tmp_path / "first.err")
    try:
        wait_until_held(first, out, tmp_path / "first.err")
        second = run([*SHORT_TRAIN, "--set", "dqn.lr=1e-4", "--out", out])
        assert first.poll() is None, "the first training ended: the test proves nothing"
    finally:
        stop(first)
    assert_refused(second, out, "train")
    assert f"pid {first.pid}" in second.stderr
    saved = json.loads((out / "config.json").read_text())
    assert saved["run"]["dqn"]["lr"] == 1e-3


def test_a_sweep_of_another_grid_into_a_sweep_in_use_is_refused(tmp_path):
    """Two sweeps with different --set into one --out left rows of two grids; now the
    second is refused while the first runs, and no row of it is written."""
    grid = tmp_path / "grid.toml"
    grid.write_text(tiny_grid(3000))
    out = tmp_path / "sweep"
    sweep = ["sweep", grid, "--setting", "walled", "--quiet", "--out", out]
    first = start([*sweep, "--set", "dqn.lr=1e-3"], tmp_path / "first.err")
    try:
        wait_until_held(first, out, tmp_path / "first.err")
        second = run([*sweep, "--set", "dqn.lr=1e-4"])
        assert first.poll() is None, "the first sweep ended: the test proves nothing"
    finally:
        stop(first)
    assert_refused(second, out, "sweep of another grid")
    grid_json = json.loads((out / "grid.json").read_text())
    assert {c["run"]["dqn"]["lr"] for c in grid_json["cells"].values()} == {1e-3}


HOLDER = """\
import sys
from crs_mujoco.experiments.lock import hold

with hold(sys.argv[1], sys.argv[2], sys.argv[3] if len(sys.argv) > 3 else None):
    print("held", flush=True)
    sys.stdin.readline()
"""


class Holder:
    """Another process holding a folder for `command` (with `key`) until the block ends."""

    def __init__(self, folder: Path, command: str, key: str | None = None) -> None:
        self.args = [str(folder), command] + ([key] if key else [])

    def __enter__(self) -> subprocess.Popen:
        self.proc = subprocess.Popen(
            [sys.executable, "-c", HOLDER, *self.args],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert self.proc.stdout.readline().strip() == "held"
        return self.proc

    def __exit__(self, *exc) -> None:
        self.proc.communicate("\n", timeout=60)


def test_the_shards_of_one_sweep_share_its_folder(tmp_path, capsys):
    """Another process holds the folder for this grid (a shard of it): both shards of the
    grid run and end while it does; a sweep of another grid is refused meanwhile."""
    from crs_mujoco.experiments.grid import expand

    grid = tmp_path / "grid.toml"
    grid.write_text(tiny_grid(2))
    cells = expand([str(grid)], "walled", False, (), None, None)
    key = lock.run_key(sorted(c.cell_id for c in cells))
    out = tmp_path / "sweep"
    base = ["sweep", str(grid), "--setting", "walled", "--quiet", "--out", str(out)]
    with Holder(out, "sweep", key):
        for shard in ("0/2", "1/2"):
            assert main([*base, "--max-runs", "1", "--shard", shard]) == out
        with pytest.raises(SystemExit) as refused:
            main([*base, "--set", "dqn.lr=0.5"])
    assert "in use by crs-mujoco sweep of another grid" in str(refused.value.code)
    assert len(list((out / "rows").glob("*.json"))) == 2


def test_a_killed_holder_leaves_the_folder_free(tmp_path):
    """The kernel drops an flock with its process: a SIGKILLed holder leaves its lock
    file, free."""
    out = tmp_path / "ro"
    holder = Holder(out, "rollout")
    proc = holder.__enter__()
    proc.kill()
    proc.wait()
    assert (out / lock.LOCK_NAME).is_file()
    assert main([*TINY_ROLLOUT, "--out", str(out)]) == out


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("trained") / "run"
    main([*SHORT_TRAIN, "--quiet", "--out", str(out)])
    return out


@pytest.mark.parametrize("command", ["eval", "rollout", "train", "sweep"])
def test_every_command_that_writes_a_folder_is_refused_while_another_holds_it(
    command, trained, tmp_path, capsys
):
    out = tmp_path / "out"
    grid = tmp_path / "grid.toml"
    grid.write_text(tiny_grid(2))
    argv = {
        "eval": ["eval", "--run", trained, "--quiet", "--out", out],
        "rollout": [*TINY_ROLLOUT, "--out", out],
        "train": [*SHORT_TRAIN, "--out", out],
        "sweep": ["sweep", grid, "--setting", "walled", "--quiet", "--out", out],
    }[command]
    with Holder(out, "rollout") as holder:
        with pytest.raises(SystemExit) as refused:
            main([str(a) for a in argv])
    message = str(refused.value.code)
    assert message.startswith("error: ") and "\n" not in message, message
    assert f"{out} is in use by crs-mujoco rollout (pid {holder.pid}" in message, message
    assert sorted(p.name for p in out.iterdir()) == sorted([lock.LOCK_NAME, lock.GATE_NAME])
    assert main([str(a) for a in argv]) == out  # free again: the same command runs


def test_a_command_removes_the_temporaries_a_killed_one_left(tmp_path):
    """A killed process's temporary (`.NAME.PID@HOST.XXXXXXXX.tmp`) is removed by the next
    command into the folder, once it holds it."""
    from crs_mujoco.files import TEMPORARY_NAME, make_temporary

    out = tmp_path / "ro"
    out.mkdir()
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    fd, mine = make_temporary(out / "summary.json")
    os.close(fd)
    stale = mine.with_name(mine.name.replace(f".{os.getpid()}@", f".{dead.stdout.strip()}@"))
    os.replace(mine, stale)
    assert TEMPORARY_NAME.match(stale.name)
    main([*TINY_ROLLOUT, "--out", str(out)])
    assert not stale.exists()


@pytest.mark.parametrize("command", ["train", "eval", "rollout", "sweep"])
def test_an_empty_out_is_refused(command, trained, tmp_path, monkeypatch):
    """--out "" wrote into the current folder."""
    monkeypatch.chdir(tmp_path)
    grid = tmp_path / "grid.toml"
    grid.write_text(tiny_grid(2))
    argv = {
        "train": SHORT_TRAIN,
        "eval": ["eval", "--run", trained, "--quiet"],
        "rollout": TINY_ROLLOUT,
        "sweep": ["sweep", grid, "--setting", "walled", "--quiet"],
    }[command]
    with pytest.raises(SystemExit) as refused:
        main([*map(str, argv), "--out", ""])
    message = str(refused.value.code)
    assert message == "error: --out '' is empty: expected a folder path", message
    assert sorted(p.name for p in tmp_path.iterdir()) == ["grid.toml"]


def test_the_lock_is_exclusive_unless_the_key_is_shared(tmp_path):
    """In one process too: a second hold of a held folder is refused, a shared key is
    shared, another key is refused, and the folder is free after the block."""
    with lock.hold(tmp_path, "sweep", "grid-a"):
        with lock.hold(tmp_path, "sweep", "grid-a"):
            pass
        for name, key in (("sweep", "grid-b"), ("train", None), ("rollout", None)):
            with pytest.raises(lock.FolderBusy, match="in use by crs-mujoco sweep"):
                with lock.hold(tmp_path, name, key):
                    pass
    with lock.hold(tmp_path, "train"):
        with pytest.raises(lock.FolderBusy, match="in use by crs-mujoco train"):
            with lock.hold(tmp_path, "sweep", "grid-a"):
                pass
    with lock.hold(tmp_path, "rollout"):
        pass
