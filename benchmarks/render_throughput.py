"""Offscreen render rate and video encode rate of crs_mujoco's renderer (crs_mujoco.record.video).

Measured in one run, on the frames of recorded episodes (the walled arena of
`train/walled.toml`'s rules: EnvConfig(boundary="wall", halfplane masks), 2 pursuers
against 1 evader, greedy rule policies for both sides, trails of 20 positions):

1. `TraceRenderer.render` at 480 x 480 with every overlay (rings, links, stale markers,
   trails, captures, caption), through `render_trace`;
2. the same frames without overlays (the bodies and the arena only), for comparison,
   and with overlays but no anti-aliasing (`samples=0`);
3. `write_video` (libx264, yuv420p, piped to imageio-ffmpeg's ffmpeg) of the frames rendered in 1,
   already in memory: the encode rate alone;
4. `render_video` of the same episodes to mp4: rendering and encoding together.

The repeats are interleaved (repeat r of every benchmark before repeat r + 1 of any) and
the median is reported; frames/s = frames / seconds.

Run:  MUJOCO_GL=egl .venv/bin/python benchmarks/render_throughput.py [--quick] [--json PATH]
"""

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_common import base_machine_info, set_gl, verdict  # noqa: E402

TARGET_FPS = 30.0
"""Frames/s the renderer must reach at 480 x 480 with overlays."""
WIDTH, HEIGHT = 480, 480
TRAIL = 20
FULL_FRAMES = 120
"""Frames per repeat (recorded episodes are concatenated up to this many)."""
FULL_REPEATS = 5
QUICK_FRAMES = 30
QUICK_REPEATS = 2
FPS = 10
"""Frame rate written into the videos (it does not change the work per frame)."""


def machine_info() -> dict[str, Any]:
    info = base_machine_info()
    import imageio_ffmpeg

    info["imageio_ffmpeg"] = imageio_ffmpeg.__version__
    info["ffmpeg"] = imageio_ffmpeg.get_ffmpeg_version()
    info["LP_NUM_THREADS"] = os.environ.get("LP_NUM_THREADS")
    return info


def gl_strings(renderer) -> dict[str, str | None]:
    """GL_VENDOR / GL_RENDERER / GL_VERSION of the renderer's context (llvmpipe, a GPU, ...)."""
    try:
        from OpenGL import GL

        renderer.renderer._gl_context.make_current()
        return {
            name: GL.glGetString(getattr(GL, f"GL_{name.upper()}")).decode()
            for name in ("vendor", "renderer", "version")
        }
    except Exception as err:  # informative only: never fail the benchmark on it
        return {"error": repr(err)}


def record_traces(n_frames: int, seed: int) -> list:
    """Whole episodes of the walled game, rule policies, until they hold >= n_frames frames."""
    from crs_mujoco import EnvConfig
    from crs_mujoco.record.trace import EpisodeRecorder
    from crs_mujoco.sim.batched import BatchedPursuit

    cfg = EnvConfig(boundary="wall", pursuer_mask="halfplane", evader_mask="halfplane")
    env = BatchedPursuit(cfg, 1)
    env.reset(seed=seed)
    rec = EpisodeRecorder(lambda b, ep: True)
    rec.start(env)
    traces: list = []
    while sum(len(t.frames) for t in traces) < n_frames:
        obs = env.obs
        pa, ea = env.rule_actions()
        rec.record(env, obs, pa, ea, env.step(pa, ea))
        traces += rec.pop_finished()
    return traces


def trim(traces: list, n_frames: int) -> list:
    """The traces with the last one cut so that they hold exactly n_frames frames."""
    import dataclasses

    out, left = [], n_frames
    for t in traces:
        if left <= 0:
            break
        out.append(dataclasses.replace(t, frames=t.frames[:left]))
        left -= len(out[-1].frames)
    return out


def timed(work: Callable[[], int]) -> tuple[float, int]:
    start = time.perf_counter()
    n = work()
    return time.perf_counter() - start, n


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer frames and repeats (smoke check)")
    p.add_argument("--json", metavar="PATH", help="write the figures to PATH as JSON")
    p.add_argument("--repeats", type=int, default=None, help="timed repeats per benchmark")
    p.add_argument("--frames", type=int, default=None, help="frames per repeat")
    p.add_argument("--seed", type=int, default=0, help="seed of the recorded episodes")
    return p.parse_args(argv)


def report(data: dict[str, Any]) -> str:
    m = data["machine"]
    gl = data["gl"]
    lines = [
        "## crs_mujoco offscreen render throughput",
        "",
        f"machine: {m['cpu_count']} CPUs ({m['cpus_usable']} usable), {m['cpu_model']}; "
        f"load average at start {', '.join(f'{x:.2f}' for x in m['loadavg_start'] or [])}, "
        f"at end {', '.join(f'{x:.2f}' for x in m.get('loadavg_end') or [])}",
        f"python {m['python']}, numpy {m['numpy']}, mujoco {m['mujoco']}, imageio-ffmpeg "
        f"{m['imageio_ffmpeg']} (ffmpeg {m['ffmpeg']}); crs_mujoco at {m['git']}",
        f"GL: MUJOCO_GL={data['gl_backend']}, {gl.get('renderer', gl.get('error'))} "
        f"({gl.get('version', '')}); LP_NUM_THREADS={m['LP_NUM_THREADS']}",
        f"mode: {'quick' if data['quick'] else 'full'}; {data['frames']} frames of "
        f"{data['episodes']} episodes per repeat, {WIDTH} x {HEIGHT}, trail {TRAIL}; median "
        f"of {data['repeats']} interleaved repeats",
        "",
        "| benchmark | frames x repeats | frames/s (median) | min - max | ms / frame |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in data["results"].values():
        med = r["median_fps"]
        lines.append(
            f"| {r['name']} | {r['frames']} x {len(r['fps'])} | {med:.1f} | "
            f"{min(r['fps']):.1f} - {max(r['fps']):.1f} | {1e3 / med:.1f} |"
        )
    lines += ["", f"video: {data['video_kb_per_frame']:.1f} kB per frame at {FPS} fps", ""]
    if data["quick"]:
        lines += ["quick mode: a smoke check only; judge the target on a full run", ""]
    lines += ["| target | measured | result |", "|---|---|---|"]
    for t in data["targets"]:
        lines.append(f"| {t['target']} | {t['measured']} | {t['result']} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Run the benchmarks, print the report and return the figures as a dict."""
    args = parse_args(argv)
    set_gl()
    from crs_mujoco.record.video import TraceRenderer, render_trace, render_video, write_video

    repeats = args.repeats or (QUICK_REPEATS if args.quick else FULL_REPEATS)
    n_frames = args.frames or (QUICK_FRAMES if args.quick else FULL_FRAMES)
    print("machine:", flush=True)
    machine = machine_info()
    for k, v in machine.items():
        print(f"  {k}: {v}", flush=True)
    traces = trim(record_traces(n_frames, args.seed), n_frames)
    config = traces[0].config
    renderer = TraceRenderer(config, WIDTH, HEIGHT, TRAIL)
    gl = gl_strings(renderer)
    from crs_mujoco.record.gl import select_gl_backend

    backend = select_gl_backend()
    print(f"GL: {backend}, {gl}", flush=True)

    no_msaa = TraceRenderer(config, WIDTH, HEIGHT, TRAIL, samples=0)

    def render_all(overlays: bool, r=renderer) -> Callable[[], int]:
        def work() -> int:
            n = 0
            for t in traces:
                for _ in render_trace(t, r, overlays=overlays):
                    n += 1
            return n

        return work

    # Warm-up (llvmpipe compiles its shaders on first use), and the input of the encoder.
    rendered = [f for t in traces for f in render_trace(t, renderer)]
    render_all(False)()
    render_all(True, no_msaa)()
    tmp = Path(tempfile.mkdtemp(prefix="render_bench_"))

    def encode() -> int:
        return write_video(tmp / "encode.mp4", iter(rendered), fps=FPS)

    def end_to_end() -> int:
        return render_video(traces, tmp / "video.mp4", FPS, WIDTH, HEIGHT, TRAIL, hold_frames=0)[
            "frames"
        ]

    benches = {
        "render_overlays": (
            f"TraceRenderer.render, {WIDTH} x {HEIGHT}, overlays",
            render_all(True),
        ),
        "render_plain": (
            f"TraceRenderer.render, {WIDTH} x {HEIGHT}, no overlays",
            render_all(False),
        ),
        "render_no_msaa": (
            f"TraceRenderer.render, {WIDTH} x {HEIGHT}, overlays, samples=0 (no anti-aliasing)",
            render_all(True, no_msaa),
        ),
        "encode": ("write_video (libx264, yuv420p), frames in memory", encode),
        "render_video": ("render_video: render with overlays + encode", end_to_end),
    }
    results: dict[str, Any] = {
        k: {"name": name, "frames": n_frames, "seconds": [], "fps": []}
        for k, (name, _) in benches.items()
    }
    try:
        for r in range(repeats):
            for key, (_, work) in benches.items():
                seconds, n = timed(work)
                if n != n_frames:
                    raise RuntimeError(f"{key} handled {n} frames, expected {n_frames}")
                results[key]["seconds"].append(seconds)
                results[key]["fps"].append(n / seconds)
            print(
                f"repeat {r + 1}/{repeats}: "
                + ", ".join(f"{k} {v['fps'][-1]:.1f}" for k, v in results.items()),
                flush=True,
            )
        video_kb = (tmp / "video.mp4").stat().st_size / 1024 / n_frames
    finally:
        renderer.close()
        no_msaa.close()
        for f in tmp.iterdir():
            f.unlink()
        tmp.rmdir()
    for v in results.values():
        v["median_fps"] = statistics.median(v["fps"])
    fps = results["render_overlays"]["median_fps"]
    targets = [
        {
            "target": f"render at {WIDTH} x {HEIGHT} with overlays >= {TARGET_FPS:.0f} frames/s",
            "measured": f"{fps:.1f} frames/s",
            "result": verdict(fps >= TARGET_FPS),
        },
        {
            "target": "(info) render without overlays",
            "measured": f"{results['render_plain']['median_fps']:.1f} frames/s",
            "result": "-",
        },
        {
            "target": "(info) render with overlays, samples=0",
            "measured": f"{results['render_no_msaa']['median_fps']:.1f} frames/s",
            "result": "-",
        },
        {
            "target": "(info) render_video, render + encode",
            "measured": f"{results['render_video']['median_fps']:.1f} frames/s",
            "result": "-",
        },
    ]
    machine["loadavg_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    data = {
        "machine": machine,
        "gl_backend": backend,
        "gl": gl,
        "quick": args.quick,
        "repeats": repeats,
        "frames": n_frames,
        "episodes": len(traces),
        "results": results,
        "video_kb_per_frame": video_kb,
        "targets": targets,
    }
    print(report(data), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(data, indent=2, default=str))
    return data


if __name__ == "__main__":
    main()
