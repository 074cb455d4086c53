"""Re-simulating a log: every episode from its config, seed stream and logged actions."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from crs_mujoco.game import core
from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.rewards import TERMS
from crs_mujoco.game.sides import team_ids
from crs_mujoco.record.mcap.reader import LogContents
from crs_mujoco.record.trace import EpisodeTrace, Frame


@dataclass(frozen=True)
class Divergence:
    episode: int
    t: int
    what: str
    logged: Any
    simulated: Any

    def __str__(self) -> str:
        return (
            f"episode {self.episode}, t={self.t}: {self.what}: logged {self.logged}, "
            f"re-simulated {self.simulated}"
        )


def verify_log(contents: LogContents, limit: int = 20) -> list[Divergence]:
    """Re-simulate every episode from its config, seed stream and logged actions.

    Compares, step by step and exactly, the positions (from `/metrics` and `/tf`), the
    in-play flags, the sensor regimes, perceived positions and ages, the rewards and each of their terms and the
    outcome. Returns up to `limit` divergences (none: the log is reproduced bit for bit).
    """
    from crs_mujoco.sim.batched import BatchedPursuit

    found: list[Divergence] = []
    envs: dict[EnvConfig, BatchedPursuit] = {}
    for i, trace in enumerate(contents.traces):
        env = envs.get(trace.config)
        if env is None:
            env = envs[trace.config] = BatchedPursuit(trace.config, 1, autoreset=False)
        tf = contents.tf_positions[i] if i < len(contents.tf_positions) else {}
        _verify_episode(i, trace, tf, env, found, limit)
        if len(found) >= limit:
            break
    return found[:limit]


class _Checker:
    def __init__(self, episode: int, found: list[Divergence]) -> None:
        self.episode, self.found = episode, found

    def __call__(self, t: int, what: str, logged, simulated) -> None:
        logged, simulated = np.asarray(logged), np.asarray(simulated)
        if logged.shape != simulated.shape or not np.array_equal(logged, simulated):
            self.found.append(
                Divergence(self.episode, t, what, logged.tolist(), simulated.tolist())
            )


def _verify_frame(check: _Checker, t: int, frame: Frame, state, perception, tf, names) -> None:
    check(t, "pursuer positions", frame.pursuer_pos, state.pursuer_pos[0])
    check(t, "evader positions", frame.evader_pos, state.evader_pos[0])
    check(t, "pursuers in play", frame.pursuer_in_play, state.pursuer_in_play[0])
    check(t, "evaders in play", frame.evader_in_play, state.evader_in_play[0])
    check(t, "sensor regimes", frame.regime, perception["regime"][0])
    check(t, "perceived positions", frame.perceived_pos, perception["perceived_pos"][0])
    if frame.age is not None:
        check(t, "sensor ages", frame.age, perception["age"][0])
    positions = np.concatenate([state.pursuer_pos[0], state.evader_pos[0]]).astype(float)
    for j, name in enumerate(names):
        logged = tf[name][t] if name in tf and t < len(tf[name]) else None
        check(t, f"/tf pose of {name}", logged, positions[j])


def _verify_episode(
    i: int, trace: EpisodeTrace, tf: dict, env, found: list[Divergence], limit: int
) -> None:
    check = _Checker(i, found)
    names = sum(team_ids(trace.config), [])
    env.reset_streams([trace.seed_entropy], [trace.seed_key], [trace.episode])
    if env.obstacles(0) != trace.obstacles:
        found.append(Divergence(i, 0, "obstacles", trace.obstacles, env.obstacles(0)))
        return
    seen = env.obs.perception
    start = {"regime": seen.regime, "perceived_pos": seen.position, "age": seen.age}
    _verify_frame(check, 0, trace.frames[0], env.state, start, tf, names)
    for step, frame in zip(trace.steps, trace.frames[1:]):
        if len(found) >= limit:
            return
        t = frame.t
        result = env.step(step.pursuer_action[None], step.evader_action[None])
        info = result.info
        _verify_frame(check, t, frame, env.state, info, tf, names)
        check(t, "pursuer rewards", step.pursuer_reward, result.pursuer_reward[0])
        check(t, "evader rewards", step.evader_reward, result.evader_reward[0])
        for name in TERMS:
            check(t, f"pursuer {name}", step.pursuer_terms[name], info["pursuer_terms"][name][0])
            check(t, f"evader {name}", step.evader_terms[name], info["evader_terms"][name][0])
        check(
            t,
            "outcome",
            core.OUTCOME_NAMES[step.outcome],
            core.OUTCOME_NAMES[info["outcome"][0]],
        )
        if info["done"][0] and t != trace.frames[-1].t:
            found.append(Divergence(i, t, "episode end", "running", "ended"))
            return
