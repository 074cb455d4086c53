"""Differential test: `BatchedPursuit` against the plain-Python reference `spec_reference`.

Many random configurations (arena sizes, team sizes, radii incl. rd == rc and non-integer
radii, tau, both scenarios, both boundary modes, every mask mode per side, both
observation encodings) are played with random actions -- drawn from the project's mask,
uniformly over all moves, or the project's greedy rule -- and every step of every env is
compared: observations, masks, rewards and their terms, positions, in-play flags, sensor
regimes and perceived positions, terminated / truncated. Start positions are checked
against the rules' scenario bands.

A failure prints the configuration, the seed, the env, the step, the start positions and
the actions played, which is all a reproducer needs (see `replay`).
"""

from __future__ import annotations

import collections
import dataclasses
import random

import numpy as np
import pytest
from spec_reference import (
    DELAYED,
    EVADER_MOVES,
    MISSING,
    PURSUER_MOVES,
    RefConfig,
    RefEnv,
    check_start,
)

from crs_mujoco import BatchedPursuit, EnvConfig

N_CONFIGS = 216
"""Configurations, split over CHUNKS test cases; 216 = 3 x (2 x 2 x 2 x 9) enumerated combos."""
CHUNKS = 8
STEPS_PER_CONFIG = 40
"""Control steps per configuration (a new seed is reset whenever an env finished)."""
NUM_ENVS = 3
REWARD_TOL = 1e-9

SIDES = (12, 12, 13, 15, 17, 20, 24, 31, 40, 64, 100)
RC_VALUES = (1.0, 1.5, 2, 3, 4.25, 5, 7.5, 10)
RD_OFFSETS = (0.0, 0.0, 0.5, 1, 2.5, 5, 7.5, 10)
MASK_MODES = ("paper", "halfplane", "none")

EVENTS = collections.Counter()
"""What the differential run exercised (checked at the end, so the test is not vacuous)."""
RAN: set[int] = set()
"""Configurations already played in this process."""


def make_config(index: int) -> EnvConfig:
    """Configuration `index`: enumerated discrete knobs, random numeric ones."""
    rng = random.Random(1_000_003 * index + 17)
    combo = index % 72
    boundary = ("exit", "wall")[combo % 2]
    scenario = (1, 2)[(combo // 2) % 2]
    observation = ("paper", "paper+regime")[(combo // 4) % 2]
    pursuer_mask = MASK_MODES[(combo // 8) % 3]
    evader_mask = MASK_MODES[(combo // 24) % 3]
    while True:
        rc = rng.choice(RC_VALUES)
        rd = rc + rng.choice(RD_OFFSETS)
        kwargs = dict(
            arena_size=(rng.choice(SIDES), rng.choice(SIDES)),
            n_pursuers=rng.randint(1, 4),
            n_evaders=rng.randint(1, 3),
            rc=rc,
            rd=rd,
            tau=rng.randint(0, 6),
            max_steps=rng.randint(15, 60),
            r0=rng.choice((100.0, 100.0, 1.0, 7.5)),
            scenario=scenario,
            pursuer_mask=pursuer_mask,
            evader_mask=evader_mask,
            boundary=boundary,
            observation=observation,
            known_start=index // 72 == 2,  # a third of the configurations
        )
        try:
            return EnvConfig(**kwargs)
        except ValueError:
            continue  # e.g. scenario 2 with rd == rc has an empty band


# -- comparison helpers --------------------------------------------------------------------
class Mismatch(AssertionError):
    pass


def _diff(diffs: list, name: str, expected, got, tol: float | None = None) -> None:
    exp = np.asarray(expected)
    act = np.asarray(got)
    if exp.shape != act.shape:
        diffs.append(f"{name}: shape expected {exp.shape}, got {act.shape}")
        return
    if tol is None:
        bad = exp != act
    else:
        bad = ~(np.abs(exp.astype(np.float64) - act.astype(np.float64)) <= tol)
    if bad.any():
        where = [tuple(int(i) for i in w) for w in np.argwhere(bad)] if exp.ndim else [()]
        diffs.append(
            f"{name}: expected (reference) {exp.tolist()!r}\n"
            f"{' ' * len(name)}  got (project)       {act.tolist()!r}\n"
            f"{' ' * len(name)}  differing at {where}"
        )


def compare_obs(diffs: list, ref: RefEnv, obs, b: int) -> None:
    po, pm, eo, em = ref.observe()
    _diff(diffs, "obs.pursuer", np.asarray(po, dtype=np.float32), obs.pursuer[b])
    _diff(diffs, "obs.pursuer_mask", np.asarray(pm, dtype=np.int8), obs.pursuer_mask[b])
    _diff(diffs, "obs.evader", np.asarray(eo, dtype=np.float32), obs.evader[b])
    _diff(diffs, "obs.evader_mask", np.asarray(em, dtype=np.int8), obs.evader_mask[b])
    if obs.pursuer.dtype != np.float32 or obs.evader.dtype != np.float32:
        diffs.append(f"observation dtypes {obs.pursuer.dtype}, {obs.evader.dtype} != float32")
    if obs.pursuer_mask.dtype != np.int8 or obs.evader_mask.dtype != np.int8:
        diffs.append(f"mask dtypes {obs.pursuer_mask.dtype}, {obs.evader_mask.dtype} != int8")


def compare_state(diffs: list, ref: RefEnv, info: dict, b: int) -> None:
    _diff(diffs, "t", ref.t, info["t"][b])
    _diff(diffs, "pursuer_pos", ref.pursuer_pos, info["pursuer_pos"][b])
    _diff(diffs, "evader_pos", ref.evader_pos, info["evader_pos"][b])
    _diff(diffs, "pursuer_in_play", ref.pursuer_in_play, info["pursuer_in_play"][b])
    _diff(diffs, "evader_in_play", ref.evader_in_play, info["evader_in_play"][b])
    cfg = ref.cfg
    regimes = np.zeros((cfg.n_pursuers, cfg.n_evaders), dtype=np.int8)
    perceived = np.asarray(info["perceived_pos"][b]).copy()
    expected_perceived = perceived.copy()
    for i in range(cfg.n_pursuers):
        r, pos = ref.perception(i)
        regimes[i] = r
        for k in range(cfg.n_evaders):
            if r[k] != MISSING:
                expected_perceived[i, k] = pos[k]
    _diff(diffs, "regime", regimes, info["regime"][b])
    _diff(diffs, "perceived_pos (non-missing)", expected_perceived, perceived)


def compare_step(diffs: list, cfg: RefConfig, ref_out, out, b: int) -> None:
    info = out.info
    _diff(diffs, "pursuer_reward", ref_out.pursuer_reward, out.pursuer_reward[b], REWARD_TOL)
    _diff(diffs, "evader_reward", ref_out.evader_reward, out.evader_reward[b], REWARD_TOL)
    for key in ("reward/shaping", "reward/boundary", "reward/capture"):
        _diff(
            diffs,
            f"pursuer_terms[{key!r}]",
            ref_out.pursuer_terms[key],
            info["pursuer_terms"][key][b],
            REWARD_TOL,
        )
        _diff(
            diffs,
            f"evader_terms[{key!r}]",
            ref_out.evader_terms[key],
            info["evader_terms"][key][b],
            REWARD_TOL,
        )
    if out.pursuer_reward.dtype != np.float64 or out.evader_reward.dtype != np.float64:
        diffs.append(f"reward dtypes {out.pursuer_reward.dtype}, {out.evader_reward.dtype}")
    _diff(diffs, "terminated", ref_out.terminated, out.terminated[b])
    _diff(diffs, "truncated", ref_out.truncated, out.truncated[b])
    _diff(diffs, "captured", ref_out.captured, info["captured"][b])
    _diff(diffs, "pursuer_moved", ref_out.pursuer_moved, info["pursuer_moved"][b])
    _diff(diffs, "evader_moved", ref_out.evader_moved, info["evader_moved"][b])
    if cfg.boundary == "wall":  # in exit mode the project's `*_blocked` flags mean "left"
        _diff(diffs, "pursuer_blocked", ref_out.pursuer_blocked, info["pursuer_blocked"][b])
        _diff(diffs, "evader_blocked", ref_out.evader_blocked, info["evader_blocked"][b])


def count_events(ref: RefEnv, ref_out) -> None:
    cfg = ref.cfg
    for i in range(cfg.n_pursuers):
        r, _ = ref.perception(i)
        if DELAYED in r:
            EVENTS["delayed regime"] += 1
    if ref_out is None:
        return
    if any(ref_out.captured):
        EVENTS["capture"] += 1
    if any(c > cfg.r0 for c in ref_out.pursuer_terms["reward/capture"]):
        EVENTS["double capture"] += 1
    if sum(ref_out.captured) and sum(c > 0 for c in ref_out.pursuer_terms["reward/capture"]) > 1:
        EVENTS["several pursuers on a capture cell"] += 1
    if any(ref_out.evader_left):
        EVENTS["evader exit"] += 1
    if any(ref_out.pursuer_left):
        EVENTS["pursuer exit"] += 1
    if any(ref_out.pursuer_blocked) or any(ref_out.evader_blocked):
        EVENTS["wall block"] += 1
    if ref_out.terminated:
        EVENTS["terminated"] += 1
    if ref_out.truncated:
        EVENTS["truncated"] += 1
    if not all(ref.pursuer_in_play) and not ref_out.terminated:
        EVENTS["play on with a pursuer out"] += 1
    if not all(ref.evader_in_play) and not ref_out.terminated:
        EVENTS["play on with an evader out"] += 1


def report(cfg, seed, b, step, start, actions, diffs) -> str:
    lines = [
        "BatchedPursuit diverges from the reference",
        f"  config : {cfg!r}",
        f"  seed   : reset(seed={seed}) with num_envs={NUM_ENVS}, env index {b}",
        f"  step   : {step} (0 = the observation after reset)",
        f"  start  : pursuers {start[0]}, evaders {start[1]}",
        f"  actions (pursuer moves, evader moves) per step: {actions}",
        "  differences:",
    ]
    lines += ["    " + d.replace("\n", "\n    ") for d in diffs]
    return "\n".join(lines)


# -- action choice -------------------------------------------------------------------------
def choose(rng: random.Random, mask, n_moves: int, in_play: bool, rule: int, style: str) -> int:
    if not in_play:
        # Ignored by the project (docs/rules.md, reading 12); out-of-range values are allowed too.
        return rng.choice((0, 8, n_moves - 1, -1, 99, rng.randrange(n_moves)))
    pick = style
    if style == "mixed":
        pick = rng.choice(("mask", "mask", "uniform", "rule"))
    if pick == "uniform":
        return rng.randrange(n_moves)
    if pick == "rule":
        return int(rule)
    allowed = [j for j in range(n_moves) if mask[j]]
    return rng.choice(allowed)


def run_config(index: int) -> None:
    RAN.add(index)
    config = make_config(index)
    cfg = RefConfig.from_env_config(config)
    rng = random.Random(index)
    env = BatchedPursuit(config, num_envs=NUM_ENVS, autoreset=False)
    steps_left = STEPS_PER_CONFIG
    episode = 0
    while steps_left > 0:
        seed = 7919 * index + episode
        episode += 1
        obs, info = env.reset(seed=seed)
        refs, starts, histories = [], [], []
        for b in range(NUM_ENVS):
            pp = [tuple(int(v) for v in p) for p in info["pursuer_pos"][b]]
            ep = [tuple(int(v) for v in e) for e in info["evader_pos"][b]]
            starts.append((pp, ep))
            histories.append([])
            diffs = check_start(cfg, pp, ep)
            ref = RefEnv(cfg, pp, ep)
            refs.append(ref)
            compare_obs(diffs, ref, obs, b)
            compare_state(diffs, ref, info, b)
            count_events(ref, None)
            if diffs:
                raise Mismatch(report(config, seed, b, 0, starts[b], [], diffs))
        style = rng.choice(("mask", "uniform", "rule", "mixed", "mixed"))
        done = False
        step = 0
        while not done and steps_left > 0:
            step += 1
            steps_left -= 1
            rule_p, rule_e = env.rule_actions()
            pa = np.zeros((NUM_ENVS, cfg.n_pursuers), dtype=np.int64)
            ea = np.zeros((NUM_ENVS, cfg.n_evaders), dtype=np.int64)
            for b, ref in enumerate(refs):
                for i in range(cfg.n_pursuers):
                    pa[b, i] = choose(
                        rng,
                        obs.pursuer_mask[b, i],
                        len(PURSUER_MOVES),
                        ref.pursuer_in_play[i],
                        rule_p[b, i],
                        style,
                    )
                for k in range(cfg.n_evaders):
                    ea[b, k] = choose(
                        rng,
                        obs.evader_mask[b, k],
                        len(EVADER_MOVES),
                        ref.evader_in_play[k],
                        rule_e[b, k],
                        style,
                    )
            out = env.step(pa, ea)
            obs = out.final_obs
            for b, ref in enumerate(refs):
                histories[b].append((pa[b].tolist(), ea[b].tolist()))
                ref_out = ref.step(pa[b].tolist(), ea[b].tolist())
                diffs = []
                compare_step(diffs, cfg, ref_out, out, b)
                compare_obs(diffs, ref, out.final_obs, b)
                compare_state(diffs, ref, out.info, b)
                count_events(ref, ref_out)
                if diffs:
                    raise Mismatch(report(config, seed, b, step, starts[b], histories[b], diffs))
                done = done or ref_out.terminated or ref_out.truncated


def replay(config: EnvConfig, seed: int, env_index: int, actions) -> tuple[RefEnv, list]:
    """Reproducer: replay one env of a failing case on both implementations.

    Returns the reference env and the list of (StepResult, RefStep) per step.
    """
    env = BatchedPursuit(config, num_envs=NUM_ENVS, autoreset=False)
    _, info = env.reset(seed=seed)
    ref = RefEnv(
        RefConfig.from_env_config(config),
        [tuple(p) for p in info["pursuer_pos"][env_index]],
        [tuple(e) for e in info["evader_pos"][env_index]],
    )
    results = []
    for pmoves, emoves in actions:
        pa = np.full((NUM_ENVS, config.n_pursuers), 8, dtype=np.int64)
        ea = np.full((NUM_ENVS, config.n_evaders), 8, dtype=np.int64)
        pa[env_index], ea[env_index] = pmoves, emoves
        out = env.step(pa, ea)
        results.append((out, ref.step(list(pmoves), list(emoves))))
    return ref, results


@pytest.mark.parametrize("chunk", range(CHUNKS))
def test_batched_matches_reference(chunk: int) -> None:
    for index in range(chunk, N_CONFIGS, CHUNKS):
        run_config(index)


def test_differential_run_exercised_the_rules() -> None:
    """The random play above reached every kind of event at least once."""
    for index in range(0, N_CONFIGS, 3):  # when run on its own (or after a subset)
        if index not in RAN:
            run_config(index)
    needed = (
        "delayed regime",
        "capture",
        "double capture",
        "several pursuers on a capture cell",
        "evader exit",
        "pursuer exit",
        "wall block",
        "terminated",
        "truncated",
        "play on with a pursuer out",
        "play on with an evader out",
    )
    missing = [e for e in needed if EVENTS[e] == 0]
    assert not missing, f"never exercised: {missing}; counts {dict(EVENTS)}"


def test_configurations_cover_the_knobs() -> None:
    configs = [make_config(i) for i in range(N_CONFIGS)]
    seen = collections.defaultdict(set)
    for c in configs:
        for f in dataclasses.fields(c):
            seen[f.name].add(getattr(c, f.name))
    assert seen["boundary"] == {"exit", "wall"}
    assert seen["scenario"] == {1, 2}
    assert seen["observation"] == {"paper", "paper+regime"}
    assert seen["pursuer_mask"] == set(MASK_MODES) == seen["evader_mask"]
    assert seen["n_pursuers"] == {1, 2, 3, 4} and seen["n_evaders"] == {1, 2, 3}
    assert set(range(7)) <= seen["tau"]
    assert any(c.rd == c.rc for c in configs)
    assert any(float(c.rc) != int(c.rc) for c in configs)
    assert any(c.arena_size[0] != c.arena_size[1] for c in configs)
    assert (12, 12) in seen["arena_size"]
