"""Batches of thousands: `BatchedPursuit` at 4,096, 16,384 and 65,536 envs, and whether one
MuJoCo model or several models of a bounded size step faster. Part of `env_throughput.py`
(its `--scale` section; `--scale-only` runs this alone).

1. Sizes. In a fresh subprocess per (dynamics, size), so that each memory figure is its
   own: build `BatchedPursuit(config, n)` with the default split
   (`sim.dynamics.ENVS_PER_MODEL`), reset, warm up, time `steps` steps of uniform random
   moves `repeats` times (CPU seconds of the process, which a loaded machine disturbs
   less than wall time); VmRSS and VmHWM after the steps (/proc/self/status), the
   models, and the arena MuJoCo reserved (the sum of `narena`: virtual until touched).
   The grid config is `EnvConfig()`, the physical one `EnvConfig(dynamics="physical",
   boundary="wall")`.
2. Layouts. In one process, side by side (repeat r of every layout before repeat r + 1
   of any): 4,096 envs of each dynamics split into models of `LAYOUTS` envs, the largest
   being one model of all 4,096; build seconds, CPU env-steps/s, reserved arena.

Run:  .venv/bin/python benchmarks/env_throughput.py --scale-only [--quick] [--json PATH]
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any

SIZES = (4096, 16384, 65536)
"""num_envs of the size probes."""
LAYOUT_ENVS = 4096
LAYOUTS = {"grid": (256, 1024, 4096), "physical": (128, 256, 1024, 4096)}
"""envs_per_model of the layout comparison, per dynamics (4096: one model)."""
STEPS = {"grid": 40, "physical": 6}
"""Timed steps per repeat at 4,096 envs (scaled down for larger batches, at least 3)."""
REPEATS = 3
QUICK_SIZES = (4096,)


def config(dynamics: str):
    from crs_mujoco import EnvConfig

    if dynamics == "grid":
        return EnvConfig()
    return EnvConfig(dynamics="physical", boundary="wall")


def _status_mb() -> dict[str, float]:
    out: dict[str, float] = {}
    with open("/proc/self/status") as f:
        for line in f:
            key, _, value = line.partition(":")
            if key in ("VmRSS", "VmHWM"):
                out[key] = int(value.split()[0]) / 1024.0
    return out


class Batch:
    """A built batch with pre-drawn random moves; `run()` times `steps` steps."""

    def __init__(self, dynamics: str, num_envs: int, steps: int, envs_per_model=None) -> None:
        import numpy as np

        from crs_mujoco import BatchedPursuit
        from crs_mujoco.game.moves import N_EVADER_MOVES, N_PURSUER_MOVES

        cfg = config(dynamics)
        began = time.perf_counter()
        self.env = BatchedPursuit(cfg, num_envs, envs_per_model=envs_per_model)
        self.build_s = time.perf_counter() - began
        self.env.reset(seed=0)
        rng = np.random.default_rng(0)
        self.moves = [
            (
                rng.integers(0, N_PURSUER_MOVES, (num_envs, cfg.n_pursuers)),
                rng.integers(0, N_EVADER_MOVES, (num_envs, cfg.n_evaders)),
            )
            for _ in range(4)
        ]
        self.num_envs, self.steps = num_envs, steps
        self.rates: list[float] = []
        models = self.env.dynamics.mj_models()
        self.models = len(models)
        self.arena_mb = sum(m.narena for m, _ in models) / 2**20

    def run(self) -> float:
        step, moves = self.env.step, self.moves
        began = time.process_time()
        for s in range(self.steps):
            step(*moves[s % 4])
        rate = self.num_envs * self.steps / (time.process_time() - began)
        self.rates.append(rate)
        return rate


def size_probe(dynamics: str, num_envs: int, repeats: int) -> dict[str, Any]:
    """(In a fresh process) build, reset, warm up and time one batch; its memory."""
    steps = max(3, STEPS[dynamics] * LAYOUT_ENVS // num_envs)
    batch = Batch(dynamics, num_envs, steps)
    after_build = _status_mb()
    for s in range(2):
        batch.env.step(*batch.moves[s])
    for _ in range(repeats):
        batch.run()
    return {
        "dynamics": dynamics,
        "num_envs": num_envs,
        "steps": steps,
        "build_s": batch.build_s,
        "env_steps_per_s": batch.rates,
        "median_env_steps_per_s": statistics.median(batch.rates),
        "models": batch.models,
        "arena_reserved_mb": batch.arena_mb,
        "after_build": after_build,
        "after_steps": _status_mb(),
    }


def run_size_probe(script: str, dynamics: str, num_envs: int, repeats: int) -> dict[str, Any]:
    """`size_probe` in a subprocess of `script` (`--scale-probe DYNAMICS:N:REPEATS`)."""
    cmd = [sys.executable, script, "--scale-probe", f"{dynamics}:{num_envs}:{repeats}"]
    env = dict(os.environ, OMP_NUM_THREADS=os.environ.get("OMP_NUM_THREADS", "1"))
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800, env=env)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return {"dynamics": dynamics, "num_envs": num_envs, "error": f"{type(exc).__name__}: {exc}"}
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        tail = " | ".join((proc.stderr or proc.stdout).strip().splitlines()[-3:])
        return {"dynamics": dynamics, "num_envs": num_envs, "error": f"exit {proc.returncode}: {tail}"}
    return json.loads(lines[-1])


def layouts(repeats: int, quick: bool) -> list[dict[str, Any]]:
    """One model against several, side by side in this process (interleaved repeats)."""
    out = []
    for dynamics, sizes in LAYOUTS.items():
        if quick:
            sizes = sizes[:2]
        print(f"building {len(sizes)} layouts of {LAYOUT_ENVS} {dynamics} envs ...", flush=True)
        batches = [Batch(dynamics, LAYOUT_ENVS, STEPS[dynamics], per) for per in sizes]
        for batch in batches:
            batch.env.step(*batch.moves[0])
        for r in range(repeats):
            for per, batch in zip(sizes, batches):
                rate = batch.run()
                print(f"  repeat {r + 1}/{repeats} {dynamics}, {per} envs a model: {rate:,.0f}", flush=True)
        for per, batch in zip(sizes, batches):
            out.append(
                {
                    "dynamics": dynamics,
                    "num_envs": LAYOUT_ENVS,
                    "envs_per_model": per,
                    "models": batch.models,
                    "build_s": batch.build_s,
                    "env_steps_per_s": batch.rates,
                    "median_env_steps_per_s": statistics.median(batch.rates),
                    "arena_reserved_mb": batch.arena_mb,
                }
            )
        del batches
    return out


def run(script: str, quick: bool, repeats: int | None = None) -> dict[str, Any]:
    """Both parts: the size probes (subprocesses of `script`) and the layouts."""
    from crs_mujoco.sim.dynamics import ENVS_PER_MODEL

    repeats = repeats or (1 if quick else REPEATS)
    sizes = []
    for dynamics in ("grid", "physical"):
        for n in QUICK_SIZES if quick else SIZES:
            print(f"size probe: {n} {dynamics} envs (subprocess) ...", flush=True)
            sizes.append(run_size_probe(script, dynamics, n, repeats))
            print(f"  {sizes[-1]}", flush=True)
    return {
        "envs_per_model": dict(ENVS_PER_MODEL),
        "sizes": sizes,
        "layouts": layouts(repeats, quick),
    }


def report(scale: dict[str, Any]) -> list[str]:
    """The scale section of the report, as markdown lines."""
    per_model = ", ".join(f"{k} {v}" for k, v in scale["envs_per_model"].items())
    lines = [
        "",
        f"### Batches of thousands (default envs a model: {per_model})",
        "",
        "| dynamics | envs | models | build s | env-steps/s (median, CPU time) | VmRSS MB | peak VmHWM MB | arena reserved MB |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for s in scale["sizes"]:
        if "error" in s:
            lines.append(f"| {s['dynamics']} | {s['num_envs']} | FAILED: {s['error']} ||||||")
            continue
        lines.append(
            f"| {s['dynamics']} | {s['num_envs']:,} | {s['models']} | {s['build_s']:.1f} | "
            f"{s['median_env_steps_per_s']:,.0f} | {s['after_steps']['VmRSS']:,.0f} | "
            f"{s['after_steps']['VmHWM']:,.0f} | {s['arena_reserved_mb']:,.0f} |"
        )
    lines += [
        "",
        f"### One model or several ({LAYOUT_ENVS} envs, side by side)",
        "",
        "| dynamics | envs a model | models | build s | env-steps/s (median, CPU time) | min - max | arena reserved MB |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in scale["layouts"]:
        lines.append(
            f"| {r['dynamics']} | {r['envs_per_model']:,} | {r['models']} | {r['build_s']:.1f} | "
            f"{r['median_env_steps_per_s']:,.0f} | {min(r['env_steps_per_s']):,.0f} - "
            f"{max(r['env_steps_per_s']):,.0f} | {r['arena_reserved_mb']:,.0f} |"
        )
    return lines


def parse_probe(text: str) -> tuple[str, int, int]:
    dynamics, n, repeats = text.split(":")
    return dynamics, int(n), int(repeats)
