"""The offscreen renderer: frames, overlays, videos, PursuitEnv frames and the GL backend choice."""

import json
import warnings

import imageio.v3 as iio
import imageio_ffmpeg
import numpy as np
import pytest
import render_reference

from crs_mujoco import EnvConfig, PursuitEnv
from crs_mujoco.game.sensor import DELAYED, FRESH, MISSING
from crs_mujoco.record import gl
from crs_mujoco.record import video as render_mod
from crs_mujoco.record.camera import AGENT_PAD, AGENTS_MIN_EXTENT, CAMERA_SMOOTHING, agents_views
from crs_mujoco.record.caption import CAPTION_BAND_PX, caption_band
from crs_mujoco.record.gl import GLFallbackWarning, select_gl_backend
from crs_mujoco.record.legend import LEGEND_BAND_PX
from crs_mujoco.record.style import PALETTE
from crs_mujoco.record.trace import EpisodeRecorder, Frame
from crs_mujoco.record.video import (
    MARKER_PX,
    TraceRenderer,
    render_trace,
    render_video,
    write_video,
)
from crs_mujoco.sim.batched import BatchedPursuit

CFG = EnvConfig(boundary="wall", n_evaders=2, rc=10.0, rd=30.0)
P0, P1 = (25, 40), (58, 50)
E0, E1 = (50, 45), (80, 20)
STALE = (46, 48)
"""pursuer_0 sees evader_0 DELAYED (25.5 cells: between rc and rd) at STALE; pursuer_1
sees it FRESH (9.4 cells); evader_1 was captured at E1 and is out of play."""


def scene_frame(t: int = 12, evader_0=E0) -> Frame:
    return Frame(
        t=t,
        pursuer_pos=np.array([P0, P1]),
        evader_pos=np.array([evader_0, E1]),
        pursuer_in_play=np.array([True, True]),
        evader_in_play=np.array([True, False]),
        regime=np.array([[DELAYED, MISSING], [FRESH, MISSING]], dtype=np.int8),
        perceived_pos=np.array([[STALE, P0], [evader_0, P1]]),
        evader_captured=np.array([False, True]),
    )


@pytest.fixture(scope="module")
def renderer():
    with TraceRenderer(CFG) as r:
        yield r


@pytest.fixture(scope="module")
def frames(renderer):
    f = scene_frame()
    return renderer.render(f), renderer.render(f, overlays=False)


def not_blank(img: np.ndarray) -> bool:
    """Not one flat colour: some contrast and more than a handful of distinct colours."""
    packed = img.astype(np.uint32) @ np.array([1 << 16, 1 << 8, 1], dtype=np.uint32)
    return img.std() > 5 and np.unique(packed).size > 20


def blended(name: str, background: float = 255.0) -> np.ndarray:
    """The pixel an overlay line of PALETTE[name] makes over a background (lines are unlit)."""
    r, g, b, a = PALETTE[name]
    return a * 255.0 * np.array([r, g, b]) + (1 - a) * background


def nearest(img: np.ndarray, renderer, cells, colour, offset_px=(0.0, 0.0), win: int = 3) -> float:
    """Smallest RGB distance to `colour` within `win` pixels of a lattice point (+ offset)."""
    col, row = np.rint(renderer.pixel(cells) + np.asarray(offset_px)).astype(int)
    patch = img[row - win : row + win + 1, col - win : col + win + 1].astype(np.float64)
    return float(np.sqrt(((patch - colour) ** 2).sum(-1)).min())


def test_frames_are_480_square_rgb_and_not_blank(frames):
    with_overlays, plain = frames
    for img in frames:
        assert img.shape == (480, 480, 3) and img.dtype == np.uint8
        assert not_blank(img)
    assert (with_overlays != plain).any(axis=-1).mean() > 0.01


def ring_point(centre, radius: float, degrees: float) -> np.ndarray:
    a = np.deg2rad(degrees)
    return np.asarray(centre) + radius * np.array([np.cos(a), np.sin(a)])


# (what, lattice point, pixel offset, palette colour): each point lies on one overlay only.
OVERLAY_POINTS = [
    ("rc ring of pursuer_0", ring_point(P0, CFG.rc, 90), (0, 0), "rc_ring"),
    ("rc ring of pursuer_1", ring_point(P1, CFG.rc, 270), (0, 0), "rc_ring"),
    ("rd ring (a dash) of pursuer_0", ring_point(P0, CFG.rd, 92.5), (0, 0), "rd_ring"),
    ("delayed link", (np.add(P0, E0)) / 2, (0, 0), "delayed"),
    ("fresh link", 0.3 * np.array(E0) + 0.7 * np.array(P1), (0, 0), "fresh"),  # off E0's label
    ("stale marker (top edge)", STALE, (0, -MARKER_PX), "delayed"),
    ("capture ring", E1, (MARKER_PX * 1.6 * 1.2, 0), "capture"),
]


@pytest.mark.parametrize(
    "what,cells,offset,colour", OVERLAY_POINTS, ids=[p[0] for p in OVERLAY_POINTS]
)
def test_each_overlay_is_drawn_in_its_palette_colour(frames, renderer, what, cells, offset, colour):
    with_overlays, plain = frames
    expected = blended(colour)
    assert nearest(with_overlays, renderer, cells, expected, offset) < 40, what
    assert nearest(plain, renderer, cells, expected, offset) > 60, what


def test_trails_show_where_an_agent_was(renderer):
    history = [scene_frame(t, evader_0=(E0[0] - 6 + t, E0[1])) for t in range(6)]
    now = scene_frame(6)
    trail = renderer.render(now, history)
    none = renderer.render(now)
    passed = (E0[0] - 3, E0[1])  # where evader_0 was three steps ago
    col, row = np.rint(renderer.pixel(passed)).astype(int)
    diff = np.abs(
        trail[row - 1 : row + 2, col - 1 : col + 2].astype(int)
        - none[row - 1 : row + 2, col - 1 : col + 2]
    )
    assert diff.max() > 20


def test_a_trail_is_cut_into_straight_runs_of_bounded_length():
    runs = render_mod._straight_runs
    track = np.array(
        [[0, 0], [1, 0], [2, 0], [2, 0], [3, 0], [4, 1], [5, 2], [6, 3], [7, 4], [8, 5]]
    )
    # East 3 steps (a hover inside), then north-east, split after 4 steps.
    assert runs(track, 4) == [(0, 4), (4, 8), (8, 9)]
    assert runs(np.array([[0, 0], [2, 1], [4, 2], [5, 2]]), 9) == [(0, 2), (2, 3)]
    assert runs(np.array([[3, 3], [3, 3]]), 4) == []


def test_an_agent_out_of_play_is_faded(frames, renderer):
    """evader_1, captured, against the same frame with it still in play: the same
    sphere, mostly floor-white."""
    img = frames[1].astype(int)
    f = scene_frame()
    still = Frame(**{**f.__dict__, "evader_in_play": np.array([True, True])})
    alive = renderer.render(still, overlays=False).astype(int)
    col, row = np.rint(renderer.pixel(E1)).astype(int)
    in_play, gone = alive[row, col], img[row, col]
    assert gone[0] - in_play[0] > 60 and gone[2] - gone[0] < in_play[2] - in_play[0]


def test_a_frame_of_other_team_sizes_is_refused(renderer):
    f = scene_frame()
    bad = Frame(**{**f.__dict__, "evader_pos": f.evader_pos[:1]})
    with pytest.raises(ValueError, match="evaders"):
        renderer.render(bad)


# -- the default camera and the caption band -------------------------------------------
def _assert_same_pixels(img: np.ndarray, ref: np.ndarray, exact: bool) -> None:
    assert img.shape == ref.shape
    if exact:
        assert np.array_equal(img, ref), f"{(img != ref).any(-1).sum()} pixels differ"
    else:  # another GL stack rasterises a little differently
        diff = np.abs(img.astype(int) - ref).max(-1)
        assert diff.mean() < 1.0 and (diff > 24).mean() < 0.005


@pytest.mark.parametrize("style", sorted(render_reference.STYLES))
@pytest.mark.parametrize("case", sorted(render_reference.CASES))
def test_the_arena_camera_draws_its_reference_frames(case, style):
    """Today's frames, pixel for pixel, against the references in tests/data/render/
    (`render_reference.py` draws them; a change to the drawing redraws them, and a
    person looks at them): the frame as the videos have it, and the view alone."""
    img, gl_renderer = render_reference.draw(case, style)
    meta = json.loads((render_reference.DATA / "reference.json").read_text())
    import mujoco

    exact = (meta["gl_renderer"], meta["mujoco"]) == (gl_renderer, mujoco.__version__)
    _assert_same_pixels(img, iio.imread(render_reference.reference_path(case, style)), exact)


def test_the_plain_frame_is_the_view_alone_and_the_bands_frame_it():
    """Without caption and legend the view fills the frame; with them it sits between
    the caption band (top) and the legend band (bottom), at the frame's width."""
    cfg, frame, history = render_reference.wall_2v2()
    size = render_reference.SIZE
    with TraceRenderer(cfg, size, size, **render_reference.STYLES["-plain"]) as r:
        assert (r.band, r.legend_rows, r.view_height) == (0, 0, size)
    with TraceRenderer(cfg, size, size) as r:
        assert r.band == CAPTION_BAND_PX and r.legend_rows == LEGEND_BAND_PX
        assert r.view_height == size - CAPTION_BAND_PX - LEGEND_BAND_PX


def test_heading_markers_point_along_each_agents_last_move():
    """wall_2v2: evader_0 moves east (+1 a step), pursuer_0 north, pursuer_1 stands. A
    heading marker is dark: the pixels just past an agent's disc along its move are dark
    with headings, not without; nothing is drawn for an agent that stood still."""
    cfg, frame, history = render_reference.wall_2v2()
    with TraceRenderer(cfg, headings=True) as r:
        on = r.render(frame, history).astype(int)
        px = r.metres_per_px
        where = lambda xy: tuple(np.rint(r.pixel([xy])[0]).astype(int))  # noqa: E731
    with TraceRenderer(cfg, headings=False) as r:
        off = r.render(frame, history).astype(int)
    reach = 1.6 * max(0.4, 5.0 * px)  # past the disc (AGENT_PX), within HEADING_REACH
    e0, p0, p1 = frame.evader_pos[0], frame.pursuer_pos[0], frame.pursuer_pos[1]
    for tip in ((e0[0] + reach, e0[1]), (p0[0], p0[1] + reach)):
        c, row = where(tip)
        assert on[row, c].max() < 90 and off[row, c].max() > 150
    c, row = where((p1[0] + reach, p1[1]))
    assert np.array_equal(
        on[row - 2 : row + 3, c - 2 : c + 3], off[row - 2 : row + 3, c - 2 : c + 3]
    )


@pytest.mark.parametrize("camera", ["arena", "agents"])
def test_the_caption_band_holds_the_caption_and_no_arena_pixel(camera):
    cfg, frame, history = render_reference.wall_2v2()
    with TraceRenderer(cfg, camera=camera) as r:
        img = r.render(frame, history)
        band = r.band
        # the arena's top edge, and every agent, lie below the band
        top = r.pixel([(x, cfg.arena_size[1]) for x in (0, 50, 100)])[:, 1]
        agents = r.pixel(np.concatenate([frame.pursuer_pos, frame.evader_pos]))[:, 1]
    assert band == CAPTION_BAND_PX
    if camera == "arena":
        assert (top > band + 5).all()
    assert (agents > band + 5).all()
    text = (f"t = {frame.t}    rc = 10   rd = 30   tau = 5", "captured 1/2")
    assert np.array_equal(img[:band], caption_band(*text, 480, band))  # nothing of the view
    assert (img[:band] == 0).all(-1).mean() > 0.7  # a black band ...
    assert (img[:band].min(-1) > 200).sum() > 200  # ... with white text on it


@pytest.mark.parametrize("camera", ["arena", "agents"])
def test_the_legend_band_says_what_each_overlay_colour_means_and_holds_no_arena_pixel(camera):
    """A frame had no legend of its own."""
    from crs_mujoco.record.legend import _over, legend_band, legend_items

    cfg, frame, history = render_reference.wall_2v2()
    with TraceRenderer(cfg, camera=camera) as r:
        img = r.render(frame, history)
        other = r.render(history[0], [])
        rows = r.legend_rows
    assert rows == LEGEND_BAND_PX
    band = img[-rows:]
    assert np.array_equal(band, legend_band(cfg, 480, rows)) and np.array_equal(band, other[-rows:])
    words = [w for w, _, _ in legend_items(cfg)]
    assert words == [
        "rc ring",
        "rd ring",
        "links:",
        "fresh",
        "delayed",
        "missing",
        "stale",
        "captured",
    ]
    for _, key, _ in legend_items(cfg):
        if key is not None:  # each swatch is in the band, in the colour it shows in the arena
            assert np.abs(band.astype(int) - _over(PALETTE[key])).max(-1).min() < 30, key
    physical = EnvConfig(dynamics="physical", boundary="wall", obstacles="random:2")
    assert "blocked" in [w for w, _, _ in legend_items(physical)]
    with TraceRenderer(cfg, width=200, height=200) as small:  # too narrow to read: none
        assert small.legend_rows == 0 and not small.labels.enabled


def test_agents_of_one_side_are_drawn_in_shades_and_labelled():
    """Three pursuers on one line were hard to tell apart."""
    from crs_mujoco.record.style import agent_shades

    base = (0.86, 0.24, 0.2, 1.0)
    assert agent_shades(base, 1) == [base]
    cfg, frame, history = render_reference.exit_3v2()
    pos = np.concatenate([frame.pursuer_pos, frame.evader_pos])
    with TraceRenderer(cfg) as r:
        img = r.render(frame, history).astype(int)
        centres = np.rint(r.pixel(pos)).astype(int)
        rgba = r._rgba
    # the pursuers' spheres, lit, differ from each other as much as from the evaders' hue
    colour = np.array([img[row, col] for col, row in centres])
    pursuers = colour[: cfg.n_pursuers][frame.pursuer_in_play]
    assert all(np.abs(a - b).max() > 40 for i, a in enumerate(pursuers) for b in pursuers[i + 1 :])
    assert len({tuple(c) for c in rgba[: cfg.n_pursuers].round(3)}) == cfg.n_pursuers
    # a label (near-black text) just up and right of every agent; none without the legend
    with TraceRenderer(cfg, legend=False) as r:
        bare = r.render(frame, history).astype(int)
        bare_centres = np.rint(r.pixel(pos)).astype(int)

    def box(image, col, row) -> np.ndarray:
        return image[max(row - 18, 0) : row, max(col + 2, 0) : col + 24]

    in_play = np.concatenate([frame.pursuer_in_play, frame.evader_in_play])
    for j, ((col, row), (bare_col, bare_row)) in enumerate(zip(centres, bare_centres)):
        label, without = box(img, col, row), box(bare, bare_col, bare_row)
        if in_play[j]:
            assert (label.sum(-1) < 150).sum() > (without.sum(-1) < 150).sum() + 10, j
        else:  # faded, as its agent is
            assert label.shape == without.shape and (label != without).any(-1).sum() > 10, j


def test_rings_are_drawn_inside_the_arena_only():
    """rd rings were drawn past the walls."""
    cfg = EnvConfig(boundary="wall", n_evaders=1, rc=10.0, rd=30.0)
    frame = _frame([(3, 50), (80, 96)], [(60, 40)])
    with TraceRenderer(cfg, caption=False, legend=False) as r:
        img = r.render(frame).astype(int)
        (left, top), (right, bottom) = r.pixel([(0, cfg.arena_size[1]), (cfg.arena_size[0], 0)])
    orange = (img[..., 0] > 150) & (img[..., 2] < 90) & (img[..., 1] > 70) & (img[..., 1] < 210)
    rows, cols = np.nonzero(orange)
    outside = (cols < left - 3) | (cols > right + 3) | (rows < top - 3) | (rows > bottom + 3)
    assert orange.sum() > 200 and not outside.any()  # the rings are drawn, and only inside
    starts, ends = render_mod._clipped(
        np.array([[-2.0, 1.0], [2.0, 1.0], [3.0, 1.0], [5.0, 5.0], [6.0, 6.0]]),
        np.zeros(2),
        np.array([4.0, 4.0]),
    )  # crossing the west side, inside, leaving through the east side, outside
    np.testing.assert_allclose(starts, [[0.0, 1.0], [2.0, 1.0], [3.0, 1.0]])
    np.testing.assert_allclose(ends, [[2.0, 1.0], [3.0, 1.0], [4.0, 3.0]])


def test_the_agents_camera_fills_the_frame_when_the_agents_are_by_a_wall():
    """Pursuers side by side along a wall left the upper half of the frame empty: the
    view held their rd rings' full width, past the wall too."""
    cfg = EnvConfig(boundary="wall", rc=10.0, rd=20.0)
    frames = [_frame([(5 + t, 3), (20 + t, 2)], [(12 + t, 1)]) for t in range(31)]
    view = agents_views(frames, cfg, 1.0, 106.0)[-1]
    top = view.centre[1] + view.extent / 2  # the rings reach y = 24 (+1 of RING_PAD)
    assert view.extent < 30 and top < 3 + cfg.rd + 5
    last = frames[-1]
    pos = np.concatenate([last.pursuer_pos, last.evader_pos])
    assert (np.abs(pos - view.centre) <= view.extent / 2 - AGENT_PAD + 1e-9).all()


def test_overlays_off_leave_the_band_blank():
    cfg, frame, history = render_reference.wall_2v2()
    with TraceRenderer(cfg) as r:
        img = r.render(frame, history, overlays=False)
    assert (img[: r.band] == 0).all()


# -- the agents camera ------------------------------------------------------------------
def _pixels_and_colours(renderer, frames):
    """Per frame: the agents in play, their pixels, and the frame's colour there."""
    out = []
    for t, frame in enumerate(frames):
        img = renderer.render(frame, frames[max(0, t - renderer.history_needed) : t])
        pos = np.concatenate([frame.pursuer_pos, frame.evader_pos])
        in_play = np.concatenate([frame.pursuer_in_play, frame.evader_in_play])
        px = renderer.pixel(pos)
        col, row = np.rint(px).astype(int).T
        inside = (col >= 0) & (col < img.shape[1]) & (row >= 0) & (row < img.shape[0])
        colour = np.zeros((len(pos), 3))
        colour[inside] = img[row[inside], col[inside]]
        alone = (np.abs(pos[:, None] - pos[None]).max(-1) > 1).sum(1) == len(pos) - 1
        out.append((in_play, px, colour, alone))
    return out


@pytest.fixture(scope="module")
def default_trace():
    """A 2-pursuer, 1-evader walled episode of the default game (rd = 20)."""
    cfg = EnvConfig(boundary="wall", pursuer_mask="halfplane", evader_mask="halfplane")
    env = BatchedPursuit(cfg, 1)
    env.reset(seed=5)
    rec = EpisodeRecorder(lambda b, ep: ep == 0)
    rec.start(env)
    while not rec.finished:
        obs = env.obs
        pa, ea = env.rule_actions()
        rec.record(env, obs, pa, ea, env.step(pa, ea))
    (tr,) = rec.pop_finished()
    return tr


@pytest.mark.parametrize("case", ["default_2v1", "exit_3v2"])
def test_the_agents_camera_frames_the_agents_in_play_larger_than_the_arena_view(
    case, default_trace
):
    if case == "default_2v1":
        cfg, frames = default_trace.config, default_trace.frames
    else:
        cfg, last, history = render_reference.exit_3v2()
        frames = [*history, last]
    with TraceRenderer(cfg, camera="agents") as r:
        agents = _pixels_and_colours(r, frames)
        rgba = r._rgba
    with TraceRenderer(cfg) as r:
        arena = _pixels_and_colours(r, frames)
    margin = 5.0  # pixels: AGENT_PAD cells are more than that at any zoom of a 100-cell arena
    assert AGENT_PAD * 452 / 106 > margin
    ratios = []
    for (in_play, px, colour, alone), (_, px_arena, _, _) in zip(agents, arena):
        seen = px[in_play]
        assert (seen[:, 0] > margin).all() and (seen[:, 0] < 480 - margin).all()
        assert (seen[:, 1] > CAPTION_BAND_PX + margin).all() and (seen[:, 1] < 480 - margin).all()
        # the agent is drawn where `pixel` says (the camera looked where it was told):
        # red (a pursuer) or blue (an evader) there, never the white floor
        hue = np.sign(rgba[:, 0] - rgba[:, 2])  # +1 red, -1 blue
        assert ((colour[:, 0] - colour[:, 2]) * hue > 60)[in_play & alone].all()
        if in_play.sum() >= 2:
            d = np.linalg.norm(seen[:, None] - seen[None], axis=-1)
            d_arena = np.linalg.norm(px_arena[in_play][:, None] - px_arena[in_play][None], axis=-1)
            far = d_arena > 0
            ratios.append((d[far] / d_arena[far]).min())
    # pairs of agents in play lie farther apart than in the arena view (3 pursuers with
    # their rd rings need a wide view: a smaller zoom there)
    assert ratios and min(ratios) > 1.0
    assert np.median(ratios) > (1.5 if case == "default_2v1" else 1.05)


def _frame(pursuers, evaders, p_in=None) -> Frame:
    n_p, n_e = len(pursuers), len(evaders)
    return Frame(
        t=0,
        pursuer_pos=np.array(pursuers),
        evader_pos=np.array(evaders),
        pursuer_in_play=np.ones(n_p, bool) if p_in is None else np.array(p_in),
        evader_in_play=np.ones(n_e, bool),
        regime=np.full((n_p, n_e), MISSING, np.int8),
        perceived_pos=np.zeros((n_p, n_e, 2), np.int64),
        evader_captured=np.zeros(n_e, bool),
    )


def test_the_agents_camera_is_smoothed_bounded_and_kept_over_the_arena():
    cfg = EnvConfig(boundary="wall")  # rc 10, rd 20, 100 x 100
    # A pursuer far away leaves play at frame 10: the framing's target jumps.
    frames = [_frame([(30, 30), (75, 70)], [(33, 34)], [True, t < 10]) for t in range(40)]
    smooth = agents_views(frames, cfg, 1.0, 106.0)
    jump = agents_views(frames, cfg, 1.0, 106.0, smoothing=1.0)
    e = np.array([v.extent for v in smooth])
    c = np.array([v.centre for v in smooth])
    e_jump = np.array([v.extent for v in jump])
    c_jump = np.array([v.centre for v in jump])
    big = np.abs(np.diff(e_jump)).max()
    assert big > 20  # unsmoothed, the view jumps
    step_e, step_c = np.abs(np.diff(e)), np.linalg.norm(np.diff(c, axis=0), axis=1)
    assert step_e.max() <= CAMERA_SMOOTHING * big + 1e-9
    assert step_c.max() <= CAMERA_SMOOTHING * np.linalg.norm(c_jump[10] - c_jump[9]) + 1e-9
    assert abs(e[-1] - e_jump[-1]) < 0.01 * e_jump[-1]  # and it settles on the target
    # the pursuer's rd ring fits: extent >= 2 (rd + 1) around the lone pursuer
    assert e_jump[-1] >= 2 * (cfg.rd + 1)
    # a lone evader left in play: at least the minimum extent, never a point
    lone = [_frame([(50, 50)], [(52, 50)], [False])]
    (view,) = agents_views(lone, EnvConfig(boundary="wall", n_pursuers=1), 1.0, 106.0)
    assert view.extent == AGENTS_MIN_EXTENT
    # near a corner, the view stays over the arena (its margin of 3 cells at most)
    (corner,) = agents_views([_frame([(2, 3), (4, 2)], [(3, 5)])], cfg, 1.0, 106.0)
    half = corner.extent / 2
    assert corner.centre[0] - half >= -3 - 1e-9 and corner.centre[1] - half >= -3 - 1e-9
    # every agent in play stays inside however fast the target moves
    run = [_frame([(10 + 3 * t, 50), (12 + 3 * t, 52)], [(14 + 3 * t, 50)]) for t in range(25)]
    for v, f in zip(agents_views(run, cfg, 1.0, 106.0), run):
        pos = np.concatenate([f.pursuer_pos, f.evader_pos])
        assert (np.abs(pos - v.centre) <= v.extent / 2 - AGENT_PAD + 1e-9).all()


def test_a_camera_that_does_not_exist_is_refused(tmp_path, trace):
    with pytest.raises(ValueError, match="camera"):
        TraceRenderer(CFG, camera="side")
    with pytest.raises(ValueError, match="camera"):
        render_video([trace], tmp_path / "v.mp4", camera="side")


# -- videos ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def trace():
    cfg = EnvConfig(boundary="wall", pursuer_mask="halfplane", evader_mask="halfplane")
    env = BatchedPursuit(cfg, 1)
    env.reset(seed=5)
    rec = EpisodeRecorder(lambda b, ep: ep == 0)
    rec.start(env)
    while not rec.finished:
        obs = env.obs
        pa, ea = env.rule_actions()
        rec.record(env, obs, pa, ea, env.step(pa, ea))
    (tr,) = rec.pop_finished()
    assert 5 <= len(tr.frames) <= 60  # a short episode keeps the test fast
    return tr


def read_back(path) -> list[np.ndarray]:
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    w, h = meta["size"]
    return [np.frombuffer(b, np.uint8).reshape(h, w, 3) for b in reader]


def test_a_video_has_the_expected_frame_count_and_frames_that_are_not_blank(tmp_path, trace):
    path = tmp_path / "out" / "episodes.mp4"
    hold = 3
    summary = render_video([trace, trace], path, fps=10, hold_frames=hold)
    expected = 2 * (len(trace.frames) + hold)
    assert summary["frames"] == expected and summary["episodes"] == 2
    assert summary["video_s"] == pytest.approx(expected / 10)
    n_frames, _ = imageio_ffmpeg.count_frames_and_secs(str(path))
    assert n_frames == expected
    decoded = read_back(path)
    assert len(decoded) == expected
    assert all(f.shape == (480, 480, 3) and not_blank(f) for f in decoded)
    assert np.abs(decoded[0].astype(int) - decoded[len(trace.frames) - 1]).max() > 50  # it moves
    assert sorted(p.name for p in path.parent.iterdir()) == ["episodes.mp4"]  # no temp left


def test_render_video_shows_a_progress_bar_only_when_asked(tmp_path, trace, capsys):
    capsys.readouterr()
    render_video([trace], tmp_path / "quiet.mp4", width=64, height=64, hold_frames=0)
    out, err = capsys.readouterr()
    assert out == "" and err == ""
    stats = render_video(
        [trace], tmp_path / "bar.mp4", width=64, height=64, hold_frames=0, progress=True
    )
    out, err = capsys.readouterr()
    assert out == ""
    assert "render:" in err and f"/{stats['frames']} [" in err and "frame/s" in err
    assert err.split("\r")[-1].strip() == ""  # the bar erased itself: the next line is clean


def test_render_video_with_the_agents_camera(tmp_path, trace):
    path = tmp_path / "agents.mp4"
    summary = render_video([trace], path, width=96, height=96, hold_frames=0, camera="agents")
    assert summary["frames"] == len(trace.frames)
    assert imageio_ffmpeg.count_frames_and_secs(str(path))[0] == len(trace.frames)


def test_render_trace_gives_one_frame_per_trace_frame(trace):
    with TraceRenderer(trace.config, width=160, height=120, trail=4) as r:
        imgs = list(render_trace(trace, r))
    assert len(imgs) == len(trace.frames)
    assert all(i.shape == (120, 160, 3) for i in imgs)
    with (
        TraceRenderer(CFG, width=64, height=64) as other,
        pytest.raises(ValueError, match="differ"),
    ):
        next(render_trace(trace, other))


def test_write_video_is_all_or_nothing(tmp_path):
    rng = np.random.default_rng(0)
    good = [rng.integers(0, 256, (64, 96, 3), dtype=np.uint8) for _ in range(7)]
    assert write_video(tmp_path / "ok.mp4", iter(good), fps=5) == 7
    assert imageio_ffmpeg.count_frames_and_secs(str(tmp_path / "ok.mp4"))[0] == 7

    def broken():
        yield from good[:3]
        raise RuntimeError("renderer died")

    with pytest.raises(RuntimeError, match="renderer died"):
        write_video(tmp_path / "bad.mp4", broken())
    with pytest.raises(ValueError, match="uint8"):
        write_video(tmp_path / "bad.mp4", [good[0].astype(np.float32)])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok.mp4"]


# -- PursuitEnv -----------------------------------------------------------------------
def test_pursuit_env_renders_the_same_overlays():
    cfg = EnvConfig(boundary="wall")
    env = PursuitEnv(cfg, render_mode="rgb_array")
    env.reset(seed=3)
    first = env.render()
    assert first.shape == (480, 480, 3) and first.dtype == np.uint8 and not_blank(first)
    r = env._renderer
    assert isinstance(r, TraceRenderer)
    p = env.core.state.pursuer_pos[0, 0]
    on_ring = [ring_point(p, cfg.rc, a) for a in (0, 90, 180, 270)]
    inside = [c for c in on_ring if 2 < c[0] < 98 and 2 < c[1] < 98]
    assert min(nearest(first, r, c, blended("rc_ring")) for c in inside) < 40
    for _ in range(3):
        env.step({a: 0 for a in env.agents})
        frame = env.render()
    assert np.array_equal(frame, env.render())  # rendering twice in a step changes nothing
    env.close()


# -- GL backend -----------------------------------------------------------------------
@pytest.fixture
def fresh_choice(monkeypatch):
    """A process that has not chosen a backend yet, with MUJOCO_GL unset; nothing installed."""
    monkeypatch.setattr(gl, "_selected", None)
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    installed = []
    monkeypatch.setattr(gl, "_install", installed.append)
    return installed


def test_a_backend_the_user_set_is_kept_without_probing(monkeypatch, fresh_choice):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    monkeypatch.setattr(gl, "_probe", lambda b: pytest.fail("probed"))
    assert select_gl_backend() == "egl" and fresh_choice == ["egl"]


def test_egl_missing_falls_back_to_osmesa_with_a_message(monkeypatch, fresh_choice):
    reasons = {"egl": "OSError: libEGL.so.1: cannot open shared object file", "osmesa": None}
    monkeypatch.setattr(gl, "_probe", reasons.get)
    with pytest.warns(GLFallbackWarning) as caught:
        assert select_gl_backend() == "osmesa"
    message = str(caught[0].message)
    assert "libEGL.so.1" in message and "libegl1" in message and "osmesa" in message
    assert fresh_choice == ["osmesa"]
    import os

    assert os.environ["MUJOCO_GL"] == "osmesa"


def test_egl_working_is_chosen_quietly(monkeypatch, fresh_choice):
    monkeypatch.setattr(gl, "_probe", lambda b: None)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert select_gl_backend() == "egl"


def test_no_backend_raises_a_clear_error_naming_the_packages(monkeypatch, fresh_choice):
    monkeypatch.setattr(gl, "_probe", lambda b: f"{b} is broken")
    with pytest.raises(RuntimeError) as err:
        select_gl_backend()
    text = str(err.value)
    assert "egl is broken" in text and "osmesa is broken" in text
    assert "libegl1" in text and "libosmesa6" in text and fresh_choice == []


def test_rendering_switched_off_or_a_conflicting_backend_is_a_clear_error(monkeypatch):
    monkeypatch.setattr(gl, "_selected", None)
    monkeypatch.setenv("MUJOCO_GL", "disable")
    with pytest.raises(RuntimeError, match="turns MuJoCo's rendering off"):
        select_gl_backend()
    # This process renders through EGL already: OSMesa cannot be loaded beside it.
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    with pytest.raises(RuntimeError, match="osmesa"):
        select_gl_backend()


@pytest.mark.parametrize(
    "platform, backend, serves",
    [
        ("linux", "egl", True),  # PyOpenGL 4: one platform for EGL and GLX
        ("linux", "glx", True),
        ("linux", "osmesa", False),
        ("egl", "egl", True),  # PyOpenGL 3: a platform per backend
        ("egl", "osmesa", False),
        ("osmesa", "osmesa", True),
        ("osmesa", "egl", False),
    ],
)
def test_a_pyopengl_platform_serves_its_own_backends_only(platform, backend, serves):
    assert gl._platform_serves(platform, backend) is serves


def test_the_probe_reports_success_or_the_reason_in_one_line():
    assert gl._probe("egl") is None  # this machine renders through EGL (llvmpipe)
    reason = gl._probe("no-such-backend")
    assert "invalid value" in reason and "\n" not in reason


def test_a_context_that_cannot_be_created_is_a_clear_error(monkeypatch):
    def no_context(*args, **kwargs):
        raise Exception("eglInitialize failed")  # what a broken driver raises, roughly

    monkeypatch.setattr(render_mod.mujoco, "Renderer", no_context)
    with pytest.raises(RuntimeError, match="could not create an offscreen egl GL context") as err:
        TraceRenderer(EnvConfig(arena_size=(10, 10)))
    assert "eglInitialize failed" in str(err.value) and "libegl1" in str(err.value)


@pytest.mark.parametrize("fps", [0, -1, float("nan"), float("inf"), True])
def test_the_library_refuses_a_bad_frame_rate_before_rendering(tmp_path, fps):
    with pytest.raises(ValueError, match="fps=.* is invalid: expected a finite number > 0"):
        write_video(tmp_path / "a.mp4", iter(()), fps=fps)
    with pytest.raises(ValueError, match="is invalid"):
        render_video([object()], tmp_path / "b.mp4", fps=fps)  # fails before touching the trace
    assert not list(tmp_path.iterdir())


def test_the_library_refuses_a_folder_as_the_video(tmp_path):
    with pytest.raises(ValueError, match="is a folder: expected a video file path"):
        render_video([object()], tmp_path, fps=10)


def test_obstacles_are_drawn_and_the_perspective_camera_sees_the_arena_at_an_angle():
    """A box drawn by the arena camera covers its footprint in the obstacle colour (the
    floor elsewhere); the perspective camera draws the same frame differently, the
    obstacle still in view."""
    from crs_mujoco.record.style import PALETTE

    cfg, frame, history = render_reference.wall_2v2()
    box = {"shape": "box", "center": [70.0, 70.0], "half_size": [6.0, 4.0]}
    with TraceRenderer(cfg) as r:
        plain = r.render(frame, history).astype(int)
        r.obstacles = [box]
        drawn = r.render(frame, history).astype(int)
        c, row = np.rint(r.pixel([box["center"]])[0]).astype(int)
        c2, row2 = np.rint(r.pixel([(70.0, 60.0)])[0]).astype(int)  # beside the box
    top = drawn[row, c]  # the box's lit top: its warm grey (PALETTE) under the headlight
    r_, g_, b_ = PALETTE["obstacle"][:3]
    assert plain[row, c].min() > 200 and (plain[row, c] - top).min() > 30
    assert top[0] > top[2] and (r_ > b_)  # warm, as its colour
    assert np.array_equal(drawn[row2, c2], plain[row2, c2])
    with TraceRenderer(cfg, camera="perspective") as r:
        r.obstacles = [box]
        tilted = r.render(frame, history).astype(int)
    assert tilted.shape == drawn.shape and np.abs(tilted - drawn).mean() > 5
    assert (np.abs(tilted - top).max(-1) < 40).sum() > 50  # the box is in view


def test_a_process_may_render_a_frame_and_then_make_an_optimizer():
    """Rendering with Mesa (EGL / OSMesa, llvmpipe) and then creating a torch optimizer, which
    imports triton the first time, crashed the process: a segfault in triton's import,
    whose LLVM clashed with the one Mesa had loaded. Both LLVMs are fine the other way round."""
    import os
    import subprocess
    import sys

    script = (
        "from crs_mujoco import EnvConfig, PursuitEnv\n"
        "env = PursuitEnv(EnvConfig(boundary='wall'), render_mode='rgb_array')\n"
        "env.reset(seed=0)\n"
        "assert env.render().std() > 0\n"
        "import torch\n"
        "torch.optim.Adam([torch.zeros(1, requires_grad=True)])\n"
        "print('trained after rendering')\n"
    )
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=300, env=env
    )
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])
    assert "trained after rendering" in proc.stdout
