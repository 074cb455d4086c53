"""SIGINT (Ctrl-C) and SIGTERM (what a scheduler sends before it kills): a clean stop.

Inside `handled()` (the command line's `main`), either signal raises `Interrupted`,
which the command line turns into one line on stderr and the exit status 128 + the
signal's number (130 for SIGINT, 143 for SIGTERM), instead of a traceback or a silent
death. Inside `deferred()` (a training's or a sweep chunk's lockstep loop) a signal is
only recorded: the loop ends the lockstep in flight, writes a checkpoint and raises
`Interrupted` itself (`stop`), so that the same command resumes exactly where it
stopped. A second signal while the first is being handled raises at once (the files are
written atomically, so nothing is left half-written).

Outside `handled()` (a library call from Python) nothing changes: Python's own
KeyboardInterrupt, the default SIGTERM.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """A command stopped by a signal. `saved` names the checkpoint it wrote (None when
    it had nothing to save); `at_rest` says the work was between two steps when it was
    raised, so that its state can still be saved."""

    def __init__(self, signum: int, saved: str | None = None, at_rest: bool = False) -> None:
        super().__init__(signum)
        self.signum = signum
        self.saved = saved
        self.at_rest = at_rest

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name

    @property
    def status(self) -> int:
        """The exit status of a process a signal ended (the shell's 128 + number)."""
        return 128 + self.signum


_pending: int | None = None
"""The signal recorded inside `deferred()` and not yet acted on."""
_deferring = 0


def _handler(signum: int, frame) -> None:
    global _pending
    if _deferring and _pending is None:
        _pending = signum
        return
    raise Interrupted(signum)


@contextlib.contextmanager
def handled() -> Iterator[None]:
    """SIGINT and SIGTERM raise `Interrupted` inside the block (or are recorded inside
    `deferred()`); the previous handlers come back after it. Only the main thread can
    handle signals: elsewhere the block runs unchanged."""
    global _pending
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, _handler) for s in SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        _pending = None


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Record a signal inside the block instead of raising it (see `pending`, `stop`).
    A signal still pending when the block ends normally is raised then, `at_rest`."""
    global _deferring, _pending
    _deferring += 1
    try:
        yield
    except BaseException:  # the command ends with this error: no signal is owed any more
        _deferring -= 1
        if not _deferring:
            _pending = None
        raise
    _deferring -= 1
    if _pending is not None and not _deferring:
        signum, _pending = _pending, None
        raise Interrupted(signum, at_rest=True)


def pending() -> int | None:
    """The signal recorded inside `deferred()`, if any."""
    return _pending


def stop(saved: str | None) -> None:
    """Raise `Interrupted` for the pending signal, once the caller has saved its state
    (`saved`: what it wrote)."""
    global _pending
    signum, _pending = _pending, None
    if signum is not None:
        raise Interrupted(signum, saved, at_rest=True)
