"""Episode logs in MCAP, for Foxglove-style viewers, replays and re-simulation.

A log file holds one or more `EpisodeTrace`s (one env's episode each), one after
another in simulation time. Topics (one message per topic per time t = 0 .. T of an
episode, `/events` only when something happens):

| topic      | encoding / schema                  | content                                          |
|------------|------------------------------------|--------------------------------------------------|
| `/scene`   | protobuf `foxglove.SceneUpdate`    | arena outline (walls or exits), agents as labelled spheres, trails of the last `trail` positions, the `rc` / `rd` rings of each pursuer in play, a pursuer -> evader link coloured by sensor regime, the stale perceived position of a delayed link, capture markers |
| `/tf`      | protobuf `foxglove.FrameTransforms`| `world` -> each agent (`pursuer_0`, `evader_0`, ...) |
| `/metrics` | JSON (JSON Schema `crs_mujoco.Metrics`) | per agent: position, in play, action and mask of the step that led to t, reward and each of its terms; per pursuer and evader pair: true distance, regime, perceived position |
| `/events`  | protobuf `foxglove.Log`            | episode start, captures, exits, wall stops, episode end |

Times: `log_time == publish_time ==` simulation time in nanoseconds. The epoch (time 0,
shown by viewers as 1970-01-01 00:00:00) is t = 0 of the file's first episode; time t of
an episode is `start + t * period`, `period` being the control period of the MJCF
(`option/timestep`, 1 s); each episode starts one period after the previous one's last
frame, so times never go backwards within a file and episodes never overlap.
Positions are grid cells, used as metres in the `world` frame (cell (x, y) is the
point (x, y, 0)); the arena spans [0, L] x [0, W].

Metadata records: `crs_mujoco.log` (labels of the whole file, package versions, git
revision, the time epoch and units) and one `crs_mujoco.episode` per episode (its
config, the seed stream that drew its start, labels, steps, outcome, time range), so
`verify_log` can re-simulate every episode from the file alone. Attachments: the
compiled MJCF of each distinct config (`application/xml`) and `config.json`
(`application/json`). Chunked (1 MiB) and zstd-compressed, with the full summary
section (statistics, chunk and message indexes).
"""

from __future__ import annotations

import bisect
import functools
import json
import math
import os
import sys
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.schema import register_schema

from crs_mujoco import core
from crs_mujoco.config import EnvConfig
from crs_mujoco.render import PALETTE, REGIME_RGBA
from crs_mujoco.sensor import DELAYED, FRESH, MISSING, REGIME_NAMES
from crs_mujoco.trace import TERM_NAMES, EpisodeTrace, Frame, Step

TOPICS = ("/scene", "/tf", "/metrics", "/events")
WORLD = "world"
METRICS_SCHEMA = "crs_mujoco.Metrics"
LOG_META = "crs_mujoco.log"
EPISODE_META = "crs_mujoco.episode"
CHUNK_BYTES = 1 << 20
RING_POINTS = 72
"""Points of the polygon drawn for an rc / rd ring."""

# Colours (r, g, b, a): the video overlays' palette, so a log and a video read alike.
# Agents keep their MJCF colours (`models/pursuer.xml`, `models/evader.xml`).
MIN_SPHERE_CELLS = 1.6
"""Smallest diameter an agent's sphere is drawn with (the MJCF's 0.8-cell bodies are
hard to see at the scale of a 100-cell arena)."""
RC_RING_RGBA = PALETTE["rc_ring"]
RD_RING_RGBA = PALETTE["rd_ring"]
LINK_RGBA = {code: REGIME_RGBA[name] for code, name in enumerate(REGIME_NAMES)}
"""Pursuer -> evader links by sensor regime code (FRESH, DELAYED, MISSING)."""
ARENA_RGBA = {"wall": (0.25, 0.25, 0.25, 1.0), "exit": (0.55, 0.55, 0.85, 1.0)}
CAPTURE_RGBA = PALETTE["capture"]
FADED_ALPHA = 0.25
"""Alpha of an agent out of play."""
PHASE_SEPARATION_PERIODS = 1
"""Control periods between the last frame of an episode and the next one's start."""


class LogError(ValueError):
    """A log file that cannot be read, or does not hold what a crs_mujoco log holds."""


# -- helpers --------------------------------------------------------------------------
@functools.lru_cache(maxsize=32)
def control_period_s(config: EnvConfig) -> float:
    """Seconds of one control step: the MJCF's `option/timestep`."""
    from crs_mujoco.physics import env_spec

    return float(env_spec(config).option.timestep)


@functools.lru_cache(maxsize=32)
def _compiled_xml(config: EnvConfig) -> str:
    from crs_mujoco.physics import env_xml

    return env_xml(config)


def agent_ids(config: EnvConfig) -> tuple[list[str], list[str]]:
    return (
        [f"pursuer_{i}" for i in range(config.n_pursuers)],
        [f"evader_{k}" for k in range(config.n_evaders)],
    )


def _color(rgba: Sequence[float], alpha: float | None = None) -> Color:
    r, g, b, a = rgba
    return Color(r=r, g=g, b=b, a=a if alpha is None else alpha)


def _point(xy: Sequence[float], z: float = 0.0) -> Point3:
    return Point3(x=float(xy[0]), y=float(xy[1]), z=z)


def _stamp(time_ns: int) -> Timestamp:
    return Timestamp(seconds=time_ns // 1_000_000_000, nanos=time_ns % 1_000_000_000)


_IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
_CIRCLE = np.stack(
    [
        np.cos(np.linspace(0, 2 * math.pi, RING_POINTS, endpoint=False)),
        np.sin(np.linspace(0, 2 * math.pi, RING_POINTS, endpoint=False)),
    ],
    -1,
)


def _pose(xy: Sequence[float], z: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=float(xy[0]), y=float(xy[1]), z=z), orientation=_IDENTITY)


def _line(kind: int, points, rgba, thickness: float = 0.3) -> LinePrimitive:
    """A line through `points` (cells, relative to its pose: the origin until moved)."""
    return LinePrimitive(
        type=kind,
        pose=_pose((0, 0)),
        thickness=thickness,
        scale_invariant=False,
        points=[p if isinstance(p, Point3) else _point(p, 0.05) for p in points],
        color=_color(rgba),
    )


# -- messages -------------------------------------------------------------------------
def _trail_points(trace: EpisodeTrace) -> dict[tuple[str, int], list[Point3]]:
    """Every agent's position at every frame as a Point3 (build once per trace)."""
    out: dict[tuple[str, int], list[Point3]] = {}
    for j in range(trace.config.n_pursuers):
        out[("pursuer", j)] = [_point(f.pursuer_pos[j], 0.05) for f in trace.frames]
    for k in range(trace.config.n_evaders):
        out[("evader", k)] = [_point(f.evader_pos[k], 0.05) for f in trace.frames]
    return out


class _SceneParts:
    """Prebuilt pieces of the `/scene` entities of one config; a frame copies and moves them
    (copying a built message is several times faster than building it field by field)."""

    def __init__(self, cfg: EnvConfig) -> None:
        self.pursuers, self.evaders = agent_ids(cfg)
        L, W = cfg.arena_size
        self.arena = SceneEntity(frame_id=WORLD, id="arena", frame_locked=False)
        self.arena.lines.append(
            _line(
                LinePrimitive.LINE_LOOP,
                [(0, 0), (L, 0), (L, W), (0, W)],
                ARENA_RGBA[cfg.boundary],
                1.0 if cfg.boundary == "wall" else 0.3,
            )
        )
        self.arena.metadata.add(key="boundary", value=cfg.boundary)
        self.agent: dict[tuple[str, int, bool], SceneEntity] = {}
        self.trail: dict[str, LinePrimitive] = {}
        looks = _agent_looks(cfg)
        for role, ids in (("pursuer", self.pursuers), ("evader", self.evaders)):
            rgba = looks[ids[0]][0]
            self.trail[role] = _line(LinePrimitive.LINE_STRIP, [], (*rgba[:3], 0.5), 0.25)
            for j, name in enumerate(ids):
                rgba, diameter = looks[name]
                for in_play in (True, False):
                    alpha = None if in_play else FADED_ALPHA
                    agent = SceneEntity(frame_id=WORLD, id=name)
                    agent.metadata.add(key="role", value=role)
                    agent.metadata.add(key="in_play", value=str(in_play).lower())
                    agent.spheres.append(
                        SpherePrimitive(
                            pose=_pose((0, 0), 0.5),
                            size=Vector3(x=diameter, y=diameter, z=diameter),
                            color=_color(rgba, alpha),
                        )
                    )
                    agent.texts.append(
                        TextPrimitive(
                            pose=_pose((0, 0), 1.0),
                            billboard=True,
                            font_size=14.0,
                            scale_invariant=True,
                            color=_color(rgba, alpha),
                            text=name,
                        )
                    )
                    self.agent[(role, j, in_play)] = agent
        self.sensor: list[SceneEntity] = []
        for name in self.pursuers:
            sensor = SceneEntity(frame_id=WORLD, id=f"{name}/sensor")
            # Ring points are relative to the pursuer: the same bytes every frame, which
            # zstd folds; only the pose moves.
            for radius, rgba in ((cfg.rc, RC_RING_RGBA), (cfg.rd, RD_RING_RGBA)):
                sensor.lines.append(_line(LinePrimitive.LINE_LOOP, radius * _CIRCLE, rgba, 0.25))
            self.sensor.append(sensor)
        self.link = {
            regime: _line(
                LinePrimitive.LINE_LIST,
                [(0, 0), (0, 0)],
                LINK_RGBA[regime],
                0.35 if regime != MISSING else 0.15,
            )
            for regime in (FRESH, DELAYED, MISSING)
        }
        self.stale_marker = SpherePrimitive(
            pose=_pose((0, 0), 0.3),
            size=Vector3(x=1.0, y=1.0, z=1.0),
            color=_color(LINK_RGBA[DELAYED], 0.6),
        )
        self.stale_line = _line(
            LinePrimitive.LINE_LIST, [(0, 0), (0, 0)], (*LINK_RGBA[DELAYED][:3], 0.4), 0.12
        )
        self.capture = {}
        for evader in self.evaders:
            mark = SceneEntity(frame_id=WORLD, id=f"{evader}/capture")
            mark.lines.append(
                _line(
                    LinePrimitive.LINE_LIST,
                    [(-1.5, -1.5), (1.5, 1.5), (-1.5, 1.5), (1.5, -1.5)],
                    CAPTURE_RGBA,
                    0.4,
                )
            )
            self.capture[evader] = mark


@functools.lru_cache(maxsize=32)
def _agent_looks(cfg: EnvConfig) -> dict[str, tuple[tuple[float, ...], float]]:
    """Agent id -> (MJCF rgba of its sphere, drawn diameter in cells)."""
    from crs_mujoco.physics import agent_names, env_spec

    model = env_spec(cfg).compile()
    out = {}
    for name in agent_names(cfg):
        geom = model.geom(f"{name}/sphere")
        diameter = max(2 * float(geom.size[0]), MIN_SPHERE_CELLS)
        out[name] = (tuple(float(c) for c in geom.rgba), diameter)
    return out


@functools.lru_cache(maxsize=32)
def _scene_parts(cfg: EnvConfig) -> _SceneParts:
    return _SceneParts(cfg)


def _move(position, xy, dx: float = 0.0) -> None:
    position.x, position.y = float(xy[0]) + dx, float(xy[1]) + dx


def _set_line(line: LinePrimitive, a, b) -> None:
    _move(line.points[0], a)
    _move(line.points[1], b)


def scene_update(
    trace: EpisodeTrace, t: int, time_ns: int, trail: int, trails: dict | None = None
) -> SceneUpdate:
    """The `/scene` message of frame t (`trails`: `_trail_points(trace)`, to reuse)."""
    cfg = trace.config
    parts = _scene_parts(cfg)
    trails = trails if trails is not None else _trail_points(trace)
    frame = trace.frames[t]
    stamp = _stamp(time_ns)
    scene = SceneUpdate()
    entities = scene.entities

    def add(template: SceneEntity) -> SceneEntity:
        entity = entities.add()
        entity.CopyFrom(template)
        entity.timestamp.CopyFrom(stamp)
        return entity

    add(parts.arena)
    lo = max(0, t - trail)
    for role, ids, pos, in_play in (
        ("pursuer", parts.pursuers, frame.pursuer_pos, frame.pursuer_in_play),
        ("evader", parts.evaders, frame.evader_pos, frame.evader_in_play),
    ):
        for j in range(len(ids)):
            agent = add(parts.agent[(role, j, bool(in_play[j]))])
            _move(agent.spheres[0].pose.position, pos[j])
            _move(agent.texts[0].pose.position, pos[j], 1.2)
            if t > lo:
                line = agent.lines.add()
                line.CopyFrom(parts.trail[role])
                line.points.extend(trails[(role, j)][lo : t + 1])

    for i in range(len(parts.pursuers)):
        if not frame.pursuer_in_play[i]:
            continue
        sensor = add(parts.sensor[i])
        centre = frame.pursuer_pos[i]
        for ring in sensor.lines:
            _move(ring.pose.position, centre)
        for k, evader in enumerate(parts.evaders):
            if not frame.evader_in_play[k]:
                continue
            regime = int(frame.regime[i, k])
            link = sensor.lines.add()
            link.CopyFrom(parts.link[regime])
            _set_line(link, centre, frame.evader_pos[k])
            sensor.metadata.add(key=f"regime/{evader}", value=REGIME_NAMES[regime])
            if regime == DELAYED:
                stale = frame.perceived_pos[i, k]
                marker = sensor.spheres.add()
                marker.CopyFrom(parts.stale_marker)
                _move(marker.pose.position, stale)
                line = sensor.lines.add()
                line.CopyFrom(parts.stale_line)
                _set_line(line, stale, frame.evader_pos[k])

    for k, evader in enumerate(parts.evaders):
        if frame.evader_captured[k]:
            mark = add(parts.capture[evader])
            _move(mark.lines[0].pose.position, frame.evader_pos[k])
    return scene


def transforms(trace: EpisodeTrace, t: int, time_ns: int) -> FrameTransforms:
    """The `/tf` message of frame t: world -> every agent."""
    frame = trace.frames[t]
    pursuers, evaders = agent_ids(trace.config)
    stamp = _stamp(time_ns)
    out = FrameTransforms()
    for ids, pos in ((pursuers, frame.pursuer_pos), (evaders, frame.evader_pos)):
        for j, name in enumerate(ids):
            out.transforms.append(
                FrameTransform(
                    timestamp=stamp,
                    parent_frame_id=WORLD,
                    child_frame_id=name,
                    translation=Vector3(x=float(pos[j][0]), y=float(pos[j][1]), z=0.0),
                    rotation=_IDENTITY,
                )
            )
    return out


def _reward_block(step: Step | None, role: str, j: int) -> dict:
    if step is None:
        return {"total": 0.0, **{name.split("/")[1]: 0.0 for name in TERM_NAMES}}
    reward = step.pursuer_reward if role == "pursuer" else step.evader_reward
    terms = step.pursuer_terms if role == "pursuer" else step.evader_terms
    return {"total": float(reward[j]), **{n.split("/")[1]: float(terms[n][j]) for n in TERM_NAMES}}


def metrics(trace: EpisodeTrace, t: int, index: int) -> dict:
    """The `/metrics` message of frame t (JSON object; see `metrics_schema`)."""
    frame = trace.frames[t]
    step = trace.steps[t - 1] if t > 0 else None
    pursuers, evaders = agent_ids(trace.config)
    d = np.sqrt(((frame.pursuer_pos[:, None, :] - frame.evader_pos[None, :, :]) ** 2).sum(-1))
    out: dict[str, Any] = {
        "episode_index": index,
        "t": t,
        "outcome": core.OUTCOME_NAMES[step.outcome] if step is not None else "running",
    }
    for role, ids in (("pursuer", pursuers), ("evader", evaders)):
        pos = frame.pursuer_pos if role == "pursuer" else frame.evader_pos
        in_play = frame.pursuer_in_play if role == "pursuer" else frame.evader_in_play
        for j, name in enumerate(ids):
            agent: dict[str, Any] = {
                "x": int(pos[j][0]),
                "y": int(pos[j][1]),
                "in_play": bool(in_play[j]),
                "action": None,
                "mask": None,
                "blocked": False,
                "reward": _reward_block(step, role, j),
            }
            if step is not None:
                action = step.pursuer_action if role == "pursuer" else step.evader_action
                mask = step.pursuer_mask if role == "pursuer" else step.evader_mask
                blocked = step.pursuer_blocked if role == "pursuer" else step.evader_blocked
                agent["action"] = int(action[j])
                agent["mask"] = [int(m) for m in mask[j]]
                agent["blocked"] = bool(blocked[j])
            if role == "pursuer":
                agent["evaders"] = {
                    ev: {
                        "distance": float(d[j, k]),
                        "regime": REGIME_NAMES[int(frame.regime[j, k])],
                        "perceived_x": int(frame.perceived_pos[j, k, 0]),
                        "perceived_y": int(frame.perceived_pos[j, k, 1]),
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


def metrics_schema(config: EnvConfig) -> dict:
    """JSON Schema of the `/metrics` messages for the config's team sizes."""
    pursuers, evaders = agent_ids(config)
    number, integer, boolean = {"type": "number"}, {"type": "integer"}, {"type": "boolean"}
    reward = {
        "type": "object",
        "properties": {"total": number, **{n.split("/")[1]: number for n in TERM_NAMES}},
    }

    def agent(extra: dict) -> dict:
        return {
            "type": "object",
            "properties": {
                "x": integer,
                "y": integer,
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
            "perceived_x": integer,
            "perceived_y": integer,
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
    pursuers, evaders = agent_ids(trace.config)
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


# -- writing --------------------------------------------------------------------------
def _json_meta(values: dict[str, Any]) -> dict[str, str]:
    """MCAP metadata values are strings: scalars as text, the rest as JSON."""
    return {
        k: v if isinstance(v, str) else json.dumps(v, sort_keys=True) for k, v in values.items()
    }


class LogWriter:
    """Writes episodes into one MCAP file; the file appears (atomically) on `close()`.

    `labels` describe the whole file (run folder, phase, policies); `provenance` is
    `records.provenance()`; `trail` is the number of past positions drawn per agent.
    """

    def __init__(
        self,
        path: Path,
        labels: dict[str, Any] | None = None,
        provenance: dict[str, Any] | None = None,
        trail: int = 20,
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.labels = dict(labels or {})
        self.provenance = dict(provenance or {})
        self.trail = trail
        fd, tmp = tempfile.mkstemp(
            dir=self.path.parent, prefix=f".{self.path.name}.", suffix=".tmp"
        )
        self._tmp = Path(tmp)
        self._file = os.fdopen(fd, "wb")
        self._writer = McapWriter(
            self._file, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD
        )
        self._writer.start(profile="", library="crs_mujoco")
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self._shape: tuple[int, int] | None = None
        self._configs: list[EnvConfig] = []
        self.episodes: list[dict[str, Any]] = []
        self.next_time_ns = 0
        self.messages = 0

    def _register(self, config: EnvConfig) -> None:
        shape = (config.n_pursuers, config.n_evaders)
        if self._shape is None:
            self._shape = shape
            w = self._writer
            for topic, cls in (("/scene", SceneUpdate), ("/tf", FrameTransforms), ("/events", Log)):
                self._channels[topic] = w.register_channel(
                    topic=topic, message_encoding="protobuf", schema_id=register_schema(w, cls)
                )
            schema = w.register_schema(
                name=METRICS_SCHEMA,
                encoding="jsonschema",
                data=json.dumps(metrics_schema(config)).encode(),
            )
            self._channels["/metrics"] = w.register_channel(
                topic="/metrics", message_encoding="json", schema_id=schema
            )
            self._sequence = dict.fromkeys(self._channels, 0)
        elif shape != self._shape:
            raise ValueError(
                f"{self.path}: an episode with {shape[0]} pursuers / {shape[1]} evaders cannot "
                f"join a log of {self._shape[0]} / {self._shape[1]}: one team size per file"
            )
        if config not in self._configs:
            self._configs.append(config)

    def _put(self, topic: str, data: bytes, time_ns: int) -> None:
        self._writer.add_message(
            channel_id=self._channels[topic],
            log_time=time_ns,
            publish_time=time_ns,
            data=data,
            sequence=self._sequence[topic],
        )
        self._sequence[topic] += 1
        self.messages += 1

    def add(self, trace: EpisodeTrace) -> None:
        """Append one recorded episode (finished, or cut short: it is logged as it is)."""
        if not trace.frames:
            raise ValueError("an episode trace without frames cannot be logged")
        self._register(trace.config)
        index = len(self.episodes)
        period_ns = round(control_period_s(trace.config) * 1e9)
        start = self.next_time_ns
        trails = _trail_points(trace)
        for t in range(len(trace.frames)):
            now = start + t * period_ns
            scene = scene_update(trace, t, now, self.trail, trails)
            self._put("/tf", transforms(trace, t, now).SerializeToString(), now)
            self._put("/scene", scene.SerializeToString(), now)
            self._put("/metrics", json.dumps(metrics(trace, t, index)).encode(), now)
            for level, text in events(trace, t, index):
                log = Log(timestamp=_stamp(now), level=level, message=text, name="crs_mujoco")
                self._put("/events", log.SerializeToString(), now)
        end = start + (len(trace.frames) - 1) * period_ns
        self.next_time_ns = end + (1 + PHASE_SEPARATION_PERIODS) * period_ns
        entry = {
            "index": index,
            "labels": trace.labels,
            "seed_entropy": trace.seed_entropy,
            "seed_key": trace.seed_key,
            "episode": trace.episode,
            "steps": trace.length,
            "outcome": trace.outcome,
            "start_time_ns": start,
            "end_time_ns": end,
            "period_ns": period_ns,
            "config": trace.config.to_dict(),
        }
        self.episodes.append(entry)
        self._writer.add_metadata(EPISODE_META, _json_meta(entry))

    def close(self) -> Path:
        """Finish the file (metadata, attachments, summary) and move it into place."""
        w = self._writer
        w.add_metadata(
            LOG_META,
            _json_meta(
                {
                    "labels": self.labels,
                    "episodes": len(self.episodes),
                    "time_epoch": "t = 0 of the first episode; log_time = publish_time = "
                    "simulation time in ns",
                    "units": "grid cells as metres in frame 'world'",
                    **self.provenance,
                }
            ),
        )
        for n, config in enumerate(self._configs):
            name = "model.xml" if len(self._configs) == 1 else f"model-{n}.xml"
            w.add_attachment(0, 0, name, "application/xml", _compiled_xml(config).encode())
        configs = [c.to_dict() for c in self._configs]
        w.add_attachment(
            0,
            0,
            "config.json",
            "application/json",
            json.dumps(
                {"labels": self.labels, "configs": configs, **self.provenance}, indent=2
            ).encode(),
        )
        w.finish()
        self._file.close()
        os.chmod(self._tmp, 0o644)
        os.replace(self._tmp, self.path)
        return self.path

    def abort(self) -> None:
        """Drop the unfinished file."""
        try:
            self._file.close()
        finally:
            self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, kind, value, tb) -> None:
        if kind is None:
            self.close()
        else:
            self.abort()


def write_log(
    path: Path,
    traces: Iterable[EpisodeTrace],
    labels: dict[str, Any] | None = None,
    provenance: dict[str, Any] | None = None,
    trail: int = 20,
) -> Path:
    """Write the traces into one MCAP file at `path` (atomically)."""
    with LogWriter(path, labels, provenance, trail) as writer:
        for trace in traces:
            writer.add(trace)
    return Path(path)


# -- reading --------------------------------------------------------------------------
@dataclass
class LogContents:
    """What a crs_mujoco log holds, decoded."""

    path: Path
    meta: dict[str, Any]
    episodes: list[dict[str, Any]]
    """The `crs_mujoco.episode` metadata records, in order."""
    traces: list[EpisodeTrace]
    """One per episode, rebuilt from `/metrics`."""
    tf_positions: list[dict[str, np.ndarray]] = field(default_factory=list)
    """Per episode: agent id -> (T + 1, 2) positions from `/tf`."""
    events: list[tuple[int, int, str]] = field(default_factory=list)
    """(time_ns, level, message) of every `/events` message."""
    attachments: dict[str, tuple[str, bytes]] = field(default_factory=dict)
    """name -> (media type, data)."""
    schemas: dict[str, str] = field(default_factory=dict)
    """topic -> schema name."""
    message_count: int = 0


def _unjson(values: dict[str, str]) -> dict[str, Any]:
    out = {}
    for k, v in values.items():
        try:
            out[k] = json.loads(v)
        except json.JSONDecodeError:
            out[k] = v
    return out


def _trace_from_metrics(entry: dict, messages: list[dict]) -> EpisodeTrace:
    config = EnvConfig.from_dict(entry["config"])
    pursuers, evaders = agent_ids(config)
    trace = EpisodeTrace(
        config=config,
        seed_entropy=int(entry["seed_entropy"]),
        seed_key=int(entry["seed_key"]),
        episode=int(entry["episode"]),
        labels=entry.get("labels") or {},
    )
    regime_code = {name: i for i, name in enumerate(REGIME_NAMES)}
    outcome_code = {name: i for i, name in enumerate(core.OUTCOME_NAMES)}
    for m in messages:
        p = [m[n] for n in pursuers]
        e = [m[n] for n in evaders]
        frame = Frame(
            t=int(m["t"]),
            pursuer_pos=np.array([[a["x"], a["y"]] for a in p], dtype=np.int64),
            evader_pos=np.array([[a["x"], a["y"]] for a in e], dtype=np.int64),
            pursuer_in_play=np.array([a["in_play"] for a in p], dtype=bool),
            evader_in_play=np.array([a["in_play"] for a in e], dtype=bool),
            regime=np.array(
                [[regime_code[a["evaders"][ev]["regime"]] for ev in evaders] for a in p],
                dtype=np.int8,
            ).reshape(len(p), len(e)),
            perceived_pos=np.array(
                [
                    [
                        [a["evaders"][ev]["perceived_x"], a["evaders"][ev]["perceived_y"]]
                        for ev in evaders
                    ]
                    for a in p
                ],
                dtype=np.int64,
            ).reshape(len(p), len(e), 2),
            evader_captured=np.array([a["captured"] for a in e], dtype=bool),
        )
        if frame.t > 0:
            prev = trace.frames[-1]
            trace.steps.append(
                Step(
                    t=frame.t,
                    pursuer_action=np.array([a["action"] for a in p], dtype=np.int64),
                    evader_action=np.array([a["action"] for a in e], dtype=np.int64),
                    pursuer_mask=np.array([a["mask"] for a in p], dtype=bool),
                    evader_mask=np.array([a["mask"] for a in e], dtype=bool),
                    pursuer_reward=np.array([a["reward"]["total"] for a in p]),
                    evader_reward=np.array([a["reward"]["total"] for a in e]),
                    pursuer_terms={
                        n: np.array([a["reward"][n.split("/")[1]] for a in p]) for n in TERM_NAMES
                    },
                    evader_terms={
                        n: np.array([a["reward"][n.split("/")[1]] for a in e]) for n in TERM_NAMES
                    },
                    captured=frame.evader_captured & ~prev.evader_captured,
                    pursuer_left=prev.pursuer_in_play & ~frame.pursuer_in_play,
                    evader_left=prev.evader_in_play & ~frame.evader_in_play,
                    pursuer_blocked=np.array([a["blocked"] for a in p], dtype=bool),
                    evader_blocked=np.array([a["blocked"] for a in e], dtype=bool),
                    outcome=outcome_code[m["outcome"]],
                )
            )
        trace.frames.append(frame)
    return trace


def read_log(path: Path) -> LogContents:
    """Decode a crs_mujoco MCAP log. A truncated, corrupt or foreign file raises LogError."""
    from mcap.reader import make_reader

    path = Path(path)
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    try:
        with path.open("rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None:
                raise LogError(f"{path}: the MCAP file has no summary section (was it truncated?)")
            schemas = {
                ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()
            }
            meta: dict[str, Any] = {}
            episodes: list[dict[str, Any]] = []
            for record in reader.iter_metadata():
                if record.name == LOG_META:
                    meta = _unjson(record.metadata)
                elif record.name == EPISODE_META:
                    episodes.append(_unjson(record.metadata))
            attachments = {a.name: (a.media_type, bytes(a.data)) for a in reader.iter_attachments()}
            starts = [int(e["start_time_ns"]) for e in episodes]
            per_episode: list[list[dict]] = [[] for _ in episodes]
            tf: list[dict[str, list]] = [{} for _ in episodes]
            log_events: list[tuple[int, int, str]] = []
            count = 0
            last_time = -1
            for _schema, channel, message in reader.iter_messages(log_time_order=False):
                count += 1
                if message.log_time < last_time:
                    raise LogError(f"{path}: log times go backwards at message {count}")
                last_time = message.log_time
                if channel.topic == "/metrics":
                    m = json.loads(message.data)
                    per_episode[m["episode_index"]].append(m)
                elif channel.topic == "/tf":
                    index = _episode_at(starts, episodes, message.log_time)
                    decoded = FrameTransforms.FromString(message.data)
                    for tr in decoded.transforms:
                        tf[index].setdefault(tr.child_frame_id, []).append(
                            (tr.translation.x, tr.translation.y)
                        )
                elif channel.topic == "/events":
                    decoded = Log.FromString(message.data)
                    log_events.append((message.log_time, decoded.level, decoded.message))
    except LogError:
        raise
    except Exception as err:  # the mcap reader raises many kinds on damaged input
        raise LogError(
            f"{path}: not a readable MCAP log ({type(err).__name__}: {err}); "
            "the file may be truncated or corrupt"
        ) from None
    if not meta:
        raise LogError(f"{path}: an MCAP file, but not a crs_mujoco log (no {LOG_META} metadata)")
    try:
        traces = [_trace_from_metrics(e, msgs) for e, msgs in zip(episodes, per_episode)]
    except (KeyError, TypeError, ValueError, IndexError) as err:
        raise LogError(
            f"{path}: /metrics messages are not what crs_mujoco writes ({err!r})"
        ) from None
    return LogContents(
        path=path,
        meta=meta,
        episodes=episodes,
        traces=traces,
        tf_positions=[{k: np.array(v) for k, v in d.items()} for d in tf],
        events=log_events,
        attachments=attachments,
        schemas=schemas,
        message_count=count,
    )


def _episode_at(starts: list[int], episodes: list[dict], time_ns: int) -> int:
    """Index of the episode whose time range holds `time_ns` (`starts`: their start times)."""
    i = bisect.bisect_right(starts, time_ns) - 1
    if i < 0 or time_ns > episodes[i]["end_time_ns"]:
        raise LogError(f"a message at {time_ns} ns lies outside every episode's time range")
    return i


def summarize_log(contents: LogContents) -> dict[str, Any]:
    """Episodes, steps and outcomes of a decoded log."""
    outcomes: dict[str, int] = {}
    for e in contents.episodes:
        outcomes[e["outcome"]] = outcomes.get(e["outcome"], 0) + 1
    return {
        "file": str(contents.path),
        "episodes": len(contents.episodes),
        "steps": sum(int(e["steps"]) for e in contents.episodes),
        "messages": contents.message_count,
        "outcomes": outcomes,
        "labels": contents.meta.get("labels", {}),
        "per_episode": [
            {
                "index": e["index"],
                "labels": e.get("labels", {}),
                "steps": e["steps"],
                "outcome": e["outcome"],
            }
            for e in contents.episodes
        ],
    }


# -- re-simulation --------------------------------------------------------------------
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
    in-play flags, the sensor regimes, the rewards and each of their terms and the
    outcome. Returns up to `limit` divergences (none: the log is reproduced bit for bit).
    """
    from crs_mujoco.batched import BatchedPursuit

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


def _verify_frame(check: _Checker, t: int, frame: Frame, state, regime, tf, names) -> None:
    check(t, "pursuer positions", frame.pursuer_pos, state.pursuer_pos[0])
    check(t, "evader positions", frame.evader_pos, state.evader_pos[0])
    check(t, "pursuers in play", frame.pursuer_in_play, state.pursuer_in_play[0])
    check(t, "evaders in play", frame.evader_in_play, state.evader_in_play[0])
    check(t, "sensor regimes", frame.regime, regime)
    positions = np.concatenate([state.pursuer_pos[0], state.evader_pos[0]]).astype(float)
    for j, name in enumerate(names):
        logged = tf[name][t] if name in tf and t < len(tf[name]) else None
        check(t, f"/tf pose of {name}", logged, positions[j])


def _verify_episode(
    i: int, trace: EpisodeTrace, tf: dict, env, found: list[Divergence], limit: int
) -> None:
    check = _Checker(i, found)
    names = sum(agent_ids(trace.config), [])
    env.reset_streams([trace.seed_entropy], [trace.seed_key], [trace.episode])
    _verify_frame(check, 0, trace.frames[0], env.state, env.obs.perception.regime[0], tf, names)
    for step, frame in zip(trace.steps, trace.frames[1:]):
        if len(found) >= limit:
            return
        t = frame.t
        result = env.step(step.pursuer_action[None], step.evader_action[None])
        info = result.info
        _verify_frame(check, t, frame, env.state, info["regime"][0], tf, names)
        check(t, "pursuer rewards", step.pursuer_reward, result.pursuer_reward[0])
        check(t, "evader rewards", step.evader_reward, result.evader_reward[0])
        for name in TERM_NAMES:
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


def iter_log_files(paths: Sequence[Path]) -> Iterator[Path]:
    """MCAP files among `paths` (a folder contributes its `*.mcap`, recursively)."""
    for p in map(Path, paths):
        if p.is_dir():
            yield from sorted(p.rglob("*.mcap"))
        else:
            yield p


# -- choosing and writing the episodes of a training or evaluation -------------------
PHASES = ("train", "test")
LAYOUTS = ("episode", "batch")


@dataclass(frozen=True)
class LogSelection:
    """Which episodes of which phase are logged (`--log-episodes`).

    Grammar: comma-separated items `[PHASE:]EPISODES`, PHASE `train` or `test` (default
    `test`), EPISODES one of `all`, `all/S` (every S-th from 0), `N`, `A-B` (inclusive)
    or `A-B/S` (every S-th from A); the whole spec may be `none`. Episode numbers count within the phase, per run,
    from 0. `runs` (None: every run) restricts the runs (their index in the trainer).
    Example: `train:0-999/100,test:0-4`.
    """

    ranges: tuple[tuple[str, int, int, int], ...] = ()
    """(phase, first, last, stride); last = -1 means no end."""
    runs: tuple[int, ...] | None = None

    @classmethod
    def parse(cls, spec: str, runs: str | None = None) -> LogSelection:
        spec = spec.strip()
        ranges = []
        if spec and spec != "none":
            for item in spec.split(","):
                item = item.strip()
                phase, _, episodes = item.rpartition(":")
                phase = phase or "test"
                if phase not in PHASES:
                    raise ValueError(
                        f"--log-episodes item {item!r}: phase {phase!r} is not one of {PHASES}"
                    )
                ranges.append((phase, *_parse_range(item, episodes)))
        chosen = None
        if runs is not None and runs.strip() not in ("", "all"):
            try:
                chosen = tuple(sorted({int(r) for r in runs.split(",")}))
            except ValueError:
                raise ValueError(
                    f"--log-runs={runs!r} is invalid: expected 'all' or run indices like 0,2"
                ) from None
            if any(r < 0 for r in chosen):
                raise ValueError(f"--log-runs={runs!r} is invalid: run indices are >= 0")
        return cls(tuple(ranges), chosen)

    @property
    def empty(self) -> bool:
        return not self.ranges

    def wants(self, phase: str, run: int, episode: int) -> bool:
        if self.runs is not None and run not in self.runs:
            return False
        for p, first, last, stride in self.ranges:
            if p == phase and episode >= first and (last < 0 or episode <= last):
                if (episode - first) % stride == 0:
                    return True
        return False


def _parse_range(item: str, text: str) -> tuple[int, int, int]:
    allowed = "expected all, all/S, N, A-B or A-B/S with integers 0 <= A <= B and S >= 1"
    body, _, stride_text = text.partition("/")
    try:
        stride = int(stride_text) if stride_text else 1
        if body == "all":
            a, b = 0, -1
        elif "-" in body:
            a, b = (int(x) for x in body.split("-", 1))
        else:
            a = b = int(body)
    except ValueError:
        raise ValueError(f"--log-episodes item {item!r} is invalid: {allowed}") from None
    if a < 0 or (b < a and body != "all") or stride < 1:
        raise ValueError(f"--log-episodes item {item!r} is invalid: {allowed}")
    return a, b, stride


_WRITERS: dict[str, LogWriter] = {}
"""Open log files of the process that writes them (the background writer, or this one)."""


def _write_task(
    path: str,
    name: str,
    labels: dict,
    provenance: dict,
    trail: int,
    trace: EpisodeTrace | None,
    close: bool,
) -> dict | None:
    """Add `trace` to the log file `name` (opened on first use); close it when asked.

    Returns the closed file's index entry, or None while it stays open.
    """
    writer = _WRITERS.get(name)
    if writer is None:
        writer = _WRITERS[name] = LogWriter(Path(path), labels, provenance, trail)
    try:
        if trace is not None:
            writer.add(trace)
        if not close:
            return None
        _WRITERS.pop(name)
        closed = writer.close()
    except BaseException:
        _WRITERS.pop(name, None)
        writer.abort()
        raise
    return {
        "file": name,
        "path": str(closed),
        "phase": labels.get("phase"),
        "episodes": [
            {
                **{k: e["labels"].get(k) for k in ("run", "cell", "seed")},
                "episode": e["episode"],
                "steps": e["steps"],
                "outcome": e["outcome"],
                "start_time_ns": e["start_time_ns"],
                "end_time_ns": e["end_time_ns"],
            }
            for e in writer.episodes
        ],
    }


def _serve() -> None:
    """The writer process: `_write_task` argument tuples in on stdin, results out on stdout.

    Every message is one pickle; a result is ("ok", entry) or ("error", text).
    """
    import pickle
    import traceback

    inbox, outbox = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr  # anything printed must not corrupt the result stream
    while True:
        try:
            args = pickle.load(inbox)
        except EOFError:
            break
        try:
            reply = ("ok", _write_task(*args))
        except BaseException as err:  # reported to the training process, which raises
            reply = ("error", f"{type(err).__name__}: {err}\n{traceback.format_exc()}")
        pickle.dump(reply, outbox)
        outbox.flush()
    for writer in list(_WRITERS.values()):
        writer.abort()


class _BackgroundWriter:
    """One writer process (`python -c ... _serve()`, a fresh interpreter: neither a fork of
    a process running torch threads nor a re-import of the caller's main script), fed
    through two threads so that the training thread never waits on the pipe."""

    def __init__(self) -> None:
        import queue
        import subprocess
        import threading

        self.proc = subprocess.Popen(
            [sys.executable, "-c", "from crs_mujoco.mcaplog import _serve; _serve()"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
        )
        self.outgoing: queue.Queue = queue.Queue()
        self.replies: queue.Queue = queue.Queue()
        self.sent = self.received = 0
        self.sender = threading.Thread(target=self._send, daemon=True)
        self.receiver = threading.Thread(target=self._receive, daemon=True)
        self.sender.start()
        self.receiver.start()

    def _send(self) -> None:
        while (data := self.outgoing.get()) is not None:
            try:
                self.proc.stdin.write(data)
                self.proc.stdin.flush()
            except (BrokenPipeError, OSError):
                return
        self.proc.stdin.close()

    def _receive(self) -> None:
        import pickle

        while True:
            try:
                self.replies.put(pickle.load(self.proc.stdout))
            except (EOFError, OSError, pickle.UnpicklingError):
                self.replies.put(("error", "the log writer process ended unexpectedly"))
                return

    def submit(self, args: tuple) -> None:
        import pickle

        self.outgoing.put(pickle.dumps(args, protocol=pickle.HIGHEST_PROTOCOL))
        self.sent += 1

    def results(self, wait: bool) -> Iterator[dict | None]:
        """Entries of the tasks finished so far (all of them when `wait`)."""
        import queue

        while self.received < self.sent:
            try:
                kind, value = self.replies.get(block=wait)
            except queue.Empty:
                return
            self.received += 1
            if kind == "error":
                raise RuntimeError(f"writing an MCAP log failed: {value}")
            yield value

    def close(self) -> None:
        self.outgoing.put(None)
        self.sender.join()
        self.proc.wait()
        self.receiver.join(timeout=5)


class EpisodeLogger:
    """Logs the selected episodes of a `Trainer` into `folder` as MCAP files.

    Layout `episode` (default): one file per episode, `PHASE/runRRR-epEEEEEE.mcap`,
    written as soon as the episode ends, so a killed training keeps every episode
    logged before the kill; a resumed training rewrites identical files. Layout `batch`:
    one file per phase, `PHASE.mcap`, holding that phase's logged episodes of every run
    in the order they ended, finished when the phase ends (a phase killed before its
    end leaves no batch file). `index.json` lists every file with its episodes (run,
    cell, seed, episode, steps, outcome, time range) and is rewritten atomically after
    each file.

    With `background=True` (the default) the files are encoded and written by one
    writer process (started at the first logged episode), so that building the messages (pure Python, about half a
    millisecond a frame) runs beside the training instead of inside its locksteps; the
    training process only records the episode and hands it over. `close()` waits for
    the writer. A worker error surfaces at the next hand-over or at `close()`.
    """

    def __init__(
        self,
        folder: Path,
        selection: LogSelection,
        layout: str = "episode",
        labels: dict[str, Any] | None = None,
        provenance: dict[str, Any] | None = None,
        trail: int = 20,
        background: bool = True,
    ) -> None:
        if layout not in LAYOUTS:
            raise ValueError(f"log layout {layout!r} is invalid: expected one of {LAYOUTS}")
        self.folder = Path(folder)
        self.selection = selection
        self.layout = layout
        self.labels = dict(labels or {})
        self.provenance = dict(provenance or {})
        self.trail = trail
        self.background = background
        self.index_path = self.folder / "index.json"
        self.index: dict[str, dict] = {}
        if self.index_path.is_file():
            try:
                previous = json.loads(self.index_path.read_text())
                self.index = {entry["file"]: entry for entry in previous.get("files", [])}
            except (json.JSONDecodeError, KeyError, TypeError):
                self.index = {}
        self._open_batches: dict[str, set[tuple[int, int]]] = {}
        self._expected: dict[str, int] = {}
        """Selected episodes per phase (counted once)."""
        self._writer: _BackgroundWriter | None = None
        self.trainer = None
        self.written: list[Path] = []

    def attach(self, trainer) -> None:
        """Record `trainer`'s selected episodes from now on."""
        from crs_mujoco.trace import EpisodeRecorder

        self.trainer = trainer
        trainer.recorder = EpisodeRecorder(self._select, self._labels, self._finish)

    def _select(self, run: int, episode: int) -> bool:
        phase = self.trainer.phase
        return episode < self.trainer.target() and self.selection.wants(phase, run, episode)

    def _labels(self, run: int, episode: int) -> dict:
        cell, seed = self.trainer.members[run]
        cfg = self.trainer.cells[cell]
        return {
            "phase": self.trainer.phase,
            "run": run,
            "cell": cell,
            "seed": seed,
            "episode": episode,
            "pursuer_policy": cfg.pursuer_policy,
            "evader_policy": cfg.evader_policy,
        }

    def _finish(self, trace: EpisodeTrace) -> None:
        phase = trace.labels["phase"]
        if self.layout == "episode":
            name = f"{phase}/run{trace.labels['run']:03d}-ep{trace.episode:06d}.mcap"
            self._submit(name, phase, trace, close=True)
        else:
            logged = self._open_batches.setdefault(phase, set())
            logged.add((trace.labels["run"], trace.episode))
            over = self._phase_over(phase, logged)
            if over:
                del self._open_batches[phase]
            self._submit(f"{phase}.mcap", phase, trace, close=over)

    def _phase_over(self, phase: str, logged: set[tuple[int, int]]) -> bool:
        """Every selected episode of the phase has been logged (only those are logged)."""
        if phase not in self._expected:
            t = self.trainer
            target = t.run.train_episodes if phase == "train" else t.run.test_episodes
            self._expected[phase] = sum(
                self.selection.wants(phase, run, ep) for run in range(t.K) for ep in range(target)
            )
        return len(logged) >= self._expected[phase]

    def _submit(self, name: str, phase: str, trace: EpisodeTrace | None, close: bool) -> None:
        args = (
            str(self.folder / name),
            name,
            {**self.labels, "phase": phase},
            self.provenance,
            self.trail,
            trace,
            close,
        )
        if not self.background:
            self._closed(_write_task(*args))
            return
        if self._writer is None:
            self._writer = _BackgroundWriter()
        self._writer.submit(args)
        self._collect(wait=False)

    def _collect(self, wait: bool) -> None:
        for entry in self._writer.results(wait):
            self._closed(entry)

    def _closed(self, entry: dict | None) -> None:
        if entry is None:
            return
        self.written.append(Path(entry.pop("path")))
        self.index[entry["file"]] = entry
        from crs_mujoco.records import write_json

        write_json(
            self.index_path,
            {
                "layout": self.layout,
                "selection": {
                    "ranges": [list(r) for r in self.selection.ranges],
                    "runs": None if self.selection.runs is None else list(self.selection.runs),
                },
                "files": sorted(self.index.values(), key=lambda e: e["file"]),
            },
        )

    def close(self) -> None:
        """Finish any batch file still open and wait for every file to be written."""
        for phase in list(self._open_batches):
            self._submit(f"{phase}.mcap", phase, None, close=True)
        self._open_batches.clear()
        if self._writer is None:
            return
        try:
            self._collect(wait=True)
        finally:
            self._writer.close()
            self._writer = None
