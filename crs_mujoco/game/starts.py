"""Start positions for scenarios 1 and 2 (docs/rules.md: Initial positions).

Each evader starts on a cell drawn uniformly from the inside cells; pursuer i, assigned
to evader `i mod NE`, on a cell drawn uniformly from the inside cells whose distance
to that evader lies in the scenario's band ((0, rc] or (rc, rd]); all start cells are
distinct. Instead of rejecting whole cells, a pursuer's cell is drawn uniformly from
the precomputed lattice offsets of the band that land inside and free, which is the
same distribution. If some pursuer has no such cell, or two evaders drew the same
cell, the whole draw is repeated. In the physical mode with obstacles the cells whose
agent disc would overlap an obstacle (`excluded_cells`) are not free: an evader drawn
on one redraws the whole attempt, a pursuer's band cells skip them (docs/rules.md:
Physical mode); without excluded cells the draws are exactly the grid mode's.

The band is never listed whole (with rd in the thousands it would hold millions of
offsets): for each dx its dy form at most two runs (`band_runs`), and the k-th offset
of the band's order is found from the runs' lengths; only the offsets that can land
inside the arena are ever listed. Memory and time grow with the arena, not the radii.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from crs_mujoco.game.bands import band_runs, expand_runs, runs_within
from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.obstacles import bounds, point_clearance

MAX_DRAWS = 1000
"""Whole-configuration redraws before the sampler gives up with a clear error."""


def in_band(a: np.ndarray, b: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """lo < sqrt(a^2 + b^2) <= hi for integer offsets (the one test of band membership:
    float64 sqrt of the exact int64 square sum)."""
    a, b = np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64)
    d = np.sqrt(a * a + b * b)
    return (d > lo) & (d <= hi)


def excluded_cells(
    obstacles: Sequence[dict], arena_size: tuple[int, int], radius: float
) -> np.ndarray:
    """(L + 1, W + 1) bool: lattice cells (x, y) where a disc of `radius` would overlap
    an obstacle (clearance <= radius: touching counts). Only the cells within `radius`
    of an obstacle's bounding box are tested (the others are farther from it)."""
    L, W = arena_size
    out = np.zeros((L + 1, W + 1), dtype=bool)
    for o in obstacles:
        x0, y0, x1, y1 = bounds(o)
        xs = np.arange(max(0, math.ceil(x0 - radius)), min(L, math.floor(x1 + radius)) + 1)
        ys = np.arange(max(0, math.ceil(y0 - radius)), min(W, math.floor(y1 + radius)) + 1)
        if len(xs) and len(ys):
            cells = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1)
            near = point_clearance(cells, [o]) <= radius
            out[xs[0] : xs[-1] + 1, ys[0] : ys[-1] + 1] |= near
    return out


def excluded_cells_of_boxes(
    centre: np.ndarray, half: np.ndarray, arena_size: tuple[int, int], radius: float
) -> np.ndarray:
    """`excluded_cells` of many envs' boxes at once: centre, half (E, K, 2) metres.
    Returns (E, L + 1, W + 1) bool. Each box's cells are tested on a stencil as large as
    the largest box's reach, all boxes together."""
    L, W = arena_size
    E, K = centre.shape[:2]
    out = np.zeros((E, L + 1, W + 1), dtype=bool)
    if K == 0:
        return out
    lo = np.ceil(centre - half - radius).astype(np.int64)  # (E, K, 2) first cell of reach
    span = int(np.floor(2 * (half.max() + radius))) + 2
    offsets = np.arange(span)
    x = lo[..., 0, None, None] + offsets[:, None]  # (E, K, S, 1)
    y = lo[..., 1, None, None] + offsets[None, :]  # (E, K, 1, S)
    dx = np.maximum(np.abs(x - centre[..., 0, None, None]) - half[..., 0, None, None], 0.0)
    dy = np.maximum(np.abs(y - centre[..., 1, None, None]) - half[..., 1, None, None], 0.0)
    inside = (x >= 0) & (x <= L) & (y >= 0) & (y <= W)
    near = (dx * dx + dy * dy <= radius * radius) & inside  # (E, K, S, S)
    e, k, i, j = np.nonzero(near)
    out[e, x[e, k, i, 0], y[e, k, 0, j]] = True
    return out


TRIES = 8
"""Uniform band offsets a pursuer tries before enumerating its free cells."""


class StartSampler:
    """Draws start positions from explicit per-episode generators, vectorised over envs.

    Each attempt takes NE + NP * (TRIES + 1) uniforms from an episode's generator.
    Evader k takes inside cell floor(u_k * n_inside) (row-major); an attempt with two
    evaders on one cell is redrawn whole. Pursuer i takes the first of TRIES uniformly
    drawn band offsets of its evader (the floor(u * K)-th of the K in `band_offsets`
    order) that lands on a free inside cell, or, if none does, the floor(u * n_free)-th
    free cell in `band_offsets` order; either way its cell is uniform over the free
    band cells. Only when no free cell exists at all is the attempt redrawn whole.
    """

    def __init__(self, config: EnvConfig) -> None:
        self.config = config
        self.arena = config.arena
        L, W = config.arena_size
        bands = {band: _Band(*band, L, W) for band in set(config.start_bands)}
        self.bands = [bands[band] for band in config.start_bands]
        """Each pursuer's start band (one object per distinct band)."""

    def sample(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """One env: returns (pursuer_pos (NP, 2), evader_pos (NE, 2)) int64 cells."""
        p, e = self.sample_batch([rng])
        return p[0], e[0]

    def sample_batch(
        self, rngs: list[np.random.Generator], excluded: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """One draw per generator: returns ((E, NP, 2), (E, NE, 2)) int64 cells.
        excluded: (E, L + 1, W + 1) bool cells no agent may start on (`excluded_cells`)."""
        cfg = self.config
        E, NP, NE = len(rngs), cfg.n_pursuers, cfg.n_evaders
        n_uniforms = NE + NP * (TRIES + 1)
        pursuers = np.zeros((E, NP, 2), dtype=np.int64)
        evaders = np.zeros((E, NE, 2), dtype=np.int64)
        todo = np.arange(E)
        for _ in range(MAX_DRAWS):
            u = np.stack([rngs[j].random(n_uniforms) for j in todo])
            p, e, ok = self._attempt(u, None if excluded is None else excluded[todo])
            pursuers[todo[ok]] = p[ok]
            evaders[todo[ok]] = e[ok]
            todo = todo[~ok]
            if len(todo) == 0:
                return pursuers, evaders
        raise RuntimeError(
            f"could not place scenario {cfg.scenario} start positions in {MAX_DRAWS} draws "
            f"(arena_size={cfg.arena_size}, rc={cfg.rc}, rd={cfg.rd}, "
            f"n_pursuers={cfg.n_pursuers}, n_evaders={cfg.n_evaders}); enlarge the arena"
        )

    def _attempt(
        self, u: np.ndarray, excluded: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """u: (E, NE + NP * (TRIES + 1)) uniforms; excluded: (E, L + 1, W + 1) bool or
        None. Returns (pursuers, evaders, ok (E,))."""
        cfg = self.config
        L, W = cfg.arena_size
        NP, NE = cfg.n_pursuers, cfg.n_evaders
        E = len(u)
        n_inside = (L - 1) * (W - 1)
        cells = np.minimum((u[:, :NE] * n_inside).astype(np.int64), n_inside - 1)
        evaders = np.stack([cells // (W - 1) + 1, cells % (W - 1) + 1], -1)
        ok = np.ones(E, dtype=bool)
        for k in range(1, NE):
            ok &= ~(cells[:, :k] == cells[:, k : k + 1]).any(-1)
        if excluded is not None:
            ok &= ~excluded[np.arange(E)[:, None], evaders[..., 0], evaders[..., 1]].any(-1)
        taken = [evaders[:, k] for k in range(NE)]
        pursuers = np.zeros((E, NP, 2), dtype=np.int64)
        rows = np.arange(E)

        def free_cells(candidates: np.ndarray, envs: np.ndarray = rows) -> np.ndarray:
            x, y = candidates[..., 0], candidates[..., 1]
            free = self.arena.inside(candidates)
            if excluded is not None:
                shape = (len(envs),) + (1,) * (candidates.ndim - 2)
                cx, cy = np.clip(x, 0, L), np.clip(y, 0, W)
                free &= ~excluded[envs.reshape(shape), cx, cy]
            for cell in taken:
                cell = cell[envs]
                shape = (len(envs),) + (1,) * (candidates.ndim - 2)
                free &= (x != cell[:, 0].reshape(shape)) | (y != cell[:, 1].reshape(shape))
            return free

        for i in range(NP):
            band = self.bands[i]
            K = band.K
            base = NE + i * (TRIES + 1)
            evader = evaders[:, i % NE]
            picks = np.minimum((u[:, base : base + TRIES] * K).astype(np.int64), K - 1)
            tries = evader[:, None, :] + band.offset(picks)  # (E, TRIES, 2)
            hit = free_cells(tries)
            found = hit.any(-1)
            cell = tries[rows, hit.argmax(-1)]
            lost = np.flatnonzero(~found)
            if len(lost):
                # Enumerate the free band cells of the (rare) envs whose tries all missed
                # (offsets that cannot land inside are never free: they are left out).
                candidates = evader[lost, None, :] + band.reachable  # (lost, R, 2)
                free = free_cells(candidates, lost)
                n_free = free.sum(-1)
                ok[lost[n_free == 0]] = False
                pick = np.minimum(
                    (u[lost, base + TRIES] * n_free).astype(np.int64), np.maximum(n_free - 1, 0)
                )
                slot = (free.cumsum(-1) > pick[:, None]).argmax(-1)
                if candidates.shape[1]:
                    cell[lost] = candidates[np.arange(len(lost)), slot]
            pursuers[:, i] = cell
            taken.append(cell)
        return pursuers, evaders, ok


class _Band:
    """A start band's lattice offsets (lo < |offset| <= hi), never listed whole: the k-th
    offset in the band's order is found from its runs (`band_runs`)."""

    def __init__(self, lo: float, hi: float, L: int, W: int) -> None:
        a, start, length = band_runs(lo, hi)
        self._run_a, self._run_start = a, start
        self._run_end = np.cumsum(length)
        """Offsets of the band up to the end of each run (in the band's order)."""
        self._run_first = self._run_end - length
        """Index of each run's first offset in the band's order."""
        self.K = int(self._run_end[-1]) if len(length) else 0
        """The number of offsets in the band."""
        # only these offsets can land inside the arena from an inside cell
        near = runs_within(band_runs(lo, hi, limit=L - 2), W - 2)
        self.reachable = expand_runs(near)
        """(R, 2) int64: the band offsets with |dx| <= L - 2 and |dy| <= W - 2, in order."""

    def offset(self, k: np.ndarray) -> np.ndarray:
        """The k-th offsets of the band (`band_offsets(lo, hi)[k]`). Returns (..., 2)."""
        run = np.searchsorted(self._run_end, k, side="right")  # empty runs are skipped
        return np.stack([self._run_a[run], self._run_start[run] + (k - self._run_first[run])], -1)
