"""`crs-mujoco render` and `crs-mujoco replay --video`: a trained run and a log to mp4."""

from __future__ import annotations

import json

import imageio_ffmpeg
import numpy as np
import pytest

from crs_mujoco.cli import main
from crs_mujoco.record.mcap.reader import read_log

TINY = [
    "--preset",
    "smoke",
    "--set",
    "env.arena_size=[30,30]",
    "--set",
    "env.max_steps=15",
    "--set",
    "dqn.learning_starts=20",
    "--set",
    "dqn.hidden=[16]",
    "--episodes",
    "3",
    "--test-episodes",
    "2",
    "--quiet",
]


def _frames(path):
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    w, h = meta["size"]
    return [np.frombuffer(f, dtype=np.uint8).reshape(h, w, 3) for f in reader]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("media") / "run"
    main(["train", *TINY, "--log-episodes", "test:0-1", "--out", str(out)])
    return out


@pytest.mark.slow
def test_render_writes_one_frame_per_step_plus_the_held_end_of_each_episode(run_dir, capsys):
    out = run_dir / "video.mp4"
    capsys.readouterr()
    assert (
        main(
            [
                "render",
                "--run",
                str(run_dir),
                "--episodes",
                "2",
                "--fps",
                "10",
                "--size",
                "240",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    # the episodes played are the run's first test episodes: their lengths are in episodes.csv
    import csv

    with (run_dir / "episodes.csv").open() as f:
        tests = [r for r in csv.DictReader(f) if r["phase"] == "test" and r["run"] == "0"]
    lengths = [int(r["length"]) for r in tests[:2]]
    hold = 5  # half a second at 10 fps
    frames = _frames(out)
    assert len(frames) == sum(n + 1 + hold for n in lengths)
    assert frames[0].shape == (240, 240, 3)
    assert all(f.std() > 5 for f in frames[:: max(1, len(frames) // 5)]), "blank frames"
    assert f"{len(frames)} frames" in text
    # the summary says why there are more frames than steps
    assert (
        f"{len(frames)} frames ({len(frames) / 10:.1f} s at 10 fps) of 2 episode(s): "
        f"{sum(lengths)} steps, plus 2 start frame(s) (t = 0) and each episode's end held "
        "5 frames"
    ) in text


@pytest.mark.slow
def test_replay_video_renders_the_logged_episodes(run_dir, tmp_path):
    logs = sorted((run_dir / "logs" / "test").glob("*.mcap"))
    assert len(logs) == 2
    out = tmp_path / "replay.mp4"
    assert main(["replay", *map(str, logs), "--video", str(out), "--size", "160"]) == 0
    steps = [read_log(p).traces[0].length for p in logs]
    assert len(_frames(out)) == sum(n + 1 + 5 for n in steps)


@pytest.mark.slow
def test_replay_video_with_the_agents_camera_shows_a_progress_bar_unless_quiet(
    run_dir, tmp_path, capsys
):
    log = sorted((run_dir / "logs" / "test").glob("*.mcap"))[0]
    steps = read_log(log).traces[0].length
    out = tmp_path / "agents.mp4"
    capsys.readouterr()
    args = ["replay", str(log), "--video", str(out), "--size", "160", "--camera", "agents"]
    assert main(args) == 0
    text, err = capsys.readouterr()
    assert len(_frames(out)) == steps + 1 + 5
    assert "render:" in err and err.split("\r")[-1].strip() == ""  # the bar erased itself
    lines = text.splitlines()
    assert lines[-1].startswith(f"wrote {out}: {steps + 6} frames") and "render:" not in text
    assert main([*args, "--quiet"]) == 0
    text, err = capsys.readouterr()
    assert "render:" not in err and text.splitlines()[-1].startswith(f"wrote {out}")


def test_render_bad_input_is_a_clear_error(tmp_path):
    with pytest.raises(SystemExit, match="must be >= 1"):
        main(
            ["render", "--run", str(tmp_path), "--episodes", "0", "--out", str(tmp_path / "v.mp4")]
        )
    with pytest.raises(SystemExit, match="not a run folder"):
        main(["render", "--run", str(tmp_path), "--out", str(tmp_path / "v.mp4")])

    assert not (tmp_path / "v.mp4").exists()


def test_replay_json_report(tmp_path, run_dir):
    log = next((run_dir / "logs" / "test").glob("*.mcap"))
    main(["replay", str(log), "--json", str(tmp_path / "r.json")])
    report = json.loads((tmp_path / "r.json").read_text())
    (entry,) = report["files"]
    assert entry["episodes"] == 1 and sum(entry["outcomes"].values()) == 1


def test_render_lists_a_few_episodes_and_counts_many():
    """`render --episodes 600` printed all 600 outcomes on one line."""
    from types import SimpleNamespace

    from crs_mujoco.cli.media import outcomes

    few = [
        SimpleNamespace(outcome="captured_all", length=12),
        SimpleNamespace(outcome="timeout", length=150),
    ]
    assert outcomes(few) == "captured_all (12 steps), timeout (150 steps)"
    many = [SimpleNamespace(outcome="evaders_gone", length=n) for n in range(1, 9)]
    many += [SimpleNamespace(outcome="captured_all", length=40) for _ in range(3)]
    assert outcomes(many) == "8 evaders_gone, 3 captured_all (1-40 steps)"
