"""Configuration of one pursuit environment (`EnvConfig`).

Defaults are the paper's (docs/rules.md: Knobs); they are written here once and nowhere else.
Every field is validated in `__post_init__`; a bad value raises `ValueError` naming
the field, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from crs_mujoco.game.arena import Arena
from crs_mujoco.game.moves import MAX_MOVE

MASK_MODES = ("paper", "halfplane", "none")
BOUNDARY_MODES = ("exit", "wall")
DYNAMICS_MODES = ("grid", "physical")
OBSERVATION_MODES = ("paper", "paper+regime", "paper+velocity")
OCCLUSION_MODES = ("block", "none")
SUBSTEPS_DEFAULT = {"grid": 1, "physical": 10}
"""`physics_substeps` when it is not given, per `dynamics` (docs/rules.md: Physical mode)."""
PHYSICAL_DEFAULTS = {
    "obstacles": "none",
    "occlusion": "block",
    "occlude_evaders": False,
    "body_radius": 0.4,
    "capture_radius": 1.0,
    "pursuer_max_force": 4.0,
    "evader_max_force": 4.0,
    "agent_contacts": True,
}
"""The knobs of the physical mode and their defaults; grid mode refuses other values."""
INVALID_MOVES_MODES = ("execute", "hover", "error")
TAU_DISTS = ("fixed", "uniform", "geometric")
"""How the delay of a report in the delayed band is drawn (docs/rules.md: Communication channel)."""
GEOMETRIC_CAP_DEFAULT = 3
"""`tau_dist='geometric'` without `tau_max` caps the delay at this many times tau."""
SCENARIOS = (1, 2)


def _is_int(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _each(value: float | tuple[float, ...], n: int) -> tuple[float, ...]:
    """A per-member field (rc, rd, body_radius) as one value per member: a tuple as it
    is, one number n times."""
    return value if isinstance(value, tuple) else (float(value),) * n


def _collapsed(values: Sequence) -> float | tuple[float, ...]:
    """A list of per-member values as a tuple of floats, or the one value all share (so
    that a list of equal values names the same configuration as that value)."""
    values = tuple(float(v) for v in values)
    return values[0] if len(set(values)) == 1 else values


def _fail(name: str, value: Any, allowed: str) -> None:
    raise ValueError(f"EnvConfig.{name}={value!r} is invalid: {allowed}")


@functools.lru_cache(maxsize=256)
def _most_band_cells(L: int, W: int, lo: float, hi: float) -> int:
    """The largest number of inside cells at a distance d, lo < d <= hi, from one inside cell.

    Only a cell's distances to the edges (up to the band's reach) matter, so it is enough
    to try coordinates within `reach + 1` of each edge and one interior coordinate. Per
    row dy the band's dx form at most two runs (`bands.band_runs`), so the inside cells
    of a start are counted by the runs' overlaps with the arena's inside columns: time
    O(X Y W) and memory O((X + Y) W) for X, Y tried coordinates, whatever the radii.
    """
    import numpy as np

    from crs_mujoco.game.bands import band_runs, runs_within

    reach = int(math.floor(hi))
    # rows dy that can land inside, each with its runs of dx (cut to what can land inside)
    dy, start, length = runs_within(band_runs(lo, hi, limit=W - 2), L - 2)
    if not length.any():
        return 0
    end = start + length - 1
    (x_lo, x_hi), (y_lo, y_hi) = Arena((L, W)).inside_range()

    def coords(lo_: int, hi_: int) -> np.ndarray:
        near = np.arange(lo_, hi_ + 1)
        keep = (near <= lo_ + reach) | (near >= hi_ - reach)
        interior = near[~keep][:1]
        return np.concatenate([near[keep], interior])

    xs, ys = coords(x_lo, x_hi), coords(y_lo, y_hi)
    # per start column x and run: how many of the run's dx land in [x_lo, x_hi]
    overlap = np.minimum(end, x_hi - xs[:, None]) - np.maximum(start, x_lo - xs[:, None]) + 1
    rows = np.unique(dy)
    per_row = np.zeros((len(xs), len(rows)))
    np.add.at(per_row.T, np.searchsorted(rows, dy), np.maximum(overlap, 0).T)  # (X, D)
    lands = (ys[None, :] + rows[:, None] >= y_lo) & (ys[None, :] + rows[:, None] <= y_hi)
    # exact: integer counts far below 2**53
    counts = per_row @ lands.astype(np.float64)  # (X, Y): inside cells per start
    return int(round(counts.max()))


@dataclass(frozen=True)
class EnvConfig:
    """The rules of one pursuit game (docs/rules.md). Change one with `dataclasses.replace`."""

    arena_size: tuple[int, int] = (100, 100)
    """(L, W) in cells; a lattice point (x, y) is inside iff 0 < x < L and 0 < y < W."""
    n_pursuers: int = 2
    """NP, the number of pursuers `pursuer_0..`."""
    n_evaders: int = 1
    """NE, the number of evaders `evader_0..`."""
    rc: float | tuple[float, ...] = 10.0
    """Communication delay radius (cells): within it a pursuer sees an evader's true
    position. One value for every pursuer, or one per pursuer (a heterogeneous team)."""
    rd: float | tuple[float, ...] = 20.0
    """Communication distance radius (cells): beyond it a pursuer sees nothing of an
    evader. One value, or one per pursuer."""
    tau: int = 5
    """Communication delay (control steps) for an evader between rc and rd."""
    max_steps: int = 150
    """Episode length limit (control steps); reaching it truncates the episode."""
    r0: float = 100.0
    """R0, the capture reward of a pursuer and the capture penalty of an evader."""
    scenario: int = 1
    """Start band: 1 puts each pursuer within (0, rc] of its evader, 2 within (rc, rd]."""
    pursuer_mask: str = "paper"
    """Pursuers' action mask: 'paper' (best-aligned moves), 'halfplane' or 'none'."""
    evader_mask: str = "paper"
    """Evaders' action mask: 'paper' (best-aligned moves), 'halfplane' or 'none'."""
    boundary: str = "exit"
    """'exit': an agent outside the arena leaves play (the paper); 'wall': it is stopped."""
    dynamics: str = "grid"
    """'grid': each move is integrated by MuJoCo and the body is snapped onto the lattice;
    'physical': bodies with mass, force-limited velocity control and contacts
    (docs/rules.md: Physical mode)."""
    observation: str = "paper"
    """Observation encoding: 'paper' (positions / arena size), 'paper+regime' (plus a
    pursuer's regime and age of each perceived position) or 'paper+velocity' (plus the
    agent's own velocity; physical mode)."""
    physics_substeps: int | None = None
    """MuJoCo steps per control step (each timestep/substeps seconds long); None: the
    mode's default (`SUBSTEPS_DEFAULT`: 1 in grid mode, 10 in physical mode)."""
    invalid_moves: str = "execute"
    """A move the agent's action mask forbids: 'execute' it (the paper's masks only guide
    the policy), replace it by 'hover', or raise an 'error' naming agent, env, move and
    the allowed moves."""
    obstacles: str = "none"
    """Physical mode: 'none', a map of `models/obstacles_<name>.xml` ('pillars', 'rooms'),
    or 'random:N' (N boxes drawn per episode from its seed)."""
    occlusion: str = "block"
    """Physical mode: 'block' (an obstacle between a pursuer and an evader makes the link
    missing) or 'none' (obstacles stop bodies, not sight)."""
    occlude_evaders: bool = False
    """Physical mode: evaders, too, see only the pursuers in line of sight."""
    body_radius: float | tuple[float, ...] = 0.4
    """Physical mode: radius of every agent's disc, metres (a cell is one metre); or one
    per agent, pursuers first."""
    capture_radius: float = 1.0
    """Physical mode: an evader is captured when a pursuer's centre comes this close."""
    pursuer_max_force: float | tuple[float, ...] = 4.0
    """Physical mode: the pursuers' force limit per axis, newtons (bodies are 1 kg); or
    one per pursuer."""
    evader_max_force: float | tuple[float, ...] = 4.0
    """Physical mode: the evaders' force limit per axis, newtons; or one per evader."""
    agent_contacts: bool = True
    """Physical mode: agents collide with each other (always with walls and obstacles)."""
    tau_dist: str = "fixed"
    """The delay of a report in the delayed band, drawn per link and step (docs/rules.md:
    Communication channel): 'fixed' (tau), 'uniform' (tau_min..tau) or 'geometric'
    (tau_min plus a geometric number of steps, mean tau, capped at tau_max)."""
    tau_min: int = 1
    """The shortest delay 'uniform' and 'geometric' draw, steps ('fixed' ignores it)."""
    tau_max: int | None = None
    """'geometric': the longest delay, steps (None: 3 tau); the other modes ignore it."""
    packet_loss: float = 0.0
    """Probability in [0, 1) that a step's report of a link in the delayed band is lost."""
    loss_in_fresh: bool = False
    """Reports of the fresh band are lost with probability `packet_loss` too."""
    max_report_age: int = 0
    """For how many steps after it arrived a link's newest report is still perceived when
    no new one comes (the link is then 'stale'); 0: stale is missing, as in the paper."""
    known_start: bool = False
    """Before a report of the delayed band can exist (t < its delay), the link reports the
    evader's start position (age t); False: such a link is missing, as the paper's eq. 21
    has it (docs/rules.md, reading 5)."""

    def __post_init__(self) -> None:
        size = self.arena_size
        if isinstance(size, list):
            object.__setattr__(self, "arena_size", tuple(size))
            size = self.arena_size
        if not (isinstance(size, tuple) and len(size) == 2 and all(_is_int(v) for v in size)):
            _fail("arena_size", size, "expected a pair of integers (L, W)")
        if min(size) < 2:
            _fail("arena_size", size, "both sides must be >= 2 so that the arena has inside cells")
        object.__setattr__(self, "arena_size", (int(size[0]), int(size[1])))
        if self.dynamics not in DYNAMICS_MODES:
            _fail("dynamics", self.dynamics, f"expected one of {DYNAMICS_MODES}")
        if self.physics_substeps is None:
            object.__setattr__(self, "physics_substeps", SUBSTEPS_DEFAULT[self.dynamics])
        for name in ("n_pursuers", "n_evaders", "max_steps", "physics_substeps"):
            value = getattr(self, name)
            if not _is_int(value) or value < 1:
                _fail(name, value, "expected an integer >= 1")
        if not _is_int(self.tau) or self.tau < 0:
            _fail("tau", self.tau, "expected an integer >= 0 (control steps)")
        for name in ("rc", "rd"):
            self._check_radii(name)
        if not _is_real(self.r0) or not math.isfinite(self.r0):
            _fail("r0", self.r0, "expected a finite number")
        rc, rd = self.pursuer_rc, self.pursuer_rd
        if min(rc) <= 0:
            _fail("rc", self.rc, "expected rc > 0")
        if any(d < c for c, d in zip(rc, rd)):
            _fail("rd", self.rd, f"expected rd >= rc, pursuer by pursuer (rc={self.rc})")
        if self.r0 < 0:
            _fail("r0", self.r0, "expected r0 >= 0")
        if self.scenario not in SCENARIOS or not _is_int(self.scenario):
            _fail("scenario", self.scenario, f"expected one of {SCENARIOS}")
        for name, allowed in (
            ("pursuer_mask", MASK_MODES),
            ("evader_mask", MASK_MODES),
            ("boundary", BOUNDARY_MODES),
            ("dynamics", DYNAMICS_MODES),
            ("observation", OBSERVATION_MODES),
            ("invalid_moves", INVALID_MOVES_MODES),
            ("occlusion", OCCLUSION_MODES),
        ):
            value = getattr(self, name)
            if value not in allowed:
                _fail(name, value, f"expected one of {allowed}")
        self._check_physical()
        self._check_channel()
        self._check_start_positions_fit()

    def _check_radii(self, name: str) -> None:
        """rc or rd: a finite number, or a list of one finite number per pursuer (kept
        as a tuple; one that holds a single value becomes that value)."""
        value = getattr(self, name)
        if isinstance(value, (list, tuple)):
            n = self.n_pursuers
            if len(value) != n or not all(_is_real(v) and math.isfinite(v) for v in value):
                _fail(name, value, f"expected a finite number, or a list of {n} (one per pursuer)")
            object.__setattr__(self, name, _collapsed(value))
        elif not _is_real(value) or not math.isfinite(value):
            _fail(name, value, "expected a finite number, or a list of one per pursuer")

    def _check_channel(self) -> None:
        """The channel's knobs (docs/rules.md: Communication channel)."""
        if self.tau_dist not in TAU_DISTS:
            _fail("tau_dist", self.tau_dist, f"expected one of {TAU_DISTS}")
        for name in ("tau_min", "max_report_age"):
            value = getattr(self, name)
            if not _is_int(value) or value < 0:
                _fail(name, value, "expected an integer >= 0 (control steps)")
        if self.tau_dist != "fixed" and self.tau_min > self.tau:
            _fail(
                "tau_min",
                self.tau_min,
                f"expected tau_min <= tau ({self.tau}) with tau_dist={self.tau_dist!r}",
            )
        if self.tau_max is not None and (not _is_int(self.tau_max) or self.tau_max < self.tau):
            _fail(
                "tau_max",
                self.tau_max,
                f"expected an integer >= tau ({self.tau}), or None ({GEOMETRIC_CAP_DEFAULT} tau)",
            )
        loss = self.packet_loss
        if not _is_real(loss) or not 0 <= loss < 1:
            _fail("packet_loss", loss, "expected a probability in [0, 1)")
        object.__setattr__(self, "packet_loss", float(loss))
        if not isinstance(self.loss_in_fresh, bool):
            _fail("loss_in_fresh", self.loss_in_fresh, "expected True or False")
        if not isinstance(self.known_start, bool):
            _fail("known_start", self.known_start, "expected True or False")

    def _check_physical(self) -> None:
        """The physical knobs (docs/rules.md: Physical mode); grid mode takes their defaults."""
        from crs_mujoco.game.obstacles import map_names, parse_obstacles

        if self.dynamics == "grid":
            for name, default in PHYSICAL_DEFAULTS.items():
                if getattr(self, name) != default:
                    _fail(
                        name,
                        getattr(self, name),
                        f"a physical-mode knob: it needs "
                        f"dynamics='physical' (grid mode has {default!r})",
                    )
            if self.observation == "paper+velocity":
                _fail("observation", self.observation, "'paper+velocity' needs dynamics='physical'")
            return
        parse_obstacles(self.obstacles, map_names(), field="EnvConfig.obstacles")
        for name in ("occlude_evaders", "agent_contacts"):
            if not isinstance(getattr(self, name), bool):
                _fail(name, getattr(self, name), "expected True or False")
        per_agent = {
            "body_radius": (self.n_agents, "agent"),
            "pursuer_max_force": (self.n_pursuers, "pursuer"),
            "evader_max_force": (self.n_evaders, "evader"),
        }
        for name in ("body_radius", "capture_radius", "pursuer_max_force", "evader_max_force"):
            value = getattr(self, name)
            if isinstance(value, (list, tuple)) and name in per_agent:
                n, who = per_agent[name]
                if len(value) != n or not all(
                    _is_real(v) and math.isfinite(v) and v > 0 for v in value
                ):
                    _fail(
                        name,
                        value,
                        f"expected a finite number > 0, or a list of {n} (one per {who})",
                    )
                object.__setattr__(self, name, _collapsed(value))
                continue
            if not _is_real(value) or not math.isfinite(value) or value <= 0:
                _fail(name, value, "expected a finite number > 0")
            object.__setattr__(self, name, float(value))
        radii = self.agent_radii
        if max(radii) > 0.5:
            _fail(
                "body_radius",
                self.body_radius,
                "expected <= 0.5 m: agents start on "
                "distinct cells one metre apart, and their discs must not overlap",
            )
        travel = MAX_MOVE / self.physics_substeps
        if travel >= min(radii):
            _fail(
                "physics_substeps",
                self.physics_substeps,
                f"too few for body_radius="
                f"{min(radii):g}: the fastest body travels {travel:g} m a substep, "
                f"which must stay below its radius (use >= {math.floor(MAX_MOVE / min(radii)) + 1})",
            )
        touching = max(radii[: self.n_pursuers]) + max(radii[self.n_pursuers :])
        if self.agent_contacts and self.capture_radius < touching:
            least = (
                f"{touching:g} (the largest pursuer's plus the largest evader's body_radius)"
                if isinstance(self.body_radius, tuple)
                else f"2 * body_radius = {touching:g}"
            )
            _fail(
                "capture_radius",
                self.capture_radius,
                f"expected >= {least} with agent_contacts: colliding bodies keep their "
                "centres that far apart, so no capture could happen",
            )

    def _check_start_positions_fit(self) -> None:
        """Refuse configurations whose start positions cannot be placed (docs/rules.md: Initial positions)."""
        L, W = self.arena_size
        inside_cells = (L - 1) * (W - 1)
        if inside_cells < self.n_agents:
            _fail(
                "arena_size",
                self.arena_size,
                f"{inside_cells} inside cells cannot hold {self.n_agents} agents on distinct cells",
            )
        need = -(-self.n_pursuers // self.n_evaders)
        for lo, hi in sorted(set(self.start_bands)):
            room = _most_band_cells(L, W, lo, hi)
            if room < need:
                band = f"({lo:g}, {hi:g}]"
                raise ValueError(
                    f"EnvConfig: scenario {self.scenario} cannot be placed: with "
                    f"arena_size={self.arena_size}, rc={self.rc}, rd={self.rd} an evader has at "
                    f"most {room} inside cells at a distance in {band}, but {need} pursuer(s) "
                    f"must start there; enlarge the arena or change the radii"
                )

    @property
    def arena(self) -> Arena:
        """The arena's geometry (`game.arena`): size, boundary, obstacles."""
        return Arena(self.arena_size, self.boundary)

    @property
    def n_agents(self) -> int:
        """NP + NE."""
        return self.n_pursuers + self.n_evaders

    @property
    def agent_radii(self) -> tuple[float, ...]:
        """Physical mode: each agent's body radius, pursuers first."""
        return _each(self.body_radius, self.n_agents)

    @property
    def heterogeneous(self) -> bool:
        """The pursuers differ in their radii (rc or rd is a tuple)."""
        return isinstance(self.rc, tuple) or isinstance(self.rd, tuple)

    @property
    def pursuer_rc(self) -> tuple[float, ...]:
        """Each pursuer's rc."""
        return _each(self.rc, self.n_pursuers)

    @property
    def pursuer_rd(self) -> tuple[float, ...]:
        """Each pursuer's rd."""
        return _each(self.rd, self.n_pursuers)

    @property
    def start_bands(self) -> tuple[tuple[float, float], ...]:
        """Per pursuer (lo, hi): it starts at a distance d with lo < d <= hi from its
        evader, (0, rc] in scenario 1, (rc, rd] in scenario 2, of its own radii."""
        if self.scenario == 1:
            return tuple((0.0, c) for c in self.pursuer_rc)
        return tuple(zip(self.pursuer_rc, self.pursuer_rd))

    @property
    def start_band(self) -> tuple[float, float]:
        """(lo, hi): a pursuer starts at a distance d with lo < d <= hi from its evader
        (every pursuer's band; `start_bands` for a heterogeneous team)."""
        bands = set(self.start_bands)
        if len(bands) > 1:
            raise ValueError(
                "the pursuers' start bands differ (heterogeneous radii): use start_bands"
            )
        return bands.pop()

    @property
    def boundary_penalty(self) -> float | tuple[float, ...]:
        """(rd - rc) / rc: the size of the boundary penalty and of the out-of-range shaping
        (per pursuer for a heterogeneous team)."""
        if self.heterogeneous:
            return tuple((d - c) / c for c, d in zip(self.pursuer_rc, self.pursuer_rd))
        return (self.rd - self.rc) / self.rc

    @property
    def max_delay(self) -> int:
        """The longest delay the channel can draw, steps: tau_max (None: 3 tau) for
        'geometric', tau otherwise."""
        if self.tau_dist != "geometric":
            return self.tau
        return GEOMETRIC_CAP_DEFAULT * self.tau if self.tau_max is None else self.tau_max

    @property
    def history_len(self) -> int:
        """How many past evader positions the sensor's ring buffer keeps: max_delay + 1
        (tau + 1 by default), and never more than the episode's max_steps + 1. A delay
        longer than the episode cannot arrive in it (docs/rules.md: Readings where the
        paper is silent, 5), so every position the sensor can ask for is of times 0 to
        max_steps, which max_steps + 1 slots hold without wrapping."""
        return min(self.max_delay, self.max_steps) + 1

    @property
    def pursuer_obs_dim(self) -> int:
        """Length of a pursuer's observation vector."""
        dim = 2 * (1 + self.n_evaders)
        if self.observation == "paper+regime":
            dim += 4 * self.n_evaders  # observations.REGIME_FEATURES
        if self.observation == "paper+velocity":
            dim += 2
        return dim

    @property
    def evader_obs_dim(self) -> int:
        """Length of an evader's observation vector."""
        return 2 * (1 + self.n_pursuers) + 2 * (self.observation == "paper+velocity")

    @property
    def physical(self) -> bool:
        """dynamics == 'physical'."""
        return self.dynamics == "physical"

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict of the fields."""
        out = dataclasses.asdict(self)
        out["arena_size"] = list(self.arena_size)
        for name in ("rc", "rd", "body_radius", "pursuer_max_force", "evader_max_force"):
            if isinstance(out[name], tuple):
                out[name] = list(out[name])
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EnvConfig:
        """Inverse of `to_dict`; unknown keys are an error naming them."""
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - fields)
        if unknown:
            raise ValueError(f"EnvConfig: unknown field(s) {unknown}; known: {sorted(fields)}")
        data = dict(data)
        if isinstance(data.get("arena_size"), list):  # anything else: __post_init__ says why
            data["arena_size"] = tuple(data["arena_size"])
        return cls(**data)
