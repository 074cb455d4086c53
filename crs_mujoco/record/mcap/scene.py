"""The `/scene` and `/tf` messages of a frame: what a viewer draws.

`/scene` (`foxglove.SceneUpdate`): the arena outline (walls or exits), agents as
labelled spheres (their MJCF colours and sizes), trails of the last `trail` positions,
the `rc` / `rd` rings of each pursuer in play, a pursuer -> evader link coloured by
sensor regime (a link an obstacle blocks in its own colour, `blocked/<evader>` in the
metadata; `age/<evader>` the perceived position's age), the old perceived position of a
delayed or a stale link (a marker in the regime's colour), capture markers, and the
episode's obstacles as entities `obstacle/<n>` (cubes and cylinders, physical mode).
`/tf` (`foxglove.FrameTransforms`): `world` -> each agent. Positions are grid cells,
used as metres in the `world` frame.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp

from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.obstacles import segments_blocked
from crs_mujoco.game.sensor import DELAYED, MISSING, REGIME_NAMES, STALE
from crs_mujoco.game.sides import team_ids
from crs_mujoco.record.style import ARENA_RGBA, PALETTE, REGIME_RGBA
from crs_mujoco.record.trace import EpisodeTrace

WORLD = "world"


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
"""Pursuer -> evader links by sensor regime code (FRESH, DELAYED, MISSING, STALE)."""
CAPTURE_RGBA = PALETTE["capture"]
BLOCKED_RGBA = PALETTE["blocked"]
OBSTACLE_RGBA = PALETTE["obstacle"]
OBSTACLE_HEIGHT = 1.0
"""Height (metres) obstacles are drawn with."""
FADED_ALPHA = 0.25
"""Alpha of an agent out of play."""


def _color(rgba: Sequence[float], alpha: float | None = None) -> Color:
    r, g, b, a = rgba
    return Color(r=r, g=g, b=b, a=a if alpha is None else alpha)


def _point(xy: Sequence[float], z: float = 0.0) -> Point3:
    return Point3(x=float(xy[0]), y=float(xy[1]), z=z)


def stamp(time_ns: int) -> Timestamp:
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
def trail_points(trace: EpisodeTrace) -> dict[tuple[str, int], list[Point3]]:
    """Every agent's position at every frame as a Point3 (build once per trace)."""
    out: dict[tuple[str, int], list[Point3]] = {}
    for j in range(trace.config.n_pursuers):
        out[("pursuer", j)] = [_point(f.pursuer_pos[j], 0.05) for f in trace.frames]
    for k in range(trace.config.n_evaders):
        out[("evader", k)] = [_point(f.evader_pos[k], 0.05) for f in trace.frames]
    return out


def _outline(obstacle: dict) -> np.ndarray:
    """The outline of an obstacle (`Arena.obstacles`' dicts), metres: (N, 2)."""
    cx, cy = obstacle["center"]
    if obstacle["shape"] == "box":
        hx, hy = obstacle["half_size"]
        return np.array(
            [(cx - hx, cy - hy), (cx + hx, cy - hy), (cx + hx, cy + hy), (cx - hx, cy + hy)]
        )
    if obstacle["shape"] == "disc":
        return np.array([cx, cy]) + obstacle["radius"] * _CIRCLE
    raise ValueError(f"obstacle shape {obstacle['shape']!r}: expected 'box' or 'disc'")


class _SceneParts:
    """Prebuilt pieces of the `/scene` entities of one config; a frame copies and moves them
    (copying a built message is several times faster than building it field by field)."""

    def __init__(self, cfg: EnvConfig) -> None:
        self.pursuers, self.evaders = team_ids(cfg)
        arena = cfg.arena
        self.arena = SceneEntity(frame_id=WORLD, id="arena", frame_locked=False)
        self.arena.lines.append(
            _line(
                LinePrimitive.LINE_LOOP,
                arena.outline(),
                ARENA_RGBA[arena.boundary],
                1.0 if arena.walled else 0.3,
            )
        )
        self.arena.metadata.add(key="boundary", value=arena.boundary)
        for n, obstacle in enumerate(arena.obstacles()):
            self.arena.lines.append(
                _line(LinePrimitive.LINE_LOOP, _outline(obstacle), ARENA_RGBA["wall"], 0.6)
            )
            self.arena.metadata.add(key=f"obstacle/{n}", value=obstacle["shape"])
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
        for i, name in enumerate(self.pursuers):
            sensor = SceneEntity(frame_id=WORLD, id=f"{name}/sensor")
            # Ring points are relative to the pursuer: the same bytes every frame, which
            # zstd folds; only the pose moves. Each pursuer has its own radii.
            rings = ((cfg.pursuer_rc[i], RC_RING_RGBA), (cfg.pursuer_rd[i], RD_RING_RGBA))
            for radius, rgba in rings:
                sensor.lines.append(_line(LinePrimitive.LINE_LOOP, radius * _CIRCLE, rgba, 0.25))
            self.sensor.append(sensor)
        self.link = {
            regime: _line(
                LinePrimitive.LINE_LIST,
                [(0, 0), (0, 0)],
                LINK_RGBA[regime],
                0.35 if regime != MISSING else 0.15,
            )
            for regime in range(len(REGIME_NAMES))
        }
        # an old perceived position (a delayed or a stale link): a marker there and a thin
        # line to the evader's true position, in the regime's colour
        self.old_marker = {
            regime: SpherePrimitive(
                pose=_pose((0, 0), 0.3),
                size=Vector3(x=1.0, y=1.0, z=1.0),
                color=_color(LINK_RGBA[regime], 0.6),
            )
            for regime in (DELAYED, STALE)
        }
        self.old_line = {
            regime: _line(
                LinePrimitive.LINE_LIST, [(0, 0), (0, 0)], (*LINK_RGBA[regime][:3], 0.4), 0.12
            )
            for regime in (DELAYED, STALE)
        }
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
    from crs_mujoco.sim.mjcf import agent_names, env_spec

    model = env_spec(cfg).compile()
    out = {}
    for j, name in enumerate(agent_names(cfg)):
        geom = model.geom(f"{name}/sphere")
        # the physical bodies' own radii (one per agent, or one for all); else the MJCF's
        radius = cfg.agent_radii[j] if cfg.physical else float(geom.size[0])
        diameter = max(2 * radius, MIN_SPHERE_CELLS)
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


def obstacle_entities(obstacles: Sequence[dict], now: Timestamp) -> list[SceneEntity]:
    """One entity per obstacle: a cube for a box, a cylinder for a disc."""
    out = []
    for n, o in enumerate(obstacles):
        entity = SceneEntity(frame_id=WORLD, id=f"obstacle/{n}", timestamp=now)
        entity.metadata.add(key="shape", value=o["shape"])
        pose = _pose(o["center"], OBSTACLE_HEIGHT / 2)
        if o["shape"] == "box":
            hx, hy = o["half_size"]
            size = Vector3(x=2 * hx, y=2 * hy, z=OBSTACLE_HEIGHT)
            entity.cubes.append(CubePrimitive(pose=pose, size=size, color=_color(OBSTACLE_RGBA)))
        else:
            d = 2 * o["radius"]
            size = Vector3(x=d, y=d, z=OBSTACLE_HEIGHT)
            entity.cylinders.append(
                CylinderPrimitive(
                    pose=pose,
                    size=size,
                    bottom_scale=1.0,
                    top_scale=1.0,
                    color=_color(OBSTACLE_RGBA),
                )
            )
        out.append(entity)
    return out


def scene_update(
    trace: EpisodeTrace, t: int, time_ns: int, trail: int, trails: dict | None = None
) -> SceneUpdate:
    """The `/scene` message of frame t (`trails`: `trail_points(trace)`, to reuse)."""
    cfg = trace.config
    parts = _scene_parts(cfg)
    trails = trails if trails is not None else trail_points(trace)
    frame = trace.frames[t]
    now = stamp(time_ns)
    scene = SceneUpdate()
    entities = scene.entities

    def add(template: SceneEntity) -> SceneEntity:
        entity = entities.add()
        entity.CopyFrom(template)
        entity.timestamp.CopyFrom(now)
        return entity

    add(parts.arena)
    entities.extend(obstacle_entities(trace.obstacles, now))
    blocked = None
    if trace.obstacles and cfg.occlusion == "block":
        blocked = segments_blocked(
            frame.pursuer_pos[:, None], frame.evader_pos[None], trace.obstacles
        )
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
            if frame.age is not None and frame.age[i, k] >= 0:
                sensor.metadata.add(key=f"age/{evader}", value=str(int(frame.age[i, k])))
            if blocked is not None:
                sensor.metadata.add(key=f"blocked/{evader}", value=str(bool(blocked[i, k])).lower())
                if blocked[i, k]:
                    link.color.CopyFrom(_color(BLOCKED_RGBA))
            if regime in parts.old_marker:
                old = frame.perceived_pos[i, k]
                marker = sensor.spheres.add()
                marker.CopyFrom(parts.old_marker[regime])
                _move(marker.pose.position, old)
                line = sensor.lines.add()
                line.CopyFrom(parts.old_line[regime])
                _set_line(line, old, frame.evader_pos[k])

    for k, evader in enumerate(parts.evaders):
        if frame.evader_captured[k]:
            mark = add(parts.capture[evader])
            _move(mark.lines[0].pose.position, frame.evader_pos[k])
    return scene


def transforms(trace: EpisodeTrace, t: int, time_ns: int) -> FrameTransforms:
    """The `/tf` message of frame t: world -> every agent."""
    frame = trace.frames[t]
    pursuers, evaders = team_ids(trace.config)
    now = stamp(time_ns)
    out = FrameTransforms()
    for ids, pos in ((pursuers, frame.pursuer_pos), (evaders, frame.evader_pos)):
        for j, name in enumerate(ids):
            out.transforms.append(
                FrameTransform(
                    timestamp=now,
                    parent_frame_id=WORLD,
                    child_frame_id=name,
                    translation=Vector3(x=float(pos[j][0]), y=float(pos[j][1]), z=0.0),
                    rotation=_IDENTITY,
                )
            )
    return out
