"""What a log holds: its channels and metadata record names, the `/metrics` messages (JSON,
with their JSON Schema) and the `/events` log lines."""

from __future__ import annotations

from typing import Any

import numpy as np
from foxglove_schemas_protobuf.Log_pb2 import Log

from crs_mujoco.game import core
from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.rewards import TERMS
from crs_mujoco.game.sensor import REGIME_NAMES
from crs_mujoco.game.sides import PURSUER, SIDES, SideSpec, team_ids
from crs_mujoco.record.trace import EpisodeTrace, Step

TOPICS = ("/scene", "/tf", "/metrics", "/events")
"""The channels of a log (see the package docstring)."""
METRICS_SCHEMA = "crs_mujoco.Metrics"
"""The JSON Schema name of the `/metrics` messages."""
LOG_META = "crs_mujoco.log"
"""The metadata record of the whole file (labels, versions, the time epoch and units)."""
EPISODE_META = "crs_mujoco.episode"
"""The metadata record of each episode (its config, seed stream, labels, outcome)."""


def _reward_block(step: Step | None, side: SideSpec, j: int) -> dict:
    if step is None:
        return {"total": 0.0, **{name.split("/")[1]: 0.0 for name in TERMS}}
    reward = getattr(step, side.key("reward"))
    terms = getattr(step, side.key("terms"))
    return {"total": float(reward[j]), **{n.split("/")[1]: float(terms[n][j]) for n in TERMS}}


def metrics(trace: EpisodeTrace, t: int, index: int) -> dict:
    """The `/metrics` message of frame t (JSON object; see `metrics_schema`): positions
    are integer cells, or float metres in the physical mode."""
    frame = trace.frames[t]
    coord = float if trace.config.physical else int
    step = trace.steps[t - 1] if t > 0 else None
    pursuers, evaders = team_ids(trace.config)
    d = np.sqrt(((frame.pursuer_pos[:, None, :] - frame.evader_pos[None, :, :]) ** 2).sum(-1))
    out: dict[str, Any] = {
        "episode_index": index,
        "t": t,
        "outcome": core.OUTCOME_NAMES[step.outcome] if step is not None else "running",
    }
    for side in SIDES.values():
        pos = getattr(frame, side.key("pos"))
        in_play = getattr(frame, side.key("in_play"))
        for j, name in enumerate(side.agent_ids(trace.config)):
            agent: dict[str, Any] = {
                "x": coord(pos[j][0]),
                "y": coord(pos[j][1]),
                "in_play": bool(in_play[j]),
                "action": None,
                "mask": None,
                "blocked": False,
                "reward": _reward_block(step, side, j),
            }
            if step is not None:
                agent["action"] = int(getattr(step, side.key("action"))[j])
                agent["mask"] = [int(m) for m in getattr(step, side.key("mask"))[j]]
                agent["blocked"] = bool(getattr(step, side.key("blocked"))[j])
            if side is PURSUER:
                agent["evaders"] = {
                    ev: {
                        "distance": float(d[j, k]),
                        "regime": REGIME_NAMES[int(frame.regime[j, k])],
                        "perceived_x": coord(frame.perceived_pos[j, k, 0]),
                        "perceived_y": coord(frame.perceived_pos[j, k, 1]),
                        "age": _age(frame, j, k),
                    }
                    for k, ev in enumerate(evaders)
                }
            else:
                agent["captured"] = bool(frame.evader_captured[j])
                agent["pursuers"] = {
                    p: {"distance": float(d[i, j])} for i, p in enumerate(pursuers)
                }
            out[name] = agent
    return out


def _age(frame, j: int, k: int) -> int | None:
    """Pursuer j's age of evader k's perceived position; None where missing (or not recorded)."""
    if frame.age is None or frame.age[j, k] < 0:
        return None
    return int(frame.age[j, k])


def metrics_schema(config: EnvConfig) -> dict:
    """JSON Schema of the `/metrics` messages for the config's team sizes."""
    pursuers, evaders = team_ids(config)
    number, integer, boolean = {"type": "number"}, {"type": "integer"}, {"type": "boolean"}
    position = number if config.physical else integer
    reward = {
        "type": "object",
        "properties": {"total": number, **{n.split("/")[1]: number for n in TERMS}},
    }

    def agent(extra: dict) -> dict:
        return {
            "type": "object",
            "properties": {
                "x": position,
                "y": position,
                "in_play": boolean,
                "action": {"type": ["integer", "null"]},
                "mask": {"type": ["array", "null"], "items": integer},
                "reward": reward,
                "blocked": boolean,
                **extra,
            },
        }

    link = {
        "type": "object",
        "properties": {
            "distance": number,
            "regime": {"type": "string", "enum": list(REGIME_NAMES)},
            "perceived_x": position,
            "perceived_y": position,
            "age": {"type": ["integer", "null"]},
        },
    }
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": METRICS_SCHEMA,
        "type": "object",
        "properties": {
            "episode_index": integer,
            "t": integer,
            "outcome": {"type": "string", "enum": list(core.OUTCOME_NAMES)},
            **{
                p: agent({"evaders": {"type": "object", "properties": {e: link for e in evaders}}})
                for p in pursuers
            },
            **{
                e: agent(
                    {
                        "captured": boolean,
                        "pursuers": {
                            "type": "object",
                            "properties": {
                                p: {"type": "object", "properties": {"distance": number}}
                                for p in pursuers
                            },
                        },
                    }
                )
                for e in evaders
            },
        },
    }


def events(trace: EpisodeTrace, t: int, index: int) -> list[tuple[int, str]]:
    """(level, text) of what happened at frame t."""
    out: list[tuple[int, str]] = []
    pursuers, evaders = team_ids(trace.config)
    frame = trace.frames[t]
    if t == 0:
        labels = ", ".join(f"{k}={v}" for k, v in trace.labels.items())
        out.append((Log.INFO, f"episode {index} start" + (f" ({labels})" if labels else "")))
        return out
    step = trace.steps[t - 1]
    for k in np.flatnonzero(step.captured):
        by = [
            pursuers[i]
            for i in range(len(pursuers))
            if (frame.pursuer_pos[i] == frame.evader_pos[k]).all() and frame.pursuer_in_play[i]
        ]
        x, y = frame.evader_pos[k]
        out.append((Log.INFO, f"{evaders[k]} captured by {', '.join(by)} at ({x}, {y})"))
    exited_e = step.evader_left & ~step.captured
    for ids, left, blocked, pos in (
        (pursuers, step.pursuer_left, step.pursuer_blocked, frame.pursuer_pos),
        (evaders, exited_e, step.evader_blocked, frame.evader_pos),
    ):
        for j in np.flatnonzero(left):
            out.append((Log.WARNING, f"{ids[j]} left the arena at ({pos[j][0]}, {pos[j][1]})"))
        if trace.config.boundary == "wall":
            for j in np.flatnonzero(blocked):
                out.append((Log.DEBUG, f"{ids[j]} stopped by a wall at ({pos[j][0]}, {pos[j][1]})"))
    if step.outcome != core.RUNNING:
        out.append(
            (Log.INFO, f"episode {index} end: {core.OUTCOME_NAMES[step.outcome]} after {t} steps")
        )
    return out
