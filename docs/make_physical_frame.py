"""Render docs/frame-physical.png and docs/frame-physical-perspective.png: one frame of a
physical-mode episode among random obstacles, from above and at an angle.

The episode: EnvConfig(dynamics="physical", boundary="wall", obstacles="random:8",
scenario=2) (the `physical-obstacles` setting's arena), greedy rule policies on both
sides, env 0 of a batch of 16 reset with seed=3; the frame is the first at or after
t = 10 in which an obstacle blocks a pursuer's link to the evader (drawn in the
"blocked" colour). Agents are discs with a heading marker along their last move.

Run:  MUJOCO_GL=egl .venv/bin/python docs/make_physical_frame.py [OUT.png [OUT-PERSPECTIVE.png]]
"""

import sys
from pathlib import Path

import imageio.v3 as iio
import numpy as np

from crs_mujoco import EnvConfig
from crs_mujoco.game.obstacles import segments_blocked
from crs_mujoco.record.trace import EpisodeRecorder
from crs_mujoco.record.video import TraceRenderer
from crs_mujoco.sim.batched import BatchedPursuit

ENVS, SEED, T_MIN = 16, 3, 10


def main(out: Path, out_perspective: Path) -> None:
    cfg = EnvConfig(dynamics="physical", boundary="wall", obstacles="random:8", scenario=2)
    env = BatchedPursuit(cfg, ENVS)
    env.reset(seed=SEED)
    rec = EpisodeRecorder(lambda b, ep: ep == 0)
    rec.start(env)
    while len(rec.finished) < ENVS:
        obs = env.obs
        pa, ea = env.rule_actions()
        rec.record(env, obs, pa, ea, env.step(pa, ea))
    traces = sorted(rec.pop_finished(), key=lambda tr: tr.labels.get("env", 0))
    for trace in traces:
        for t, frame in enumerate(trace.frames[T_MIN:], T_MIN):
            blocked = segments_blocked(
                frame.pursuer_pos[:, None], frame.evader_pos[None], trace.obstacles
            )
            if (blocked & frame.pursuer_in_play[:, None] & frame.evader_in_play[None]).any():
                break
        else:
            continue
        break
    for path, camera in ((out, "arena"), (out_perspective, "perspective")):
        with TraceRenderer(cfg, camera=camera) as renderer:
            renderer.obstacles = list(trace.obstacles)
            img = renderer.render(trace.frames[t], trace.frames[:t])
        iio.imwrite(path, img)
        print(f"wrote {path} (episode of seed {SEED}, t = {t}, {np.count_nonzero(blocked)} blocked link(s))")


if __name__ == "__main__":
    here = Path(__file__).resolve().parent
    args = [Path(a) for a in sys.argv[1:]]
    main(
        args[0] if args else here / "frame-physical.png",
        args[1] if len(args) > 1 else here / "frame-physical-perspective.png",
    )
