"""One writer per folder: the lock a command holds on its output folder while it runs.

Two commands writing one folder at once mix their files: two trainings with different
learning rates into one `--out` left the config of one beside the episodes, summary and
policy of the other, and two sweeps of different grids left rows of both. So every
command that writes a run folder (train, eval, rollout, sweep) holds the folder's lock
from before its first look at the folder to its end, and a second command is refused
with a one-line error naming the folder and the command that holds it. The sweeps of one
grid (the shards of a sweep, or the same sweep started twice) share the lock; they split
the work chunk by chunk (`sweep.take_chunk_lock`).

The lock is an OS advisory lock (`fcntl.flock`) on `FOLDER/.crs-mujoco.lock`, which also
says who holds it (command, pid, host, since when, for a sweep its grid): the kernel
releases it when the process ends, however it ends, so a killed command never leaves a
stale lock behind. `FOLDER/.crs-mujoco.gate` serialises the moments in which a command
takes the lock (a few milliseconds). Both files stay in the folder; they are free when
no command runs. Advisory locks bind only the processes that take them, and a folder
shared over a network file system is only as safe as that system's `flock`.
"""

from __future__ import annotations

import contextlib
import datetime
import errno
import fcntl
import json
import os
import socket
import time
from collections.abc import Callable, Iterator
from pathlib import Path

LOCK_NAME = ".crs-mujoco.lock"
GATE_NAME = ".crs-mujoco.gate"
GATE_WAIT_S = 30.0
"""How long to wait for another command to finish taking or checking the lock."""


class FolderBusy(ValueError):
    """The folder is held by another command."""


def _holder(command: str, key: str | None) -> dict:
    return {
        "command": command,
        "key": key,
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "since": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
    }


def _read(fd: int) -> dict:
    try:
        data = json.loads(os.pread(fd, 4096, 0) or b"{}")
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _write(fd: int, holder: dict) -> None:
    data = json.dumps(holder).encode() + b"\n"
    os.ftruncate(fd, 0)
    os.pwrite(fd, data, 0)


def _try(fd: int, mode: int) -> bool:
    try:
        fcntl.flock(fd, mode | fcntl.LOCK_NB)
    except OSError as err:
        if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            return False
        raise
    return True


@contextlib.contextmanager
def _gate(folder: Path, create: bool = True) -> Iterator[None]:
    flags = os.O_RDWR | (os.O_CREAT if create else 0)
    fd = os.open(folder / GATE_NAME, flags, 0o644)
    try:
        deadline = time.monotonic() + GATE_WAIT_S
        while not _try(fd, fcntl.LOCK_EX):
            if time.monotonic() > deadline:
                raise FolderBusy(
                    f"{folder}: another command has been taking its lock for "
                    f"{GATE_WAIT_S:.0f} s ({folder / GATE_NAME} is held): is it stopped?"
                )
            time.sleep(0.01)
        yield
    finally:
        os.close(fd)  # releases the gate


def _busy(folder: Path, holder: dict, command: str, shared: bool) -> FolderBusy:
    who = f"crs-mujoco {holder['command']}" if "command" in holder else "another command"
    where = ", ".join(
        part
        for part in (
            f"pid {holder['pid']}" if "pid" in holder else "",
            f"on {holder['host']}" if "host" in holder else "",
            f"since {holder['since']}" if "since" in holder else "",
        )
        if part
    )
    what = " of another grid" if shared and holder.get("command") == command else ""
    where = f" ({where})" if where else ""
    return FolderBusy(
        f"{folder} is in use by {who}{what}{where}: {command} would mix its files "
        "with that command's; wait for it to end, or choose another --out"
    )


def _take(folder: Path, fd: int, command: str, key: str | None, claim: bool) -> None:
    """Take the lock on `fd` (under the gate), writing this process in as its holder when
    it was free and `claim`; FolderBusy when another command holds it."""
    if _try(fd, fcntl.LOCK_EX):  # no one holds it
        if claim:
            _write(fd, _holder(command, key))
        if key is not None:  # share it (the gate keeps anyone from cutting in)
            fcntl.flock(fd, fcntl.LOCK_SH)
        return
    holder = _read(fd)
    same = key is not None and holder.get("command") == command and holder.get("key") == key
    if not (same and _try(fd, fcntl.LOCK_SH)):
        raise _busy(folder, holder, command, key is not None)


def _refuse_if_busy(folder: Path, command: str, key: str | None) -> None:
    """FolderBusy when another command holds `folder`, creating and writing nothing."""
    if not ((folder / LOCK_NAME).is_file() and (folder / GATE_NAME).is_file()):
        return  # never held (or made by an earlier version): nothing can hold it
    fd = os.open(folder / LOCK_NAME, os.O_RDWR)
    try:
        with _gate(folder, create=False):
            _take(folder, fd, command, key, claim=False)
    finally:
        os.close(fd)


@contextlib.contextmanager
def hold(
    folder: Path,
    command: str,
    key: str | None = None,
    check: Callable[[], None] | None = None,
) -> Iterator[Path]:
    """Hold `folder`'s lock (creating the folder) while the block runs, for `command`.

    Without `key` the lock is exclusive. Commands that give the same `key` (the sweeps
    of one grid) share it with each other and with no one else. Raises FolderBusy naming
    the folder and its holder when another command holds it. `check()` (the command's
    refusals of what the folder holds) runs twice: before anything is created or
    written, so that a refusal leaves the folder as it was, and again once the lock is
    held, when no other command can change the folder any more."""
    folder = Path(folder)
    _refuse_if_busy(folder, command, key)
    if check is not None:
        check()
    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        with _gate(folder):
            _take(folder, fd, command, key, claim=True)
        if check is not None:
            check()
        yield folder
    finally:
        os.close(fd)  # releases the lock


def run_key(data: object) -> str:
    """A short fingerprint of JSON data (a sweep's cells) for `hold`'s `key`."""
    import hashlib

    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]
