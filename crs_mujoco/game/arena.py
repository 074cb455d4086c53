"""The arena's geometry: the one owner of where the arena is, its walls and its obstacles.

The arena of `arena_size = (L, W)` spans [0, L] x [0, W] (a cell is one metre); a
lattice point is inside iff 0 < x < L and 0 < y < W (docs/rules.md: World).

| question                          | answer                                         | asked by |
|-----------------------------------|------------------------------------------------|----------|
| is a position inside?             | `inside`: 0 < x < L and 0 < y < W (`inside_range`: the inside coordinates per axis) | the core (exit rule), the start sampler, the start-band check |
| where does a wall stop a move?    | `clip_to_walls`: each coordinate into [1, L-1] / [1, W-1] | the core (wall rule) |
| where are the four boundaries?    | `Arena.sides`: the segments x = 0, x = L, y = 0, y = W | the MJCF composition (drawn lines, wall geoms) |
| what outline is drawn?            | `Arena.outline`: the corners, counter-clockwise | the MCAP scene |
| where is the middle, how large?   | `Arena.centre`, `Arena.extent`                 | the cameras of the MJCF and the videos |
| which obstacles?                  | `Arena.obstacles`: none in the grid rules; in the physical mode an episode's come from `game/obstacles.py` (a map's, or `random:N` drawn from the episode's stream), through `BatchedPursuit.obstacles(b)` | the start sampler (`starts.excluded_cells`), the MJCF composition (`sim.mjcf.compose_env_mjcf`), the sensor (ray casts, `sim/sight.py`), the MCAP scene and the video (from the episode's trace) |
| can a pursuer see an evader?      | `Arena.line_of_sight`: None (nothing blocks) in the grid rules; the physical shell hands the core its ray casts' answer (`core.State.sight`) | the sensor |
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

BOUNDARIES = ("exit", "wall")
SIDE_NAMES = ("south", "north", "west", "east")


@functools.lru_cache(maxsize=64)
def _corners(arena_size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """((L, W), (L - 1, W - 1)) as read-only (2,) int64 arrays."""
    size = np.array(arena_size, dtype=np.int64)
    last = size - 1
    size.setflags(write=False)
    last.setflags(write=False)
    return size, last


def inside(pos: np.ndarray, arena_size: tuple[int, int]) -> np.ndarray:
    """0 < x < L and 0 < y < W. pos: (..., 2) int64 cells. Returns (...) bool."""
    size, _ = _corners(tuple(arena_size))
    ok = (pos > 0) & (pos < size)
    return ok[..., 0] & ok[..., 1]


def clip_to_walls(pos: np.ndarray, arena_size: tuple[int, int]) -> np.ndarray:
    """Each coordinate clipped into [1, L-1] / [1, W-1]. pos: (..., 2) int64 cells."""
    _, last = _corners(tuple(arena_size))
    return np.minimum(np.maximum(pos, 1), last)


@dataclass(frozen=True)
class Arena:
    """One arena: its size in cells and what its boundary does."""

    size: tuple[int, int]
    """(L, W) in cells."""
    boundary: str = "exit"
    """'exit' (an agent outside leaves play) or 'wall' (the boundary stops it)."""

    @property
    def centre(self) -> np.ndarray:
        """(2,) float64 metres: the middle of [0, L] x [0, W]."""
        return np.asarray(self.size, dtype=np.float64) / 2

    @property
    def extent(self) -> float:
        """The longer side, metres (what a camera must frame)."""
        return float(max(self.size))

    @property
    def walled(self) -> bool:
        return self.boundary == "wall"

    def sides(self) -> dict[str, tuple[tuple[float, float], tuple[float, float]]]:
        """The four boundary segments, name -> ((x0, y0), (x1, y1)) in metres."""
        L, W = (float(v) for v in self.size)
        return {
            "south": ((0.0, 0.0), (L, 0.0)),
            "north": ((0.0, W), (L, W)),
            "west": ((0.0, 0.0), (0.0, W)),
            "east": ((L, 0.0), (L, W)),
        }

    def outline(self) -> np.ndarray:
        """(4, 2) float64 corners of the boundary, counter-clockwise from the origin."""
        L, W = (float(v) for v in self.size)
        return np.array([(0.0, 0.0), (L, 0.0), (L, W), (0.0, W)])

    def inside(self, pos: np.ndarray) -> np.ndarray:
        return inside(pos, self.size)

    def inside_range(self) -> tuple[tuple[int, int], tuple[int, int]]:
        """((1, L - 1), (1, W - 1)): the inside lattice coordinates, inclusive, per axis."""
        L, W = self.size
        return (1, L - 1), (1, W - 1)

    def clip(self, pos: np.ndarray) -> np.ndarray:
        return clip_to_walls(pos, self.size)

    def obstacles(self) -> list[dict[str, Any]]:
        """The obstacles, as `{"shape": "box", "center": [x, y], "half_size": [hx, hy]}` or
        `{"shape": "disc", "center": [x, y], "radius": r}`; none in an open arena."""
        return []

    def line_of_sight(self, a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
        """(...) bool: the segment from a to b ((..., 2), broadcastable) crosses no
        obstacle; None when nothing can block (an open arena), which callers read as
        every link clear."""
        return None
