"""Overlay geoms added to a MuJoCo scene after `update_scene`: flat segments, squares,
discs, and solid boxes and cylinders (the obstacles). Everything is decoration
(`mjCAT_DECOR`); a full scene drops the rest of the overlays and never fails.

Overlays lie flat just above the floor, in this order from the bottom (`Z`): rings,
trails, links, markers. The agents' spheres (and their discs) cover them; an agent's
heading marker lies above its sphere.
"""

from __future__ import annotations

import mujoco
import numpy as np

Z = {"ring": 0.05, "trail": 0.06, "link": 0.07, "marker": 0.08, "heading": 0.9}
"""Height of each overlay layer, metres."""
_IDENTITY = np.eye(3).reshape(-1)
_ZERO3 = np.zeros(3)


class SceneDrawer:
    """Draws into `renderer.scene` (the scene of the frame being rendered)."""

    def __init__(self, renderer: mujoco.Renderer) -> None:
        self.renderer = renderer

    def _new_geom(self) -> mujoco.MjvGeom | None:
        scene = self.renderer.scene
        if scene.ngeom >= scene.maxgeom:
            return None
        geom = scene.geoms[scene.ngeom]
        scene.ngeom += 1
        return geom

    def segment(self, a, b, layer: str, rgba, width_px: float) -> None:
        """A line from a to b (x, y metres) on `layer`, `width_px` pixels wide."""
        if a[0] == b[0] and a[1] == b[1]:
            return
        geom = self._new_geom()
        if geom is None:
            return
        z = Z[layer]
        mujoco.mjv_initGeom(
            geom,
            mujoco.mjtGeom.mjGEOM_LINE,
            _ZERO3,
            _ZERO3,
            _IDENTITY,
            np.asarray(rgba, np.float32),
        )
        mujoco.mjv_connector(
            geom,
            mujoco.mjtGeom.mjGEOM_LINE,
            width_px,
            np.array([a[0], a[1], z]),
            np.array([b[0], b[1], z]),
        )
        geom.category = mujoco.mjtCatBit.mjCAT_DECOR
        geom.specular = 0.0

    def polyline(self, points: np.ndarray, layer: str, rgba, width_px: float, every: int = 1):
        """Segments between consecutive points; every `every`-th one (dashed for every > 1)."""
        for s in range(0, len(points) - 1, every):
            self.segment(points[s], points[s + 1], layer, rgba, width_px)

    def square(self, centre: np.ndarray, half: float, rgba, width_px: float) -> None:
        corners = centre + half * np.array([(-1, -1), (1, -1), (1, 1), (-1, 1), (-1, -1)])
        self.polyline(corners, "marker", rgba, width_px)

    def disc(self, centre: np.ndarray, radius: float, rgba) -> None:
        """A flat disc on the marker layer."""
        geom = self._new_geom()
        if geom is None:
            return
        half_height = Z["marker"]
        mujoco.mjv_initGeom(
            geom,
            mujoco.mjtGeom.mjGEOM_CYLINDER,
            np.array([radius, radius, half_height]),
            np.array([centre[0], centre[1], half_height]),
            _IDENTITY,
            np.asarray(rgba, np.float32),
        )
        geom.size[2] = half_height  # mjv_initGeom gives a cylinder its radius as half-height
        geom.category = mujoco.mjtCatBit.mjCAT_DECOR
        geom.specular = 0.0

    def solid(self, obstacle: dict, origin: np.ndarray, height: float, rgba) -> None:
        """An obstacle dict (`game/obstacles.py`) as a solid box or cylinder standing on
        the floor, its centre shifted by `origin`."""
        geom = self._new_geom()
        if geom is None:
            return
        x, y = np.asarray(obstacle["center"], dtype=np.float64) + origin
        if obstacle["shape"] == "box":
            kind = mujoco.mjtGeom.mjGEOM_BOX
            size = np.array([*obstacle["half_size"], height / 2])
        else:
            kind = mujoco.mjtGeom.mjGEOM_CYLINDER
            size = np.array([obstacle["radius"], height / 2, 0.0])
        mujoco.mjv_initGeom(
            geom, kind, size, np.array([x, y, height / 2]), _IDENTITY, np.asarray(rgba, np.float32)
        )
        geom.category = mujoco.mjtCatBit.mjCAT_DECOR
