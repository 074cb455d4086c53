"""Environment throughput and memory of crs_mujoco, side by side with PettingZoo SISL pursuit.

Measured in one run, so that the figures share the machine's state (a shared 2-core
machine drifts from minute to minute):

1. `BatchedPursuit(EnvConfig(), n)` at n = 1, 64 and 1024 envs, random moves
   (uniform over all moves, pre-generated outside the timed loop), MuJoCo in the loop.
2. `PursuitEnv(EnvConfig())`, the PettingZoo `ParallelEnv` over one env, uniform random
   moves, reset whenever `env.agents` is empty.
3. The peer, PettingZoo SISL `pursuit_v6.parallel_env` (PettingZoo 1.28 retired
   `pursuit_v5`) on a 100 x 100 grid with 2 pursuers and 1 evader, uniform random moves,
   reset whenever `env.agents` is empty.
4. The same at 1024 envs over a lossy channel (`CHANNEL`: uniform delays, 30% loss,
   reports kept 3 steps), beside the paper's.
5. The physical mode (docs/rules.md: Physical mode): `BatchedPursuit` at 1024 envs of
   `EnvConfig(dynamics="physical", boundary="wall")` (10 substeps a control step, the
   default), without obstacles and with `obstacles="random:4"` (4 boxes an arena, line
   of sight cast every step), uniform random moves; and the seconds MuJoCo's `mj_step`
   took in those steps (MuJoCo's own timer): its floor, the rate the physical mode
   would reach with everything but MuJoCo's step free.
6. The physics peer, VMAS `simple_tag` (2 adversaries, 1 good agent, 2 landmarks, 1024
   envs, CPU, one torch thread, uniform random continuous actions; `physics_peer.py`).
7. Memory of a fresh subprocess that builds `BatchedPursuit(EnvConfig(tau=10), 1024)`,
   resets it and runs 200 steps (VmRSS and peak VmHWM from /proc/self/status), and the
   same for the physical mode with `random:4` obstacles.
8. Batches of thousands (`env_scale.py`): 4,096, 16,384 and 65,536 envs of both
   dynamics (env-steps/s and memory, a subprocess each), and 4,096 envs in one MuJoCo
   model against models of a bounded size, side by side. `--no-scale` skips it,
   `--scale-only` runs it alone.

Each timed benchmark is warmed up, then timed over a fixed number of steps; the
repeats are interleaved (repeat r of every benchmark runs before repeat r + 1 of any),
and the median is reported. env-steps/s = num_envs * steps / seconds.

Run:  MUJOCO_GL=egl .venv/bin/python benchmarks/env_throughput.py [--quick] [--json PATH]
      [--no-scale | --scale-only]
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import env_scale  # noqa: E402
from bench_common import base_machine_info, emit, fmt_rate, profile_top, set_gl, verdict  # noqa: E402
from physics_peer import make_vmas  # noqa: E402

BATCHED_SIZES = (1, 64, 1024)
"""num_envs of the BatchedPursuit benchmarks."""
FULL_STEPS = {
    "batched_1": 4000,
    "batched_64": 4000,
    "batched_1024": 500,
    "channel_1024": 500,
    "pursuit_env": 8000,
    "sisl": 8000,
    "physical_1024": 40,
    "physical_obstacles_1024": 40,
    "vmas_1024": 200,
}
"""Timed steps per repeat (about 3 s each on a 2-core machine)."""
FULL_REPEATS = 5
QUICK_DIVISOR = 10
QUICK_REPEATS = 2
WARMUP_MIN_STEPS = 150
"""Fewest warm-up steps: one episode (EnvConfig().max_steps, SISL's max_cycles)."""
PROFILE_STEPS = 300
"""Steps of BatchedPursuit(1024) under cProfile with --profile (a third of it with --quick)."""

TARGET_BATCHED_1024 = 300_000.0
"""env-steps/s BatchedPursuit must reach at 1024 envs (about 100x SISL)."""
TARGET_PURSUIT_ENV_RATIO = 3.0
"""PursuitEnv (with its per-agent infos) must step at least this many times as fast as
SISL, measured side by side in one run."""
TARGET_MEMORY_MB = 200.0
"""Resident set size allowed for 1024 envs with tau <= 10."""
TARGET_PHYSICAL_RATIO = 1.0
"""The physical mode at 1024 envs, with and without obstacles, must step at least as
fast as VMAS simple_tag at 1024 envs, measured side by side in one run."""
PHYSICAL = {"physical_1024": {}, "physical_obstacles_1024": {"obstacles": "random:4"}}
CHANNEL = {"tau_dist": "uniform", "packet_loss": 0.3, "max_report_age": 3}
"""The channel benchmark's EnvConfig knobs (docs/rules.md: Communication channel): two
uniforms drawn per link and step, the reports kept in the state."""
"""The physical-mode benchmarks: EnvConfig knobs on top of dynamics='physical' and walls."""

MEMORY_PROBE_ENVS = 1024
MEMORY_PROBE_TAU = 10
MEMORY_PROBE_STEPS = 200

SISL_KWARGS = {
    "x_size": 100,
    "y_size": 100,
    "n_pursuers": 2,
    "n_evaders": 1,
    "max_cycles": 150,
    "render_mode": None,
}
"""pursuit_v6.parallel_env arguments: the CRS defaults (100 x 100 arena, 2 v 1, 150 steps);
the rest (obs_range=7, n_catch=2, surround=True, ...) are SISL's defaults."""


# -- helpers --------------------------------------------------------------------------
def proc_status_mb() -> dict[str, float]:
    """VmRSS and VmHWM of this process in MB (MiB), from /proc/self/status."""
    out: dict[str, float] = {}
    try:
        with open("/proc/self/status") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key in ("VmRSS", "VmHWM"):
                    out[key] = int(value.split()[0]) / 1024.0  # kB -> MB
    except OSError:
        pass
    return out


def machine_info() -> dict[str, Any]:
    info = base_machine_info()
    info["pettingzoo"] = None
    try:
        import pettingzoo

        info["pettingzoo"] = pettingzoo.__version__
    except ImportError:
        pass
    return info


@dataclass
class Bench:
    """One timed benchmark: `run()` advances `steps` steps and returns the seconds taken."""

    key: str
    name: str
    num_envs: int
    steps: int
    run: Callable[[], float]
    warmup: Callable[[], Any]
    build_s: float | None = None
    seconds: list[float] = field(default_factory=list)
    mujoco_s: list[float] = field(default_factory=list)
    """Per repeat, the seconds spent in `mj_step` (physical benches: MuJoCo's timer)."""
    mujoco_timer: Callable[[], float] | None = None
    """The seconds `mj_step` took since the last call (physical benches)."""

    def rates(self) -> list[float]:
        return [self.num_envs * self.steps / s for s in self.seconds]

    def summary(self) -> dict[str, Any]:
        rates = self.rates()
        return {
            "name": self.name,
            "num_envs": self.num_envs,
            "steps": self.steps,
            "repeats": len(self.seconds),
            "build_s": self.build_s,
            "seconds": self.seconds,
            "env_steps_per_s": rates,
            "median_env_steps_per_s": statistics.median(rates) if rates else None,
            "mujoco_s": self.mujoco_s or None,
        }


# -- benchmarks -----------------------------------------------------------------------
def physical_config(key: str):
    from crs_mujoco import EnvConfig

    return EnvConfig(dynamics="physical", boundary="wall", **PHYSICAL[key])


def make_batched(
    num_envs: int,
    steps: int,
    warmup_steps: int,
    seed: int,
    physical: str | None = None,
    channel: bool = False,
) -> Bench:
    """BatchedPursuit of EnvConfig(), with `physical` (a key of PHYSICAL) of that
    physical-mode config, or with `channel` of EnvConfig(**CHANNEL)."""
    import numpy as np

    from crs_mujoco import BatchedPursuit, EnvConfig
    from crs_mujoco.game.moves import N_EVADER_MOVES, N_PURSUER_MOVES

    if channel:
        cfg = EnvConfig(**CHANNEL)
    else:
        cfg = EnvConfig() if physical is None else physical_config(physical)
    t0 = time.perf_counter()
    env = BatchedPursuit(cfg, num_envs)
    build_s = time.perf_counter() - t0
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    n = max(steps, warmup_steps)
    pa = rng.integers(0, N_PURSUER_MOVES, (n, num_envs, cfg.n_pursuers), dtype=np.int64)
    ea = rng.integers(0, N_EVADER_MOVES, (n, num_envs, cfg.n_evaders), dtype=np.int64)

    def advance(count: int) -> float:
        step = env.step
        t = time.perf_counter()
        for s in range(count):
            step(pa[s], ea[s])
        return time.perf_counter() - t

    what = "" if physical is None else f", physical, obstacles={cfg.obstacles}"
    if channel:
        what = ", channel: " + ", ".join(f"{k}={v}" for k, v in CHANNEL.items())
    return Bench(
        key="channel_1024" if channel else (physical or f"batched_{num_envs}"),
        name=f"BatchedPursuit ({num_envs} env{'s' if num_envs > 1 else ''}{what})",
        num_envs=num_envs,
        steps=steps,
        run=lambda: advance(steps),
        warmup=lambda: advance(warmup_steps),
        build_s=build_s,
        mujoco_timer=None if physical is None else _step_timer(env.dynamics.mj_models()),
    )


def _step_timer(models) -> Callable[[], float]:
    """A function that returns the seconds MuJoCo's `mj_step` took on the datas of
    `models` ((model, data) pairs) since its last call (MuJoCo's mjTIMER_STEP)."""
    import mujoco

    timers = [data.timer[mujoco.mjtTimer.mjTIMER_STEP] for _, data in models]

    def seconds() -> float:
        spent = sum(float(timer.duration) for timer in timers)
        for timer in timers:
            timer.duration = 0.0
            timer.number = 0
        return spent

    return seconds


def _parallel_loop(env, steps: int, warmup_steps: int, seed: int, reset_seed: int):
    """(run, warmup) for a PettingZoo ParallelEnv with uniform random moves, pre-generated."""
    import numpy as np

    agents = list(env.possible_agents)
    sizes = np.array([env.action_space(a).n for a in agents])
    rng = np.random.default_rng(seed)
    n = max(steps, warmup_steps)
    actions = (rng.random((n, len(agents))) * sizes).astype(np.int64).tolist()
    index = {a: j for j, a in enumerate(agents)}
    env.reset(seed=reset_seed)

    def advance(count: int) -> float:
        t = time.perf_counter()
        for s in range(count):
            row = actions[s]
            env.step({a: row[index[a]] for a in env.agents})
            if not env.agents:
                env.reset()
        return time.perf_counter() - t

    return (lambda: advance(steps)), (lambda: advance(warmup_steps))


def make_pursuit_env(steps: int, warmup_steps: int, seed: int) -> Bench:
    from crs_mujoco import EnvConfig, PursuitEnv

    t0 = time.perf_counter()
    env = PursuitEnv(EnvConfig())
    build_s = time.perf_counter() - t0
    run, warmup = _parallel_loop(env, steps, warmup_steps, seed, reset_seed=seed)
    return Bench("pursuit_env", "PursuitEnv (PettingZoo, 1 env)", 1, steps, run, warmup, build_s)


def make_sisl(steps: int, warmup_steps: int, seed: int) -> Bench:
    """The peer; raises ImportError (or whatever SISL raises) when it cannot be built."""
    from pettingzoo.sisl import pursuit_v6 as pursuit

    t0 = time.perf_counter()
    env = pursuit.parallel_env(**SISL_KWARGS)
    build_s = time.perf_counter() - t0
    run, warmup = _parallel_loop(env, steps, warmup_steps, seed, reset_seed=seed)
    return Bench("sisl", "SISL pursuit_v6 (peer, 1 env)", 1, steps, run, warmup, build_s)


def make_vmas_bench(steps: int, warmup_steps: int, seed: int) -> Bench:
    peer = make_vmas(1024, steps, warmup_steps, seed)
    name = f"VMAS {peer['version']} simple_tag (peer, 1024 envs, 1 thread)"
    return Bench("vmas_1024", name, 1024, steps, peer["run"], peer["warmup"], peer["build_s"])


# -- memory ---------------------------------------------------------------------------
def memory_probe(physical: str | None = None) -> dict[str, Any]:
    """Run in a fresh process: build 1024 envs (tau=10, or the physical config of
    `physical`), reset, 200 steps (50 physical); RSS figures in MB."""
    set_gl()
    out: dict[str, Any] = {"start": proc_status_mb()}
    import dataclasses

    import numpy as np

    from crs_mujoco import BatchedPursuit, EnvConfig
    from crs_mujoco.game.moves import N_EVADER_MOVES, N_PURSUER_MOVES

    out["after_import"] = proc_status_mb()
    cfg = EnvConfig(tau=MEMORY_PROBE_TAU)
    steps = MEMORY_PROBE_STEPS
    if physical is not None:
        cfg = dataclasses.replace(physical_config(physical), tau=MEMORY_PROBE_TAU)
        steps = MEMORY_PROBE_STEPS // 4
    t0 = time.perf_counter()
    env = BatchedPursuit(cfg, MEMORY_PROBE_ENVS)
    out["build_s"] = time.perf_counter() - t0
    out["after_build"] = proc_status_mb()
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    shape_p = (MEMORY_PROBE_ENVS, cfg.n_pursuers)
    shape_e = (MEMORY_PROBE_ENVS, cfg.n_evaders)
    for _ in range(steps):
        env.step(
            rng.integers(0, N_PURSUER_MOVES, shape_p), rng.integers(0, N_EVADER_MOVES, shape_e)
        )
    out["after_steps"] = proc_status_mb()
    out.update(num_envs=MEMORY_PROBE_ENVS, tau=MEMORY_PROBE_TAU, steps=steps, physical=physical)
    return out


def run_memory_probe(physical: str | None = None) -> dict[str, Any]:
    """The memory probe in a subprocess, so that this process's allocations don't count."""
    cmd = [sys.executable, os.path.abspath(__file__), "--memory-probe", physical or "grid"]
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    try:
        proc = subprocess.run(
            cmd, capture_output=True, text=True, timeout=600, env=env, check=False
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return {"error": f"{type(exc).__name__}: {exc}"}
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-5:]
        return {"error": f"memory probe exited {proc.returncode}: " + " | ".join(tail)}
    return json.loads(lines[-1])


# -- report ---------------------------------------------------------------------------
def evaluate(results: dict[str, Any], memory: dict[str, Any]) -> list[dict[str, Any]]:
    """The targets, each with its measured value and PASS / FAIL / SKIP."""
    med = {k: v["median_env_steps_per_s"] for k, v in results.items()}
    sisl = med.get("sisl")
    b1024 = med.get("batched_1024")
    penv = med.get("pursuit_env")
    targets = []
    ratio = f" ({b1024 / sisl:.0f}x SISL)" if sisl and b1024 else ""
    targets.append(
        {
            "target": f"BatchedPursuit at 1024 envs >= {TARGET_BATCHED_1024:,.0f} env-steps/s (about 100x SISL)",
            "measured": f"{fmt_rate(b1024)} env-steps/s{ratio}",
            "result": verdict(None if b1024 is None else b1024 >= TARGET_BATCHED_1024),
        }
    )
    channel = med.get("channel_1024")
    if channel and b1024:
        targets.append(
            {
                "target": "(info) BatchedPursuit at 1024 envs over the lossy channel, against the paper's",
                "measured": f"{fmt_rate(channel)} env-steps/s ({channel / b1024:.2f}x)",
                "result": "info",
            }
        )
    targets.append(
        {
            "target": f"PursuitEnv >= {TARGET_PURSUIT_ENV_RATIO:g}x SISL (side by side)",
            "measured": (
                f"{fmt_rate(penv)} vs {fmt_rate(sisl)} env-steps/s ({penv / sisl:.2f}x)"
                if sisl and penv
                else "SISL not measured"
            ),
            "result": verdict(
                None if not (sisl and penv) else penv >= TARGET_PURSUIT_ENV_RATIO * sisl
            ),
        }
    )
    rss = memory.get("after_steps", {}).get("VmRSS")
    hwm = memory.get("after_steps", {}).get("VmHWM")
    targets.append(
        {
            "target": f"RSS <= {TARGET_MEMORY_MB:.0f} MB for 1024 envs, tau=10 (VmRSS after reset + 200 steps)",
            "measured": "n/a" if rss is None else f"{rss:.0f} MB",
            "result": verdict(None if rss is None else rss <= TARGET_MEMORY_MB),
        }
    )
    targets.append(
        {
            "target": f"(info) peak RSS <= {TARGET_MEMORY_MB:.0f} MB (VmHWM, includes the model compile)",
            "measured": "n/a" if hwm is None else f"{hwm:.0f} MB",
            "result": verdict(None if hwm is None else hwm <= TARGET_MEMORY_MB),
        }
    )
    return targets


def evaluate_physical(results: dict[str, Any], memory: dict[str, Any] | None) -> list[dict]:
    """The physical mode's targets against VMAS (SKIP where either was not measured)."""
    med = {k: v["median_env_steps_per_s"] for k, v in results.items()}
    vmas = med.get("vmas_1024")
    out = []
    for key in PHYSICAL:
        rate = med.get(key)
        measured = (
            f"{fmt_rate(rate)} vs {fmt_rate(vmas)} env-steps/s ({rate / vmas:.2f}x)"
            if rate and vmas
            else "not measured"
        )
        out.append(
            {
                "target": f"{results[key]['name'] if key in results else key} >= "
                f"{TARGET_PHYSICAL_RATIO:g}x VMAS simple_tag (side by side)",
                "measured": measured,
                "result": verdict(
                    None if not (rate and vmas) else rate >= TARGET_PHYSICAL_RATIO * vmas
                ),
            }
        )
        spent = results.get(key, {}).get("mujoco_s")
        if spent and rate:
            r = results[key]
            floor = r["num_envs"] * r["steps"] / statistics.median(spent)
            share = statistics.median(m / t for m, t in zip(spent, r["seconds"]))
            out.append(
                {
                    "target": f"(info) {key}: MuJoCo's mj_step alone in those steps (its floor)",
                    "measured": f"{share:.0%} of the step; {fmt_rate(floor)} env-steps/s if "
                    f"the rest were free" + (f" ({floor / vmas:.2f}x VMAS)" if vmas else ""),
                    "result": "info",
                }
            )
    if memory and "after_steps" in memory:
        out.append(
            {
                "target": "(info) RSS of 1024 physical envs with random:4 obstacles",
                "measured": f"{memory['after_steps']['VmRSS']:.0f} MB (peak "
                f"{memory['after_steps']['VmHWM']:.0f} MB, build {memory['build_s']:.1f} s)",
                "result": "info",
            }
        )
    return out


def report(report_data: dict[str, Any]) -> str:
    m = report_data["machine"]
    lines = [
        "## crs_mujoco environment throughput",
        "",
        f"machine: {m['cpu_count']} CPUs ({m['cpus_usable']} usable), {m['cpu_model']}; "
        f"load average at start {', '.join(f'{x:.2f}' for x in m['loadavg_start'] or [])}, "
        f"at end {', '.join(f'{x:.2f}' for x in m.get('loadavg_end') or [])}",
        f"python {m['python']}, numpy {m['numpy']}, mujoco {m['mujoco']}, "
        f"pettingzoo {m['pettingzoo']}, MUJOCO_GL={m['MUJOCO_GL']}; crs_mujoco at {m['git']}",
        f"mode: {'quick' if report_data['quick'] else 'full'}; median of "
        f"{report_data['repeats']} interleaved repeats; random uniform moves",
        "",
    ]
    results = report_data["results"]
    sisl = results.get("sisl", {}).get("median_env_steps_per_s")
    lines += [
        "| benchmark | envs | steps x repeats | build s | env-steps/s (median) | min - max | ratio to SISL |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results.values():
        med = r["median_env_steps_per_s"]
        rates = r["env_steps_per_s"]
        ratio = f"{med / sisl:.2f}x" if sisl else "n/a"
        build = "" if r["build_s"] is None else f"{r['build_s']:.2f}"
        lines.append(
            f"| {r['name']} | {r['num_envs']} | {r['steps']} x {r['repeats']} | {build} | "
            f"{fmt_rate(med)} | {fmt_rate(min(rates))} - {fmt_rate(max(rates))} | {ratio} |"
        )
    if report_data.get("sisl_skipped"):
        lines += ["", f"SISL peer SKIPPED: {report_data['sisl_skipped']}"]
    if report_data.get("vmas_skipped"):
        lines += ["", f"VMAS peer SKIPPED: {report_data['vmas_skipped']}"]
    lines.append("")
    build_1024 = results.get("batched_1024", {}).get("build_s")
    if build_1024 is not None:
        lines.append(f"build time of the 1024-env model (EnvConfig()): {build_1024:.2f} s")
    mem = report_data["memory"]
    if "error" in mem:
        lines.append(f"memory probe not run or FAILED: {mem['error']}")
    else:
        lines.append(
            f"memory (fresh subprocess, {mem['num_envs']} envs, tau={mem['tau']}, reset + "
            f"{mem['steps']} steps): VmRSS {mem['after_steps']['VmRSS']:.0f} MB, peak VmHWM "
            f"{mem['after_steps']['VmHWM']:.0f} MB; after import {mem['after_import']['VmRSS']:.0f} MB, "
            f"after build {mem['after_build']['VmRSS']:.0f} MB; build {mem['build_s']:.2f} s"
        )
    lines += ["", "| target | measured | result |", "|---|---|---|"]
    if report_data["quick"]:
        lines.insert(-2, "quick mode: a smoke check only; judge the targets on a full run")
        lines.insert(-2, "")
    for t in report_data["targets"]:
        lines.append(f"| {t['target']} | {t['measured']} | {t['result']} |")
    if report_data.get("scale"):
        lines += env_scale.report(report_data["scale"])
    if report_data.get("profile"):
        lines += ["", "BatchedPursuit.step at 1024 envs, cProfile top 10 by own time:", "```"]
        lines += [report_data["profile"].rstrip(), "```"]
    if report_data.get("profile_pursuit_env"):
        lines += ["", "PursuitEnv.step (1 env), cProfile top 10 by own time:", "```"]
        lines += [report_data["profile_pursuit_env"].rstrip(), "```"]
    return "\n".join(lines)


def profile_pursuit_env(steps: int, seed: int) -> str:
    """cProfile of `steps` PursuitEnv(EnvConfig()) steps with random moves; top 10 by own time."""
    bench = make_pursuit_env(steps, warmup_steps=WARMUP_MIN_STEPS, seed=seed)
    bench.warmup()
    return profile_top(lambda: bench.run())


def profile_batched(steps: int, seed: int) -> str:
    """cProfile of `steps` BatchedPursuit(EnvConfig(), 1024) steps; top 10 by own time."""

    bench = make_batched(1024, steps, warmup_steps=WARMUP_MIN_STEPS, seed=seed)
    bench.warmup()
    return profile_top(lambda: bench.run())


# -- entry point ----------------------------------------------------------------------
def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer steps and repeats (smoke check)")
    p.add_argument("--json", metavar="PATH", help="write the figures to PATH as JSON")
    p.add_argument("--repeats", type=int, default=None, help="timed repeats per benchmark")
    p.add_argument("--seed", type=int, default=0, help="seed of the resets and random moves")
    p.add_argument("--no-sisl", action="store_true", help="skip the SISL peer")
    p.add_argument(
        "--profile",
        action="store_true",
        help="also cProfile BatchedPursuit.step at 1024 envs and PursuitEnv.step",
    )
    p.add_argument("--no-physical", action="store_true", help="skip the physical mode and VMAS")
    p.add_argument(
        "--physical-only",
        action="store_true",
        help="only the physical mode, its MuJoCo floors and VMAS (and their memory probe)",
    )
    p.add_argument("--no-scale", action="store_true", help="skip the batches of thousands")
    p.add_argument(
        "--scale-only",
        action="store_true",
        help="only the batches of thousands (env_scale.py: sizes and layouts)",
    )
    p.add_argument("--memory-probe", choices=["grid", *PHYSICAL], help=argparse.SUPPRESS)
    p.add_argument("--scale-probe", type=env_scale.parse_probe, help=argparse.SUPPRESS)
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Run the benchmarks, print the report and return the figures as a dict."""
    args = parse_args(argv)
    set_gl()
    if args.memory_probe:
        result = memory_probe(None if args.memory_probe == "grid" else args.memory_probe)
        print(json.dumps(result), flush=True)
        return result
    if args.scale_probe:
        result = env_scale.size_probe(*args.scale_probe)
        print(json.dumps(result), flush=True)
        return result
    if args.scale_only:
        machine = machine_info()
        data = {"machine": machine, "quick": args.quick}
        data["scale"] = env_scale.run(os.path.abspath(__file__), args.quick, args.repeats)
        machine["loadavg_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
        head = [
            "## crs_mujoco batches of thousands",
            "",
            f"machine: {machine['cpu_count']} CPUs, {machine['cpu_model']}; load average "
            f"{machine['loadavg_start']} at start, {machine['loadavg_end']} at end; "
            f"mujoco {machine['mujoco']}; crs_mujoco at {machine['git']}",
        ]
        return emit(data, "\n".join(head + env_scale.report(data["scale"])), args.json)

    quick = args.quick
    repeats = args.repeats or (QUICK_REPEATS if quick else FULL_REPEATS)
    steps = {k: max(1, v // QUICK_DIVISOR) if quick else v for k, v in FULL_STEPS.items()}

    def warm(key: str) -> int:
        # At least one episode length, so that the timed steps see the steady-state rate
        # of episode ends and resets (the first max_steps steps after a reset see fewer).
        return max(WARMUP_MIN_STEPS, steps[key] // 10)

    print("machine:", flush=True)
    machine = machine_info()
    for k, v in machine.items():
        print(f"  {k}: {v}", flush=True)

    benches: list[Bench] = []
    for n in () if args.physical_only else BATCHED_SIZES:
        key = f"batched_{n}"
        print(f"building BatchedPursuit({n}) ...", flush=True)
        benches.append(make_batched(n, steps[key], warm(key), args.seed))
    if not args.physical_only:
        print("building BatchedPursuit(1024, channel) ...", flush=True)
        benches.append(
            make_batched(1024, steps["channel_1024"], warm("channel_1024"), args.seed, channel=True)
        )
    sisl_skipped = None
    if not args.physical_only:
        print("building PursuitEnv ...", flush=True)
        benches.append(make_pursuit_env(steps["pursuit_env"], warm("pursuit_env"), args.seed))
    if args.no_sisl or args.physical_only:
        sisl_skipped = "--no-sisl given" if args.no_sisl else "--physical-only given"
    else:
        print("building SISL pursuit_v6 ...", flush=True)
        try:
            benches.append(make_sisl(steps["sisl"], warm("sisl"), args.seed))
        except Exception as exc:  # ImportError (pygame, pymunk missing) or a build failure
            sisl_skipped = (
                f"{type(exc).__name__}: {exc} (install it with "
                f'`pip install "pettingzoo[sisl]"`, the `bench` extra)'
            )
            print(f"SISL peer SKIPPED: {sisl_skipped}", flush=True)

    vmas_skipped = None
    if args.no_physical:
        vmas_skipped = "--no-physical given"
    else:
        for key in PHYSICAL:
            print(f"building BatchedPursuit(1024, {key}) ...", flush=True)
            benches.append(make_batched(1024, steps[key], warm(key) // 10, args.seed, key))
        print("building VMAS simple_tag ...", flush=True)
        try:
            benches.append(make_vmas_bench(steps["vmas_1024"], warm("vmas_1024"), args.seed))
        except ImportError as exc:
            vmas_skipped = f'{exc} (install it with `pip install -e ".[bench]"`)'
            print(f"VMAS peer SKIPPED: {vmas_skipped}", flush=True)

    for b in benches:
        b.warmup()
    for r in range(repeats):
        for b in benches:
            if b.mujoco_timer:
                b.mujoco_timer()
            b.seconds.append(b.run())
            if b.mujoco_timer:
                b.mujoco_s.append(b.mujoco_timer())
            rate = b.num_envs * b.steps / b.seconds[-1]
            print(f"  repeat {r + 1}/{repeats} {b.name}: {rate:,.0f} env-steps/s", flush=True)
    results = {b.key: b.summary() for b in benches}
    del benches  # free the 1024-env model before the probe and the profile

    memory = {"error": "--physical-only given"}
    if not args.physical_only:
        print("memory probe (subprocess) ...", flush=True)
        memory = run_memory_probe()
    memory_physical = None
    if not args.no_physical:
        print("memory probe, physical mode with obstacles (subprocess) ...", flush=True)
        memory_physical = run_memory_probe("physical_obstacles_1024")

    scale = None
    if not args.no_scale:
        scale = env_scale.run(os.path.abspath(__file__), quick, None)

    profile = profile_env = None
    if args.profile:
        print("profiling BatchedPursuit.step at 1024 envs ...", flush=True)
        profile = profile_batched(PROFILE_STEPS // (3 if quick else 1), args.seed)
        print("profiling PursuitEnv.step ...", flush=True)
        profile_env = profile_pursuit_env(steps["pursuit_env"], args.seed)

    machine["loadavg_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    data: dict[str, Any] = {
        "machine": machine,
        "quick": quick,
        "repeats": repeats,
        "seed": args.seed,
        "sisl_kwargs": SISL_KWARGS,
        "sisl_skipped": sisl_skipped,
        "results": results,
        "build_s_1024": results.get("batched_1024", {}).get("build_s"),
        "memory": memory,
        "memory_physical": memory_physical,
        "vmas_skipped": vmas_skipped,
        "profile": profile,
        "profile_pursuit_env": profile_env,
        "main_process_mb": proc_status_mb(),
        "scale": scale,
    }
    grid_targets = [] if args.physical_only else evaluate(results, memory)
    data["targets"] = grid_targets + evaluate_physical(results, memory_physical)
    return emit(data, report(data), args.json)


if __name__ == "__main__":
    main()
