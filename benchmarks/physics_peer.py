"""The physics peer of `env_throughput.py`: VMAS `simple_tag` on the CPU.

VMAS (a vectorised 2D physics simulator for multi-robot learning, in torch) steps
`simple_tag` with 2 adversaries, 1 good agent and 2 landmarks, continuous actions drawn
uniformly in [-1, 1] per axis (pre-generated outside the timed loop), `num_envs`
environments at once, on one torch thread (as the MuJoCo side runs on one thread).
`simple_tag` has no episode limit, so nothing resets. Install VMAS with the `bench`
extra (`pip install -e ".[bench]"`).
"""

from __future__ import annotations

import time
from typing import Any

VMAS_KWARGS = {"num_good_agents": 1, "num_adversaries": 2, "num_landmarks": 2}
"""simple_tag arguments: 2 chasers, 1 runner, 2 landmarks (the rest VMAS's defaults)."""


def make_vmas(num_envs: int, steps: int, warmup_steps: int, seed: int) -> dict[str, Any]:
    """`run` / `warmup` callables and the build time; raises ImportError without VMAS."""
    import torch
    import vmas

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    env = vmas.make_env(
        scenario="simple_tag",
        num_envs=num_envs,
        device="cpu",
        continuous_actions=True,
        seed=seed,
        **VMAS_KWARGS,
    )
    env.reset()
    build_s = time.perf_counter() - t0
    n = max(steps, warmup_steps)
    gen = torch.Generator().manual_seed(seed)
    actions = [
        [torch.rand(num_envs, 2, generator=gen) * 2 - 1 for _ in env.agents] for _ in range(n)
    ]

    def advance(count: int) -> float:
        t = time.perf_counter()
        for s in range(count):
            env.step(actions[s])
        return time.perf_counter() - t

    return {
        "run": lambda: advance(steps),
        "warmup": lambda: advance(warmup_steps),
        "build_s": build_s,
        "version": vmas.__version__,
    }
