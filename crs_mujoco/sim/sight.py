"""Line of sight by MuJoCo ray casts against the obstacle geoms (docs/rules.md: Obstacles).

Each obstacle has a *sight geom*: the same box or cylinder, in its own geom group
(`SIGHT_GROUP`: not drawn by default, no contacts; not transparent either, since ray
casts skip geoms whose alpha is 0), shrunk by `SIGHT_MARGIN` on every side. A link
from a at to b is blocked when the ray from a along b - a meets a sight geom at a
distance x with 0 <= x <= 1 (MuJoCo returns x in multiples of the ray's vector), i.e.
before reaching b. Agent bodies are in no sight group, so they never block.

The shrinking makes the ray casts answer like the exact rule of `game/obstacles.py`
(the interior blocks, the boundary does not) for pairs placed exactly on an edge, where
a ray that only touches a geom's face may or may not be reported as a hit; a segment
passing within `SIGHT_MARGIN` of an obstacle's boundary, inside it, is read as clear.
The tests compare both on random maps and at the edges.

Rays from one pursuer to all its evaders go out in one `mj_multiRay` call. Before any
ray is cast, a batched bounding-box test over every env at once (`SightModels.blocked`)
finds the links whose segment's box overlaps some obstacle's box: a segment can only
cross an obstacle whose box its own box meets, so only those links are cast, and the
rest are clear without a ray (the answer is the ray casts' all the same).
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from crs_mujoco.game.obstacles import bounds

SIGHT_GROUP = 4
"""The geom group of the sight geoms (rendering shows groups 0-2 by default)."""
SIGHT_MARGIN = 1e-6
"""Metres the sight geoms are shrunk by on every side."""
SIGHT_HEIGHT = 0.5
"""Half-height of the sight geoms, metres; rays travel at their mid-height, z = 0."""

SIGHT_MEMORY = "64K"
"""The arena of each env's sight `MjData` (MJCF `<size memory>`)."""

_GROUPS = np.zeros(6, dtype=np.uint8)
_GROUPS[SIGHT_GROUP] = 1


def sight_geom_xml(obstacle: dict, name: str, origin: Sequence[float] = (0.0, 0.0)) -> str:
    """The MJCF `<geom>` of one obstacle's sight geom, its centre shifted by `origin`."""
    x = obstacle["center"][0] + origin[0]
    y = obstacle["center"][1] + origin[1]
    common = f'name="{name}" group="{SIGHT_GROUP}" contype="0" conaffinity="0" pos="{x!r} {y!r} 0"'
    if obstacle["shape"] == "box":
        hx, hy = (h - SIGHT_MARGIN for h in obstacle["half_size"])
        return f'<geom {common} type="box" size="{hx!r} {hy!r} {SIGHT_HEIGHT}"/>'
    r = obstacle["radius"] - SIGHT_MARGIN
    return f'<geom {common} type="cylinder" size="{r!r} {SIGHT_HEIGHT}"/>'


def place_geom(
    model: mujoco.MjModel, geom: int, obstacle: dict, shrink: float, z: float, height: float
) -> None:
    """Move and resize geom `geom` of `model` to `obstacle` (its shape must match), less
    `shrink` on every side, with its bounding sphere and box updated."""
    x, y = obstacle["center"]
    model.geom_pos[geom] = (x, y, z)
    if obstacle["shape"] == "box":
        hx, hy = (h - shrink for h in obstacle["half_size"])
        model.geom_size[geom] = (hx, hy, height)
        model.geom_aabb[geom] = (0, 0, 0, hx, hy, height)
        model.geom_rbound[geom] = float(np.sqrt(hx * hx + hy * hy + height * height))
    else:
        r = obstacle["radius"] - shrink
        model.geom_size[geom] = (r, height, 0)
        model.geom_aabb[geom] = (0, 0, 0, r, r, height)
        model.geom_rbound[geom] = float(np.sqrt(r * r + height * height))


class SightModels:
    """The sight geoms of every env, cast against one env at a time.

    Ray casts test every geom of a model, so each env must cast against its own
    obstacles only, not every env's. Every env has the same shapes in the same order, so
    one small model of them serves all: each env's geometry (geom sizes, bounding
    volumes, world positions) is kept in arrays, and written into the model and its data
    before that env's rays are cast. (One model and `MjData` per env did the same with
    430 KB each: 440 MB at 1024 envs.)"""

    def __init__(self, per_env: Sequence[Sequence[dict]]) -> None:
        template = list(per_env[0])
        self.shapes = [o["shape"] for o in template]
        self.model = sight_model(template)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, self.data)  # the geoms' orientations (identity)
        B, K = len(per_env), len(template)
        self.size = np.zeros((B, K, 3))
        self.aabb = np.zeros((B, K, 6))
        self.rbound = np.zeros((B, K))
        self.xpos = np.zeros((B, K, 3))
        self.boxes = np.zeros((B, K, 4))
        """(B, K, 4): each env's obstacles' bounding boxes (x0, y0, x1, y1)."""
        self._loaded = -1
        for env, items in enumerate(per_env):
            self.set(env, items)

    def set(self, env: int, obstacles: Sequence[dict]) -> None:
        """Env `env`'s obstacles (the same shapes in the same order)."""
        model = self.model
        for g, o in enumerate(obstacles):
            place_geom(model, g, o, SIGHT_MARGIN, 0.0, SIGHT_HEIGHT)
            self.boxes[env, g] = bounds(o)
        K = len(self.shapes)
        self.size[env] = model.geom_size[:K]
        self.aabb[env] = model.geom_aabb[:K]
        self.rbound[env] = model.geom_rbound[:K]
        self.xpos[env] = model.geom_pos[:K]
        self._loaded = -1

    def _load(self, env: int) -> None:
        """Write env `env`'s geometry into the shared model and data."""
        if self._loaded != env:
            self.model.geom_size[:] = self.size[env]
            self.model.geom_aabb[:] = self.aabb[env]
            self.model.geom_rbound[:] = self.rbound[env]
            self.data.geom_xpos[:] = self.xpos[env]
            self._loaded = env

    def blocked(
        self, a: np.ndarray, b: np.ndarray, envs: Sequence[int] | None = None
    ) -> np.ndarray:
        """(G, P, E) bool: pursuer p of env envs[g] at a[g, p] sees evader e at b[g, e]
        through an obstacle (arena metres); envs: all in order by default."""
        B, P, E = a.shape[0], a.shape[1], b.shape[1]
        out = np.zeros((B, P, E), dtype=bool)
        if not self.shapes:
            return out
        envs = np.arange(B) if envs is None else np.asarray(envs, dtype=np.int64)
        ends = np.broadcast_arrays(a[:, :, None], b[:, None])  # (B, P, E, 2) each
        lo, hi = np.minimum(*ends)[..., None, :], np.maximum(*ends)[..., None, :]
        box = self.boxes[envs][:, None, None]  # (B, 1, 1, K, 4)
        near = (lo < box[..., 2:]) & (hi > box[..., :2])  # boxes overlap on both axes
        candidate = (near[..., 0] & near[..., 1]).any(-1)  # (B, P, E)
        for g, p in zip(*np.nonzero(candidate.any(-1))):
            self._load(int(envs[g]))
            hit = rays_blocked(self.model, self.data, a[g, p : p + 1], b[g])[0]
            out[g, p] = hit & candidate[g, p]
        return out


def sight_model(obstacles: Sequence[dict]) -> mujoco.MjModel:
    """A model holding only the sight geoms of `obstacles` (one arena at the origin)."""
    geoms = "".join(sight_geom_xml(o, f"sight_{i}") for i, o in enumerate(obstacles))
    # ray casts need no contacts or constraints: a small arena instead of MuJoCo's
    # default (13.6 MB per MjData, one MjData per env)
    return mujoco.MjModel.from_xml_string(
        f'<mujoco><size memory="{SIGHT_MEMORY}"/><worldbody>{geoms}</worldbody></mujoco>'
    )


def rays_blocked(
    model: mujoco.MjModel, data: mujoco.MjData, a: np.ndarray, b: np.ndarray
) -> np.ndarray:
    """(P, E) bool: the ray from pursuer p at a[p] to evader e at b[e] meets a sight geom
    before b[e]. a: (P, 2), b: (E, 2) metres in the model's frame; `data` must hold the
    geoms' positions (`mj_forward` or a step since the last change)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    n_rays = len(b)
    out = np.zeros((len(a), n_rays), dtype=bool)
    if n_rays == 0 or model.ngeom == 0:
        return out
    vec = np.zeros((n_rays, 3))
    geomid = np.zeros(n_rays, dtype=np.int32)
    dist = np.zeros(n_rays)
    pnt = np.zeros(3)
    for p, origin in enumerate(a):
        pnt[:2] = origin
        vec[:, :2] = b - origin
        length = np.sqrt((vec[:, :2] ** 2).sum(-1))
        cutoff = float(length.max()) + 1.0  # geoms farther than every target cannot block
        mujoco.mj_multiRay(
            model, data, pnt, vec.reshape(-1), _GROUPS, 1, -1, geomid, dist, None, n_rays, cutoff
        )
        # a pursuer on its evader's position sees it (no segment to block)
        out[p] = (dist >= 0) & (dist <= 1) & (length > 0)
    return out
