"""The videos' cameras: what a top-down orthographic view frames, frame by frame.

`CAMERAS`: `arena` frames the whole arena (the MJCF's `top` camera as it is); `agents`
follows the agents in play (`agents_views`): their bounding box, with the pursuers' rd
rings (the parts inside the arena, all that is drawn) across the box's narrower side,
at least `AGENTS_MIN_EXTENT` cells, smoothed over the frames, kept over the arena
(the rule and why: docs/videos.md); `perspective` sees the whole arena at an angle
(`perspective_camera`), the overlays drawn as in the top view.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from crs_mujoco.game.config import EnvConfig
from crs_mujoco.record.trace import Frame
from crs_mujoco.sim.mjcf import TOP_CAMERA, env_spec

CAMERAS = ("arena", "agents", "perspective")
"""`arena`: the whole arena (the MJCF's top camera); `agents`: follows the agents in play;
`perspective`: the whole arena seen at an angle from the south (`perspective_camera`)."""
PERSPECTIVE_ELEVATION = -40.0
"""Degrees below the horizon the perspective camera looks down at the arena's centre."""
PERSPECTIVE_AZIMUTH = 90.0
"""Degrees: the perspective camera stands south of the arena, looking north."""
PERSPECTIVE_DISTANCE = 1.5
"""The perspective camera's distance from the arena's centre, in arena extents."""
AGENTS_MIN_EXTENT = 25.0
"""Smallest vertical extent (cells) of the agents camera: a capture does not zoom to a point."""
AGENT_PAD = 2.0
"""Cells kept around every agent in play by the agents camera."""
RING_PAD = 1.0
"""Cells kept beyond each pursuer's rd ring (which holds its rc ring) by the agents camera."""
CAMERA_SMOOTHING = 0.2
"""Weight of the newest frame's framing in the agents camera's moving average (per frame)."""
CAMERA_WINDOW = 30
"""Frames the agents camera averages over (0.8 ** 30 < 0.002 of the oldest one is left)."""


def perspective_camera(config: EnvConfig):
    """A free MuJoCo camera (`mujoco.MjvCamera`) seeing the whole arena at an angle."""
    import mujoco

    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = (*config.arena.centre, 0.0)
    cam.distance = PERSPECTIVE_DISTANCE * config.arena.extent
    cam.elevation = PERSPECTIVE_ELEVATION
    cam.azimuth = PERSPECTIVE_AZIMUTH
    return cam


@dataclass(frozen=True)
class View:
    """What a top-down orthographic camera frames: its centre and its vertical extent.

    centre: (x, y) in cells (the arena's frame: it spans [0, L] x [0, W]); extent: the
    height of the view in cells (its width is extent * aspect, aspect = width / height of
    the view in pixels).
    """

    centre: tuple[float, float]
    extent: float


class _Framing:
    """Where the agents camera may look: at most the arena view, kept over the arena."""

    def __init__(self, config: EnvConfig, aspect: float, arena_extent: float) -> None:
        arena = config.arena
        self.aspect = float(aspect)
        self.max_extent = float(arena_extent)
        margin = (arena_extent - arena.extent) / 2  # what the arena view shows past a side
        self.lo = (-margin, -margin)
        self.hi = (arena.size[0] + margin, arena.size[1] + margin)
        self.ring_pad = max(AGENT_PAD, max(config.pursuer_rd) + RING_PAD)
        # the rings are drawn inside the arena only: past a wall there is nothing to frame
        self.ring_lo = np.array([-RING_PAD, -RING_PAD])
        self.ring_hi = np.array([arena.size[0] + RING_PAD, arena.size[1] + RING_PAD])

    def boxes(self, frames: Sequence[Frame], rings: bool) -> tuple[np.ndarray, np.ndarray]:
        """(T, 2) lo and hi corners per frame of the agents in play (of all agents where
        none is), each with its pad: AGENT_PAD, and for a pursuer its rd ring when `rings`
        (the part of it inside the arena, as it is drawn, with RING_PAD)."""
        n_p = len(frames[0].pursuer_pos)
        pos = np.stack([np.concatenate([f.pursuer_pos, f.evader_pos]) for f in frames]).astype(
            np.float64
        )  # (T, N, 2)
        in_play = np.stack([np.concatenate([f.pursuer_in_play, f.evader_in_play]) for f in frames])
        in_play |= ~in_play.any(1, keepdims=True)
        pad = np.full(pos.shape[1], AGENT_PAD)
        if rings:
            pad[:n_p] = self.ring_pad
        pad = pad[None, :, None]
        lo, hi = pos - pad, pos + pad
        if rings:  # a ring's box ends RING_PAD past the arena's side, as its drawing does
            agent_lo, agent_hi = pos - AGENT_PAD, pos + AGENT_PAD
            lo = np.minimum(np.maximum(lo, self.ring_lo), agent_lo)
            hi = np.maximum(np.minimum(hi, self.ring_hi), agent_hi)
        lo = np.where(in_play[..., None], lo, np.inf).min(1)
        hi = np.where(in_play[..., None], hi, -np.inf).max(1)
        return lo, hi

    def clip(self, cx: float, cy: float, extent: float) -> tuple[float, float, float]:
        """No larger than the arena view; on an axis where the view is narrower than the
        arena (with the arena view's margin), it stays over the arena."""
        extent = min(extent, self.max_extent)
        out = []
        for c, half, lo, hi in zip(
            (cx, cy), (extent * self.aspect / 2, extent / 2), self.lo, self.hi
        ):
            out.append((lo + hi) / 2 if 2 * half >= hi - lo else min(max(c, lo + half), hi - half))
        return out[0], out[1], extent

    def fit(self, lo, hi, agent_lo, agent_hi) -> tuple[float, float, float]:
        """The target view, clipped: at least AGENTS_MIN_EXTENT high, holding the agents'
        box (agent_lo, agent_hi) and the rings' box (lo, hi) across its narrower side
        (in view units): a view that held the rings' longer side too would leave the
        rest of the frame empty (pursuers side by side along a wall: a wide, low box).
        Centred on the rings' box, moved as little as possible to hold the agents."""
        need = max(agent_hi[1] - agent_lo[1], (agent_hi[0] - agent_lo[0]) / self.aspect)
        rings = min(hi[1] - lo[1], (hi[0] - lo[0]) / self.aspect)
        extent = max(need, rings, AGENTS_MIN_EXTENT)
        cx, cy, extent = self.contain(
            (lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, extent, agent_lo, agent_hi
        )
        return self.clip(cx, cy, extent)

    def contain(self, cx: float, cy: float, extent: float, lo, hi) -> tuple[float, float, float]:
        """The view grown and moved as little as possible to hold the box."""
        hx, hy = extent * self.aspect / 2, extent / 2
        scale = max(1.0, (hi[0] - lo[0]) / 2 / hx, (hi[1] - lo[1]) / 2 / hy)
        hx, hy = hx * scale, hy * scale
        cx = min(max(cx, hi[0] - hx), lo[0] + hx)
        cy = min(max(cy, hi[1] - hy), lo[1] + hy)
        return cx, cy, extent * scale


def agents_views(
    frames: Sequence[Frame],
    config: EnvConfig,
    aspect: float = 1.0,
    arena_extent: float | None = None,
    smoothing: float = CAMERA_SMOOTHING,
) -> list[View]:
    """The agents camera's view of each frame, given the frames before it.

    Per frame, the target is the smallest view (at least AGENTS_MIN_EXTENT cells high)
    holding every agent in play with AGENT_PAD cells around it and, across the narrower
    side of their box, each pursuer's rd ring (with its rc ring) with RING_PAD cells
    beyond, as far as the ring lies inside the arena (the videos draw no ring past a
    wall); along the longer side the rings may be cut, so that the frame is not half
    empty (pursuers side by side along a wall ring a wide, low box). The view moves towards it by
    `smoothing` of the gap in centre and in extent (an exponential moving average; 1
    follows the target exactly), then grows or moves just enough to hold every agent in
    play (with AGENT_PAD), so the average never loses one. It is at most the arena view's
    extent (`arena_extent`, default the arena camera's) and, where it is narrower than the
    arena, kept over the arena (with the arena view's margin): near a wall it does not show
    far outside. The first frame's view is its target.
    """
    if not 0 < smoothing <= 1:
        raise ValueError(f"smoothing={smoothing!r} is invalid: expected 0 < smoothing <= 1")
    if not frames:
        return []
    if arena_extent is None:
        arena_extent = float(env_spec(config).camera(TOP_CAMERA).fovy)
    framing = _Framing(config, aspect, arena_extent)
    ring_lo, ring_hi = framing.boxes(frames, rings=True)
    agent_lo, agent_hi = framing.boxes(frames, rings=False)
    views: list[View] = []
    for t in range(len(frames)):
        tx, ty, te = framing.fit(
            ring_lo[t].tolist(), ring_hi[t].tolist(), agent_lo[t].tolist(), agent_hi[t].tolist()
        )
        if t == 0:
            cx, cy, extent = tx, ty, te
        else:
            cx += smoothing * (tx - cx)
            cy += smoothing * (ty - cy)
            extent += smoothing * (te - extent)
        cx, cy, extent = framing.contain(cx, cy, extent, agent_lo[t].tolist(), agent_hi[t].tolist())
        cx, cy, extent = framing.clip(cx, cy, extent)
        views.append(View((cx, cy), extent))
    return views
