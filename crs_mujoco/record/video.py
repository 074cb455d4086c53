"""Offscreen rendering: top-down frames of an episode with the sensor overlays, and videos.

A `TraceRenderer` owns a one-arena MuJoCo model (`grid.GridDynamics(config, 1)`, the
MJCF of `models/`) and a `mujoco.Renderer` looking through the arena's orthographic
top-down camera. `render(frame, history)` puts the bodies at the frame's cells and adds
overlay geoms to the renderer's scene:

| overlay        | drawn for                                  | colour (`PALETTE` key)         |
|----------------|--------------------------------------------|--------------------------------|
| agent disc     | every agent, under its sphere (faded when out of play) | its shade of its side's MJCF colour (`style.agent_shades`) |
| agent label    | every agent, beside its disc: `P0`, ..., `E0`, ... (`record.legend`) | near-black, white halo |
| rc ring        | each pursuer in play, radius `rc`, inside the arena only | `rc_ring`                |
| rd ring        | each pursuer in play, radius `rd` (dashed), inside the arena only | `rd_ring`       |
| link           | each pursuer in play to each evader in play | `fresh` / `delayed` / `missing` / `stale` (its regime) |
| old position   | a DELAYED link: square at the perceived (t - d) cell; a STALE link: ring at its last report's cell | `delayed` / `stale` |
| trail          | each agent's last `trail` cells, fading    | the agent's colour, faint      |
| capture marker | each captured evader, on its capture cell  | `capture`                      |
| caption        | a band above the view: t, rc, rd, tau, evaders captured | `CAPTION_RGBA` (white on black) |
| legend         | a band below the view: what each overlay colour means (`record.legend`) | white band |

Two cameras look straight down, orthographic (`CAMERAS`): `arena` frames the whole
arena (the MJCF's `top` camera as it is), `agents` follows the agents in play (`View`,
`agents_views`: their bounding box with the pursuers' rd rings across its narrower side,
at least `AGENTS_MIN_EXTENT` cells, smoothed over the frames, kept over the arena). The
caption sits in a band of `CAPTION_BAND_PX` rows above the view and the legend in one of
`legend.LEGEND_BAND_PX` rows below it, never over the arena: the view is rendered
between them, at the frame's width and the rest of its height.

Sizes of the overlays are in pixels (`*_PX`), converted to metres through the view's
orthographic extent at every frame, so a frame reads the same whatever the arena size
or the zoom; sizes the MJCF defines (the spheres) are read from the model. Out-of-play
agents stay where they left (docs/rules.md: One control step, step 6), drawn at
`OUT_OF_PLAY_ALPHA`. `render_trace` turns an `EpisodeTrace` into frames,
`write_video` (`record.encode`) encodes frames into a video file (H.264 in an .mp4,
.mkv or .mov, complete or not at all), and `render_video` does both for several
episodes.

The cameras are `record.camera`'s, the caption band `record.caption`'s, and the GL backend
is chosen by `gl.select_gl_backend`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

import mujoco
import numpy as np

from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.obstacles import segments_blocked
from crs_mujoco.game.sensor import DELAYED, REGIME_NAMES, STALE
from crs_mujoco.record.camera import (
    CAMERA_WINDOW,
    CAMERAS,
    View,
    agents_views,
    perspective_camera,
)
from crs_mujoco.record.caption import caption_band, caption_rows, delay_caption, radii_caption
from crs_mujoco.record.draw import SceneDrawer
from crs_mujoco.record.encode import VIDEO_FORMATS, check_video_path, write_video
from crs_mujoco.record.gl import install_hint, select_gl_backend
from crs_mujoco.record.legend import AgentLabels, legend_band, legend_rows
from crs_mujoco.record.style import PALETTE, REGIME_RGBA, agent_shades
from crs_mujoco.record.trace import EpisodeTrace, Frame
from crs_mujoco.sim.grid import GridDynamics
from crs_mujoco.sim.mjcf import TOP_CAMERA, agent_names, env_spec

HEADING_RGBA = PALETTE["heading"]
TRAIL_ALPHA = (0.05, 0.30)
"""Alpha of a trail's oldest and newest segment (faint: the disc marks the agent)."""
OUT_OF_PLAY_ALPHA = 0.35
"""Alpha of an agent that left play (captured or exited): drawn where it left."""

# -- sizes (pixels of the output frame) -----------------------------------------------
AGENT_PX = 5.0
"""Smallest radius of an agent's disc; a sphere larger than that on screen shows as is."""
RING_PX = 2.0
LINK_PX = 2.0
TRAIL_PX = 3.0
HEADING_PX = 3.0
"""Width of an agent's heading marker: a stroke along its last move from inside its disc
out past its rim (the body of a small planar robot and where it is going); the disc's
centre keeps the agent's colour."""
HEADING_REACH = 2.2
"""Length of the heading marker, in agent disc radii."""
OBSTACLE_DRAWN_HEIGHT = 1.0
"""Metres an obstacle is drawn tall (the top-down view shows its footprint)."""
MARKER_PX = 5.0
"""Half-size of the stale-position square and of the capture cross."""
RING_SEGMENTS = 40
"""Straight segments per ring (at rd = 30 cells in a 100-cell arena, a chord strays 0.4 px
from the circle); every segment is one geom, drawn on its own, so fewer is faster."""
TRAIL_RUN = 4
"""Steps one straight trail segment may span (longer ones fade in visible bands)."""
RD_DASH = 2
"""The rd ring draws every RD_DASH-th segment (dashed); the rc ring is solid."""


# -- frames ---------------------------------------------------------------------------
def _straight_runs(points: np.ndarray, longest: int) -> list[tuple[int, int]]:
    """Split a track (T, 2) into runs (a, b), a < b, each of at most `longest` steps in one
    direction (steps that stay put join any run), so that a straight stretch is one geom.
    """
    runs: list[tuple[int, int]] = []
    start, heading = 0, None
    for s in range(len(points) - 1):
        dx, dy = (int(v) for v in points[s + 1] - points[s])
        if dx == 0 and dy == 0:
            continue
        g = math.gcd(dx, dy)
        step = (dx // g, dy // g)
        if heading is not None and (step != heading or s - start >= longest):
            runs.append((start, s))
            start = s
        heading = step
    if heading is not None:
        runs.append((start, len(points) - 1))
    return runs


def _circle(segments: int) -> np.ndarray:
    """(segments + 1, 2) unit circle points, the first repeated at the end."""
    a = np.linspace(0.0, 2.0 * math.pi, segments + 1)
    return np.stack([np.cos(a), np.sin(a)], -1)


_UNIT_CIRCLE = _circle(RING_SEGMENTS)


def _clipped(points: np.ndarray, lo, hi, every: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The segments points[s] -> points[s + 1] (every `every`-th, s = 0, every, ...) cut
    to the box [lo, hi] (Liang-Barsky): (K, 2) starts and ends of the parts inside it;
    a segment wholly outside is left out."""
    a, b = points[:-1:every], points[1::every]
    d = b - a
    t0, t1 = np.zeros(len(a)), np.ones(len(a))
    keep = np.ones(len(a), dtype=bool)
    for p, q in ((-d, a - lo), (d, hi - a)):
        for axis in (0, 1):
            pa, qa = p[:, axis], q[:, axis]
            keep &= ~((pa == 0) & (qa < 0))  # parallel to this side and outside it
            with np.errstate(divide="ignore", invalid="ignore"):
                r = qa / pa
            t0 = np.where(pa < 0, np.maximum(t0, r), t0)
            t1 = np.where(pa > 0, np.minimum(t1, r), t1)
    keep &= t0 < t1
    return (a + t0[:, None] * d)[keep], (a + t1[:, None] * d)[keep]


def _apply_arena_visual(model: mujoco.MjModel, config: EnvConfig) -> None:
    """Give `model` the headlight and render quality of the arena's MJCF.

    The tiled model carries only the offscreen buffer size of `<visual>`
    (`mjcf.env_xml_header`); without this its headlight and shadow map would be
    MuJoCo's defaults instead of `models/arena.xml`'s.
    """
    visual = env_spec(config).visual
    for name in ("active", "ambient", "diffuse", "specular"):
        setattr(model.vis.headlight, name, getattr(visual.headlight, name))
    for name in ("shadowsize", "offsamples", "numslices", "numstacks", "numquads"):
        setattr(model.vis.quality, name, getattr(visual.quality, name))


def _floor_as_box(model: mujoco.MjModel, floor: str) -> None:
    """Draw the floor plane as a box of the same size and material, its top face at z = 0.

    The box's top face looks the same from above, and llvmpipe draws it several times
    faster than MuJoCo's plane (benchmarks/render_throughput.py). This model is only
    rendered, never stepped, so the change touches no dynamics.
    """
    g = model.geom(floor).id
    if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE:
        return
    thickness = model.geom_size[g, 2]  # the plane's grid spacing: a small, positive number
    model.geom_type[g] = mujoco.mjtGeom.mjGEOM_BOX
    model.geom_pos[g, 2] -= thickness
    model.geom_size[g, 2] = thickness


class TraceRenderer:
    """Top-down frames of one env of `config` (its arena and team sizes), with overlays.

    width, height: pixels (at most the MJCF's offscreen buffer, `models/arena.xml`).
    trail: positions of history each agent's trail shows.
    samples: multisamples per pixel (anti-aliasing); None keeps the model's (MuJoCo's
    default, 4); 0 renders about twice as fast on llvmpipe, with jagged lines.
    camera: 'arena' (the whole arena) or 'agents' (follows the agents in play; see
    `agents_views`: a frame's view depends on the `CAMERA_WINDOW` frames before it, so
    pass them as its history).
    caption: draw the caption band (t, rc, rd, tau, captures) above the view; without it
    the view fills the frame.
    headings: draw each agent's heading marker (its last move), so that an agent reads
    as a small planar robot: a body and where it is going.
    legend: draw the legend band below the view (what each overlay colour means) and
    each agent's label (`P0`, ..., `E0`, ...) beside it (`record.legend`; not on frames
    narrower than `legend.LEGEND_MIN_WIDTH_PX`, nor labels through the perspective
    camera).
    """

    def __init__(
        self,
        config: EnvConfig,
        width: int = 480,
        height: int = 480,
        trail: int = 20,
        samples: int | None = None,
        camera: str = "arena",
        caption: bool = True,
        headings: bool = True,
        legend: bool = True,
    ) -> None:
        self.headings = headings
        if camera not in CAMERAS:
            raise ValueError(f"camera={camera!r} is invalid: expected one of {CAMERAS}")
        if trail < 0:
            raise ValueError(f"trail={trail!r} is invalid: expected an integer >= 0")
        if samples is not None and samples < 0:
            raise ValueError(f"samples={samples!r} is invalid: expected None or an integer >= 0")
        backend = select_gl_backend()
        self.config = config
        self.width, self.height = int(width), int(height)
        self.trail = int(trail)
        self.camera = camera
        self.band = caption_rows(self.width, self.height) if caption else 0
        """Rows of the caption band at the top of the frame (0: no caption)."""
        self.legend_rows = legend_rows(self.width, self.height) if legend else 0
        """Rows of the legend band at the bottom of the frame (0: no legend)."""
        self.view_height = self.height - self.band - self.legend_rows
        self._legend = (
            legend_band(config, self.width, self.legend_rows) if self.legend_rows else None
        )
        self.labels = AgentLabels(config, self.width)
        self.labels.enabled &= legend and camera != "perspective"
        self.physics = GridDynamics(config, 1)
        model = self.physics.model
        self.camera_name = self.physics.camera_name(0)
        prefix = self.camera_name.removesuffix(TOP_CAMERA)  # the env's name prefix in the model
        _apply_arena_visual(model, config)
        _floor_as_box(model, f"{prefix}floor")
        if samples is not None:
            model.vis.quality.offsamples = int(samples)
        try:
            self.renderer = mujoco.Renderer(model, self.view_height, self.width)
            self.draw = SceneDrawer(self.renderer)
            self.obstacles: list[dict] = []
            """The obstacles drawn (`render_trace` sets the trace's)."""
        except ValueError:
            raise
        except Exception as err:  # any GL failure: say what to do
            raise RuntimeError(
                f"MuJoCo could not create an offscreen {backend} GL context ({err}); "
                f"{install_hint(backend)}"
            ) from err
        # Orthographic camera: fovy is its vertical extent in metres.
        cam = model.camera(self.camera_name)
        self._cam_id = cam.id
        self._cam_pos = model.cam_pos[cam.id].copy()
        self.arena_view = View(tuple(float(c) for c in config.arena.centre), float(cam.fovy[0]))
        """The arena camera's view (the MJCF's top camera)."""
        self.view = self.arena_view
        """The view of the last frame rendered (the arena view before the first)."""
        self.metres_per_px = self.view.extent / self.view_height
        names = agent_names(config)
        self._geom_ids = np.array([model.geom(f"{prefix}{n}/sphere").id for n in names])
        mjcf_rgba = model.geom_rgba[self._geom_ids]
        n_p = config.n_pursuers
        self._rgba = np.array(
            agent_shades(mjcf_rgba[0], n_p) + agent_shades(mjcf_rgba[n_p], config.n_evaders)
        )
        """(N, 4) the agents' colours, pursuers first: shades of their side's MJCF colour
        (`style.agent_shades`), so that agents of one side are told apart."""
        self._radius = model.geom_size[self._geom_ids, 0].copy()
        if config.physical:  # the bodies' own radii (one per agent, or one for all)
            self._radius = np.asarray(config.agent_radii, dtype=np.float64)
            model.geom_size[self._geom_ids, 0] = self._radius
        self._origin = self.physics.world_origin()[0]
        self._band_text: tuple[str, str] | None = None
        self._band_image: np.ndarray | None = None

    @property
    def history_needed(self) -> int:
        """Frames before a frame that its rendering uses (trail, and the agents camera)."""
        return max(self.trail, CAMERA_WINDOW if self.camera == "agents" else 0)

    def view_of(self, frame: Frame, history: Sequence[Frame] = ()) -> View:
        """The camera's view of `frame` after `history` (earlier frames, oldest first)."""
        if self.camera != "agents":
            return self.arena_view
        window = [*list(history)[-CAMERA_WINDOW:], frame]
        return agents_views(
            window, self.config, self.width / self.view_height, self.arena_view.extent
        )[-1]

    def pixel(self, cells) -> np.ndarray:
        """(col, row) pixel coordinates in the frame, float, of lattice points (..., 2) in
        the view of the last frame rendered (below the caption band)."""
        cells = np.asarray(cells, np.float64)
        cx, cy = self.view.centre
        col = self.width / 2 + (cells[..., 0] - cx) / self.metres_per_px - 0.5
        row = self.band + self.view_height / 2 - (cells[..., 1] - cy) / self.metres_per_px - 0.5
        return np.stack([col, row], -1)

    # -- context manager ----------------------------------------------------------------
    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None

    def __enter__(self) -> TraceRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- rendering ----------------------------------------------------------------------
    def render(
        self, frame: Frame, history: Sequence[Frame] = (), overlays: bool = True
    ) -> np.ndarray:
        """The frame as seen from the camera, under its caption band. Returns (H, W, 3) uint8.

        history: earlier frames of the episode, oldest first (the last `trail` are drawn
        as trails; the agents camera averages its framing over the last CAMERA_WINDOW).
        overlays=False draws the bodies alone (for comparison), under a blank band.
        """
        if self.renderer is None:
            raise RuntimeError("the renderer is closed")
        cfg = self.config
        if frame.pursuer_pos.shape != (cfg.n_pursuers, 2) or frame.evader_pos.shape != (
            cfg.n_evaders,
            2,
        ):
            raise ValueError(
                f"frame has {len(frame.pursuer_pos)} pursuers and {len(frame.evader_pos)} "
                f"evaders; this renderer draws {cfg.n_pursuers} and {cfg.n_evaders}"
            )
        pos = np.concatenate([frame.pursuer_pos, frame.evader_pos])
        in_play = np.concatenate([frame.pursuer_in_play, frame.evader_in_play])
        model = self.physics.model
        rgba = self._rgba.copy()
        rgba[~in_play, 3] *= OUT_OF_PLAY_ALPHA
        model.geom_rgba[self._geom_ids] = rgba
        self.physics.set_positions(pos[None])
        self.physics.update_kinematics()
        self._aim(self.view_of(frame, history))
        # mj_kinematics leaves the cameras alone; the top camera's pose comes from here.
        mujoco.mj_camlight(model, self.physics.data)
        camera = self.camera_name
        if self.camera == "perspective":
            camera = perspective_camera(self.config)
            camera.lookat[:2] += self._origin
        self.renderer.update_scene(self.physics.data, camera=camera)
        if overlays:
            self._overlays(frame, list(history)[-self.trail :] if self.trail else [], rgba)
        out = np.empty((self.height, self.width, 3), np.uint8)
        if self.band:
            out[: self.band] = self._band(self._caption(frame) if overlays else ("", ""))
        self.renderer.render(out=out[self.band : self.band + self.view_height])
        if self._legend is not None:
            out[self.band + self.view_height :] = self._legend
        if overlays and self.labels.enabled:
            centres = self.pixel(pos)
            radius = np.maximum(self._radius / self.metres_per_px, AGENT_PX)
            alpha = np.where(in_play, 1.0, OUT_OF_PLAY_ALPHA)
            self.labels.draw(out, centres, radius, alpha)
        return out

    def _aim(self, view: View) -> None:
        """Point the top camera at `view` (the arena view leaves the MJCF's camera as it is)."""
        self.view = view
        self.metres_per_px = view.extent / self.view_height
        model = self.physics.model
        if view == self.arena_view:
            model.cam_pos[self._cam_id] = self._cam_pos
        else:
            shift = np.subtract(view.centre, self.arena_view.centre)
            model.cam_pos[self._cam_id] = self._cam_pos + np.array([shift[0], shift[1], 0.0])
        model.cam_fovy[self._cam_id] = view.extent

    def _caption(self, frame: Frame) -> tuple[str, str]:
        cfg = self.config
        return (
            f"t = {frame.t}    {radii_caption(cfg)}   {delay_caption(cfg)}",
            f"captured {int(frame.evader_captured.sum())}/{cfg.n_evaders}",
        )

    def _band(self, text: tuple[str, str]) -> np.ndarray:
        if self._band_text != text:
            self._band_text = text
            self._band_image = caption_band(*text, self.width, self.band)
        return self._band_image

    def _overlays(self, frame: Frame, history: list[Frame], agent_rgba: np.ndarray) -> None:
        cfg = self.config
        px = self.metres_per_px
        pursuers = frame.pursuer_pos.astype(np.float64) + self._origin
        evaders = frame.evader_pos.astype(np.float64) + self._origin
        # Rings around each pursuer in play, inside the arena only (nothing is sensed
        # past a wall or an exit).
        rc, rd = cfg.pursuer_rc, cfg.pursuer_rd  # each pursuer's own radii
        lo, hi = self._origin, self._origin + np.asarray(cfg.arena.size, dtype=np.float64)
        for i in np.flatnonzero(frame.pursuer_in_play):
            for radius, key, every in ((rc[i], "rc_ring", 1), (rd[i], "rd_ring", RD_DASH)):
                starts, ends = _clipped(pursuers[i] + radius * _UNIT_CIRCLE, lo, hi, every)
                for a, b in zip(starts, ends):
                    self.draw.segment(a, b, "ring", PALETTE[key], RING_PX)
        # Trails, oldest segment faintest.
        if history:
            track = (
                np.stack(
                    [np.concatenate([h.pursuer_pos, h.evader_pos]) for h in history]
                    + [np.concatenate([frame.pursuer_pos, frame.evader_pos])]
                ).astype(np.float64)
                + self._origin
            )  # (T, N, 2)
            n_seg = len(track) - 1
            alphas = np.linspace(*TRAIL_ALPHA, n_seg) if n_seg > 1 else [TRAIL_ALPHA[1]]
            for j in range(track.shape[1]):
                colour = agent_rgba[j].copy()
                for a, b in _straight_runs(track[:, j], TRAIL_RUN):
                    colour[3] = alphas[b - 1]
                    self.draw.segment(track[a, j], track[b, j], "trail", colour, TRAIL_PX)
        # Obstacles (physical mode), as solid footprints under the overlays.
        for obstacle in self.obstacles:
            self.draw.solid(obstacle, self._origin, OBSTACLE_DRAWN_HEIGHT, PALETTE["obstacle"])
        blocked = None
        if self.obstacles and cfg.occlusion == "block":
            blocked = segments_blocked(
                frame.pursuer_pos[:, None], frame.evader_pos[None], self.obstacles
            )
        # Links coloured by regime (a link an obstacle blocks in its own colour); a
        # DELAYED link also marks its perceived (old) cell with a square, a STALE one the
        # cell of its last report with a ring.
        perceived = frame.perceived_pos.astype(np.float64) + self._origin
        for i in np.flatnonzero(frame.pursuer_in_play):
            for k in np.flatnonzero(frame.evader_in_play):
                regime = int(frame.regime[i, k])
                colour = REGIME_RGBA[REGIME_NAMES[regime]]
                if blocked is not None and blocked[i, k]:
                    colour = PALETTE["blocked"]
                self.draw.segment(pursuers[i], evaders[k], "link", colour, LINK_PX)
                if regime == DELAYED:
                    self.draw.square(perceived[i, k], MARKER_PX * px, colour, LINK_PX)
                elif regime == STALE:
                    ring = perceived[i, k] + MARKER_PX * px * _circle(16)
                    self.draw.polyline(ring, "marker", colour, LINK_PX)
        # Capture markers: a cross in a ring on the captured evader's cell.
        for k in np.flatnonzero(frame.evader_captured):
            c, r = evaders[k], MARKER_PX * px * 1.6
            colour = PALETTE["capture"]
            for sx in (-1.0, 1.0):
                self.draw.segment(c + (-r, -sx * r), c + (r, sx * r), "marker", colour, LINK_PX + 1)
            self.draw.polyline(c + r * 1.2 * _circle(24), "marker", colour, LINK_PX)
        # Discs under the spheres, so that an agent stays visible in a large arena, and a
        # heading marker along each agent's last move.
        radius = np.maximum(self._radius, AGENT_PX * px)
        centres = np.concatenate([pursuers, evaders])
        for j, p in enumerate(centres):
            self.draw.disc(p, radius[j], agent_rgba[j])
        if history and self.headings:
            last = history[-1]
            moved = centres - np.concatenate([last.pursuer_pos, last.evader_pos]) - self._origin
            in_play = np.concatenate([frame.pursuer_in_play, frame.evader_in_play])
            for j in np.flatnonzero(in_play):
                norm = float(np.hypot(*moved[j]))
                if norm > 1e-9:
                    ahead = moved[j] / norm * radius[j]
                    base, tip = centres[j] + 0.7 * ahead, centres[j] + HEADING_REACH * ahead
                    self.draw.segment(base, tip, "heading", HEADING_RGBA, HEADING_PX)


def render_trace(
    trace: EpisodeTrace, renderer: TraceRenderer, overlays: bool = True
) -> Iterator[np.ndarray]:
    """One (H, W, 3) uint8 frame per `trace.frames`, each with the trail of the frames before."""
    cfg, own = trace.config, renderer.config
    if (cfg.arena_size, cfg.n_pursuers, cfg.n_evaders, cfg.boundary) != (
        own.arena_size,
        own.n_pursuers,
        own.n_evaders,
        own.boundary,
    ):
        raise ValueError(
            "the trace's arena or teams differ from the renderer's config; "
            "build a TraceRenderer(trace.config)"
        )
    back = renderer.history_needed
    renderer.obstacles = list(trace.obstacles)
    for t, frame in enumerate(trace.frames):
        history = trace.frames[max(0, t - back) : t]
        yield renderer.render(frame, history, overlays=overlays)


# -- video ----------------------------------------------------------------------------
def _hold(frames: Iterable[np.ndarray], repeat: int) -> Iterator[np.ndarray]:
    """The frames, then the last one `repeat` more times."""
    last = None
    for last in frames:
        yield last
    if last is not None:
        for _ in range(repeat):
            yield last


def render_video(
    traces: Sequence[EpisodeTrace],
    path: str | Path,
    fps: float = 10,
    width: int = 480,
    height: int = 480,
    trail: int = 20,
    hold_frames: int | None = None,
    camera: str = "arena",
    progress: bool = False,
) -> dict:
    """Render the episodes one after another into one video file at `path` (an .mp4,
    .mkv or .mov: `encode.VIDEO_FORMATS`).

    An episode of T steps has T + 1 frames (t = 0, its start, to T), and its last frame
    is held for `hold_frames` extra frames (default: half a second), so the video has
    sum(T + 1 + hold_frames) frames. Episodes of
    other configs get their own renderer. camera: 'arena' or 'agents' (`TraceRenderer`).
    progress: a progress bar over the frames on stderr (gone when the video is written).
    Returns {"path", "episodes", "steps", "hold_frames", "frames", "video_s", "wall_s",
    "frames_per_s"} (steps: of all the episodes; frames_per_s: rendered and encoded per
    second of wall time).
    """
    from tqdm.auto import tqdm

    check_video_path(path, fps)  # before any frame is rendered
    if not traces:
        raise ValueError("no episodes to render")
    if camera not in CAMERAS:
        raise ValueError(f"camera={camera!r} is invalid: expected one of {CAMERAS}")
    hold = max(0, round(fps / 2)) if hold_frames is None else int(hold_frames)
    renderers: dict[EnvConfig, TraceRenderer] = {}
    total = sum(len(trace.frames) + hold for trace in traces)
    bar = tqdm(total=total, desc="render", unit="frame", disable=not progress, leave=False)

    def frames() -> Iterator[np.ndarray]:
        for trace in traces:
            if trace.config not in renderers:
                renderers[trace.config] = TraceRenderer(
                    trace.config, width, height, trail, camera=camera
                )
            for frame in _hold(render_trace(trace, renderers[trace.config]), hold):
                yield frame
                bar.update()

    start = time.perf_counter()
    try:
        count = write_video(path, frames(), fps=fps)
    finally:
        bar.close()
        for r in renderers.values():
            r.close()
    wall = time.perf_counter() - start
    return {
        "path": str(path),
        "episodes": len(traces),
        "steps": sum(trace.length for trace in traces),
        "hold_frames": hold,
        "frames": count,
        "video_s": count / fps,
        "wall_s": wall,
        "frames_per_s": count / wall if wall > 0 else float("nan"),
    }


__all__ = [
    "CAMERAS",
    "VIDEO_FORMATS",
    "TraceRenderer",
    "View",
    "agents_views",
    "render_trace",
    "render_video",
    "write_video",
]
