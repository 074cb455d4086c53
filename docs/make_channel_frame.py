"""Render docs/frame-channel.png: one frame of the walled grid game over a lossy,
jittery channel that keeps stale reports, with a stale link and a delayed one.

The episode: EnvConfig(arena_size=(50, 50), boundary="wall", pursuer_mask="halfplane",
evader_mask="halfplane", n_pursuers=3, scenario=2, tau_dist="uniform", tau_min=1, tau=5, packet_loss=0.3,
max_report_age=3), greedy rule policies on both sides, env 0..15 of a batch reset with
seed=2; the frame is the first at or after t = 5 with a stale link and a delayed one.

Run:  MUJOCO_GL=egl .venv/bin/python docs/make_channel_frame.py [OUT.png]
"""

import sys
from pathlib import Path

import imageio.v3 as iio

from crs_mujoco import EnvConfig
from crs_mujoco.game.sensor import DELAYED, STALE
from crs_mujoco.record.trace import EpisodeRecorder
from crs_mujoco.record.video import TraceRenderer
from crs_mujoco.sim.batched import BatchedPursuit

ENVS, SEED, T_MIN = 16, 2, 5
CONFIG = EnvConfig(
    arena_size=(50, 50),
    boundary="wall",
    pursuer_mask="halfplane",
    evader_mask="halfplane",
    n_pursuers=3,
    scenario=2,
    tau_dist="uniform",
    tau_min=1,
    tau=5,
    packet_loss=0.3,
    max_report_age=3,
)


def main(out: Path) -> None:
    env = BatchedPursuit(CONFIG, ENVS)
    env.reset(seed=SEED)
    rec = EpisodeRecorder(lambda b, ep: ep == 0, lambda b, ep: {"env": b})
    rec.start(env)
    while len(rec.finished) < ENVS:
        obs = env.obs
        pa, ea = env.rule_actions()
        rec.record(env, obs, pa, ea, env.step(pa, ea))
    traces = sorted(rec.pop_finished(), key=lambda tr: tr.labels["env"])
    for trace in traces:
        for t, frame in enumerate(trace.frames[T_MIN:], T_MIN):  # noqa: B007 (t: the frame found)
            shown = frame.pursuer_in_play[:, None] & frame.evader_in_play[None]
            if ((frame.regime == STALE) & shown).any() and (
                (frame.regime == DELAYED) & shown
            ).any():
                break
        else:
            continue
        break
    else:
        raise SystemExit("no frame with a stale and a delayed link: change SEED")
    with TraceRenderer(CONFIG) as renderer:
        img = renderer.render(trace.frames[t], trace.frames[:t])
    iio.imwrite(out, img)
    print(f"wrote {out} (env {trace.labels['env']}, t = {t}, ages {trace.frames[t].age.tolist()})")


if __name__ == "__main__":
    here = Path(__file__).resolve().parent
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else here / "frame-channel.png")
