"""Start positions for scenarios 1 and 2 (SPEC: Initial positions).

Each evader starts on a cell drawn uniformly from the inside cells; pursuer i, assigned
to evader `i mod NE`, on a cell drawn uniformly from the inside cells whose distance
to that evader lies in the scenario's band ((0, rc] or (rc, rd]); all start cells are
distinct. Instead of rejecting whole cells, a pursuer's cell is drawn uniformly from
the precomputed lattice offsets of the band that land inside and free, which is the
same distribution. If some pursuer has no such cell the whole draw is repeated.
"""

from __future__ import annotations

import numpy as np

from crs_mujoco.config import EnvConfig

MAX_DRAWS = 1000
"""Whole-configuration redraws before the sampler gives up with a clear error."""


def band_offsets(lo: float, hi: float) -> np.ndarray:
    """All integer offsets (dx, dy) with lo < sqrt(dx^2 + dy^2) <= hi. Returns (K, 2) int64."""
    reach = int(np.floor(hi))
    axis = np.arange(-reach, reach + 1)
    grid = np.stack(np.meshgrid(axis, axis, indexing="ij"), -1).reshape(-1, 2)
    d = np.sqrt((grid * grid).sum(-1))
    return grid[(d > lo) & (d <= hi)].astype(np.int64)


class StartSampler:
    """Draws start positions of one env from an explicit generator."""

    def __init__(self, config: EnvConfig) -> None:
        self.config = config
        self.offsets = band_offsets(*config.start_band)

    def sample(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Returns (pursuer_pos (NP, 2), evader_pos (NE, 2)) int64 cells."""
        cfg = self.config
        L, W = cfg.arena_size
        for _ in range(MAX_DRAWS):
            cells = rng.choice((L - 1) * (W - 1), size=cfg.n_evaders, replace=False)
            evaders = np.stack([cells // (W - 1) + 1, cells % (W - 1) + 1], -1).astype(np.int64)
            taken = {tuple(e) for e in evaders.tolist()}
            pursuers = np.empty((cfg.n_pursuers, 2), dtype=np.int64)
            for i in range(cfg.n_pursuers):
                candidates = evaders[i % cfg.n_evaders] + self.offsets
                ok = (
                    (candidates[:, 0] > 0)
                    & (candidates[:, 0] < L)
                    & (candidates[:, 1] > 0)
                    & (candidates[:, 1] < W)
                )
                for cell in taken:
                    ok &= (candidates[:, 0] != cell[0]) | (candidates[:, 1] != cell[1])
                free = np.flatnonzero(ok)
                if len(free) == 0:
                    break
                pursuers[i] = candidates[free[rng.integers(len(free))]]
                taken.add(tuple(pursuers[i].tolist()))
            else:
                return pursuers, evaders
        raise RuntimeError(
            f"could not place scenario {cfg.scenario} start positions in {MAX_DRAWS} draws "
            f"(arena_size={cfg.arena_size}, rc={cfg.rc}, rd={cfg.rd}, "
            f"n_pursuers={cfg.n_pursuers}, n_evaders={cfg.n_evaders}); enlarge the arena"
        )
