"""Encoding frames into a video file with ffmpeg, complete or not at all.

`write_video` pipes (H, W, 3) uint8 frames to the ffmpeg that imageio-ffmpeg ships,
which encodes them as H.264 (libx264, yuv420p) into the container the file's extension
names (`VIDEO_FORMATS`; any other extension is refused before anything is rendered).

ffmpeg writes a temporary beside the video (`crs_mujoco.files.make_temporary`, which
also removes the temporaries killed processes left in that folder); the temporary is
renamed onto the video only when ffmpeg has exited with status 0, so a video that
could not be finished (ffmpeg failed, was killed, or the file size limit or a full disk
stopped it; the renderer failed; Ctrl-C) leaves the earlier video at that path as it
was and no temporary. ffmpeg's failure is an OSError naming the video and saying why
(its last error line, or the signal that stopped it).
"""

from __future__ import annotations

import errno
import math
import os
import signal
import subprocess
import tempfile
import threading
from collections.abc import Iterable
from fractions import Fraction
from pathlib import Path

import numpy as np

from crs_mujoco.files import make_temporary, move_into_place

VIDEO_FORMATS = {".mp4": "mp4", ".mkv": "matroska", ".mov": "mov"}
"""The video files `write_video` makes, by extension (any case): the ffmpeg container
format, holding H.264 (libx264, yuv420p)."""
CRF = 25
"""libx264's constant rate factor (0 lossless .. 51 worst): imageio-ffmpeg's default
quality, 5 of 10, which the videos had before they were encoded here."""


def video_format(path: str | Path, option: str | None = None) -> str:
    """The ffmpeg container format of the video file `path` (by its extension); a
    ValueError names the path (and `option`, the one that gave it) and the extensions
    allowed."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_FORMATS:
        given = f"{option} {path}" if option else str(path)
        got = f"{path.suffix!r}" if path.suffix else "no extension"
        raise ValueError(
            f"{given}: a video file must end in one of {', '.join(VIDEO_FORMATS)} "
            f"(H.264 in that container), not {got}"
        )
    return VIDEO_FORMATS[suffix]


def check_fps(fps: float) -> float:
    """`fps` if it is a finite number > 0, else a ValueError."""
    if (
        isinstance(fps, bool)
        or not isinstance(fps, (int, float))
        or not (math.isfinite(fps) and fps > 0)
    ):
        raise ValueError(f"fps={fps!r} is invalid: expected a finite number > 0")
    return fps


def check_video_path(path: str | Path, fps: float) -> Path:
    """The checked video path: fps a finite number > 0, the path not a folder, its
    extension one of `VIDEO_FORMATS`."""
    check_fps(fps)
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path} is a folder: expected a video file path")
    video_format(path)
    return path


def _command(tmp: Path, width: int, height: int, fps: float, container: str) -> list[str]:
    import imageio_ffmpeg

    rate = Fraction(fps).limit_denominator()
    even = [] if width % 2 == 0 and height % 2 == 0 else ["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2"]
    return [
        imageio_ffmpeg.get_ffmpeg_exe(),
        "-y",
        "-loglevel",
        "error",
        "-f",
        "rawvideo",
        "-vcodec",
        "rawvideo",
        "-s",
        f"{width}x{height}",
        "-pix_fmt",
        "rgb24",
        "-r",
        str(rate),
        "-i",
        "-",
        "-an",
        "-vcodec",
        "libx264",
        "-pix_fmt",
        "yuv420p",  # what players expect of H.264 (a size of odd pixels is padded)
        "-crf",
        str(CRF),
        *even,
        "-f",
        container,
        str(tmp),
    ]


class _Encoder:
    """One ffmpeg process encoding into `tmp`; `failure()` says why it did not finish."""

    def __init__(self, command: list[str], log) -> None:
        self.log = log
        # its own session: a Ctrl-C meant for us does not stop it half-way; we stop it
        self.process = subprocess.Popen(
            command,
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=log,
            start_new_session=True,
        )

    def send(self, frame: np.ndarray) -> bool:
        """Pipe one frame; False when ffmpeg has stopped reading (it failed)."""
        try:
            self.process.stdin.write(frame.tobytes())
        except (BrokenPipeError, ValueError):
            return False
        return True

    def finish(self) -> int:
        """Close the input and wait for ffmpeg: its exit status."""
        try:
            self.process.stdin.close()
        except BrokenPipeError:
            pass
        return self.process.wait()

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait()
        if not self.process.stdin.closed:
            try:
                self.process.stdin.close()
            except BrokenPipeError:
                pass

    def failure(self, path: Path, status: int) -> OSError:
        self.log.seek(0)
        said = [line.strip() for line in self.log.read().decode(errors="replace").splitlines()]
        said = [line for line in said if line]
        if status < 0:
            name = signal.Signals(-status).name
            if -status == signal.SIGXFSZ:
                return OSError(
                    errno.EFBIG,
                    f"File too large (the video encoder, ffmpeg, got {name})",
                    str(path),
                )
            return OSError(
                errno.EIO, f"the video encoder, ffmpeg, was stopped by {name}", str(path)
            )
        reason = said[-1] if said else "no message"
        code = errno.ENOSPC if "No space left" in reason else errno.EIO
        return OSError(
            code, f"the video encoder, ffmpeg, failed (exit status {status}: {reason})", str(path)
        )


class _Terminated(BaseException):
    """SIGTERM arrived while a video was being written."""


def write_video(path: str | Path, frames: Iterable[np.ndarray], fps: float = 10) -> int:
    """Encode (H, W, 3) uint8 frames into the video file `path` (`VIDEO_FORMATS`: H.264
    in the container its extension names). Returns the frames written.

    Frames are encoded as they come (a generator is never held in memory). The video
    appears complete or not at all (module docstring): an earlier file at `path` stays
    as it was when this fails, and an OSError names `path` when ffmpeg does. A SIGTERM
    meanwhile (what a scheduler or `kill` sends) first stops ffmpeg and removes the
    temporary, then ends the process as it would have (where nothing else handles
    SIGTERM); a SIGKILL leaves the temporary to the next writer into the folder.
    """
    in_main = threading.current_thread() is threading.main_thread()
    if not in_main or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        return _write_video(path, frames, fps)

    def unwind(signum, frame):
        raise _Terminated

    signal.signal(signal.SIGTERM, unwind)
    try:
        return _write_video(path, frames, fps)
    except _Terminated:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTERM)  # cleaned up: now end as SIGTERM ends us
        raise  # (not reached while SIGTERM ends the process)
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _write_video(path: str | Path, frames: Iterable[np.ndarray], fps: float) -> int:
    path = check_video_path(path, fps)
    container = video_format(path)
    fd, tmp = make_temporary(path)
    os.close(fd)
    encoder = None
    count = 0
    shape = None
    stopped = False
    with tempfile.TemporaryFile() as log:
        try:
            for frame in frames:
                frame = np.asarray(frame)
                if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
                    raise ValueError(
                        f"frame {count} is {frame.dtype} {frame.shape}: expected (H, W, 3) uint8"
                    )
                if encoder is None:
                    shape = frame.shape
                    encoder = _Encoder(_command(tmp, shape[1], shape[0], fps, container), log)
                elif frame.shape != shape:
                    raise ValueError(f"frame {count} is {frame.shape}; the first was {shape}")
                if not encoder.send(np.ascontiguousarray(frame)):
                    stopped = True  # ffmpeg stopped reading: its status and log say why
                    break
                count += 1
            if encoder is None:
                raise ValueError("no frames to write")
            status = encoder.finish()
            if status != 0 or stopped:
                raise encoder.failure(path, status)
            encoder = None
            move_into_place(tmp, path)
        finally:
            if encoder is not None:
                encoder.kill()
            tmp.unlink(missing_ok=True)
    return count
