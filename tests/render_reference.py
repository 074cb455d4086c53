"""Fixed frames for the renderer's pixel-for-pixel check, and the tool that draws the references.

`tests/data/render/` holds, for each case of CASES, the frame the renderer draws at
480 x 480: `CASE-480x480.png` as the videos have it (caption band, legend band, agent
labels, heading markers) and `CASE-480x480-plain.png` with none of those (the view
alone). tests/test_render.py checks that today's renderer draws the same pixels, so a
change to the drawing is a deliberate one: redraw the references with

    MUJOCO_GL=egl python tests/render_reference.py

look at the PNGs, and commit them with the change. The frames are built by hand (no
simulation), so the references depend only on the renderer, the MJCF and the GL stack
(`reference.json` records the revision they were drawn at, the GL renderer and MuJoCo's
version; on another GL stack the test allows a rasteriser's small differences).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.sensor import DELAYED, FRESH, MISSING
from crs_mujoco.record.trace import Frame

DATA = Path(__file__).resolve().parent / "data" / "render"
SIZE = 480
STYLES = {
    "": {},
    "-plain": {"caption": False, "legend": False, "headings": False},
}
"""Reference name suffix -> the `TraceRenderer` options it is drawn with."""


def _frame(t, pursuers, evaders, p_in, e_in, regime, perceived, captured) -> Frame:
    return Frame(
        t=t,
        pursuer_pos=np.array(pursuers, dtype=np.int64),
        evader_pos=np.array(evaders, dtype=np.int64),
        pursuer_in_play=np.array(p_in, dtype=bool),
        evader_in_play=np.array(e_in, dtype=bool),
        regime=np.array(regime, dtype=np.int8),
        perceived_pos=np.array(perceived, dtype=np.int64),
        evader_captured=np.array(captured, dtype=bool),
    )


def wall_2v2() -> tuple[EnvConfig, Frame, list[Frame]]:
    """Walled 100 x 100, 2 pursuers, 2 evaders: every overlay (rings, fresh / delayed /
    missing links, stale marker, capture marker, faded evader, trails)."""
    cfg = EnvConfig(boundary="wall", n_evaders=2, rc=10.0, rd=30.0)
    p0, p1, e1 = (25, 40), (58, 50), (80, 20)

    def at(t: int) -> Frame:
        e0 = (44 + t, 45)
        return _frame(
            t,
            [(p0[0], p0[1] - 6 + t), p1],
            [e0, e1],
            [True, True],
            [True, False],
            [[DELAYED, MISSING], [FRESH, MISSING]],
            [[(e0[0] - 4, 48), p0], [e0, p1]],
            [False, True],
        )

    return cfg, at(6), [at(t) for t in range(6)]


def exit_3v2() -> tuple[EnvConfig, Frame, list[Frame]]:
    """Exit boundary, 3 pursuers (one left the arena at the west side), 2 evaders in play."""
    cfg = EnvConfig(boundary="exit", n_pursuers=3, n_evaders=2)

    def at(t: int) -> Frame:
        return _frame(
            t,
            [(30 + t, 30), (62, 70 - t), (0, 55)],
            [(40 + t, 42), (72, 80)],
            [True, True, t < 2],
            [True, True],
            [[FRESH, MISSING], [MISSING, DELAYED], [MISSING, MISSING]],
            [[(40 + t, 42), (30 + t, 30)], [(62, 70 - t), (72, 77)], [(0, 55), (0, 55)]],
            [False, False],
        )

    return cfg, at(4), [at(t) for t in range(4)]


CASES = {"wall_2v2": wall_2v2, "exit_3v2": exit_3v2}


def reference_path(case: str, style: str = "") -> Path:
    return DATA / f"{case}-{SIZE}x{SIZE}{style}.png"


def gl_renderer_string(renderer) -> str:
    from OpenGL import GL

    renderer.renderer._gl_context.make_current()
    return GL.glGetString(GL.GL_RENDERER).decode()


def draw(case: str, style: str) -> tuple[np.ndarray, str]:
    """The frame of `case` in `style`, as today's renderer draws it, and the GL renderer."""
    from crs_mujoco.record.video import TraceRenderer

    cfg, frame, history = CASES[case]()
    with TraceRenderer(cfg, SIZE, SIZE, **STYLES[style]) as r:
        return r.render(frame, history), gl_renderer_string(r)


def _revision() -> str:
    root = Path(__file__).resolve().parent.parent
    git = ["git", "-C", str(root)]
    head = subprocess.run([*git, "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    dirty = subprocess.run(
        [*git, "status", "--porcelain", "crs_mujoco/record"], capture_output=True, text=True
    )
    return head.stdout.strip() + (" (crs_mujoco/record modified)" if dirty.stdout.strip() else "")


def main() -> None:
    import imageio.v3 as iio
    import mujoco

    DATA.mkdir(parents=True, exist_ok=True)
    for old in DATA.glob("*.png"):
        old.unlink()
    gl = None
    for case in CASES:
        for style in STYLES:
            img, gl = draw(case, style)
            iio.imwrite(reference_path(case, style), img)
            print(f"wrote {reference_path(case, style)}")
    meta = {"revision": _revision(), "gl_renderer": gl, "mujoco": mujoco.__version__}
    (DATA / "reference.json").write_text(json.dumps(meta, indent=2) + "\n")
    print(meta)


if __name__ == "__main__":
    main(*sys.argv[1:])
