"""Running `crs-mujoco` commands in tests: in this process (`error_of`) or in a process
of their own (`command`, `environment`, `start`)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from crs_mujoco.cli import main


def error_of(argv: list) -> str:
    """The one-line `error: ...` that the command `argv` (run in this process by
    `crs_mujoco.cli.main`) must end with. The test fails where the command returns, ends
    with a traceback, or exits with a message of another form."""
    try:
        result = main([str(a) for a in argv])
    except SystemExit as stop:
        message = str(stop.code)
        assert message.startswith("error: ") and "\n" not in message, message
        return message
    except Exception as err:  # what a user would see as a traceback
        pytest.fail(f"traceback instead of a one-line error: {type(err).__name__}: {err}"[:600])
    pytest.fail(f"accepted (returned {result!r}) instead of a one-line error")


def command(*args) -> list[str]:
    """The command line of `crs-mujoco args...` in a process of its own."""
    return [sys.executable, "-m", "crs_mujoco.cli", *map(str, args)]


def environment() -> dict[str, str]:
    """This process's environment, with MUJOCO_GL=egl where it is not set."""
    return {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


def start(args: list, log: Path) -> subprocess.Popen:
    """Start `crs-mujoco args...` in a session of its own (so that a signal to its process
    group reaches its children too), stdout discarded, stderr written to `log`."""
    with log.open("w") as err:
        return subprocess.Popen(
            command(*args),
            stdout=subprocess.DEVNULL,
            stderr=err,
            env=environment(),
            start_new_session=True,
        )
