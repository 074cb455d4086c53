"""Named obstacle maps: MJCF files `models/obstacles_<name>.xml`, read as obstacle dicts.

A map is a model whose worldbody holds named geoms only, each a `box` (read as an
axis-aligned box: centre `pos[:2]`, half sizes `size[:2]`) or a `cylinder` (a disc:
centre `pos[:2]`, radius `size[0]`); heights and colours are drawing only. The file is
parsed with dm_control's `mjcf` (classes and defaults resolved), like the arena and the
agents. Shipped: `pillars` (nine discs of radius 3 m, 25 m apart) and `rooms` (two
crossing inner walls with doorways), both for the 100 x 100 arena.
"""

from __future__ import annotations

import functools

from crs_mujoco import resources
from crs_mujoco.game.obstacles import MAP_PREFIX as PREFIX
from crs_mujoco.game.obstacles import check_obstacle, fits_arena, map_names

__all__ = ["PREFIX", "load_map", "map_names"]


@functools.lru_cache(maxsize=32)
def _read(name: str) -> tuple[tuple[str, dict], ...]:
    """(geom name, obstacle dict) of every geom of map `name`."""
    from crs_mujoco.sim.mjcf import _mjcf

    names = map_names()
    if name not in names:
        raise ValueError(f"unknown obstacle map {name!r}: the maps are {names}")
    path = resources.models_dir() / f"{PREFIX}{name}.xml"
    root = _mjcf().from_path(str(path))
    if root.worldbody.find_all("body"):
        raise ValueError(f"{path}: an obstacle map holds geoms only, no bodies")
    out = []
    for geom in root.worldbody.find_all("geom"):
        where = f"{path.name}: geom {geom.name!r}"
        if not geom.name:
            raise ValueError(f"{path.name}: every geom of a map must be named")
        kind = geom.type or (geom.dclass.geom.type if geom.dclass is not None else None)
        size = geom.size if geom.size is not None else geom.dclass.geom.size
        pos = [0.0, 0.0] if geom.pos is None else [float(v) for v in geom.pos[:2]]
        if kind == "box":
            item = {"shape": "box", "center": pos, "half_size": [float(v) for v in size[:2]]}
        elif kind == "cylinder":
            item = {"shape": "disc", "center": pos, "radius": float(size[0])}
        else:
            raise ValueError(f"{where}: type {kind!r} is not an obstacle (box or cylinder)")
        out.append((geom.name, check_obstacle(item, where)))
    return tuple(out)


def load_map(name: str, arena_size: tuple[int, int]) -> list[dict]:
    """The obstacles of map `name`, checked to lie in the arena of `arena_size`."""
    items = _read(name)
    for geom, o in items:
        if not fits_arena(o, arena_size):
            raise ValueError(
                f"obstacle map {name!r}: geom {geom!r} does not fit in the {arena_size[0]} x "
                f"{arena_size[1]} arena (the shipped maps are drawn for 100 x 100)"
            )
    return [{**o, "center": list(o["center"])} for _, o in items]
