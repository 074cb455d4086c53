"""How to step many physical arenas at once: one tiled model, or one arena and many MjData.

The physical mode (agents as discs with mass on two slide joints, force-limited velocity
actuators, contacts with the walls, the obstacles and each other) needs `num_envs`
arenas stepped every control step. Two layouts, measured side by side in one run on
the same arena:

| layout | what is stepped |
|---|---|
| `tiled` | one `MjModel` holding `num_envs` arenas side by side, far enough apart that no contact can cross between them; one `mj_step(nstep=substeps)` a control step |
| `rollout, T threads` | one arena's `MjModel` and `num_envs` states, stepped by `mujoco.rollout` (MuJoCo's C loop over the states, on a pool of T threads) `substeps` steps a control step |
| `MjData loop` | one arena's `MjModel`, `num_envs` `MjData`, a Python loop of `mj_step` (the baseline) |

The arena is the paper's 100 x 100 cells (a cell is a metre) with four walls, 2
pursuers and 1 evader (cylinders of radius 0.4 m, 1 kg, `<velocity>` actuators with
`kv` and a force range) and `--obstacles N` boxes. Every control step each agent gets a
new random velocity target of up to 2 cells a step. env-steps/s = num_envs x control
steps / seconds; each layout is built, warmed up for 10 control steps, then timed.
The script also checks that the tiled model and the rollout give the same positions
to rounding (the arenas are independent).

Run:  .venv/bin/python benchmarks/physics_layout.py [--envs 1024] [--obstacles 4] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import base_machine_info, fmt_rate  # noqa: E402

SIZE = 100.0
GAP = 8.0
AGENTS = 3
RADIUS = 0.4
MAX_FORCE = 20.0
KV = 20.0


def arena_xml(obstacles: int, arenas: int = 1, timestep: float = 0.05) -> str:
    """MJCF of `arenas` copies of the arena side by side (one row of columns)."""
    cols = max(1, int(arenas**0.5))
    parts, actuators = [], []
    rng = __import__("random").Random(0)
    boxes = [
        (rng.uniform(15, 85), rng.uniform(15, 85), rng.uniform(2, 6), rng.uniform(2, 6))
        for _ in range(obstacles)
    ]
    for a in range(arenas):
        ox, oy = (a % cols) * (SIZE + GAP), (a // cols) * (SIZE + GAP)
        h = SIZE / 2
        for name, (x, y, sx, sy) in {
            "s": (h, -0.5, h + 1, 0.5),
            "n": (h, SIZE + 0.5, h + 1, 0.5),
            "w": (-0.5, h, 0.5, h + 1),
            "e": (SIZE + 0.5, h, 0.5, h + 1),
        }.items():
            parts.append(
                f'<geom name="wall_{name}_{a}" type="box" pos="{ox + x} {oy + y} 0.5" '
                f'size="{sx} {sy} 0.5"/>'
            )
        for i, (x, y, sx, sy) in enumerate(boxes):
            parts.append(
                f'<geom name="obstacle_{i}_{a}" type="box" pos="{ox + x} {oy + y} 0.5" '
                f'size="{sx} {sy} 0.5"/>'
            )
        for j in range(AGENTS):
            x, y = ox + 10 + 30 * j, oy + 10 + 25 * j
            parts.append(
                f'<body name="agent_{j}_{a}" pos="{x} {y} 0.3">'
                f'<joint name="x_{j}_{a}" type="slide" axis="1 0 0"/>'
                f'<joint name="y_{j}_{a}" type="slide" axis="0 1 0"/>'
                f'<geom type="cylinder" size="{RADIUS} 0.2" mass="1"/></body>'
            )
            for ax in "xy":
                actuators.append(
                    f'<velocity joint="{ax}_{j}_{a}" kv="{KV}" forcerange="{-MAX_FORCE} '
                    f'{MAX_FORCE}" forcelimited="true"/>'
                )
    return (
        f'<mujoco><option timestep="{timestep}" gravity="0 0 0"/>'
        f"<worldbody>{''.join(parts)}</worldbody>"
        f"<actuator>{''.join(actuators)}</actuator></mujoco>"
    )


def _targets(rng, n_envs: int, steps: int, substeps: int):
    """Velocity targets (m per control step = m/s at a 1 s control period), per env."""

    return rng.uniform(-2, 2, (steps, n_envs, AGENTS * 2)) / (substeps * 0.05)


def run_tiled(n_envs, obstacles, substeps, steps, seed=0):
    import mujoco
    import numpy as np

    t0 = time.perf_counter()
    model = mujoco.MjModel.from_xml_string(arena_xml(obstacles, n_envs))
    build = time.perf_counter() - t0
    data = mujoco.MjData(model)
    ctrl = _targets(np.random.default_rng(seed), n_envs, steps + 10, substeps)
    for k in range(10):
        data.ctrl[:] = ctrl[k].reshape(-1)
        mujoco.mj_step(model, data, nstep=substeps)
    t0 = time.perf_counter()
    for k in range(10, steps + 10):
        data.ctrl[:] = ctrl[k].reshape(-1)
        mujoco.mj_step(model, data, nstep=substeps)
    wall = time.perf_counter() - t0
    return {
        "build_s": build,
        "seconds": wall,
        "rate": n_envs * steps / wall,
        "qpos": data.qpos.copy(),
    }


def run_rollout(n_envs, obstacles, substeps, steps, threads, seed=0):
    import mujoco
    import numpy as np
    from mujoco import rollout

    t0 = time.perf_counter()
    model = mujoco.MjModel.from_xml_string(arena_xml(obstacles, 1))
    build = time.perf_counter() - t0
    datas = [mujoco.MjData(model) for _ in range(max(1, threads))]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty((n_envs, mujoco.mj_stateSize(model, spec)))
    mujoco.mj_getState(model, datas[0], state[0], spec)
    state[:] = state[0]
    ctrl = _targets(np.random.default_rng(seed), n_envs, steps + 10, substeps)
    pool = rollout.Rollout(nthread=threads) if threads > 1 else None

    def step(k):
        nonlocal state
        control = np.repeat(ctrl[k][:, None, :], substeps, axis=1)
        if pool is not None:
            out, _ = pool.rollout(model, datas, state, control, nstep=substeps)
        else:
            out, _ = rollout.rollout(model, datas[0], state, control, nstep=substeps)
        state = out[:, -1, :]

    for k in range(10):
        step(k)
    t0 = time.perf_counter()
    for k in range(10, steps + 10):
        step(k)
    wall = time.perf_counter() - t0
    if pool is not None:
        pool.close()
    nq = model.nq
    return {
        "build_s": build,
        "seconds": wall,
        "rate": n_envs * steps / wall,
        "qpos": state[:, 1 : 1 + nq].reshape(-1),  # the state starts with the time
    }


def run_loop(n_envs, obstacles, substeps, steps, seed=0):
    import mujoco
    import numpy as np

    model = mujoco.MjModel.from_xml_string(arena_xml(obstacles, 1))
    datas = [mujoco.MjData(model) for _ in range(n_envs)]
    ctrl = _targets(np.random.default_rng(seed), n_envs, steps + 10, substeps)
    t0 = None
    for k in range(steps + 10):
        if k == 10:
            t0 = time.perf_counter()
        for e, d in enumerate(datas):
            d.ctrl[:] = ctrl[k][e]
            mujoco.mj_step(model, d, nstep=substeps)
    wall = time.perf_counter() - t0
    return {"build_s": 0.0, "seconds": wall, "rate": n_envs * steps / wall}


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    args = parse_args(argv)
    import numpy as np

    print(f"machine: {base_machine_info()}")
    results: dict[str, Any] = {}
    for name, fn in (
        ("tiled", lambda: run_tiled(args.envs, args.obstacles, args.substeps, args.steps)),
        (
            "rollout, 1 thread",
            lambda: run_rollout(args.envs, args.obstacles, args.substeps, args.steps, 1),
        ),
        (
            "rollout, 2 threads",
            lambda: run_rollout(args.envs, args.obstacles, args.substeps, args.steps, 2),
        ),
        ("MjData loop", lambda: run_loop(args.envs, args.obstacles, args.substeps, args.steps)),
    ):
        results[name] = fn()
        r = results[name]
        print(f"{name}: {fmt_rate(r['rate'])} env-steps/s (build {r['build_s']:.1f} s)", flush=True)
    same = float(np.abs(results["tiled"]["qpos"] - results["rollout, 1 thread"]["qpos"]).max())
    print(f"\nlargest position difference, tiled against rollout: {same:.2e} m")
    print(
        f"\n| layout ({args.envs} envs, {args.obstacles} obstacles, {args.substeps} substeps) | "
        "env-steps/s | ratio to tiled |\n|---|---:|---:|"
    )
    for name, r in results.items():
        print(f"| {name} | {fmt_rate(r['rate'])} | {r['rate'] / results['tiled']['rate']:.2f}x |")
    out = {
        "envs": args.envs,
        "obstacles": args.obstacles,
        "substeps": args.substeps,
        "max_position_difference": same,
        "layouts": {k: {kk: v for kk, v in r.items() if kk != "qpos"} for k, r in results.items()},
    }
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return out


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=1024, help="arenas (default 1024)")
    ap.add_argument("--obstacles", type=int, default=4, help="boxes per arena (default 4)")
    ap.add_argument("--substeps", type=int, default=20, help="MuJoCo steps a control step")
    ap.add_argument("--steps", type=int, default=30, help="timed control steps")
    ap.add_argument("--json", default=None, help="also write the figures here")
    args = ap.parse_args(argv)
    for name in ("envs", "substeps", "steps"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} {getattr(args, name)}: expected an integer >= 1")
    if args.obstacles < 0:
        ap.error(f"--obstacles {args.obstacles}: expected an integer >= 0")
    return args


if __name__ == "__main__":
    main()
