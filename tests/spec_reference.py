"""A deliberately simple reference implementation of the game rules of `docs/rules.md`.

One env, scalar, loop-based, plain Python lists and tuples; written from the rules and
their readings where the paper is silent only (none of `crs_mujoco`'s rule modules were
consulted). It exists to be compared against the fast batched implementation in
`tests/test_differential.py`.

Readings of docs/rules.md ("Readings where the paper is silent") followed here (numbers
as there):
 1 wall: the clip is part of the move; penalty in every step in which the clip changed
   the position.
 2 exit: the body stays where it left (outside the arena).
 3 capture reward is per evader captured; every pursuer on the cell gets it.
 4 shaping counts everyone in play at the start of the step, with the new positions;
   agents already out of play get 0.
 5 a delayed evader's distance is to its stale position; regime by true distance.
 6 distances are sqrt of exact integer sums; target choice compares integer squares.
 7 a pursuer on its aim point has v = 0 -> hover only.
 8 paper observation: own position then the opponents only; paper+regime appends
   (fresh, delayed, stale) flags and the age / 10 per evader for pursuers.
 9 termination beats truncation.
12 out-of-play agents: observation encoded from where they left, hover-only mask.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

# docs/rules.md "Moves": index order is part of the API.
PURSUER_MOVES: tuple[tuple[int, int], ...] = (
    (0, 2),
    (2, 0),
    (0, -2),
    (-2, 0),
    (0, 1),
    (1, 0),
    (0, -1),
    (-1, 0),
    (0, 0),
)
EVADER_MOVES: tuple[tuple[int, int], ...] = PURSUER_MOVES + ((1, 1), (1, -1), (-1, -1), (-1, 1))
HOVER = 8

FRESH, DELAYED, MISSING = 0, 1, 2

COS_TOL = 1e-9


@dataclass(frozen=True)
class RefConfig:
    L: int
    W: int
    n_pursuers: int
    n_evaders: int
    rc: float
    rd: float
    tau: int
    max_steps: int
    r0: float
    pursuer_mask: str
    evader_mask: str
    boundary: str
    observation: str
    scenario: int
    known_start: bool = False

    @classmethod
    def from_env_config(cls, cfg) -> RefConfig:
        L, W = cfg.arena_size
        return cls(
            L=int(L),
            W=int(W),
            n_pursuers=int(cfg.n_pursuers),
            n_evaders=int(cfg.n_evaders),
            rc=float(cfg.rc),
            rd=float(cfg.rd),
            tau=int(cfg.tau),
            max_steps=int(cfg.max_steps),
            r0=float(cfg.r0),
            pursuer_mask=str(cfg.pursuer_mask),
            evader_mask=str(cfg.evader_mask),
            boundary=str(cfg.boundary),
            observation=str(cfg.observation),
            scenario=int(cfg.scenario),
            known_start=bool(cfg.known_start),
        )


# -- small helpers -------------------------------------------------------------------------
def sq_dist(a, b) -> int:
    dx = a[0] - b[0]
    dy = a[1] - b[1]
    return dx * dx + dy * dy


def dist(a, b) -> float:
    return math.sqrt(sq_dist(a, b))


def inside(cfg: RefConfig, pos) -> bool:
    return 0 < pos[0] < cfg.L and 0 < pos[1] < cfg.W


def boundary_penalty(cfg: RefConfig) -> float:
    return -(cfg.rd - cfg.rc) / cfg.rc


# -- sensor (docs/rules.md "Sensor") -------------------------------------------------------
def sense(cfg: RefConfig, pursuer, evaders, evader_in_play, history, t):
    """Regimes and perceived positions (None where missing) of every evader for one pursuer.

    history[s] is the list of the evaders' true positions at time s (s = 0..t).
    """
    regimes = []
    perceived = []
    for k, e in enumerate(evaders):
        if not evader_in_play[k]:
            regimes.append(MISSING)
            perceived.append(None)
            continue
        d = dist(pursuer, e)
        if d <= cfg.rc:
            regimes.append(FRESH)
            perceived.append(tuple(e))
        elif d <= cfg.rd and (t >= cfg.tau or cfg.known_start):
            regimes.append(DELAYED)
            perceived.append(tuple(history[max(t - cfg.tau, 0)][k]))
        else:
            regimes.append(MISSING)
            perceived.append(None)
    return regimes, perceived


# -- masks (docs/rules.md "Observations and action masks") ---------------------------------
def hover_only(n_moves: int) -> list[int]:
    mask = [0] * n_moves
    mask[HOVER] = 1
    return mask


def mask_for(mode: str, v, moves) -> list[int]:
    """The action mask of one in-play agent with direction v (None = no aim)."""
    n = len(moves)
    if mode == "none":
        return [1] * n
    if v is None or (v[0] == 0 and v[1] == 0):
        return hover_only(n)
    if mode == "halfplane":
        mask = [0] * n
        for j, m in enumerate(moves):
            if j == HOVER or m[0] * v[0] + m[1] * v[1] > 0:
                mask[j] = 1
        return mask
    if mode == "paper":
        norm_v = math.hypot(v[0], v[1])
        cosines = []
        for j, m in enumerate(moves):
            if j == HOVER:
                cosines.append(None)
                continue
            cosines.append((m[0] * v[0] + m[1] * v[1]) / (math.hypot(m[0], m[1]) * norm_v))
        best = max(c for c in cosines if c is not None)
        return [0 if c is None else int(c >= best - COS_TOL) for c in cosines]
    raise ValueError(f"unknown mask mode {mode!r}")


def pursuer_aim(own, regimes, perceived):
    """Perceived position of the evader nearest (perceived, integer squares; ties lowest)."""
    best = None
    best_sq = None
    for k, r in enumerate(regimes):
        if r == MISSING:
            continue
        s = sq_dist(own, perceived[k])
        if best_sq is None or s < best_sq:
            best, best_sq = perceived[k], s
    return best


def evader_fled(own, pursuers, pursuer_in_play):
    """Position of the in-play pursuer nearest (true, integer squares; ties lowest)."""
    best = None
    best_sq = None
    for j, p in enumerate(pursuers):
        if not pursuer_in_play[j]:
            continue
        s = sq_dist(own, p)
        if best_sq is None or s < best_sq:
            best, best_sq = p, s
    return best


# -- shaping (docs/rules.md "Rewards") -------------------------------------------------------
def pursuer_shaping(cfg: RefConfig, distances) -> float:
    if not distances:
        return -(cfg.rd - cfg.rc) / cfg.rc
    dp = sum(distances) / len(distances)
    if dp <= cfg.rc:
        return (cfg.rc - dp) / cfg.rc
    if dp <= cfg.rd:
        return -(dp - cfg.rc) / (cfg.rd - cfg.rc)
    return -(cfg.rd - cfg.rc) / cfg.rc


def evader_shaping(cfg: RefConfig, distances) -> float:
    if not distances:
        return (cfg.rd - cfg.rc) / cfg.rc
    de = sum(distances) / len(distances)
    if de <= cfg.rc:
        return -(cfg.rc - de) / cfg.rc
    if de <= cfg.rd:
        return (de - cfg.rc) / (cfg.rd - cfg.rc)
    return (cfg.rd - cfg.rc) / cfg.rc


@dataclass
class RefStep:
    """The outcome of one reference step (lists indexed by agent)."""

    pursuer_reward: list[float]
    evader_reward: list[float]
    pursuer_terms: dict[str, list[float]]
    evader_terms: dict[str, list[float]]
    pursuer_moved: list[bool]
    evader_moved: list[bool]
    pursuer_left: list[bool]
    """Left play through the arena boundary in this step (exit mode)."""
    evader_left: list[bool]
    """Left play through the arena boundary in this step (capture is `captured`)."""
    pursuer_blocked: list[bool]
    evader_blocked: list[bool]
    captured: list[bool]
    terminated: bool
    truncated: bool


@dataclass
class RefEnv:
    """One game. Construct with the start positions; then `step` repeatedly."""

    cfg: RefConfig
    pursuer_pos: list[tuple[int, int]]
    evader_pos: list[tuple[int, int]]
    t: int = 0
    pursuer_in_play: list[bool] = field(default_factory=list)
    evader_in_play: list[bool] = field(default_factory=list)
    history: list[list[tuple[int, int]]] = field(default_factory=list)
    terminated: bool = False
    truncated: bool = False

    def __post_init__(self) -> None:
        self.pursuer_pos = [(int(x), int(y)) for x, y in self.pursuer_pos]
        self.evader_pos = [(int(x), int(y)) for x, y in self.evader_pos]
        assert len(self.pursuer_pos) == self.cfg.n_pursuers
        assert len(self.evader_pos) == self.cfg.n_evaders
        self.t = 0
        self.pursuer_in_play = [True] * self.cfg.n_pursuers
        self.evader_in_play = [True] * self.cfg.n_evaders
        self.history = [list(self.evader_pos)]

    # -- perception / observation of the current state --------------------------------------
    def perception(self, i: int):
        """(regimes, perceived) of pursuer i at the current time, from where it stands."""
        return sense(
            self.cfg,
            self.pursuer_pos[i],
            self.evader_pos,
            self.evader_in_play,
            self.history,
            self.t,
        )

    def regimes(self) -> list[list[int]]:
        return [self.perception(i)[0] for i in range(self.cfg.n_pursuers)]

    def pursuer_obs(self, i: int) -> list[float]:
        cfg = self.cfg
        own = self.pursuer_pos[i]
        regimes, perceived = self.perception(i)
        vec = [own[0] / cfg.L, own[1] / cfg.W]
        for k in range(cfg.n_evaders):
            pos = own if regimes[k] == MISSING else perceived[k]
            vec += [pos[0] / cfg.L, pos[1] / cfg.W]
        if cfg.observation == "paper+regime":
            for k in range(cfg.n_evaders):
                # the paper's channel; a known start's report is t steps old before t = tau
                age = {FRESH: 0, DELAYED: min(cfg.tau, self.t)}.get(regimes[k], 0)
                vec += [float(regimes[k] == FRESH), float(regimes[k] == DELAYED), 0.0, age / 10]
        return vec

    def evader_obs(self, k: int) -> list[float]:
        cfg = self.cfg
        own = self.evader_pos[k]
        vec = [own[0] / cfg.L, own[1] / cfg.W]
        for j in range(cfg.n_pursuers):
            pos = self.pursuer_pos[j] if self.pursuer_in_play[j] else own
            vec += [pos[0] / cfg.L, pos[1] / cfg.W]
        return vec

    def pursuer_mask(self, i: int) -> list[int]:
        if not self.pursuer_in_play[i]:
            return hover_only(len(PURSUER_MOVES))
        own = self.pursuer_pos[i]
        regimes, perceived = self.perception(i)
        aim = pursuer_aim(own, regimes, perceived)
        v = None if aim is None else (aim[0] - own[0], aim[1] - own[1])
        return mask_for(self.cfg.pursuer_mask, v, PURSUER_MOVES)

    def evader_mask(self, k: int) -> list[int]:
        if not self.evader_in_play[k]:
            return hover_only(len(EVADER_MOVES))
        own = self.evader_pos[k]
        fled = evader_fled(own, self.pursuer_pos, self.pursuer_in_play)
        v = None if fled is None else (own[0] - fled[0], own[1] - fled[1])
        return mask_for(self.cfg.evader_mask, v, EVADER_MOVES)

    def observe(self):
        """(pursuer obs, pursuer masks, evader obs, evader masks), lists per agent."""
        cfg = self.cfg
        return (
            [self.pursuer_obs(i) for i in range(cfg.n_pursuers)],
            [self.pursuer_mask(i) for i in range(cfg.n_pursuers)],
            [self.evader_obs(k) for k in range(cfg.n_evaders)],
            [self.evader_mask(k) for k in range(cfg.n_evaders)],
        )

    # -- one control step (docs/rules.md "One control step") ----------------------------------
    def _move(self, pos, move):
        cfg = self.cfg
        x, y = pos[0] + move[0], pos[1] + move[1]
        if cfg.boundary == "wall":
            cx = min(max(x, 1), cfg.L - 1)
            cy = min(max(y, 1), cfg.W - 1)
            return (cx, cy), (cx, cy) != (x, y)
        return (x, y), False

    def step(self, pursuer_actions, evader_actions) -> RefStep:
        cfg = self.cfg
        assert not (self.terminated or self.truncated), "episode over"
        NP, NE = cfg.n_pursuers, cfg.n_evaders
        p_moved = list(self.pursuer_in_play)
        e_moved = list(self.evader_in_play)
        p_blocked = [False] * NP
        e_blocked = [False] * NE

        # 1. everyone in play moves at once (the wall clip is part of the move).
        new_p = list(self.pursuer_pos)
        for i in range(NP):
            if p_moved[i]:
                new_p[i], p_blocked[i] = self._move(new_p[i], PURSUER_MOVES[pursuer_actions[i]])
        new_e = list(self.evader_pos)
        for k in range(NE):
            if e_moved[k]:
                new_e[k], e_blocked[k] = self._move(new_e[k], EVADER_MOVES[evader_actions[k]])
        self.pursuer_pos = new_p
        self.evader_pos = new_e

        # 2. time and history.
        self.t += 1
        self.history.append(list(new_e))

        # 3. shaping from the new positions of everyone who moved (in play at the start).
        p_shaping = [0.0] * NP
        for i in range(NP):
            if not p_moved[i]:
                continue
            regimes, perceived = sense(cfg, new_p[i], new_e, e_moved, self.history, self.t)
            distances = [dist(new_p[i], perceived[k]) for k in range(NE) if regimes[k] != MISSING]
            p_shaping[i] = pursuer_shaping(cfg, distances)
        e_shaping = [0.0] * NE
        for k in range(NE):
            if not e_moved[k]:
                continue
            distances = [dist(new_e[k], new_p[j]) for j in range(NP) if p_moved[j]]
            e_shaping[k] = evader_shaping(cfg, distances)

        # 4. boundary.
        p_boundary = [0.0] * NP
        e_boundary = [0.0] * NE
        p_left = [False] * NP
        e_left = [False] * NE
        pen = boundary_penalty(cfg)
        for i in range(NP):
            if not p_moved[i]:
                continue
            if cfg.boundary == "exit":
                if not inside(cfg, new_p[i]):
                    self.pursuer_in_play[i] = False
                    p_left[i] = True
                    p_boundary[i] = pen
            elif p_blocked[i]:
                p_boundary[i] = pen
        for k in range(NE):
            if not e_moved[k]:
                continue
            if cfg.boundary == "exit":
                if not inside(cfg, new_e[k]):
                    self.evader_in_play[k] = False
                    e_left[k] = True
                    e_boundary[k] = pen
            elif e_blocked[k]:
                e_boundary[k] = pen

        # 5. capture.
        p_capture = [0.0] * NP
        e_capture = [0.0] * NE
        captured = [False] * NE
        for k in range(NE):
            if not self.evader_in_play[k]:
                continue
            on_cell = [i for i in range(NP) if self.pursuer_in_play[i] and new_p[i] == new_e[k]]
            if on_cell:
                captured[k] = True
                e_capture[k] = -cfg.r0
                for i in on_cell:
                    p_capture[i] += cfg.r0
        for k in range(NE):
            if captured[k]:
                self.evader_in_play[k] = False

        # 6. termination / truncation.
        terminated = not any(self.evader_in_play) or not any(self.pursuer_in_play)
        truncated = (not terminated) and self.t == cfg.max_steps
        self.terminated, self.truncated = terminated, truncated

        p_reward = [
            (p_shaping[i] + p_boundary[i] + p_capture[i]) if p_moved[i] else 0.0 for i in range(NP)
        ]
        e_reward = [
            (e_shaping[k] + e_boundary[k] + e_capture[k]) if e_moved[k] else 0.0 for k in range(NE)
        ]
        return RefStep(
            pursuer_reward=p_reward,
            evader_reward=e_reward,
            pursuer_terms={
                "reward/shaping": p_shaping,
                "reward/boundary": p_boundary,
                "reward/capture": p_capture,
            },
            evader_terms={
                "reward/shaping": e_shaping,
                "reward/boundary": e_boundary,
                "reward/capture": e_capture,
            },
            pursuer_moved=p_moved,
            evader_moved=e_moved,
            pursuer_left=p_left,
            evader_left=e_left,
            pursuer_blocked=p_blocked,
            evader_blocked=e_blocked,
            captured=captured,
            terminated=terminated,
            truncated=truncated,
        )


def check_start(cfg: RefConfig, pursuers, evaders) -> list[str]:
    """docs/rules.md "Initial positions": violations (empty when the start is valid)."""
    problems = []
    cells = [tuple(p) for p in pursuers] + [tuple(e) for e in evaders]
    for c in cells:
        if not inside(cfg, c):
            problems.append(f"start cell {c} is not inside the {cfg.L}x{cfg.W} arena")
    if len(set(cells)) != len(cells):
        problems.append(f"start cells are not distinct: {cells}")
    lo, hi = (0.0, cfg.rc) if cfg.scenario == 1 else (cfg.rc, cfg.rd)
    for i, p in enumerate(pursuers):
        k = i % cfg.n_evaders
        d = dist(p, evaders[k])
        if not (lo < d <= hi):
            problems.append(
                f"pursuer_{i} at {tuple(p)} is {d:.6g} from evader_{k} at {tuple(evaders[k])}, "
                f"outside scenario {cfg.scenario}'s band ({lo:g}, {hi:g}]"
            )
    return problems
