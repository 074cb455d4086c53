"""The pure batched game: state in, state out (docs/rules.md: One control step).

`transition` applies one control step to a batch of envs given what the dynamics
measured of the moves; `observe` encodes what every agent sees; `initial_state` and
`reset_where` start episodes. Nothing here holds state or draws randomness; the MuJoCo
shell in `sim/batched.py` calls these functions and owns the bodies (through one
`sim.dynamics.Dynamics`).

Order of one step (docs/rules.md: One control step), for the agents in play at its start:
1. every agent moves at once (the dynamics integrates the moves);
   on the lattice with `boundary="wall"` each coordinate is clipped into [1, L-1] / [1, W-1] as part
   of the move: the wall stops the body, so the clipped cell is its new position for
   everything that follows (docs/rules.md: Readings where the paper is silent, 1);
2. t <- t + 1 and the evaders' new true positions enter the history;
3. shaping rewards from the new positions of every agent that moved;
4. boundary: outside the arena an agent leaves play (exit) or was stopped (wall); both
   cost the boundary penalty;
5. capture of evaders in play sharing a cell with pursuers in play;
6. termination (no evader or no pursuer in play) or truncation (t == max_steps).

`transition` starts from what the dynamics measured over the step (`motion.Measured`,
the same for both dynamics): where the bodies ended, which a wall stopped, which pairs
met, their velocities and the line of sight. The grid's lattice measures by the rules
above (`motion.on_lattice`); the physical mode (docs/rules.md: Physical mode) by
MuJoCo: positions are float64 metres, a wall stops a body by contact (the penalty is
paid where an agent touched one), an evader is captured when a pursuer came within
`capture_radius` at any substep, and the sensor reads the ray casts' line of sight
(`State.sight`). Nothing here asks which.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from crs_mujoco.game import masks, rewards, sensor, streams
from crs_mujoco.game.arena import inside
from crs_mujoco.game.arrays import all_last, any_last, count_last, rows
from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.motion import Measured
from crs_mujoco.game.moves import EVADER_MOVES, HOVER, PURSUER_MOVES
from crs_mujoco.game.observations import evader_observation, pursuer_observation
from crs_mujoco.game.params import Params, as_params, by_mode
from crs_mujoco.game.sensor import MISSING, Perception, ring_index

RUNNING, CAPTURED_ALL, EVADERS_GONE, PURSUERS_GONE, TRUNCATED = range(5)
OUTCOME_NAMES = ("running", "captured_all", "evaders_gone", "pursuers_gone", "truncated")
"""Outcome codes: all evaders captured (success); no evader in play but some left the
arena; no pursuer in play; `max_steps` reached."""


_HOVER_ONLY_P = (np.arange(len(PURSUER_MOVES)) == HOVER).astype(np.int8)
_HOVER_ONLY_E = (np.arange(len(EVADER_MOVES)) == HOVER).astype(np.int8)


@dataclass(frozen=True)
class State:
    """A batch of games at time t. Shapes: B envs, NP pursuers, NE evaders."""

    t: np.ndarray
    """(B,) int64 control steps since the episode began."""
    pursuer_pos: np.ndarray
    """(B, NP, 2) int64 cells; for a pursuer out of play, where it left."""
    evader_pos: np.ndarray
    """(B, NE, 2) int64 cells; for an evader out of play, where it left."""
    pursuer_in_play: np.ndarray
    """(B, NP) bool."""
    evader_in_play: np.ndarray
    """(B, NE) bool."""
    history: np.ndarray
    """(B, tau + 1, NE, 2) int64 ring buffer: slot t % (tau + 1) holds the evaders at t."""
    evader_captured: np.ndarray
    """(B, NE) bool: captured this episode."""
    evader_exited: np.ndarray
    """(B, NE) bool: left the arena this episode."""
    pursuer_exited: np.ndarray
    """(B, NP) bool: left the arena this episode."""
    key: np.ndarray
    """(B, 2) uint32: the episode's stream key (`game.streams`), for rules that draw."""
    pursuer_vel: np.ndarray | None = None
    """Physical mode: (B, NP, 2) float64 velocities, cells per control step; None in grid mode."""
    evader_vel: np.ndarray | None = None
    """Physical mode: (B, NE, 2) float64."""
    sight: np.ndarray | None = None
    """(B, NP, NE) bool: pursuer i's line of sight to evader k is clear (physical mode with
    obstacles and occlusion); None: nothing blocks."""
    report_position: np.ndarray | None = None
    """The channel's memory (`sensor.Reports`), while some env keeps stale reports
    (`max_report_age` > 0), as of time t (this step's reports in it); None otherwise:
    (B, NP, NE, 2) the newest report's position."""
    report_time: np.ndarray | None = None
    """(B, NP, NE) int64: when that position was true."""
    report_arrival: np.ndarray | None = None
    """(B, NP, NE) int64: the step it arrived (-1: none)."""

    @property
    def reports(self) -> sensor.Reports | None:
        """The channel's memory as one `sensor.Reports`, or None."""
        if self.report_position is None:
            return None
        return sensor.Reports(self.report_position, self.report_time, self.report_arrival)

    @property
    def num_envs(self) -> int:
        return len(self.t)


class Observation(NamedTuple):
    """What every agent observes at time t."""

    pursuer: np.ndarray
    """(B, NP, D_p) float32 observation vectors."""
    pursuer_mask: np.ndarray
    """(B, NP, 9) int8 allowed moves (hover only for a pursuer out of play)."""
    evader: np.ndarray
    """(B, NE, D_e) float32."""
    evader_mask: np.ndarray
    """(B, NE, 13) int8."""
    perception: Perception
    """The sensor's view of each pursuer: regime, perceived position and distance."""
    pursuer_aim: masks.Aim
    """Each pursuer's aim (nearest perceived evader)."""
    evader_aim: masks.Aim
    """Each evader's fled pursuer (nearest pursuer in play)."""


class Transition(NamedTuple):
    """Everything one control step produced, before any reset."""

    pursuer_reward: np.ndarray
    """(B, NP) float64: shaping + boundary + capture (0 for a pursuer already out of play)."""
    evader_reward: np.ndarray
    """(B, NE) float64."""
    pursuer_terms: dict
    """'reward/shaping', 'reward/boundary', 'reward/capture': (B, NP) float64 each."""
    evader_terms: dict
    """The same terms for the evaders, (B, NE) float64 each."""
    pursuer_moved: np.ndarray
    """(B, NP) bool: in play at the start of the step (acted in it)."""
    evader_moved: np.ndarray
    """(B, NE) bool."""
    pursuer_left: np.ndarray
    """(B, NP) bool: left play in this step."""
    evader_left: np.ndarray
    """(B, NE) bool: left play in this step (captured or exited)."""
    captured: np.ndarray
    """(B, NE) bool: captured in this step."""
    pursuer_blocked: np.ndarray
    """(B, NP) bool: outside the arena this step (left play, or stopped by a wall)."""
    evader_blocked: np.ndarray
    """(B, NE) bool."""
    terminated: np.ndarray
    """(B,) bool: no evader or no pursuer in play."""
    truncated: np.ndarray
    """(B,) bool: t reached max_steps and the episode did not terminate."""
    outcome: np.ndarray
    """(B,) int8 outcome code (RUNNING while the episode goes on)."""


def initial_state(
    config: EnvConfig | Params,
    pursuer_pos: np.ndarray,
    evader_pos: np.ndarray,
    key: np.ndarray | None = None,
    sight: np.ndarray | None = None,
) -> State:
    """Episodes at t = 0 from start positions (B, NP, 2) and (B, NE, 2) cells (int64;
    float64 metres in the physical mode, where the bodies start at rest).

    key: (B, 2) uint32 stream keys of the episodes (`streams.episode_key`); zeros if None.
    sight: (B, NP, NE) bool line of sight at the start positions (None: nothing blocks).
    """
    params = as_params(config)
    config = params.shape
    B = len(pursuer_pos)
    dtype = np.float64 if config.physical else np.int64
    pursuer_pos = np.asarray(pursuer_pos, dtype=dtype).copy()
    evader_pos = np.asarray(evader_pos, dtype=dtype).copy()
    history = np.broadcast_to(
        evader_pos[:, None], (B, params.history_len, config.n_evaders, 2)
    ).copy()
    key = np.zeros((B, 2), np.uint32) if key is None else np.asarray(key, np.uint32).copy()
    sight = None if sight is None else np.asarray(sight, dtype=bool).copy()
    reports = None
    if sensor.keeps_reports(params):  # the reports of t = 0 arrive at once
        t0 = np.zeros(B, dtype=np.int64)
        in_play = np.ones((B, config.n_evaders), dtype=bool)
        none_yet = sensor.no_reports(pursuer_pos, config.n_evaders)
        reports = _perceive(
            params, key, pursuer_pos, evader_pos, in_play, history, t0, sight, none_yet
        ).reports
    return State(
        t=np.zeros(B, dtype=np.int64),
        pursuer_pos=pursuer_pos,
        evader_pos=evader_pos,
        pursuer_in_play=np.ones((B, config.n_pursuers), dtype=bool),
        evader_in_play=np.ones((B, config.n_evaders), dtype=bool),
        history=history,
        evader_captured=np.zeros((B, config.n_evaders), dtype=bool),
        evader_exited=np.zeros((B, config.n_evaders), dtype=bool),
        pursuer_exited=np.zeros((B, config.n_pursuers), dtype=bool),
        key=key,
        pursuer_vel=np.zeros_like(pursuer_pos) if config.physical else None,
        evader_vel=np.zeros_like(evader_pos) if config.physical else None,
        sight=sight,
        **_report_fields(reports),
    )


def _report_fields(reports: sensor.Reports | None) -> dict:
    """State's report_* fields of `reports` (all None for None)."""
    if reports is None:
        return {"report_position": None, "report_time": None, "report_arrival": None}
    return {
        "report_position": reports.position,
        "report_time": reports.time,
        "report_arrival": reports.arrival,
    }


def resize_history(state: State, history_len: int) -> State:
    """The state with its ring buffer re-laid for `history_len` slots: each of the last
    `history_len` times t' up to t at slot `t' % history_len`, and the slots of times
    before 0 holding the start, as `initial_state` fills them. For a snapshot taken
    when the history was not yet bounded by the episode (docs/rules.md: Readings where
    the paper is silent, 5)."""
    old = state.history
    if old.shape[1] == history_len:
        return state
    # a window reaching before 0 means t < history_len <= the old length: slot 0 holds
    # time 0, the start
    history = np.broadcast_to(old[:, :1], (len(old), history_len) + old.shape[2:]).copy()
    when = state.t[:, None] - np.arange(history_len)[None, :]  # (B, H) the times kept
    b, k = np.nonzero(when >= 0)
    history[b, when[b, k] % history_len] = old[b, when[b, k] % old.shape[1]]
    return dataclasses.replace(state, history=history)


def reset_where(state: State, where: np.ndarray, fresh: State) -> State:
    """Replace the envs selected by `where` ((B,) bool) with `fresh` (a State of those envs)."""
    out = {}
    if state.report_position is not None and fresh.report_position is None:
        # the fresh envs keep no stale reports (others of the batch do): their memory
        # is never read, so it starts empty
        n_evaders = fresh.evader_pos.shape[1]
        fresh = dataclasses.replace(
            fresh, **_report_fields(sensor.no_reports(fresh.pursuer_pos, n_evaders))
        )
    for name in State.__dataclass_fields__:
        old = getattr(state, name)
        if old is None:  # a field of the other mode: None in every state of the batch
            out[name] = None
            continue
        value = old.copy()
        value[where] = getattr(fresh, name)
        out[name] = value
    return State(**out)


def _perceive(
    params: Params,
    key: np.ndarray,
    pursuer_pos: np.ndarray,
    evader_pos: np.ndarray,
    evader_in_play: np.ndarray,
    history: np.ndarray,
    t: np.ndarray,
    sight: np.ndarray | None = None,
    reports: sensor.Reports | None = None,
) -> Perception:
    """The batch's sensor model at time t, with the line of sight (`sight`, from the
    physical shell, else the arena's), the channel's memory (`reports`) and, for a model
    that draws, step t's uniforms from each episode's stream."""
    model = sensor.model_for(params)
    visible = sight
    if visible is None:
        visible = params.arena.line_of_sight(pursuer_pos[:, :, None], evader_pos[:, None])
    noise = None
    if model.draws:
        B, NP, NE = len(t), pursuer_pos.shape[1], evader_pos.shape[1]
        noise = streams.uniforms(key, t, streams.SENSOR, NP * NE * model.draws)
        noise = noise.reshape(B, NP, NE, model.draws)
    return model.perceive(
        params, pursuer_pos, evader_pos, evader_in_play, history, t, visible, noise, reports
    )


def perceive_state(
    config: EnvConfig | Params, state: State, evader_in_play: np.ndarray
) -> Perception:
    """The sensor's view at the state's time for the given evader statuses."""
    params = as_params(config)
    return _perceive(
        params,
        state.key,
        state.pursuer_pos,
        state.evader_pos,
        evader_in_play,
        state.history,
        state.t,
        state.sight,
        state.reports,
    )


def _masks(
    aim: masks.Aim, role: str, modes: str | tuple[str, ...], reach: int | None
) -> np.ndarray:
    """Action masks when every env has mode `modes` (a str) or env b has `modes[b]`;
    `reach` None (float aims, the physical mode): computed directly, not looked up."""

    def one(mode: str) -> np.ndarray:
        if reach is None:
            return masks.action_mask(aim, masks.table_of(role), mode)
        return masks.action_mask_cached(aim, role, mode, reach)

    return by_mode(modes, one)


def observe(
    config: EnvConfig | Params, state: State, perception: Perception | None = None
) -> Observation:
    """Observations, masks and aims of every agent at the state's time.

    `perception` may be passed when already computed for the same positions and time
    (its MISSING entries are then widened to the evaders out of play).
    """
    params = as_params(config)
    config = params.shape
    if perception is None:
        perception = perceive_state(params, state, state.evader_in_play)
    else:
        in_play = state.evader_in_play
        if np.count_nonzero(in_play) < in_play.size:  # evaders that left play are MISSING
            gone = ~in_play[:, None, :]
            perception = Perception(
                np.where(gone, MISSING, perception.regime).astype(np.int8, copy=False),
                np.where(gone[..., None], state.pursuer_pos[:, :, None, :], perception.position),
                np.where(gone, np.inf, perception.distance),
                np.where(gone, -1, perception.age),
                perception.reports,
            )
    if perception.reports is not None:  # the channel's memory lives in the state
        perception = perception._replace(reports=None)
    p_aim = masks.pursuer_aim(state.pursuer_pos, perception.position, perception.distance)
    pursuers_seen = state.pursuer_in_play  # (B, NP), or (B, NE, NP) when evaders are occluded
    if config.occlude_evaders and state.sight is not None:
        pursuers_seen = state.pursuer_in_play[:, None, :] & state.sight.transpose(0, 2, 1)
    e_aim = masks.evader_aim(state.evader_pos, state.pursuer_pos, pursuers_seen)
    # lattice aims: |v| per axis never exceeds L + 2, so a table of them is looked up
    reach = None if config.physical else max(config.arena_size) + 4
    p_mask = _masks(p_aim, "pursuer", params.pursuer_mask, reach)
    e_mask = _masks(e_aim, "evader", params.evader_mask, reach)
    # An agent out of play may only hover (PettingZoo's final observation, docs/rules.md: One control step, step 6).
    # The int8 hover-only row makes the int8 masks.
    p_mask = np.where(state.pursuer_in_play[..., None], p_mask, _HOVER_ONLY_P)
    e_mask = np.where(state.evader_in_play[..., None], e_mask, _HOVER_ONLY_E)
    return Observation(
        pursuer=pursuer_observation(
            state.pursuer_pos,
            perception.position,
            perception.regime,
            config.arena_size,
            config.observation,
            state.pursuer_vel,
            perception.age,
        ),
        pursuer_mask=p_mask,
        evader=evader_observation(
            state.evader_pos,
            state.pursuer_pos,
            pursuers_seen,
            config.arena_size,
            state.evader_vel if config.observation == "paper+velocity" else None,
        ),
        evader_mask=e_mask,
        perception=perception,
        pursuer_aim=p_aim,
        evader_aim=e_aim,
    )


@functools.lru_cache(maxsize=64)
def _team_sign(n_pursuers: int, n_evaders: int) -> np.ndarray:
    """(NP + NE,) float64, read-only: +1 per pursuer, -1 per evader (`rewards.shaping`)."""
    out = np.array([1.0] * n_pursuers + [-1.0] * n_evaders)
    out.setflags(write=False)
    return out


def _mean_over(values: np.ndarray, where: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mean of `values` over the last axis where `where` holds (0 where it never holds),
    whether it ever holds). values: (..., K) float64; where: broadcastable bool."""
    count = count_last(where)
    total = np.where(where, values, 0.0).sum(-1)
    return total / np.maximum(count, 1), count > 0


def _boundary(wall, arena_size, moved, pos, touched):
    """Which of the (B, N) agents that moved left play or were stopped: (blocked, exited).

    A wall stopped those it touched (`Measured.touched`); without walls, an agent whose
    position is outside the open arena has left play. wall: True / False for every env,
    or (B,) bool per env.
    """
    if isinstance(wall, np.ndarray):
        walled = moved & touched & wall[:, None]
        exits = moved & ~inside(pos, arena_size) & ~wall[:, None]
        return walled | exits, exits
    if wall:
        return moved & touched, np.zeros_like(moved)
    exits = moved & ~inside(pos, arena_size)
    return exits, exits


def transition(
    config: EnvConfig | Params, state: State, measured: Measured
) -> tuple[State, Transition, Perception]:
    """One control step, given what the dynamics measured of the moves (`Measured`:
    where the bodies ended, walls, meetings, velocities, sight; `motion.on_lattice`
    measures old position + move on the lattice).

    Returns the new state, what the step produced, and the sensor's view at the new
    time computed for the reward (pass it to `observe` to save recomputing it).
    """
    params = as_params(config)
    config = params.shape
    NP, NE = state.pursuer_pos.shape[1], state.evader_pos.shape[1]
    rc, rd = Params.per_agent(params.rc, NE), Params.per_agent(params.rd, NE)
    p_moved, e_moved = state.pursuer_in_play, state.evader_in_play
    # Where the rules treat both teams alike (steps 1 and 4), they apply once to the
    # (B, NP + NE) agents, pursuers first; [:, :NP] and [:, NP:] are the teams.
    moved = np.concatenate([p_moved, e_moved], 1)

    # 1 and 4 (where the step leaves a body): the exit rule removes, the wall stops.
    pos, sight = measured.pos, measured.sight
    blocked, exited = _boundary(params.wall, config.arena_size, moved, pos, measured.touched)
    p_pos, e_pos = pos[:, :NP], pos[:, NP:]

    # 2. Time advances; the evaders' true positions enter the history.
    t = state.t + 1
    history = state.history.copy()
    history[rows(len(t)), ring_index(t, params.history_len)] = e_pos

    # 3. Shaping from the new positions of everyone who moved (docs/rules.md: statuses changed in
    # this step remove nobody from this computation).
    perception = _perceive(
        params, state.key, p_pos, e_pos, e_moved, history, t, sight, state.reports
    )
    dp, any_seen = _mean_over(perception.distance, perception.regime != MISSING)
    true_d = sensor.distance(e_pos[:, :, None, :], p_pos[:, None, :, :])  # (B, NE, NP)
    de, any_mover = _mean_over(true_d, p_moved[:, None, :])
    shaping = rewards.shaping(
        np.concatenate([dp, de], 1),
        np.concatenate([any_seen, any_mover.repeat(NE, 1)], 1),
        rc,
        rd,
        _team_sign(NP, NE),
    )
    shaping = np.where(moved, shaping, 0.0)

    # 4. Boundary penalty (only a mover is ever blocked) and statuses.
    penalty = rewards.boundary_penalty(blocked, rc, rd)
    in_play = moved & ~exited

    # 5. Capture: evaders in play that met pursuers in play (on one cell; in the physical
    # mode, within capture_radius at some substep of the step).
    same_cell = measured.met & in_play[:, :NP, None] & in_play[:, None, NP:]
    p_capture, e_capture, captured = rewards.capture_terms(same_cell, Params.col(params.r0, 2))
    in_play[:, NP:] &= ~captured
    p_in_play, e_in_play = in_play[:, :NP], in_play[:, NP:]
    reward = sum((shaping, penalty, np.concatenate([p_capture, e_capture], 1)))

    # 6. Termination and truncation; the outcome code of each episode that ended.
    evader_captured = state.evader_captured | captured
    any_pursuer, any_evader = any_last(p_in_play), any_last(e_in_play)
    running = any_pursuer & any_evader
    terminated = ~running
    truncated = running & (t >= params.max_steps)
    outcome = np.zeros(len(t), dtype=np.int8)  # RUNNING
    if np.count_nonzero(terminated) or np.count_nonzero(truncated):
        outcome[truncated] = TRUNCATED
        outcome[~any_pursuer] = PURSUERS_GONE
        outcome[~any_evader] = EVADERS_GONE
        outcome[all_last(evader_captured)] = CAPTURED_ALL

    p_terms = {
        "reward/shaping": shaping[:, :NP],
        "reward/boundary": penalty[:, :NP],
        "reward/capture": p_capture,
    }
    e_terms = {
        "reward/shaping": shaping[:, NP:],
        "reward/boundary": penalty[:, NP:],
        "reward/capture": e_capture,
    }
    new_state = State(
        t=t,
        pursuer_pos=p_pos,
        evader_pos=e_pos,
        pursuer_in_play=p_in_play,
        evader_in_play=e_in_play,
        history=history,
        evader_captured=evader_captured,
        evader_exited=state.evader_exited | exited[:, NP:],
        pursuer_exited=state.pursuer_exited | exited[:, :NP],
        key=state.key,
        pursuer_vel=None if measured.velocity is None else measured.velocity[:, :NP],
        evader_vel=None if measured.velocity is None else measured.velocity[:, NP:],
        sight=sight,
        **_report_fields(perception.reports),
    )
    left = moved & ~in_play
    out = Transition(
        pursuer_reward=reward[:, :NP],
        evader_reward=reward[:, NP:],
        pursuer_terms=p_terms,
        evader_terms=e_terms,
        pursuer_moved=p_moved,
        evader_moved=e_moved,
        pursuer_left=left[:, :NP],
        evader_left=left[:, NP:],
        captured=captured,
        pursuer_blocked=blocked[:, :NP],
        evader_blocked=blocked[:, NP:],
        terminated=terminated,
        truncated=truncated,
        outcome=outcome,
    )
    return new_state, out, perception
