"""Re-simulating a log: every episode from its config, seed stream and logged actions.

`verify` replays each episode's logged actions through `BatchedPursuit` from the start its
seed stream draws, records the re-simulation as the training does (`EpisodeRecorder`),
and checks the file against it, exactly:

| what                          | checked against the re-simulation                            |
|-------------------------------|--------------------------------------------------------------|
| the frames                    | every step from t = 0 to the episode's end in `/metrics` once, in order; the re-simulated episode ends where the frames end |
| `/metrics`, each frame        | positions, in-play flags, sensor regimes, perceived positions and ages, rewards and each term, outcome (named divergences); then the whole message (actions, masks, blocked flags, distances, captures) |
| `/tf`, each frame             | every agent's pose                                           |
| message times                 | one `/metrics`, `/tf` and `/scene` message per frame, at `start + t x period` |
| `crs_mujoco.episode` metadata | steps and outcome (the re-simulation's), index, period, start and end times |
| `crs_mujoco.log` metadata     | the number of episodes                                       |

A log that passes holds every step of every episode once, and says what the
re-simulation says, so its summary may be read from either; `Verification.episodes`
holds the re-simulated steps and outcomes (what `replay --verify` reports). An
episode whose frames stop before it ends verifies only if its metadata says so
(outcome `running`, the steps logged): a cut-short episode, logged as it is.
`/scene` drawings and `/events` texts are made from the same trace as `/metrics` when
the file is written; their timing is checked, not their drawing or wording.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.rewards import TERMS
from crs_mujoco.game.sides import team_ids
from crs_mujoco.record.mcap.reader import STEP_TOPICS, LogContents
from crs_mujoco.record.mcap.schema import LOG_META, metrics
from crs_mujoco.record.mcap.writer import PHASE_SEPARATION_PERIODS, control_period_s
from crs_mujoco.record.trace import EpisodeRecorder, EpisodeTrace, Frame, Step


@dataclass(frozen=True)
class Divergence:
    """One way the file differs from its re-simulation (or from what it must hold)."""

    episode: int | None
    """The episode's index in the file; None for the file as a whole."""
    t: int | None
    """The frame (time step); None for an episode's metadata."""
    what: str
    logged: Any
    simulated: Any
    against: str = "re-simulated"
    """What `simulated` is: the re-simulation's value, or what the file must hold."""

    def __str__(self) -> str:
        where = ", ".join(
            part
            for part in (
                None if self.episode is None else f"episode {self.episode}",
                None if self.t is None else f"t={self.t}",
            )
            if part
        )
        return (
            f"{where or 'the file'}: {self.what}: logged {self.logged}, "
            f"{self.against} {self.simulated}"
        )


@dataclass
class Verification:
    """What `verify` found."""

    divergences: list[Divergence] = field(default_factory=list)
    """The first `limit` divergences found."""
    count: int = 0
    """Every divergence found (more than `divergences` holds past the limit)."""
    episodes: list[dict[str, Any]] = field(default_factory=list)
    """Per episode, the re-simulation's {"steps", "outcome"}: of the steps it could
    replay (all of them, unless a divergence says why not)."""

    @property
    def matches(self) -> bool:
        return self.count == 0


class _Found:
    def __init__(self, limit: int) -> None:
        self.limit, self.result = limit, Verification()

    def __call__(self, divergence: Divergence) -> None:
        self.result.count += 1
        if len(self.result.divergences) < self.limit:
            self.result.divergences.append(divergence)

    def room(self) -> bool:
        return len(self.result.divergences) < self.limit


def verify(contents: LogContents, limit: int = 20) -> Verification:
    """Re-simulate every episode from its config, seed stream and logged actions and
    check the file against it (module docstring); keep the first `limit` (>= 1)
    divergences. None: the log holds exactly what the re-simulation makes."""
    if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
        raise ValueError(f"limit={limit!r} is invalid: expected an integer >= 1")
    from crs_mujoco.sim.batched import BatchedPursuit

    found = _Found(limit)
    said = contents.meta.get("episodes")
    if said != len(contents.episodes):
        found(
            Divergence(
                None, None, f"episodes in {LOG_META}", said, len(contents.episodes), "records"
            )
        )
    envs: dict[EnvConfig, BatchedPursuit] = {}
    next_start = 0
    for i, trace in enumerate(contents.traces):
        env = envs.get(trace.config)
        if env is None:
            env = envs[trace.config] = BatchedPursuit(trace.config, 1, autoreset=False)
        replayed, whole = _verify_episode(i, contents, env, found)
        found.result.episodes.append({"steps": replayed.length, "outcome": replayed.outcome})
        next_start = _verify_times(i, contents, replayed, whole, next_start, found)
    return found.result


def verify_log(contents: LogContents, limit: int = 20) -> list[Divergence]:
    """The first `limit` divergences `verify` finds (none: the log is reproduced bit for
    bit)."""
    return verify(contents, limit).divergences


class _Checker:
    def __init__(self, episode: int, found: _Found) -> None:
        self.episode, self.found = episode, found
        self.diverged_at: set[int] = set()

    def __call__(self, t: int, what: str, logged, simulated) -> None:
        logged, simulated = np.asarray(logged), np.asarray(simulated)
        if logged.shape != simulated.shape or not np.array_equal(logged, simulated):
            self.diverged_at.add(t)
            if self.found.room():
                logged, simulated = logged.tolist(), simulated.tolist()
            self.found(Divergence(self.episode, t, what, logged, simulated))


def _first_out_of_order(ts: list[int]) -> int:
    """The first j whose frame is not t = j (len(ts) when all are)."""
    return next((j for j, t in enumerate(ts) if t != j), len(ts))


def _sequence_divergence(i: int, ts: list[int], j: int) -> Divergence:
    what = "/metrics frames (each step from t = 0 once, in order)"
    if j == 0:
        return Divergence(i, 0, what, f"t = {ts[0]} first", "t = 0", "expected")
    t = ts[j]
    if t > j:
        gap = f"t = {j}" if t == j + 1 else f"t = {j}-{t - 1}"
        return Divergence(
            i, j, what, f"t = {t} after t = {j - 1}", f"t = {j} ({gap} missing)", "expected"
        )
    again = "again" if t in ts[:j] else "out of order"
    return Divergence(i, j, what, f"t = {t} {again} after t = {j - 1}", f"t = {j}", "expected")


def _verify_episode(i: int, contents: LogContents, env, found: _Found) -> tuple[EpisodeTrace, bool]:
    """Check episode i step by step. Returns its re-simulation (of the steps it could
    replay) and whether that is the whole episode the file holds (every frame from
    t = 0 once, in order, every action replayed)."""
    trace, entry = contents.traces[i], contents.episodes[i]
    check = _Checker(i, found)
    ts = [frame.t for frame in trace.frames]
    n = _first_out_of_order(ts)
    whole = n == len(ts) and n > 0
    if not trace.frames:
        found(Divergence(i, 0, "/metrics frames", "none", "t = 0 onwards", "expected"))
    elif not whole:
        found(_sequence_divergence(i, ts, n))
    env.reset_streams([trace.seed_entropy], [trace.seed_key], [trace.episode])
    recorder = EpisodeRecorder(lambda b, ep: True)
    recorder.start(env)
    replayed = recorder.open[0]
    if n == 0:  # no frame t = 0: nothing to replay from
        return replayed, False
    if env.obstacles(0) != trace.obstacles:
        found(Divergence(i, 0, "obstacles", trace.obstacles, env.obstacles(0)))
        return replayed, False
    for step in trace.steps[: max(0, n - 1)]:  # the steps of the frames t = 1 .. n - 1
        obs = env.obs
        pa, ea = step.pursuer_action[None], step.evader_action[None]
        try:
            result = env.step(pa, ea)
        except ValueError as err:
            found(
                Divergence(
                    i,
                    step.t,
                    "actions",
                    [pa[0].tolist(), ea[0].tolist()],
                    f"refused ({err})",
                    "the rules",
                )
            )
            whole = False
            break
        recorder.record(env, obs, pa, ea, result)
        if result.info["done"][0]:
            break
    _compare_frames(i, contents, replayed, check)
    last = replayed.frames[-1].t
    if replayed.finished and last < n - 1:
        found(
            Divergence(
                i,
                last,
                "episode end",
                f"running (frames go on to t = {n - 1})",
                f"ended ({replayed.outcome})",
            )
        )
    elif whole:
        ends = "" if replayed.finished else f" (not ended at t = {last}, the last frame logged)"
        if int(entry.get("steps", -1)) != replayed.length:
            found(
                Divergence(
                    i, None, "metadata steps", entry.get("steps"), f"{replayed.length}{ends}"
                )
            )
        if entry.get("outcome") != replayed.outcome:
            found(
                Divergence(
                    i, None, "metadata outcome", entry.get("outcome"), f"{replayed.outcome}{ends}"
                )
            )
    return replayed, whole and not (replayed.finished and last < n - 1)


def _compare_frames(i: int, contents: LogContents, replayed: EpisodeTrace, check) -> None:
    trace = contents.traces[i]
    tf = contents.tf_positions[i] if i < len(contents.tf_positions) else {}
    names = sum(team_ids(trace.config), [])
    expected = replayed
    if trace.frames[0].age is None:  # written before ages were logged
        expected = dataclasses.replace(
            replayed, frames=[dataclasses.replace(f, age=None) for f in replayed.frames]
        )
    raw = contents.metrics[i] if i < len(contents.metrics) else []
    for t, frame in enumerate(replayed.frames):
        _compare_frame(check, t, trace.frames[t], frame, tf, names)
        if t > 0:
            _compare_step(check, t, trace.steps[t - 1], replayed.steps[t - 1])
        if t in check.diverged_at or t >= len(raw):
            continue
        want = json.dumps(metrics(expected, t, i)).encode()
        if raw[t] != want:
            differs = _difference(json.loads(raw[t]), json.loads(want))
            if differs is not None:  # else only a key an older version left out for a null
                check.diverged_at.add(t)
                check.found(Divergence(i, t, f"/metrics {differs[0]}", *differs[1:]))


def _difference(logged: Any, want: Any, at: str = "") -> tuple[str, Any, Any] | None:
    """(key path, logged value, re-simulated value) where two JSON values first differ,
    a missing key counting as null; None where they are the same."""
    if isinstance(logged, dict) and isinstance(want, dict):
        for key in sorted(set(logged) | set(want), key=str):
            found = _difference(logged.get(key), want.get(key), f"{at}.{key}" if at else key)
            if found is not None:
                return found
        return None
    return None if logged == want else (at or "message", logged, want)


def _compare_frame(check: _Checker, t: int, logged: Frame, sim: Frame, tf, names) -> None:
    check(t, "pursuer positions", logged.pursuer_pos, sim.pursuer_pos)
    check(t, "evader positions", logged.evader_pos, sim.evader_pos)
    check(t, "pursuers in play", logged.pursuer_in_play, sim.pursuer_in_play)
    check(t, "evaders in play", logged.evader_in_play, sim.evader_in_play)
    check(t, "sensor regimes", logged.regime, sim.regime)
    check(t, "perceived positions", logged.perceived_pos, sim.perceived_pos)
    if logged.age is not None:
        check(t, "sensor ages", logged.age, sim.age)
    positions = np.concatenate([sim.pursuer_pos, sim.evader_pos]).astype(float)
    for j, name in enumerate(names):
        pose = tf[name][t] if name in tf and t < len(tf[name]) else None
        check(t, f"/tf pose of {name}", pose, positions[j])


def _compare_step(check: _Checker, t: int, logged: Step, sim: Step) -> None:
    from crs_mujoco.game import core

    check(t, "pursuer rewards", logged.pursuer_reward, sim.pursuer_reward)
    check(t, "evader rewards", logged.evader_reward, sim.evader_reward)
    for name in TERMS:
        check(t, f"pursuer {name}", logged.pursuer_terms[name], sim.pursuer_terms[name])
        check(t, f"evader {name}", logged.evader_terms[name], sim.evader_terms[name])
    check(t, "outcome", core.OUTCOME_NAMES[logged.outcome], core.OUTCOME_NAMES[sim.outcome])


def _verify_times(
    i: int, contents: LogContents, replayed: EpisodeTrace, whole: bool, start: int, found: _Found
) -> int:
    """Check episode i's metadata times and its messages' times: one per frame of the
    re-simulation on each of `STEP_TOPICS`, at start + t x period (only those of the
    frames replayed, when not `whole`); `start` is where it must begin. Returns where
    the next episode must begin."""
    entry = contents.episodes[i]
    period = round(control_period_s(replayed.config) * 1e9)
    end = start + replayed.length * period
    if entry.get("index") != i:
        found(Divergence(i, None, "metadata index", entry.get("index"), i, "its place"))
    checked = (("period_ns", period), ("start_time_ns", start), ("end_time_ns", end))
    for key, want in checked if whole else checked[:2]:
        if entry.get(key) != want:
            found(Divergence(i, None, f"metadata {key}", entry.get(key), want))
    times = contents.times[i] if i < len(contents.times) else {}
    want = [start + t * period for t in range(replayed.length + 1)]
    for topic in STEP_TOPICS:
        got = times.get(topic, [])
        if not whole:
            got = got[: len(want)]
        if got != want:
            k = next((k for k, (a, b) in enumerate(zip(got, want)) if a != b), None)
            k = min(len(got), len(want)) if k is None else k
            found(
                Divergence(
                    i,
                    k,
                    f"{topic} messages (one per frame, at start + t x period)",
                    f"{got[k]} ns" if k < len(got) else "none",
                    f"{want[k]} ns" if k < len(want) else "none",
                    "expected",
                )
            )
    if not whole and isinstance(entry.get("end_time_ns"), int):
        end = entry["end_time_ns"]  # the end could not be replayed: go on from the file's
    return end + (1 + PHASE_SEPARATION_PERIODS) * period
