"""Would tiling the members of one side's update keep its working set in cache?

A lockstep's updates run their elementwise passes (ReLU's backward, copies, Adam) at
memory speed: 100 members' activations and replay buffers do not stay in cache. This
times the project's own update (`learn.dqn.SideLearner.update`: replay sample, targets,
forward, backward, Adam) of M members at once against the same M members split into T
learners of M / T members updated one after the other (the ideal tiling: each tile its
own weights, buffers and optimiser, so nothing is gathered or scattered between tiles).
Rounds alternate the layouts in one process; each round's figure is the median of its
updates, and between updates a 60 MB pass evicts the caches as a lockstep's env step and
the other side's update do.

    python benchmarks/update_tiling.py [--members 100] [--tiles 1,2,4] [--rounds 5] [--json PATH]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_common import base_machine_info, emit  # noqa: E402


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--members", type=int, default=100, help="members of the side (100)")
    p.add_argument("--tiles", default="1,2,4", help="tile counts to compare, the first the base")
    p.add_argument("--rounds", type=int, default=5, help="alternated rounds (5)")
    p.add_argument("--updates", type=int, default=60, help="timed updates a round (60)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (1)")
    p.add_argument("--json", default=None, help="also write the figures as JSON")
    args = p.parse_args(argv)
    try:
        args.tile_counts = [int(t) for t in args.tiles.split(",")]
    except ValueError:
        p.error(f"--tiles {args.tiles!r}: expected comma-separated integers, e.g. 1,2,4")
    for t in args.tile_counts:
        if t < 1 or args.members % t:
            p.error(f"--tiles: {t} does not divide --members {args.members} into tiles")
    for name in ("members", "rounds", "updates", "threads"):
        if getattr(args, name) < 1:
            p.error(f"--{name}={getattr(args, name)} must be >= 1")
    return args


def learners(members: int, tiles: int):
    """`tiles` SideLearners of members / tiles members each, their buffers full."""
    from crs_mujoco.learn.config import DQNConfig
    from crs_mujoco.learn.dqn import SideLearner

    config = DQNConfig()
    per = members // tiles
    out = []
    for t in range(tiles):
        side = SideLearner(config, list(range(t * per, (t + 1) * per)), 6, 9, torch.device("cpu"))
        buf, g = side.buffer, torch.Generator().manual_seed(t)
        buf.obs.copy_(torch.rand(buf.obs.shape, generator=g) * 100)
        buf.next_obs.copy_(torch.rand(buf.next_obs.shape, generator=g) * 100)
        buf.action.copy_(torch.randint(0, 9, buf.action.shape, generator=g))
        buf.reward.copy_(torch.randn(buf.reward.shape, generator=g))
        buf.next_allowed.fill_(True)
        buf.size[:] = buf.capacity
        out.append(side)
    return out


def time_updates(sides, updates: int, rng: np.random.Generator, evict: torch.Tensor) -> float:
    """Median ms of one update of every member (all tiles)."""
    batch = sides[0].config.batch_size
    times = []
    for _ in range(updates):
        evict.mul_(1.0)
        start = time.perf_counter()
        for side in sides:
            m = len(side.updates)
            side.update(np.ones(m, dtype=bool), rng.random((m, batch)))
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e3


def main(argv=None) -> dict:
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    layouts = {t: learners(args.members, t) for t in args.tile_counts}
    rng = np.random.default_rng(0)
    evict = torch.zeros(60_000_000 // 4)
    for sides in layouts.values():  # warm up
        time_updates(sides, 10, rng, evict)
    rounds = []
    for r in range(args.rounds):
        order = args.tile_counts if r % 2 == 0 else args.tile_counts[::-1]
        rounds.append({t: time_updates(layouts[t], args.updates, rng, evict) for t in order})
        line = ", ".join(f"{t} tile(s) {rounds[-1][t]:.2f} ms" for t in args.tile_counts)
        print(f"round {r + 1}: {line}", flush=True)
    base = args.tile_counts[0]
    summary, lines = {}, []
    for t in args.tile_counts:
        ratios = [row[base] / row[t] for row in rounds]
        summary[t] = {
            "median_ms": statistics.median(row[t] for row in rounds),
            "speedup_vs_base": statistics.median(ratios),
            "speedup_range": [min(ratios), max(ratios)],
        }
        lines.append(
            f"{args.members} members in {t} tile(s): median {summary[t]['median_ms']:.2f} ms an "
            f"update of all, {summary[t]['speedup_vs_base']:.2f}x the {base}-tile layout "
            f"(rounds {min(ratios):.2f}-{max(ratios):.2f}x)"
        )
    report = {"machine": base_machine_info(), "args": vars(args), "rounds": rounds}
    report["summary"] = summary
    return emit(report, "\n".join(lines), args.json)


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
