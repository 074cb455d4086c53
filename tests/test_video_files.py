"""Video files (`crs_mujoco.record.encode`): what the extension says, complete or not at
all, an earlier video kept when a new one fails, and failures that name the file."""

from __future__ import annotations

import errno
import signal
import subprocess
import sys
import time

import imageio_ffmpeg
import numpy as np
import pytest
from test_temporaries import file_size_limit

from crs_mujoco import files
from crs_mujoco.cli import main
from crs_mujoco.record.encode import VIDEO_FORMATS, video_format, write_video

RNG = np.random.default_rng(0)
NOISE = [RNG.integers(0, 256, (64, 64, 3), dtype=np.uint8) for _ in range(30)]
"""Frames that compress badly: 30 of them make a video of some 300 kB."""


def _count(path) -> int:
    return imageio_ffmpeg.count_frames_and_secs(str(path))[0]


@pytest.fixture
def good(tmp_path):
    """A folder holding a good 3-frame video, `video.mp4`, and its bytes."""
    path = tmp_path / "video.mp4"
    assert write_video(path, NOISE[:3], fps=5) == 3
    return path, path.read_bytes()


def test_a_video_the_encoder_cannot_finish_is_an_error_and_the_old_video_stays(good):
    """Under `ulimit -f 10` the render said "wrote ...: 156 frames" of a 10 kB file
    without its moov atom, which had replaced a good mp4."""
    path, before = good
    with file_size_limit(10_000), pytest.raises(OSError) as caught:
        write_video(path, NOISE, fps=5)
    assert caught.value.errno == errno.EFBIG and caught.value.filename == str(path)
    assert "File too large" in caught.value.strerror
    assert path.read_bytes() == before and _count(path) == 3
    assert [p.name for p in path.parent.iterdir()] == ["video.mp4"], "no temporary is left"


def test_the_cli_says_file_too_large_in_one_line_naming_the_video(good, tmp_path):
    from test_mcaplog import _play

    from crs_mujoco.record.mcap.writer import write_log

    path, before = good
    log = write_log(tmp_path / "logs" / "ep.mcap", _play(episodes=1)[0])
    with file_size_limit(2_000), pytest.raises(SystemExit) as caught:  # a few frames' worth
        main(["replay", str(log), "--video", str(path), "--size", "64", "--quiet"])
    message = str(caught.value)
    assert message.startswith(f"error: {path}: File too large") and "\n" not in message
    assert path.read_bytes() == before


def test_a_renderer_that_fails_half_way_keeps_the_old_video(good):
    path, before = good

    def broken():
        yield from NOISE[:5]
        raise RuntimeError("renderer died")

    with pytest.raises(RuntimeError, match="renderer died"):
        write_video(path, broken(), fps=5)
    assert path.read_bytes() == before
    assert [p.name for p in path.parent.iterdir()] == ["video.mp4"]


@pytest.mark.parametrize(
    "name, magic",
    [
        ("v.mp4", lambda b: b[4:8] == b"ftyp" and b[8:12] == b"isom"),
        ("v.MP4", lambda b: b[4:8] == b"ftyp" and b[8:12] == b"isom"),
        ("v.mov", lambda b: b[4:8] == b"ftyp" and b[8:12] == b"qt  "),
        ("v.mkv", lambda b: b[:4] == b"\x1a\x45\xdf\xa3"),
    ],
)
def test_the_extension_picks_the_container(tmp_path, name, magic):
    path = tmp_path / name
    assert write_video(path, NOISE[:4], fps=5) == 4
    assert magic(path.read_bytes()[:16]) and _count(path) == 4


@pytest.mark.parametrize("name", ["x.avi", "x.gif", "x.webm", "x", "x.mp4.part"])
def test_another_extension_is_refused_naming_those_allowed(tmp_path, name):
    """`render --out x.avi` wrote an mp4 named .avi."""
    allowed = ", ".join(VIDEO_FORMATS)
    with pytest.raises(ValueError, match=f"a video file must end in one of {allowed}"):
        write_video(tmp_path / name, NOISE[:2])
    with pytest.raises(SystemExit, match=f"error: --out {tmp_path / name}: a video file must"):
        main(["render", "--run", str(tmp_path), "--out", str(tmp_path / name)])
    with pytest.raises(SystemExit, match=f"error: --video {tmp_path / name}: a video file must"):
        main(["replay", str(tmp_path), "--video", str(tmp_path / name)])
    assert not list(tmp_path.iterdir())
    assert video_format(tmp_path / "ok.Mkv") == "matroska"


_SLOW_WRITER = """
import sys, time
import numpy as np
from crs_mujoco.record.encode import write_video

def frames():  # a render that takes its time
    rng = np.random.default_rng(1)
    while True:
        yield rng.integers(0, 256, (64, 64, 3), dtype=np.uint8)
        time.sleep(0.02)

write_video(sys.argv[1], frames(), fps=5)
"""


def _writing(path) -> subprocess.Popen:
    """A process writing the video `path`, once its temporary exists."""
    child = subprocess.Popen([sys.executable, "-c", _SLOW_WRITER, str(path)])
    deadline = time.time() + 60
    while not any(files.TEMPORARY_NAME.match(p.name) for p in path.parent.iterdir()):
        assert child.poll() is None and time.time() < deadline, "the writer never started"
        time.sleep(0.05)
    time.sleep(0.3)  # some frames encoded
    return child


def test_a_terminated_render_leaves_no_temporary_and_the_old_video(good):
    path, before = good
    child = _writing(path)
    child.send_signal(signal.SIGTERM)
    assert child.wait(timeout=30) == -signal.SIGTERM  # it still ends as SIGTERM ends it
    assert [p.name for p in path.parent.iterdir()] == ["video.mp4"]
    assert path.read_bytes() == before


def test_a_killed_renders_temporary_is_removed_by_the_next_video_into_its_folder(good):
    path, before = good
    child = _writing(path)
    child.kill()
    child.wait(timeout=30)
    left = [p for p in path.parent.iterdir() if files.TEMPORARY_NAME.match(p.name)]
    assert len(left) == 1 and path.read_bytes() == before
    nxt = path.parent / "next.mp4"  # the next run into the folder: another process
    subprocess.run([sys.executable, "-c", _NEXT_WRITER, str(nxt)], check=True)
    assert sorted(p.name for p in path.parent.iterdir()) == ["next.mp4", "video.mp4"]


_NEXT_WRITER = """
import sys
import numpy as np
from crs_mujoco.record.encode import write_video

write_video(sys.argv[1], [np.zeros((16, 16, 3), np.uint8)] * 2, fps=5)
"""


@pytest.mark.parametrize(
    "argv",
    [
        ["render", "--run", "RUN", "--out", ""],
        ["replay", "LOG", "--video", " "],
        ["replay", "LOG", "--json", ""],
    ],
)
def test_an_empty_output_path_is_refused(tmp_path, argv):
    """An empty --out named the current folder ('--out . is a folder')."""
    argv = [str(tmp_path) if a in ("RUN", "LOG") else a for a in argv]
    option = argv[-2]
    with pytest.raises(SystemExit, match=f"error: {option} '\\s*' is invalid: expected a"):
        main(argv)
