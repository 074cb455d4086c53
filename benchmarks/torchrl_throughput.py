"""Env-steps/s of the native TorchRL env against `BatchedPursuit`'s own, and PettingZooWrapper.

Measured side by side in one run, so that the figures share the machine's state (a
shared 2-core machine drifts from minute to minute), on `EnvConfig()` (the paper's
100 x 100 arena, 2 pursuers, 1 evader, the exit rule) at `--envs` envs (1,024):

1. `BatchedPursuit(config, n)` with autoreset: `env.step(pursuer_moves, evader_moves)`.
2. `crs_mujoco.torchrl_env(num_envs=n)`: `env.step_and_maybe_reset(td)`, what TorchRL's
   collectors and non-stop rollouts call (the env's own path: the finished envs are
   restarted inside the step).
3. The same env in a `TransformedEnv` (no transforms): TorchRL's generic
   `step_and_maybe_reset`, its partial reset included, the path a BenchMARL experiment
   takes.
4. TorchRL's `PettingZooWrapper` over `crs_mujoco.parallel_env()` (one game per object):
   `step_and_maybe_reset` with the wrapper's own random actions.

1-3 play the same moves from the same seeds, so they play the same episodes:
`--moves random` (the default), uniform over all moves, drawn before the timed loop;
`--moves rule`, the greedy rule's moves of both sides, computed from the current
observations outside the timed call. Only the env calls are timed (setting the actions
into the tensordict is the policy's work). Each benchmark is warmed up, then timed over
a fixed number of steps; repeats are interleaved (repeat r of every benchmark runs
before repeat r + 1 of any) and the medians are reported, with the ratio of the
TorchRL env's median to `BatchedPursuit`'s (the target: at least 0.8) and the range of
the per-repeat ratios. env-steps/s = num_envs * steps / seconds.

Run:  .venv/bin/python benchmarks/torchrl_throughput.py [--quick] [--moves rule]
      [--envs N] [--device cuda] [--json PATH] [--profile]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
import warnings
from collections.abc import Callable

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_common import base_machine_info, emit, fmt_rate, profile_top, verdict  # noqa: E402

TARGET = 0.8
"""The issue's target: the TorchRL env at least this fraction of BatchedPursuit's rate."""
FULL = {"steps": 300, "repeats": 5, "warmup": 30, "pz_steps": 400}
QUICK = {"steps": 40, "repeats": 2, "warmup": 5, "pz_steps": 40}


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="a smoke check: few steps, 2 repeats")
    p.add_argument("--envs", type=int, default=1024, help="num_envs (default 1024)")
    p.add_argument("--moves", choices=("random", "rule"), default="random")
    p.add_argument("--device", default="cpu", help="the TorchRL env's device (default cpu)")
    p.add_argument("--no-pettingzoo", action="store_true", help="skip PettingZooWrapper")
    p.add_argument("--profile", action="store_true", help="cProfile the TorchRL env's loop")
    p.add_argument("--json", default=None, help="also write the figures to this file")
    args = p.parse_args(argv)
    if args.envs < 1:
        p.error(f"--envs={args.envs} is invalid: expected >= 1")
    return args


class Moves:
    """The moves of step i, the same for every benchmark: drawn up front ('random') or
    the greedy rule's on the current observations ('rule')."""

    def __init__(self, kind: str, envs: int, steps: int, config) -> None:
        self.kind = kind
        rng = np.random.default_rng(0)
        if kind == "random":
            self.pursuer = rng.integers(0, 9, (steps, envs, config.n_pursuers))
            self.evader = rng.integers(0, 13, (steps, envs, config.n_evaders))

    def __call__(self, i: int, core) -> tuple[np.ndarray, np.ndarray]:
        """(pursuer, evader) moves of step i of the batch `core` (a BatchedPursuit)."""
        if self.kind == "rule":
            return core.rule_actions()
        return self.pursuer[i], self.evader[i]


def run_batched(config, envs: int, steps: int, warmup: int, moves: Moves) -> dict:
    """BatchedPursuit with autoreset: seconds of `step` over `steps` steps."""
    from crs_mujoco import BatchedPursuit

    env = BatchedPursuit(config, envs)
    env.reset(seed=0)
    seconds = 0.0
    for i in range(warmup + steps):
        p, e = moves(i, env)
        t = time.perf_counter()
        env.step(p, e)
        if i >= warmup:
            seconds += time.perf_counter() - t
    return {"rate": envs * steps / seconds, "seconds": seconds}


def make_torchrl(config, envs: int, device: str, transformed: bool):
    import crs_mujoco

    fields = {k: getattr(config, k) for k in config.__dataclass_fields__}
    env = crs_mujoco.torchrl_env(num_envs=envs, device=device, **fields)
    if transformed:
        from torchrl.envs import TransformedEnv

        return env, TransformedEnv(env)
    return env, env


def run_torchrl(
    config, envs: int, steps: int, warmup: int, moves: Moves, device: str, transformed: bool
) -> dict:
    """The TorchRL env: seconds of `step_and_maybe_reset` over `steps` steps."""
    import torch

    base, env = make_torchrl(config, envs, device, transformed)
    td = env.reset(seed=0)
    seconds = 0.0
    for i in range(warmup + steps):
        p, e = moves(i, base.core)
        td.set(("pursuer", "action"), torch.from_numpy(p).to(device))
        td.set(("evader", "action"), torch.from_numpy(e).to(device))
        t = time.perf_counter()
        _, td = env.step_and_maybe_reset(td)
        if device != "cpu":
            torch.cuda.synchronize()
        if i >= warmup:
            seconds += time.perf_counter() - t
    return {"rate": envs * steps / seconds, "seconds": seconds}


def run_pettingzoo(config, steps: int, warmup: int) -> dict:
    """TorchRL's PettingZooWrapper over one PursuitEnv, its own random actions."""
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    import crs_mujoco

    fields = {k: getattr(config, k) for k in config.__dataclass_fields__}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "PettingZoo in TorchRL is tested with ..."
        env = PettingZooWrapper(
            env=crs_mujoco.parallel_env(**fields), use_mask=True, return_state=True, seed=0
        )
    td = env.reset()
    seconds = 0.0
    for i in range(warmup + steps):
        td = env.rand_action(td)
        t = time.perf_counter()
        _, td = env.step_and_maybe_reset(td)
        if i >= warmup:
            seconds += time.perf_counter() - t
    return {"rate": steps / seconds, "seconds": seconds}


def interleaved(benchmarks: dict[str, Callable[[], dict]], repeats: int) -> dict[str, list]:
    """Each benchmark `repeats` times, repeat r of all before repeat r + 1 of any."""
    out: dict[str, list] = {name: [] for name in benchmarks}
    for _ in range(repeats):
        for name, work in benchmarks.items():
            out[name].append(work())
    return out


def main(argv=None) -> dict:
    args = parse_args(argv)
    import torch

    from crs_mujoco import EnvConfig

    torch.set_num_threads(1)
    sizes = QUICK if args.quick else FULL
    config = EnvConfig()
    steps, warmup, repeats = sizes["steps"], sizes["warmup"], sizes["repeats"]
    moves = Moves(args.moves, args.envs, warmup + steps, config)
    n = args.envs
    benchmarks: dict[str, Callable[[], dict]] = {
        "batched": lambda: run_batched(config, n, steps, warmup, moves),
        "torchrl": lambda: run_torchrl(config, n, steps, warmup, moves, args.device, False),
        "torchrl_transformed": lambda: run_torchrl(
            config, n, steps, warmup, moves, args.device, True
        ),
    }
    if not args.no_pettingzoo:
        benchmarks["pettingzoo_wrapper"] = lambda: run_pettingzoo(
            config, sizes["pz_steps"], sizes["warmup"]
        )
    runs = interleaved(benchmarks, repeats)
    rates = {name: [r["rate"] for r in rs] for name, rs in runs.items()}
    median = {name: statistics.median(v) for name, v in rates.items()}
    ratios = {}
    for name in ("torchrl", "torchrl_transformed"):
        per = [a / b for a, b in zip(rates[name], rates["batched"])]
        ratios[name] = {
            "of_medians": median[name] / median["batched"],
            "per_repeat_min": min(per),
            "per_repeat_max": max(per),
        }
    data = {
        "machine": {**base_machine_info(), "torch": torch.__version__},
        "config": "EnvConfig()",
        "envs": n,
        "moves": args.moves,
        "device": args.device,
        "steps": steps,
        "repeats": repeats,
        "rates": rates,
        "median": median,
        "ratio_to_batched": ratios,
        "target": TARGET,
    }
    try:
        import torchrl

        data["machine"]["torchrl"] = torchrl.__version__
    except ImportError:
        pass
    info = data["machine"]
    lines = [
        "## The TorchRL env against BatchedPursuit",
        "",
        f"machine: {info['cpu_count']} CPUs, {info['cpu_model']}; python {info['python']}, "
        f"numpy {info['numpy']}, mujoco {info['mujoco']}, torch {info['torch']}, torchrl "
        f"{info.get('torchrl')}; crs_mujoco at {info['git']}; load average at start "
        f"{info['loadavg_start']}",
        f"EnvConfig(), {n} envs, {args.moves} moves, the TorchRL env on {args.device}; median "
        f"of {repeats} interleaved repeats of {steps} steps",
        "",
        "| benchmark | env-steps/s | of BatchedPursuit's | per repeat |",
        "|---|---:|---:|---:|",
        f"| BatchedPursuit, `step` (autoreset) | {fmt_rate(median['batched'])} | 1.00x | |",
    ]
    for name, label in (
        ("torchrl", "TorchRL env, `step_and_maybe_reset`"),
        ("torchrl_transformed", "TorchRL env in a `TransformedEnv` (TorchRL's generic path)"),
    ):
        r = ratios[name]
        lines.append(
            f"| {label} | {fmt_rate(median[name])} | {r['of_medians']:.2f}x | "
            f"{r['per_repeat_min']:.2f}-{r['per_repeat_max']:.2f}x |"
        )
    if "pettingzoo_wrapper" in median:
        pz = median["pettingzoo_wrapper"]
        lines.append(
            f"| `PettingZooWrapper` over `parallel_env()` (one game) | {fmt_rate(pz)} | "
            f"{pz / median['batched']:.4f}x | |"
        )
    ok = ratios["torchrl"]["of_medians"] >= TARGET
    lines += [
        "",
        "| target | measured | result |",
        "|---|---|---|",
        f"| the TorchRL env >= {TARGET}x BatchedPursuit's rate | "
        f"{ratios['torchrl']['of_medians']:.2f}x | {verdict(ok)} |",
    ]
    if args.profile:
        base, env = make_torchrl(config, n, args.device, False)
        td = env.reset(seed=0)

        def loop() -> None:
            nonlocal td
            for i in range(steps):
                p, e = moves(i, base.core)
                td.set(("pursuer", "action"), torch.from_numpy(p).to(args.device))
                td.set(("evader", "action"), torch.from_numpy(e).to(args.device))
                _, td = env.step_and_maybe_reset(td)

        lines += ["", "profile of the TorchRL env's loop (own time):", profile_top(loop, 25)]
    return emit(data, "\n".join(lines), args.json)


if __name__ == "__main__":
    main()
