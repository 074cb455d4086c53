"""Temporaries and failed writes (`crs_mujoco.files`): a file appears complete or not at all,
a killed writer's temporary is removed by the next writer into its folder, and a write
that fails names its file."""

from __future__ import annotations

import contextlib
import errno
import os
import resource
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from crs_mujoco import files
from crs_mujoco.files import atomic_write, make_temporary, remove_stale_temporaries, write_json


def _dead_pid() -> int:
    """The pid of a process that has ended (and been reaped)."""
    done = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        check=True,
        capture_output=True,
        text=True,
    )
    return int(done.stdout)


def _temporary(folder, name: str, pid: int, host: str | None = None):
    path = folder / f".{name}.{pid}@{host or files._host()}.abc_12xy.tmp"
    path.write_bytes(b"half a file")
    return path


@contextlib.contextmanager
def file_size_limit(limit: int):
    """Files this process (and its children) write stop at `limit` bytes (`ulimit -f`):
    a write past it fails with EFBIG (Python ignores SIGXFSZ)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))


def test_temporaries_name_their_writer_and_look_like_what_remove_stale_recognises(tmp_path):
    fd, path = make_temporary(tmp_path / "summary.json")
    os.close(fd)
    match = files.TEMPORARY_NAME.match(path.name)
    assert path.parent == tmp_path and match is not None
    assert match["name"] == "summary.json" and int(match["pid"]) == os.getpid()
    assert match["host"] == files._host()
    long_fd, long_path = make_temporary(tmp_path / ("x" * 240))  # still a legal file name
    os.close(long_fd)
    assert len(long_path.name) < 255 and files.TEMPORARY_NAME.match(long_path.name)


def test_only_temporaries_of_gone_processes_of_this_machine_are_removed(tmp_path):
    fd, mine = make_temporary(tmp_path / "summary.json")  # (first: it tidies the folder)
    os.close(fd)
    dead = _temporary(tmp_path, "config.json", _dead_pid())
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        time.sleep(0.05)
        live = _temporary(tmp_path, "episodes.csv", sleeper.pid)
        reused = _temporary(tmp_path, "policy.pt", os.getpid())  # this pid, an older file:
        week_ago = time.time() - 7 * 86400  # the pid's earlier holder wrote it
        os.utime(reused, (week_ago, week_ago))
        elsewhere = _temporary(tmp_path, "grid.json", _dead_pid(), host="another-machine")
        legacy = tmp_path / ".config.json.k2j4h5g1"  # an older version's: names no process
        legacy.write_bytes(b"")
        plain = tmp_path / "config.json"
        plain.write_bytes(b"{}")
        removed = remove_stale_temporaries(tmp_path)
        assert sorted(removed) == sorted([dead, reused])
        assert not dead.exists() and not reused.exists()
        for kept in (mine, live, elsewhere, legacy, plain):
            assert kept.exists(), kept
    finally:
        sleeper.kill()
        sleeper.wait()
    assert remove_stale_temporaries(tmp_path / "missing") == []


def test_a_zombie_is_a_gone_writer(tmp_path):
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    deadline = time.time() + 10
    while time.time() < deadline:  # ended, not yet reaped (no wait() until the end)
        with open(f"/proc/{child.pid}/stat") as f:
            if f.read().rsplit(")", 1)[1].split()[0] == "Z":
                break
        time.sleep(0.01)
    path = _temporary(tmp_path, "x.json", child.pid)
    assert remove_stale_temporaries(tmp_path) == [path]
    child.wait()


_KILLED_WRITER = """
import os, signal, sys
from pathlib import Path
from crs_mujoco.files import atomic_write

def write(f):
    f.write(b"half of it")
    f.flush()
    os.kill(os.getpid(), signal.SIGKILL)

atomic_write(Path(sys.argv[1]), write)
"""


def test_a_killed_writers_temporary_is_removed_by_the_next_write_into_its_folder(tmp_path):
    target = tmp_path / "summary.json"
    done = subprocess.run([sys.executable, "-c", _KILLED_WRITER, str(target)])
    assert done.returncode == -signal.SIGKILL
    (left,) = tmp_path.iterdir()
    assert files.TEMPORARY_NAME.match(left.name) and not target.exists()
    write_json(tmp_path / "other.json", {"a": 1})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["other.json"]


def test_a_write_past_the_file_size_limit_names_the_file_and_keeps_the_old_one(tmp_path):
    target = tmp_path / "big.json"
    write_json(target, {"old": True})
    with file_size_limit(10_000), pytest.raises(OSError) as caught:
        atomic_write(target, lambda f: f.write(bytes(100_000)))
    assert caught.value.errno == errno.EFBIG and caught.value.filename == str(target)
    assert "File too large" in str(caught.value) and str(target) in str(caught.value)
    assert files.read_json(target) == {"old": True}
    assert [p.name for p in tmp_path.iterdir()] == ["big.json"], "no temporary is left"


def test_the_cli_says_file_too_large_in_one_line_naming_the_file(tmp_path):
    script = textwrap.dedent(
        """
        import resource, sys
        from crs_mujoco.cli import main
        resource.setrlimit(resource.RLIMIT_FSIZE, (2_000, resource.RLIM_INFINITY))
        main(sys.argv[1:])
        """
    )
    out = tmp_path / "roll"
    done = subprocess.run(
        [
            sys.executable,
            "-c",
            script,
            "rollout",
            "--episodes",
            "40",
            "--num-envs",
            "2",
            "--out",
            str(out),
            "--quiet",
        ],
        capture_output=True,
        text=True,
    )
    assert done.returncode != 0
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert lines[0].startswith(f"error: {out}/") and lines[0].endswith(": File too large")
