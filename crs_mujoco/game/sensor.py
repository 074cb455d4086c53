"""The sensor layer: what a pursuer perceives of each evader (docs/rules.md: Sensor).

For pursuer i and evader k at time t, with d the Euclidean distance of their true
positions:

| regime      | condition                        | perceived position        |
|-------------|----------------------------------|---------------------------|
| FRESH (0)   | d <= rc                          | evader's position at t    |
| DELAYED (1) | rc < d <= rd and t >= tau        | evader's position at t-tau|
| MISSING (2) | otherwise, or k out of play      | none                      |

Evaders are not constrained: they perceive every pursuer in play exactly. A link the
arena blocks (`Arena.line_of_sight`; an open arena blocks nothing) is MISSING.

The communication channel (docs/rules.md: Communication channel; `ChannelSensor`)
generalises the table: the delay d of a delayed report is drawn per link and step
(`tau_dist`), a report may be lost (`packet_loss`), and a link without a report this
step is STALE (3) while its newest report arrived at most `max_report_age` steps ago:
the pursuer perceives that report's position, `age` = d + the steps since it arrived.
With the defaults (fixed delay, no loss, no stale reports) it is the table above.

The core asks `model_for(params)` for the sensor model of a batch. A model may draw
randomness (`SensorModel.draws` uniforms per link and step): the core hands it the
step's draws from the episode's own stream (`game.streams`), so that an episode replays
exactly from its seed and actions. The paper's sensor (`PaperSensor`) draws nothing.
"""

from __future__ import annotations

import functools
from typing import NamedTuple, Protocol

import numpy as np

from crs_mujoco.game.arrays import rows
from crs_mujoco.game.params import Params, by_mode

FRESH = 0
DELAYED = 1
MISSING = 2
STALE = 3
REGIMES = ("fresh", "delayed", "missing", "stale")
"""Regime names indexed by code (`REGIMES[FRESH] == "fresh"`); codes stay stable."""
REGIME_NAMES = REGIMES
"""The same tuple, under its older name."""


class Reports(NamedTuple):
    """The newest report each pursuer received of each evader (the channel's memory, kept
    in the game state while some env keeps stale reports)."""

    position: np.ndarray
    """(B, NP, NE, 2): the reported position (cells; metres in the physical mode)."""
    time: np.ndarray
    """(B, NP, NE) int64: the step at which the reported position was true."""
    arrival: np.ndarray
    """(B, NP, NE) int64: the step the report arrived; -1 for none (or an evader out of play)."""


def no_reports(pursuer_pos: np.ndarray, n_evaders: int) -> Reports:
    """Reports of a batch before any arrived (pursuer_pos: (B, NP, 2))."""
    B, NP = pursuer_pos.shape[:2]
    return Reports(
        np.broadcast_to(pursuer_pos[:, :, None], (B, NP, n_evaders, 2)).copy(),
        np.zeros((B, NP, n_evaders), dtype=np.int64),
        np.full((B, NP, n_evaders), -1, dtype=np.int64),
    )


class Perception(NamedTuple):
    """What each pursuer perceives of each evader."""

    regime: np.ndarray
    """(B, NP, NE) int8: FRESH, DELAYED, MISSING or STALE."""
    position: np.ndarray
    """(B, NP, NE, 2) int64, cells: perceived position (the pursuer's own where MISSING)."""
    distance: np.ndarray
    """(B, NP, NE) float64, cells: distance to the perceived position (inf where MISSING)."""
    age: np.ndarray | None = None
    """(B, NP, NE) int64: steps since the perceived position was true (0 fresh, the
    delay when delayed, the delay plus the steps since arrival when stale; -1 missing).
    None only in a perception unpickled from a snapshot older than ages (`paper_age`)."""
    reports: Reports | None = None
    """The channel's memory after this step's reports (None: no env keeps stale reports)."""


def distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distance between lattice points: sqrt of the exact integer square sum.

    a, b: (..., 2) int64 cells, broadcastable. Returns float64 cells.
    """
    diff = a - b
    sq = diff * diff
    return np.sqrt(sq[..., 0] + sq[..., 1])


def ring_index(t: np.ndarray, history_len: int) -> np.ndarray:
    """Slot of time t in the evader-position ring buffer (of length H > tau)."""
    return t % history_len


def perceive(
    pursuer_pos: np.ndarray,
    evader_pos: np.ndarray,
    evader_in_play: np.ndarray,
    history: np.ndarray,
    t: np.ndarray,
    rc,
    rd,
    tau,
    visible: np.ndarray | None = None,
    known_start=False,
) -> Perception:
    """Apply the rc / rd / tau bands.

    pursuer_pos: (B, NP, 2) int64 cells; evader_pos: (B, NE, 2) int64 cells, true
    positions at time t; evader_in_play: (B, NE) bool; history: (B, H, NE, 2) int64 with
    H > tau, slot `t % H` holds the evaders' true positions at time t; t: (B,) int64 steps.
    rc, rd (cells) and tau (steps): scalars, or (B,) arrays of per-env values.
    visible: (B, NP, NE) bool, False where the arena blocks the link; None: nothing blocks.
    known_start: scalar or (B,) bool; where True, a link of the delayed band before
    t = tau reports the evader's start position (slot of time 0, age t) instead of none.
    """
    p = pursuer_pos[:, :, None, :]
    true_d = distance(p, evader_pos[:, None, :, :])
    in_play = evader_in_play[:, None, :]
    if visible is not None:
        in_play = in_play & visible
    fresh = (true_d <= Params.per_pursuer(rc, 3)) & in_play
    # a delayed position exists from t = tau on (before it, the start's where known_start)
    late = ((t >= tau) | known_start)[:, None, None] & in_play
    delayed = (true_d <= Params.per_pursuer(rd, 3)) & late & ~fresh

    position = np.where(fresh[..., None], evader_pos[:, None], p)
    # fresh and delayed exclude each other: MISSING - 2 fresh - delayed picks the regime.
    regime = MISSING - 2 * fresh.view(np.int8) - delayed.view(np.int8)
    # The distance to the perceived position: the true one where fresh, to the position
    # at t - tau where delayed (looked up only when some link is delayed).
    if np.count_nonzero(delayed):
        then = np.maximum(t - tau, 0)  # t - tau, or the start before t = tau (known_start)
        old = history[rows(len(t)), ring_index(then, history.shape[1])]  # (B, NE, 2)
        position = np.where(delayed[..., None], old[:, None], position)
        dist = np.where(fresh | delayed, distance(p, position), np.inf)
    else:
        dist = np.where(fresh, true_d, np.inf)
    age = paper_age(regime, tau)
    if np.any(known_start):
        age = np.where(regime == DELAYED, np.minimum(age, t[:, None, None]), age)
    return Perception(regime, position, dist, age)


def paper_age(regime: np.ndarray, tau) -> np.ndarray:
    """The ages of the paper's channel (a fixed delay, nothing kept): 0 where FRESH, tau
    where DELAYED, -1 where MISSING; tau a scalar or (B,) per env."""
    return np.where(regime == DELAYED, Params.col(tau, 3), np.where(regime == FRESH, 0, -1))


class SensorModel(Protocol):
    """How a batch's pursuers perceive the evaders."""

    draws: int
    """Uniforms drawn per pursuer-evader link per step (0: the model is deterministic)."""

    def perceive(
        self,
        params: Params,
        pursuer_pos: np.ndarray,
        evader_pos: np.ndarray,
        evader_in_play: np.ndarray,
        history: np.ndarray,
        t: np.ndarray,
        visible: np.ndarray | None,
        noise: np.ndarray | None,
        reports: Reports | None,
    ) -> Perception:
        """The perception at time t (arguments as `perceive`'s); noise: (B, NP, NE, draws)
        uniforms in [0, 1) of this step from each episode's stream, None when draws == 0;
        reports: the channel's memory before this step's reports arrived (or with them:
        the result is the same), None when no env keeps stale reports."""
        ...


class PaperSensor:
    """The paper's sensor: the rc / rd / tau bands of the table above, nothing random."""

    draws = 0

    def perceive(
        self, params, pursuer_pos, evader_pos, evader_in_play, history, t, visible, noise, reports
    ) -> Perception:
        return perceive(
            pursuer_pos,
            evader_pos,
            evader_in_play,
            history,
            t,
            params.rc,
            params.rd,
            params.tau,
            visible,
            params.known_start,
        )


def draw_delay(params: Params, u: np.ndarray) -> np.ndarray:
    """(B, NP, NE) int64 delays from uniforms `u` (B, NP, NE) in [0, 1), by inversion of
    each env's `tau_dist`: 'fixed' tau; 'uniform' tau_min + floor(u (tau - tau_min + 1));
    'geometric' tau_min + G with P(G >= g) = (1 - q)^g, q = 1 / (tau - tau_min + 1)
    (so that the mean is tau before the cap), capped at max_delay."""
    tau = Params.col(params.tau, 3)
    low = Params.col(params.tau_min, 3)
    span = tau - low + 1  # >= 1 where the draw is used (tau_min <= tau is checked)

    def fixed():
        return np.broadcast_to(tau, u.shape).astype(np.int64)

    def uniform():
        return np.minimum(low + np.floor(u * span).astype(np.int64), tau)

    def geometric():
        q = 1.0 / np.maximum(span, 1)
        with np.errstate(divide="ignore"):  # q = 1 (tau == tau_min): log1p(-1) = -inf, G = 0
            g = np.floor(np.log1p(-u) / np.log1p(-q))
        g = np.where(q >= 1.0, 0.0, g)
        cap = Params.col(params.max_delay, 3)
        return np.minimum(low + np.minimum(g, cap).astype(np.int64), cap)

    draws = {"fixed": fixed, "uniform": uniform, "geometric": geometric}
    return by_mode(params.tau_dist, lambda mode: draws[mode]())


class ChannelSensor:
    """The communication channel (docs/rules.md: Communication channel): the bands of
    `perceive` with a drawn delay, packet loss and stale reports. Two uniforms per link
    and step: the delay's and the loss's."""

    draws = 2

    def perceive(
        self, params, pursuer_pos, evader_pos, evader_in_play, history, t, visible, noise, reports
    ) -> Perception:
        p = pursuer_pos[:, :, None, :]
        true_d = distance(p, evader_pos[:, None, :, :])
        in_play = evader_in_play[:, None, :]
        seen = in_play if visible is None else in_play & visible
        in_rc = true_d <= Params.per_pursuer(params.rc, 3)
        in_rd = true_d <= Params.per_pursuer(params.rd, 3)
        delay = draw_delay(params, noise[..., 0])
        lost = noise[..., 1] < Params.col(params.packet_loss, 3)
        fresh = in_rc & seen & ~(lost & Params.col(params.loss_in_fresh, 3))
        now = t[:, None, None]
        # before its delay has passed, a report exists only where the start is known
        delay = np.where(Params.col(params.known_start, 3), np.minimum(delay, now), delay)
        delayed = in_rd & ~in_rc & seen & ~lost & (now >= delay)

        position = np.where(fresh[..., None], evader_pos[:, None], p)
        if np.count_nonzero(delayed):
            slot = ring_index(now - delay, history.shape[1])  # (B, NP, NE)
            B, NP, NE = delay.shape
            old = history[rows(B)[:, None, None], slot, np.arange(NE)[None, None, :]]
            position = np.where(delayed[..., None], old, position)
        age = np.where(fresh, 0, np.where(delayed, delay, -1))
        regime = np.full(delay.shape, MISSING, dtype=np.int8)
        regime[fresh] = FRESH
        regime[delayed] = DELAYED
        kept = None
        if reports is not None:
            arrived = fresh | delayed
            arrival = np.where(arrived, now, reports.arrival)
            arrival = np.where(in_play, arrival, -1)  # an evader out of play: dropped
            kept = Reports(
                np.where(arrived[..., None], position, reports.position),
                np.where(arrived, now - age, reports.time),
                arrival,
            )
            keep = Params.col(params.max_report_age, 3)
            stale = ~arrived & (arrival >= 0) & (now - arrival <= keep)
            if np.count_nonzero(stale):
                position = np.where(stale[..., None], kept.position, position)
                age = np.where(stale, now - kept.time, age)
                regime[stale] = STALE
        dist = np.where(regime != MISSING, distance(p, position), np.inf)
        return Perception(regime, position, dist, age, kept)


PAPER_SENSOR = PaperSensor()
CHANNEL_SENSOR = ChannelSensor()


def keeps_reports(params: Params) -> bool:
    """Whether some env of the batch keeps stale reports (`max_report_age` > 0): the game
    state then carries the channel's memory (`Reports`)."""
    return bool(np.any(np.asarray(params.max_report_age) > 0))


@functools.lru_cache(maxsize=64)
def model_for(params: Params) -> SensorModel:
    """The sensor model of a batch: the paper's while every env has the default channel
    (a fixed delay, no loss, no stale reports), else the channel's."""
    default = (
        np.all(np.asarray(params.tau_dist) == "fixed")
        and not np.any(np.asarray(params.packet_loss) > 0)
        and not keeps_reports(params)
    )
    return PAPER_SENSOR if default else CHANNEL_SENSOR
