"""The background log writer: one writer process fed through a pipe, beside the training."""

from __future__ import annotations

import sys
from collections.abc import Iterator

from crs_mujoco.record.mcap.writer import abort_open, write_task


def serve() -> None:
    """The writer process: `write_task` argument tuples in on stdin, results out on stdout.

    Every message is one pickle; a result is ("ok", entry), ("oserror", (errno,
    strerror, filename)) for a file that could not be written (a full disk, `File too
    large`: the training process raises it as the OSError it is) or ("error", text).
    """
    import pickle
    import signal
    import traceback

    # Ctrl-C reaches the whole process group: the training process handles it (ends the
    # lockstep, checkpoints) and closes this writer's input, which ends it cleanly.
    for name in ("SIGINT", "SIGTERM"):
        signal.signal(getattr(signal, name), signal.SIG_IGN)
    inbox, outbox = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr  # anything printed must not corrupt the result stream
    while True:
        try:
            args = pickle.load(inbox)
        except EOFError:
            break
        try:
            reply = ("ok", write_task(*args))
        except OSError as err:
            reply = ("oserror", (err.errno, err.strerror or str(err), err.filename))
        except BaseException as err:  # reported to the training process, which raises
            reply = ("error", f"{type(err).__name__}: {err}\n{traceback.format_exc()}")
        pickle.dump(reply, outbox)
        outbox.flush()
    abort_open()


class BackgroundWriter:
    """One writer process (`python -c ... serve()`, a fresh interpreter: neither a fork of
    a process running torch threads nor a re-import of the caller's main script), fed
    through two threads so that the training thread never waits on the pipe."""

    def __init__(self) -> None:
        import queue
        import subprocess
        import threading

        self.proc = subprocess.Popen(
            [sys.executable, "-c", "from crs_mujoco.record.mcap.background import serve; serve()"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
        )
        self.outgoing: queue.Queue = queue.Queue()
        self.replies: queue.Queue = queue.Queue()
        self.sent = self.received = 0
        self.sender = threading.Thread(target=self._send, daemon=True)
        self.receiver = threading.Thread(target=self._receive, daemon=True)
        self.sender.start()
        self.receiver.start()

    def _send(self) -> None:
        while (data := self.outgoing.get()) is not None:
            try:
                self.proc.stdin.write(data)
                self.proc.stdin.flush()
            except (BrokenPipeError, OSError):
                return
        self.proc.stdin.close()

    def _receive(self) -> None:
        import pickle

        while True:
            try:
                self.replies.put(pickle.load(self.proc.stdout))
            except (EOFError, OSError, pickle.UnpicklingError):
                self.replies.put(("error", "the log writer process ended unexpectedly"))
                return

    def submit(self, args: tuple) -> None:
        import pickle

        self.outgoing.put(pickle.dumps(args, protocol=pickle.HIGHEST_PROTOCOL))
        self.sent += 1

    def results(self, wait: bool) -> Iterator[dict | None]:
        """Entries of the tasks finished so far (all of them when `wait`)."""
        import queue

        while self.received < self.sent:
            try:
                kind, value = self.replies.get(block=wait)
            except queue.Empty:
                return
            self.received += 1
            if kind == "oserror":  # one line naming the file, as an OSError here would be
                raise OSError(*value)
            if kind == "error":
                raise RuntimeError(f"writing an MCAP log failed: {value}")
            yield value

    def close(self) -> None:
        self.outgoing.put(None)
        self.sender.join()
        self.proc.wait()
        self.receiver.join(timeout=5)
