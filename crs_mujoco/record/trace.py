"""Episode traces: what one env did, step by step, for logs, replays and videos.

An `EpisodeTrace` is the plain-array record of one episode of one env: its config, the
seed stream that drew its start (so it can be re-simulated), one `Frame` per time
t = 0 .. T (where the bodies were and what the sensor gave each pursuer) and one
`Step` per control step 1 .. T (the moves, masks, rewards and their terms, events).
`EpisodeRecorder` builds traces from a running `BatchedPursuit`, for a chosen subset of
envs and episodes; the MCAP logs (`record.mcap`) and the videos (`record.video`) read
them, and `replay` rebuilds them from a log.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from crs_mujoco.game import core
from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.rewards import TERMS


@dataclass(frozen=True)
class Frame:
    """One env at time t (after the step that led to t; the start for t = 0)."""

    t: int
    pursuer_pos: np.ndarray
    """(NP, 2) int64 cells (where it left, for a pursuer out of play); float64 metres in
    the physical mode, as are all positions of a frame."""
    evader_pos: np.ndarray
    """(NE, 2) int64 cells."""
    pursuer_in_play: np.ndarray
    """(NP,) bool."""
    evader_in_play: np.ndarray
    """(NE,) bool."""
    regime: np.ndarray
    """(NP, NE) int8 sensor regime (`sensor.FRESH` / `DELAYED` / `MISSING` / `STALE`)."""
    perceived_pos: np.ndarray
    """(NP, NE, 2) int64 cells: what each pursuer perceives of each evader (an old
    position when DELAYED or STALE; the pursuer's own cell when MISSING)."""
    evader_captured: np.ndarray
    """(NE,) bool: captured at or before t."""
    age: np.ndarray | None = None
    """(NP, NE) int64: steps since each perceived position was true (-1 missing); None
    in a trace that did not record it."""


@dataclass(frozen=True)
class Step:
    """The control step from t - 1 to t."""

    t: int
    pursuer_action: np.ndarray
    """(NP,) int64 move indices (`moves.PURSUER_MOVES`)."""
    evader_action: np.ndarray
    """(NE,) int64 (`moves.EVADER_MOVES`)."""
    pursuer_mask: np.ndarray
    """(NP, 9) bool: the moves allowed when the action was chosen."""
    evader_mask: np.ndarray
    """(NE, 13) bool."""
    pursuer_reward: np.ndarray
    """(NP,) float64, the sum of `pursuer_terms`."""
    evader_reward: np.ndarray
    """(NE,) float64."""
    pursuer_terms: dict[str, np.ndarray]
    """TERMS -> (NP,) float64."""
    evader_terms: dict[str, np.ndarray]
    """TERMS -> (NE,) float64."""
    captured: np.ndarray
    """(NE,) bool: captured in this step."""
    pursuer_left: np.ndarray
    """(NP,) bool: left play in this step (exit)."""
    evader_left: np.ndarray
    """(NE,) bool: left play in this step (captured or exit)."""
    pursuer_blocked: np.ndarray
    """(NP,) bool: outside the arena in this step (left, or stopped by a wall)."""
    evader_blocked: np.ndarray
    """(NE,) bool."""
    outcome: int
    """`core.OUTCOME_NAMES` index; RUNNING until the last step."""


@dataclass
class EpisodeTrace:
    """One episode of one env."""

    config: EnvConfig
    seed_entropy: int
    """The env's seed stream: its start was drawn by
    `SeedSequence(seed_entropy, spawn_key=(seed_key, episode))`."""
    seed_key: int
    episode: int
    frames: list[Frame] = field(default_factory=list)
    steps: list[Step] = field(default_factory=list)
    labels: dict[str, Any] = field(default_factory=dict)
    """Who played it: phase, run, cell, seed, policies (free-form, JSON-able)."""
    obstacles: list[dict] = field(default_factory=list)
    """The episode's obstacles (`BatchedPursuit.obstacles`); none in grid mode."""

    @property
    def length(self) -> int:
        return len(self.steps)

    @property
    def outcome(self) -> str:
        code = self.steps[-1].outcome if self.steps else core.RUNNING
        return core.OUTCOME_NAMES[code]

    @property
    def finished(self) -> bool:
        return self.outcome != "running"


def frame_of(info: dict, b: int, evader_captured: np.ndarray) -> Frame:
    """Env b's frame from a `BatchedPursuit` info dict (reset's or step's)."""
    return Frame(
        t=int(info["t"][b]),
        pursuer_pos=np.array(info["pursuer_pos"][b]),
        evader_pos=np.array(info["evader_pos"][b]),
        pursuer_in_play=np.array(info["pursuer_in_play"][b]),
        evader_in_play=np.array(info["evader_in_play"][b]),
        regime=np.array(info["regime"][b]),
        perceived_pos=np.array(info["perceived_pos"][b]),
        evader_captured=np.array(evader_captured),
        age=np.array(info["age"][b]),
    )


def step_of(
    info: dict,
    b: int,
    pursuer_action: np.ndarray,
    evader_action: np.ndarray,
    obs_before: core.Observation,
    pursuer_reward: np.ndarray,
    evader_reward: np.ndarray,
) -> Step:
    """Env b's step from the observation it was chosen on and the step's result."""
    return Step(
        t=int(info["t"][b]),
        pursuer_action=np.asarray(pursuer_action[b], dtype=np.int64).copy(),
        evader_action=np.asarray(evader_action[b], dtype=np.int64).copy(),
        pursuer_mask=obs_before.pursuer_mask[b].astype(bool),
        evader_mask=obs_before.evader_mask[b].astype(bool),
        pursuer_reward=np.array(pursuer_reward[b], dtype=np.float64),
        evader_reward=np.array(evader_reward[b], dtype=np.float64),
        pursuer_terms={k: np.array(info["pursuer_terms"][k][b]) for k in TERMS},
        evader_terms={k: np.array(info["evader_terms"][k][b]) for k in TERMS},
        captured=np.array(info["captured"][b]),
        pursuer_left=np.array(info["pursuer_left"][b]),
        evader_left=np.array(info["evader_left"][b]),
        pursuer_blocked=np.array(info["pursuer_blocked"][b]),
        evader_blocked=np.array(info["evader_blocked"][b]),
        outcome=int(info["outcome"][b]),
    )


Selector = Callable[[int, int], bool]
"""select(env, episode) -> record this episode of this env?"""


class EpisodeRecorder:
    """Records the chosen episodes of a `BatchedPursuit` into `EpisodeTrace`s.

    Call `start(env)` after `env.reset(...)` and `record(env, obs_before, pursuer_actions,
    evader_actions, result)` after every `env.step`; finished traces collect in
    `finished` (take them with `pop_finished`). Works with and without auto-reset: a
    new episode that starts inside a step is picked up from the env's state after it.
    `labels(env, episode)` gives each trace its labels.
    """

    def __init__(
        self,
        select: Selector,
        labels: Callable[[int, int], dict] | None = None,
        on_finish: Callable[[EpisodeTrace], None] | None = None,
    ) -> None:
        self.select = select
        self.labels = labels or (lambda b, ep: {})
        self.on_finish = on_finish
        """Called with each trace as its episode ends (instead of keeping it in `finished`)."""
        self.open: dict[int, EpisodeTrace] = {}
        self.finished: list[EpisodeTrace] = []

    def _open(self, env, b: int, info: dict) -> None:
        episode = int(env.episode[b])
        if not self.select(b, episode):
            self.open.pop(b, None)
            return
        trace = EpisodeTrace(
            config=env.params.config_of(b),
            seed_entropy=int(env.seed_entropy[b]),
            seed_key=int(env.seed_key[b]),
            episode=episode,
            labels=dict(self.labels(b, episode)),
            obstacles=env.obstacles(b),
        )
        n_e = info["evader_pos"].shape[1]
        trace.frames.append(frame_of(info, b, np.zeros(n_e, dtype=bool)))
        self.open[b] = trace

    def start(self, env) -> None:
        """Open traces for the episodes the env's reset just began."""
        self.open.clear()
        info = env.current_info()
        for b in range(env.num_envs):
            self._open(env, b, info)

    def record(self, env, obs_before, pursuer_actions, evader_actions, result) -> None:
        info = result.info
        for b, trace in list(self.open.items()):
            trace.steps.append(
                step_of(
                    info,
                    b,
                    pursuer_actions,
                    evader_actions,
                    obs_before,
                    result.pursuer_reward,
                    result.evader_reward,
                )
            )
            captured = trace.frames[-1].evader_captured | info["captured"][b]
            trace.frames.append(frame_of(info, b, captured))
            if info["done"][b]:
                done = self.open.pop(b)
                if self.on_finish is None:
                    self.finished.append(done)
                else:
                    self.on_finish(done)
        if env.autoreset and info["done"].any():
            fresh = env.current_info()
            for b in np.flatnonzero(info["done"]):
                self._open(env, int(b), fresh)

    def pop_finished(self) -> list[EpisodeTrace]:
        out, self.finished = self.finished, []
        return out


# -- plain values, for checkpoints ------------------------------------------------------
def _fields(obj) -> dict[str, Any]:
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}


def _stack(items: list) -> dict[str, tuple[str, Any]]:
    """Dataclass records (Frames or Steps) as one stacked column per field."""
    if not items:
        return {}
    columns: dict[str, tuple[str, Any]] = {}
    for name, first in _fields(items[0]).items():
        values = [getattr(item, name) for item in items]
        if isinstance(first, dict):
            columns[name] = ("dict", {k: np.stack([v[k] for v in values]) for k in first})
        elif isinstance(first, (int, np.integer)) and not isinstance(first, np.ndarray):
            columns[name] = ("int", np.array(values, dtype=np.int64))
        else:
            columns[name] = ("array", np.stack(values))
    return columns


def _unstack(columns: dict[str, tuple[str, Any]], cls) -> list:
    if not columns:
        return []
    kind, first = next(iter(columns.values()))
    n = len(next(iter(first.values()))) if kind == "dict" else len(first)
    out = []
    for i in range(n):
        values = {}
        for name, (kind, column) in columns.items():
            if kind == "dict":
                values[name] = {k: v[i] for k, v in column.items()}
            elif kind == "int":
                values[name] = int(column[i])
            else:
                values[name] = column[i]
        out.append(cls(**values))
    return out


def trace_state(trace: EpisodeTrace) -> dict[str, Any]:
    """An episode trace as plain values: its fields, the config as a dict, and frames
    and steps as one stacked numpy column per field (compact, for checkpoints)."""
    return {
        **_fields(trace),
        "config": trace.config.to_dict(),
        "frames": _stack(trace.frames),
        "steps": _stack(trace.steps),
    }


def trace_from_state(state: dict[str, Any]) -> EpisodeTrace:
    """Inverse of `trace_state`."""
    return EpisodeTrace(
        **{
            **state,
            "config": EnvConfig.from_dict(state["config"]),
            "frames": _unstack(state["frames"], Frame),
            "steps": _unstack(state["steps"], Step),
        }
    )
