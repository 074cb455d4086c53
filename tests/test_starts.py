"""Start positions (docs/rules.md: Initial positions): band offsets and the sampler."""

from __future__ import annotations

import math

import numpy as np
import pytest

from crs_mujoco.game.bands import band_offsets
from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.starts import StartSampler


def offsets_set(lo, hi) -> set[tuple[int, int]]:
    out = band_offsets(lo, hi)
    assert out.dtype == np.int64
    assert out.ndim == 2 and out.shape[1] == 2
    as_set = {tuple(o) for o in out.tolist()}
    assert len(as_set) == len(out)  # no duplicates
    return as_set


def brute_force(lo, hi) -> set[tuple[int, int]]:
    r = int(hi) + 2
    return {
        (dx, dy)
        for dx in range(-r, r + 1)
        for dy in range(-r, r + 1)
        if lo < math.sqrt(dx * dx + dy * dy) <= hi
    }


# ---------------------------------------------------------------- band_offsets


def test_band_offsets_small_disks_by_hand():
    assert offsets_set(0.0, 1.0) == {(1, 0), (-1, 0), (0, 1), (0, -1)}
    assert offsets_set(0.0, 1.5) == {
        (1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)
    }  # fmt: skip
    assert offsets_set(1.0, 1.5) == {(1, 1), (1, -1), (-1, 1), (-1, -1)}
    assert offsets_set(1.0, 2.0) == {
        (1, 1), (1, -1), (-1, 1), (-1, -1), (2, 0), (-2, 0), (0, 2), (0, -2)
    }  # fmt: skip
    assert offsets_set(0.0, 0.5) == set()


def test_band_offsets_scenario_1_thresholds():
    s1 = offsets_set(0.0, 10.0)
    assert (0, 0) not in s1  # d = 0 is not in (0, rc]
    assert {(6, 8), (-8, 6), (10, 0), (0, -10), (1, 0)} <= s1  # d == rc included
    assert (7, 8) not in s1 and (10, 1) not in s1  # just above rc
    # Gauss circle: 317 lattice points with x^2 + y^2 <= 100, minus the origin.
    assert len(s1) == 316


def test_band_offsets_scenario_2_thresholds():
    s2 = offsets_set(10.0, 20.0)
    assert (6, 8) not in s2 and (10, 0) not in s2  # d == rc excluded (lower end open)
    assert (7, 8) in s2 and (10, 1) in s2  # just above rc
    assert {(12, 16), (-16, 12), (20, 0), (0, -20)} <= s2  # d == rd included
    assert (12, 17) not in s2 and (20, 1) not in s2  # just above rd
    # 1257 points with x^2 + y^2 <= 400 minus the 317 with x^2 + y^2 <= 100.
    assert len(s2) == 1257 - 317


@pytest.mark.parametrize(
    "lo, hi", [(0.0, 10.0), (10.0, 20.0), (0.0, math.sqrt(50.0)), (2.5, 7.3), (3.0, 3.0)]
)
def test_band_offsets_match_brute_force(lo, hi):
    assert offsets_set(lo, hi) == brute_force(lo, hi)


# ---------------------------------------------------------------- sampler


def draws(cfg: EnvConfig, n: int, seed: int = 0):
    sampler = StartSampler(cfg)
    rng = np.random.default_rng(seed)
    return [sampler.sample(rng) for _ in range(n)]


def check_positions(cfg: EnvConfig, pursuers, evaders):
    L, W = cfg.arena_size
    assert pursuers.shape == (cfg.n_pursuers, 2) and pursuers.dtype == np.int64
    assert evaders.shape == (cfg.n_evaders, 2) and evaders.dtype == np.int64
    cells = np.concatenate([pursuers, evaders])
    assert ((cells[:, 0] > 0) & (cells[:, 0] < L) & (cells[:, 1] > 0) & (cells[:, 1] < W)).all()
    assert len({tuple(c) for c in cells.tolist()}) == len(cells)  # all distinct
    lo, hi = cfg.start_band
    for i, p in enumerate(pursuers):
        e = evaders[i % cfg.n_evaders]  # pursuer i is assigned evader i mod NE
        d = math.dist(p.tolist(), e.tolist())
        assert lo < d <= hi, (i, p, e, d)


CONFIGS = [
    EnvConfig(),
    EnvConfig(scenario=2),
    EnvConfig(arena_size=(20, 12), n_pursuers=5, n_evaders=2, rc=3.0, rd=6.0),
    EnvConfig(arena_size=(20, 12), n_pursuers=5, n_evaders=2, rc=3.0, rd=6.0, scenario=2),
    EnvConfig(arena_size=(6, 6), n_pursuers=3, n_evaders=3, rc=1.0, rd=1.5, scenario=2),
    EnvConfig(arena_size=(8, 5), n_pursuers=4, n_evaders=1, rc=1.0, rd=2.0),
]


@pytest.mark.parametrize("cfg", CONFIGS, ids=lambda c: f"{c.arena_size}-s{c.scenario}")
def test_sampler_respects_band_arena_and_distinctness(cfg):
    for pursuers, evaders in draws(cfg, 200, seed=11):
        check_positions(cfg, pursuers, evaders)


def test_scenario_bands_are_used_at_their_ends():
    # Band (1, 2] in a roomy arena: over many draws both d = sqrt(2) and d = 2 occur,
    # and d = 1 (the excluded lower end) never does.
    cfg = EnvConfig(arena_size=(30, 30), n_pursuers=1, n_evaders=1, rc=1.0, rd=2.0, scenario=2)
    seen = set()
    for pursuers, evaders in draws(cfg, 300, seed=3):
        seen.add(int(((pursuers[0] - evaders[0]) ** 2).sum()))
    assert seen == {2, 4}


def test_same_seed_same_positions():
    cfg = EnvConfig(arena_size=(20, 12), n_pursuers=5, n_evaders=2, rc=3.0, rd=6.0)
    a = draws(cfg, 20, seed=99)
    b = draws(cfg, 20, seed=99)
    c = draws(cfg, 20, seed=100)
    for (pa, ea), (pb, eb) in zip(a, b, strict=True):
        assert pa.tolist() == pb.tolist() and ea.tolist() == eb.tolist()
    assert any(pa.tolist() != pc.tolist() for (pa, _), (pc, _) in zip(a, c, strict=True))


def test_evader_cells_uniform_over_small_arena():
    # 6 x 6 arena: 25 inside cells. Band (0, 1.5]: even a corner cell has 3 free
    # neighbours for the 2 pursuers, so no draw is ever rejected and the evader's cell
    # should be uniform over the 25 cells.
    cfg = EnvConfig(arena_size=(6, 6), n_pursuers=2, n_evaders=1, rc=1.5, rd=3.0)
    n = 5000
    evaders = np.array([e[0] for _, e in draws(cfg, n, seed=2024)])
    index = (evaders[:, 0] - 1) * 5 + (evaders[:, 1] - 1)
    counts = np.bincount(index, minlength=25)
    assert len(counts) == 25 and counts.min() > 0
    expected = n / 25
    chi2 = ((counts - expected) ** 2 / expected).sum()
    # df = 24: mean 24, P(chi2 > 60) ~ 5e-5. A sampler that, say, never used the border
    # (16 of 25 cells) would give chi2 in the thousands.
    assert chi2 < 60, (chi2, counts.reshape(5, 5))


def test_pursuer_cell_uniform_over_the_band():
    # One pursuer, evader away from the border: the pursuer is uniform over the 8 cells of
    # band (0, 1.5] around it.
    cfg = EnvConfig(arena_size=(6, 6), n_pursuers=1, n_evaders=1, rc=1.5, rd=3.0)
    offsets = []
    for pursuers, evaders in draws(cfg, 6000, seed=5):
        e = evaders[0]
        if 2 <= e[0] <= 4 and 2 <= e[1] <= 4:
            offsets.append(tuple((pursuers[0] - e).tolist()))
    table = sorted(brute_force(0.0, 1.5))
    counts = np.array([offsets.count(o) for o in table])
    assert counts.sum() == len(offsets)  # every offset is in the band
    expected = len(offsets) / 8
    chi2 = ((counts - expected) ** 2 / expected).sum()
    assert chi2 < 30, (chi2, dict(zip(table, counts.tolist(), strict=True)))  # df = 7


def test_second_pursuer_avoids_first():
    # Band (0, 1]: 4 neighbours. With 4 pursuers on one evader they must take all four.
    cfg = EnvConfig(arena_size=(20, 20), n_pursuers=4, n_evaders=1, rc=1.0, rd=2.0)
    for pursuers, evaders in draws(cfg, 50, seed=8):
        offsets = {tuple(o) for o in (pursuers - evaders[0]).tolist()}
        assert offsets == {(1, 0), (-1, 0), (0, 1), (0, -1)}


# ---------------------------------------------------------------- the O(arena) sampler
# The sampler once listed the whole band (O(rd^2) memory: rd = 6000 took gigabytes). It
# no longer does, and must draw exactly what it drew then: every start stream of every
# config (and so every result) is unchanged. `OldSampler` is that algorithm, verbatim.


def old_band_offsets(lo: float, hi: float) -> np.ndarray:
    reach = int(np.floor(hi))
    axis = np.arange(-reach, reach + 1)
    grid = np.stack(np.meshgrid(axis, axis, indexing="ij"), -1).reshape(-1, 2)
    d = np.sqrt((grid * grid).sum(-1))
    return grid[(d > lo) & (d <= hi)].astype(np.int64)


class OldSampler:
    """The start sampler as it was (crs-mujoco 0.1), the reference of the draws."""

    TRIES = 8

    def __init__(self, config: EnvConfig) -> None:
        self.config = config
        self.offsets = old_band_offsets(*config.start_band)

    def sample_batch(self, rngs):
        cfg = self.config
        E, NP, NE = len(rngs), cfg.n_pursuers, cfg.n_evaders
        n_uniforms = NE + NP * (self.TRIES + 1)
        pursuers = np.zeros((E, NP, 2), dtype=np.int64)
        evaders = np.zeros((E, NE, 2), dtype=np.int64)
        todo = np.arange(E)
        for _ in range(1000):
            u = np.stack([rngs[j].random(n_uniforms) for j in todo])
            p, e, ok = self._attempt(u)
            pursuers[todo[ok]] = p[ok]
            evaders[todo[ok]] = e[ok]
            todo = todo[~ok]
            if len(todo) == 0:
                return pursuers, evaders
        raise RuntimeError("could not place")

    def _attempt(self, u):
        cfg = self.config
        L, W = cfg.arena_size
        NP, NE = cfg.n_pursuers, cfg.n_evaders
        E, K = len(u), len(self.offsets)
        n_inside = (L - 1) * (W - 1)
        cells = np.minimum((u[:, :NE] * n_inside).astype(np.int64), n_inside - 1)
        evaders = np.stack([cells // (W - 1) + 1, cells % (W - 1) + 1], -1)
        ok = np.ones(E, dtype=bool)
        for k in range(1, NE):
            ok &= ~(cells[:, :k] == cells[:, k : k + 1]).any(-1)
        taken = [evaders[:, k] for k in range(NE)]
        pursuers = np.zeros((E, NP, 2), dtype=np.int64)
        rows = np.arange(E)

        def free_cells(candidates):
            x, y = candidates[..., 0], candidates[..., 1]
            free = (x > 0) & (x < L) & (y > 0) & (y < W)
            for cell in taken:
                shape = (E,) + (1,) * (candidates.ndim - 2)
                free &= (x != cell[:, 0].reshape(shape)) | (y != cell[:, 1].reshape(shape))
            return free

        for i in range(NP):
            base = NE + i * (self.TRIES + 1)
            evader = evaders[:, i % NE]
            picks = np.minimum((u[:, base : base + self.TRIES] * K).astype(np.int64), K - 1)
            tries = evader[:, None, :] + self.offsets[picks]
            hit = free_cells(tries)
            found = hit.any(-1)
            cell = tries[rows, hit.argmax(-1)]
            lost = np.flatnonzero(~found)
            if len(lost):
                candidates = evader[:, None, :] + self.offsets
                free = free_cells(candidates)[lost]
                n_free = free.sum(-1)
                ok[lost[n_free == 0]] = False
                pick = np.minimum(
                    (u[lost, base + self.TRIES] * n_free).astype(np.int64),
                    np.maximum(n_free - 1, 0),
                )
                slot = (free.cumsum(-1) > pick[:, None]).argmax(-1)
                cell[lost] = candidates[lost, slot]
            pursuers[:, i] = cell
            taken.append(cell)
        return pursuers, evaders, ok


def random_configs(count: int, seed: int):
    """`count` valid small configs: arenas 2..15, radii from 0.5 to beyond the arena."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        L, W = (int(v) for v in rng.integers(2, 16, 2))
        rc = float(rng.choice([rng.uniform(0.5, 9.0), rng.integers(1, 9), 40.0]))
        rd = rc + float(rng.choice([0.0, rng.uniform(0.0, 9.0), rng.integers(0, 6), 30.0]))
        try:
            out.append(
                EnvConfig(
                    arena_size=(L, W),
                    n_pursuers=int(rng.integers(1, 6)),
                    n_evaders=int(rng.integers(1, 3)),
                    rc=rc,
                    rd=rd,
                    scenario=int(rng.integers(1, 3)),
                )
            )
        except ValueError:  # cannot be placed: refused by EnvConfig, not sampled
            continue
    return out


@pytest.mark.parametrize(
    "lo, hi", [(0.0, 10.0), (10.0, 20.0), (2.5, 7.3), (3.0, 3.0), (0.0, 0.5), (0.7, 1.0)]
)
def test_band_offsets_keep_their_order(lo, hi):
    assert np.array_equal(band_offsets(lo, hi), old_band_offsets(lo, hi))


@pytest.mark.parametrize("cfg", CONFIGS, ids=lambda c: f"{c.arena_size}-s{c.scenario}")
def test_the_sampler_finds_the_kth_band_offset_without_listing_the_band(cfg):
    band = StartSampler(cfg).bands[0]
    listed = band_offsets(*cfg.start_band)
    assert band.K == len(listed)
    assert np.array_equal(band.offset(np.arange(band.K)), listed)
    L, W = cfg.arena_size
    near = (np.abs(listed[:, 0]) <= L - 2) & (np.abs(listed[:, 1]) <= W - 2)
    assert np.array_equal(band.reachable, listed[near])


def test_the_sampler_draws_what_the_listing_sampler_drew():
    """On 300 random small configs (tight arenas, radii beyond them, rejections), ten
    batches of five envs each: the same cells, draw for draw."""
    for n, cfg in enumerate(random_configs(300, seed=20240601)):
        new, old = StartSampler(cfg), OldSampler(cfg)
        streams = [[np.random.default_rng([n, k]) for k in range(5)] for _ in range(2)]
        for _ in range(10):
            got = new.sample_batch(streams[0])
            want = old.sample_batch(streams[1])
            assert all(np.array_equal(g, w) for g, w in zip(got, want, strict=True)), cfg


def test_the_sampler_draws_what_it_drew_on_the_paper_configs():
    for cfg in CONFIGS:
        new, old = StartSampler(cfg), OldSampler(cfg)
        a = [new.sample_batch([np.random.default_rng(s)]) for s in range(100)]
        b = [old.sample_batch([np.random.default_rng(s)]) for s in range(100)]
        for (pa, ea), (pb, eb) in zip(a, b, strict=True):
            assert np.array_equal(pa, pb) and np.array_equal(ea, eb)


def test_radii_far_beyond_the_arena_cost_nothing_of_the_radii():
    """rc = 3000 (2.8e7 band offsets): the sampler lists only what can land inside."""
    cfg = EnvConfig(arena_size=(20, 20), n_pursuers=2, n_evaders=1, rc=3000.0, rd=6000.0)
    band = StartSampler(cfg).bands[0]
    assert band.K > 2.8e7 and len(band.reachable) <= 37 * 37
    for pursuers, evaders in draws(cfg, 50, seed=1):
        check_positions(cfg, pursuers, evaders)
