"""`crs-mujoco replay` and `crs-mujoco render`: episode logs and videos.

- `crs-mujoco replay FILE_OR_DIR... [--verify] [--video OUT.mp4] [--json PATH]`: summary
  of MCAP logs (episodes, steps, outcomes); `--verify` re-simulates each episode from the
  logged config, seed stream and actions, checks that the file holds every step once
  and says what the re-simulation says (`record.mcap.verify`), reports the
  re-simulation's steps and outcomes and any divergence (exit status 1 when there is
  one); `--video` renders the logged trajectories through MuJoCo.
- `crs-mujoco render --run DIR [--episodes N] --out OUT.mp4`: plays a trained run's
  policies on its test episodes and renders them offscreen.
"""

from __future__ import annotations

import argparse
import functools
import math
from collections import Counter
from pathlib import Path

from crs_mujoco.files import writable_file, write_json


@functools.lru_cache(maxsize=1)
def max_video_size() -> int:
    """The largest video side, pixels: the offscreen buffer of `models/arena.xml`."""
    from crs_mujoco.game.config import EnvConfig
    from crs_mujoco.sim.mjcf import env_spec

    visual = env_spec(EnvConfig()).visual.global_
    return int(min(visual.offwidth, visual.offheight))


def check_video_options(args: argparse.Namespace, video: str | None) -> None:
    """Refuse, before any work, video options that cannot make a video (a SystemExit
    naming the option): `video` is the video file to write, if any (.mp4, .mkv or .mov)."""
    if not (math.isfinite(args.fps) and args.fps > 0):
        raise SystemExit(f"error: --fps={args.fps:g} is invalid: expected a finite number > 0")
    largest = max_video_size()
    if not 1 <= args.size <= largest:
        raise SystemExit(
            f"error: --size={args.size} is invalid: expected 1..{largest} pixels "
            "(the offscreen buffer of models/arena.xml)"
        )
    if video is not None:
        from crs_mujoco.record.encode import VIDEO_FORMATS, video_format

        option = "--video" if args.command == "replay" else "--out"
        _refuse_empty(option, video, f"a video file path ({', '.join(VIDEO_FORMATS)})")
        try:
            writable_file(Path(video), option, f"a video file path ({', '.join(VIDEO_FORMATS)})")
            video_format(video, option)
        except ValueError as err:
            raise SystemExit(f"error: {err}") from None


def _refuse_empty(option: str, value: str, expected: str) -> None:
    """An empty path (`--out ""`) would name the current folder: refuse it."""
    if not value.strip():
        raise SystemExit(f"error: {option} {value!r} is invalid: expected {expected}")


def _video(traces, out: Path, args: argparse.Namespace) -> dict:
    from crs_mujoco.record.gl import select_gl_backend
    from crs_mujoco.record.video import render_video

    backend = select_gl_backend()
    stats = render_video(
        traces,
        out,
        fps=args.fps,
        width=args.size,
        height=args.size,
        camera=args.camera,
        progress=not args.quiet,
    )
    n = stats["episodes"]
    print(
        f"wrote {out}: {stats['frames']} frames ({stats['video_s']:.1f} s at {args.fps:g} fps) "
        f"of {n} episode(s): {stats['steps']} steps, plus {n} start frame(s) (t = 0) and "
        f"each episode's end held {stats['hold_frames']} frames; rendered with "
        f"MUJOCO_GL={backend} at {stats['frames_per_s']:.1f} frames/s"
    )
    return stats


def cmd_replay(args: argparse.Namespace) -> int:
    from crs_mujoco.record.mcap.reader import LogError, iter_log_files, read_log, summarize_log
    from crs_mujoco.record.mcap.verify import verify

    if args.max_divergences < 1:
        raise SystemExit(
            f"error: --max-divergences={args.max_divergences} is invalid: expected an integer "
            ">= 1 (the divergences printed per file; a log that diverges fails whatever it is)"
        )
    if args.video is not None:
        check_video_options(args, args.video)
    if args.json is not None:
        _refuse_empty("--json", args.json, "a .json file path")
        try:
            writable_file(Path(args.json), "--json", "a .json file path")
        except ValueError as err:
            raise SystemExit(f"error: {err}") from None
    files = list(iter_log_files(args.files))
    if not files:
        raise SystemExit(f"error: no .mcap files in {', '.join(map(str, args.files))}")
    report, traces, diverged, unreadable = [], [], 0, 0
    for path in files:
        try:
            contents = read_log(path)
        except LogError as err:
            if not args.verify:
                raise SystemExit(f"error: {err}") from None
            # --verify checks every file: report this one and go on
            unreadable += 1
            reason = str(err).removeprefix(str(path)).lstrip(": ")
            print(f"{path}: UNREADABLE: {reason}")
            report.append({"file": str(path), "unreadable": reason})
            continue
        found = verify(contents, limit=args.max_divergences) if args.verify else None
        # verified, the summary is the re-simulation's, not what the metadata claims
        summary = summarize_log(contents, None if found is None else found.episodes)
        outcomes = ", ".join(f"{k} {v}" for k, v in sorted(summary["outcomes"].items()))
        source = "" if found is None else " (re-simulated)"
        print(
            f"{path}: {summary['episodes']} episode(s), {summary['steps']} steps{source}, "
            f"{summary['messages']} messages; outcomes: {outcomes}"
        )
        if found is not None:
            summary["verified"] = found.matches
            summary["divergence_count"] = found.count
            summary["divergences"] = [str(d) for d in found.divergences]
            if not found.matches:
                diverged += 1
                print(f"  verify: DIVERGES ({found.count} found, {len(found.divergences)} shown)")
                for d in found.divergences:
                    print(f"    {d}")
            else:
                print(
                    f"  verify: re-simulated {summary['episodes']} episode(s) from the logged "
                    "config, seeds and actions: every step present once; positions, regimes, "
                    "perceived positions and ages, rewards, outcomes, steps and message times "
                    "match exactly"
                )
        report.append(summary)
        traces.extend(contents.traces)
    if args.verify and (diverged or unreadable):
        print(f"verify: {diverged} file(s) diverge, {unreadable} unreadable, of {len(files)}")
    if args.video is not None:
        _video(traces, Path(args.video), args)
    if args.json is not None:
        write_json(Path(args.json), {"files": report})
    return 1 if diverged or unreadable else 0


def outcomes(traces, listed: int = 10) -> str:
    """Each episode's outcome and length, or for more than `listed` episodes the count of
    each outcome and the range of the lengths (a line, not a page)."""
    if len(traces) <= listed:
        return ", ".join(f"{tr.outcome} ({tr.length} steps)" for tr in traces)
    counts = Counter(tr.outcome for tr in traces)
    lengths = [tr.length for tr in traces]
    return (
        ", ".join(f"{n} {o}" for o, n in counts.most_common())
        + f" ({min(lengths)}-{max(lengths)} steps)"
    )


def cmd_render(args: argparse.Namespace) -> int:
    from crs_mujoco.experiments.runs import evaluate, read_run_config
    from crs_mujoco.files import provenance
    from crs_mujoco.record.trace import EpisodeRecorder

    if args.episodes < 1:
        raise SystemExit(f"error: --episodes={args.episodes} must be >= 1")
    check_video_options(args, args.out)
    run = args.run_index
    if (Path(args.run) / "config.json").is_file():  # else evaluate says what is missing
        try:
            seeds = read_run_config(Path(args.run)).seeds
        except (TypeError, ValueError) as err:
            raise SystemExit(f"error: {err}") from None
        if not 0 <= run < len(seeds):
            raise SystemExit(
                f"error: --run-index={run} is invalid: {args.run} holds {len(seeds)} run(s) "
                f"(seeds {list(seeds)}), indices 0-{len(seeds) - 1}"
            )
    recorder = EpisodeRecorder(lambda b, ep: b == run and ep < args.episodes)
    try:
        summary, _ = evaluate(
            Path(args.run),
            args.episodes,
            args.pursuer_policy,
            args.evader_policy,
            None,
            provenance(),
            progress=False,
            recorder=recorder,
            save=False,
        )
    except (TypeError, ValueError) as err:
        raise SystemExit(f"error: {err}") from None
    traces = sorted(recorder.pop_finished(), key=lambda tr: tr.episode)
    print(f"played {len(traces)} test episode(s) of run {run} from {args.run}: {outcomes(traces)}")
    _video(traces, Path(args.out), args)
    return 0


def _video_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fps", type=float, default=10.0, help="video frames per second (default 10)")
    p.add_argument("--size", type=int, default=480, help="video width = height in pixels (480)")
    p.add_argument(
        "--camera",
        choices=("arena", "agents", "perspective"),
        default="arena",
        help="arena: the whole arena from above (default); agents: follow the agents in "
        "play; perspective: the whole arena at an angle",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar while rendering")


def add_parsers(sub) -> None:
    """Register `replay` and `render` on the `crs-mujoco` subparsers."""
    rp = sub.add_parser("replay", help="summarise, verify or render MCAP episode logs")
    rp.add_argument("files", nargs="+", help="MCAP files, or folders searched for *.mcap")
    rp.add_argument(
        "--verify",
        action="store_true",
        help="re-simulate from the logged config, seeds and actions; exit 1 on divergence",
    )
    rp.add_argument(
        "--video",
        default=None,
        help="render the logged episodes into this video file (.mp4, .mkv or .mov)",
    )
    rp.add_argument("--json", default=None, help="write the summary (and divergences) as JSON")
    rp.add_argument(
        "--max-divergences",
        type=int,
        default=20,
        help="divergences printed per file (default 20, at least 1)",
    )
    _video_options(rp)
    rp.set_defaults(func=cmd_replay)
    rd = sub.add_parser("render", help="render a trained run's test episodes into a video")
    rd.add_argument("--run", required=True, help="a run folder written by train")
    rd.add_argument("--episodes", type=int, default=1, help="test episodes to render (default 1)")
    rd.add_argument(
        "--run-index", type=int, default=0, help="which of the folder's runs (seeds) to play (0)"
    )
    rd.add_argument("--pursuer-policy", default=None, help="default: the trained one")
    rd.add_argument("--evader-policy", default=None, help="default: the trained one")
    rd.add_argument("--out", required=True, help="video file to write (.mp4, .mkv or .mov)")
    _video_options(rd)
    rd.set_defaults(func=cmd_render)


__all__ = ["add_parsers", "cmd_render", "cmd_replay"]
