"""Obstacles and the geometric line-of-sight test (docs/rules.md: Obstacles).

An obstacle is a dict, as the env API returns it:

    {"shape": "box", "center": [x, y], "half_size": [hx, hy]}   axis-aligned, metres
    {"shape": "disc", "center": [x, y], "radius": r}

A link from a pursuer at `a` to an evader at `b` is blocked when the segment from a to b
passes through an obstacle's interior. Touching its boundary does not block: a segment
that runs along a box's face or grazes a corner or a disc sees past it. (The boundary
has measure zero, so this only decides pairs placed exactly on an edge; the tests place
some there on purpose.)

`segments_blocked` is the exact computation in floating point (a slab test for boxes,
the closest point of the segment for discs), batched over pairs and obstacles. The
physical mode's sensor asks MuJoCo's ray casts (`sim/sight.py`) and is tested against it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

SHAPES = ("box", "disc")


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def check_obstacle(item: Any, where: str = "obstacle") -> dict[str, Any]:
    """`item` as a normalised obstacle dict (floats), or a ValueError naming the field."""
    if not isinstance(item, dict):
        raise ValueError(f"{where}: expected a dict with 'shape', got {type(item).__name__}")
    shape = item.get("shape")
    if shape not in SHAPES:
        raise ValueError(f"{where}.shape={shape!r} is invalid: expected one of {SHAPES}")
    keys = {"box": ("shape", "center", "half_size"), "disc": ("shape", "center", "radius")}[shape]
    unknown = sorted(set(item) - set(keys))
    if unknown:
        raise ValueError(
            f"{where}: unknown field(s) {unknown} for a {shape}; expected {list(keys)}"
        )
    center = item.get("center")
    if not (isinstance(center, (list, tuple)) and len(center) == 2 and all(map(_number, center))):
        raise ValueError(f"{where}.center={center!r} is invalid: expected [x, y], finite numbers")
    if shape == "box":
        half = item.get("half_size")
        if not (
            isinstance(half, (list, tuple))
            and len(half) == 2
            and all(_number(h) and h > 0 for h in half)
        ):
            raise ValueError(
                f"{where}.half_size={half!r} is invalid: expected [hx, hy], numbers > 0"
            )
        return {
            "shape": "box",
            "center": [float(c) for c in center],
            "half_size": [float(h) for h in half],
        }
    radius = item.get("radius")
    if not (_number(radius) and radius > 0):
        raise ValueError(f"{where}.radius={radius!r} is invalid: expected a number > 0")
    return {"shape": "disc", "center": [float(c) for c in center], "radius": float(radius)}


def bounds(obstacle: dict) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1): the obstacle's bounding box."""
    (x, y) = obstacle["center"]
    hx, hy = obstacle["half_size"] if obstacle["shape"] == "box" else [obstacle["radius"]] * 2
    return (x - hx, y - hy, x + hx, y + hy)


def fits_arena(obstacle: dict, arena_size: tuple[int, int]) -> bool:
    """The obstacle lies within [0, L] x [0, W]."""
    x0, y0, x1, y1 = bounds(obstacle)
    return x0 >= 0 and y0 >= 0 and x1 <= arena_size[0] and y1 <= arena_size[1]


RANDOM_HALF_SIZE = (1.0, 5.0)
"""Half sizes (metres) of the boxes of `random:N`, drawn uniformly per axis."""
RANDOM_MARGIN = 2.0
"""Metres kept free between a random box and the arena's boundary."""


def random_boxes(u: np.ndarray, arena_size: tuple[int, int]) -> list[dict]:
    """N axis-aligned boxes from (N, 4) uniforms in [0, 1): half sizes uniform in
    RANDOM_HALF_SIZE, centres uniform where the box keeps RANDOM_MARGIN from the
    boundary. Boxes may overlap one another."""
    u = np.asarray(u, dtype=np.float64).reshape(-1, 4)
    lo, hi = RANDOM_HALF_SIZE
    half = lo + (hi - lo) * u[:, :2]
    size = np.asarray(arena_size, dtype=np.float64)
    low = RANDOM_MARGIN + half
    centre = low + u[:, 2:] * (size - 2 * low)
    return [
        {"shape": "box", "center": c.tolist(), "half_size": h.tolist()}
        for c, h in zip(centre, half)
    ]


RANDOM_MAX = 32
"""Most boxes `random:N` may ask for (32 boxes of up to 10 x 10 m cover at most a third
of the paper's arena)."""


MAP_PREFIX = "obstacles_"
"""Obstacle maps are the files `models/obstacles_<name>.xml` (`sim/obstacle_maps.py`)."""


def map_names() -> list[str]:
    """The obstacle maps shipped in models/, sorted."""
    from crs_mujoco import resources

    folder = resources.models_dir()
    return sorted(p.stem[len(MAP_PREFIX) :] for p in folder.glob(f"{MAP_PREFIX}*.xml"))


def parse_obstacles(
    value: object, maps: Sequence[str], field: str = "obstacles"
) -> tuple[str, object]:
    """The `obstacles` knob: ("none", None), ("map", name) for a map of `maps`, or
    ("random", N) for "random:N" (N boxes drawn per episode, 1 <= N <= RANDOM_MAX).
    `field` names the knob in the error."""
    allowed = f"'none', a map ({', '.join(repr(m) for m in maps)}) or 'random:N' with 1 <= N <= {RANDOM_MAX}"
    if not isinstance(value, str):
        raise ValueError(f"{field}={value!r} is invalid: expected {allowed}")
    if value == "none":
        return ("none", None)
    if value in maps:
        return ("map", value)
    if value.startswith("random:"):
        count = value.removeprefix("random:")
        if count.isdigit() and 1 <= int(count) <= RANDOM_MAX:
            return ("random", int(count))
    raise ValueError(f"{field}={value!r} is invalid: expected {allowed}")


def episode_obstacles(
    keys: np.ndarray, count: int, arena_size: tuple[int, int]
) -> list[list[dict]]:
    """Each env's `random:count` boxes for the episodes whose stream keys are `keys`
    ((B, 2) uint32, `streams.episode_keys`): drawn at step 0 with purpose
    `streams.OBSTACLES`, so an episode's obstacles depend only on its seed."""
    from crs_mujoco.game.streams import OBSTACLES, uniforms

    keys = np.asarray(keys, dtype=np.uint32).reshape(-1, 2)
    u = uniforms(keys, np.zeros(len(keys), dtype=np.int64), OBSTACLES, 4 * count)
    return [random_boxes(row.reshape(count, 4), arena_size) for row in u]


def _boxes(obstacles: Sequence[dict]) -> tuple[np.ndarray, np.ndarray]:
    items = [o for o in obstacles if o["shape"] == "box"]
    centre = np.array([o["center"] for o in items], dtype=np.float64).reshape(-1, 2)
    half = np.array([o["half_size"] for o in items], dtype=np.float64).reshape(-1, 2)
    return centre, half


def _discs(obstacles: Sequence[dict]) -> tuple[np.ndarray, np.ndarray]:
    items = [o for o in obstacles if o["shape"] == "disc"]
    centre = np.array([o["center"] for o in items], dtype=np.float64).reshape(-1, 2)
    radius = np.array([o["radius"] for o in items], dtype=np.float64)
    return centre, radius


def _through_boxes(
    a: np.ndarray, d: np.ndarray, centre: np.ndarray, half: np.ndarray
) -> np.ndarray:
    """(n, m): segment a + t d, t in [0, 1], meets the open box m (slab test)."""
    lo = (centre - half)[None]  # (1, m, 2)
    hi = (centre + half)[None]
    a = a[:, None]  # (n, 1, 2)
    d = d[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (lo - a) / d
        t1 = (hi - a) / d
    near = np.minimum(t0, t1)
    far = np.maximum(t0, t1)
    # an axis the segment does not move along: inside the open slab, or never
    still = d == 0
    inside = (a > lo) & (a < hi)
    near = np.where(still, np.where(inside, -np.inf, np.inf), near)
    far = np.where(still, np.where(inside, np.inf, -np.inf), far)
    enter = np.maximum(near[..., 0], near[..., 1])
    leave = np.minimum(far[..., 0], far[..., 1])
    # the open box is met on a stretch of positive length within [0, 1]
    return np.maximum(enter, 0.0) < np.minimum(leave, 1.0)


def _through_discs(
    a: np.ndarray, d: np.ndarray, centre: np.ndarray, radius: np.ndarray
) -> np.ndarray:
    """(n, m): segment a + t d, t in [0, 1], meets the open disc m."""
    rel = centre[None] - a[:, None]  # (n, m, 2)
    dd = (d * d).sum(-1)[:, None]  # (n, 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(dd > 0, (rel * d[:, None]).sum(-1) / dd, 0.0)
    t = np.clip(t, 0.0, 1.0)
    closest = a[:, None] + t[..., None] * d[:, None]
    gap = ((closest - centre[None]) ** 2).sum(-1)
    return gap < radius[None] ** 2


def segments_blocked(a: np.ndarray, b: np.ndarray, obstacles: Sequence[dict]) -> np.ndarray:
    """(...) bool: the segment from a to b ((..., 2) metres, broadcastable) passes through
    the interior of some obstacle."""
    a, b = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    shape = a.shape[:-1]
    a2, d2 = a.reshape(-1, 2), (b - a).reshape(-1, 2)
    blocked = np.zeros(len(a2), dtype=bool)
    centre, half = _boxes(obstacles)
    if len(centre):
        blocked |= _through_boxes(a2, d2, centre, half).any(-1)
    centre, radius = _discs(obstacles)
    if len(centre):
        blocked |= _through_discs(a2, d2, centre, radius).any(-1)
    return blocked.reshape(shape)


def point_clearance(p: np.ndarray, obstacles: Sequence[dict]) -> np.ndarray:
    """(...) float: distance from p ((..., 2)) to the nearest obstacle (0 inside one;
    inf without obstacles): what the start sampler keeps above an agent's radius."""
    p = np.asarray(p, dtype=np.float64)
    flat = p.reshape(-1, 2)
    best = np.full(len(flat), np.inf)
    centre, half = _boxes(obstacles)
    if len(centre):
        out = np.maximum(np.abs(flat[:, None] - centre[None]) - half[None], 0.0)
        best = np.minimum(best, np.sqrt((out**2).sum(-1)).min(-1))
    centre, radius = _discs(obstacles)
    if len(centre):
        dist = np.sqrt(((flat[:, None] - centre[None]) ** 2).sum(-1)) - radius[None]
        best = np.minimum(best, np.maximum(dist, 0.0).min(-1))
    return best.reshape(p.shape[:-1])
