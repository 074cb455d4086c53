"""Play fixed policies on `BatchedPursuit` and collect per-episode records.

Episodes are chosen by index, not by completion time: env b contributes its episodes
0 .. k-1 with k = ceil(episodes / num_envs), and the first `episodes` of them in
(episode, env) order are kept, so short episodes are not over-represented.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from tqdm.auto import tqdm

from crs_mujoco.batched import BatchedPursuit
from crs_mujoco.config import EnvConfig
from crs_mujoco.core import OUTCOME_NAMES, Observation
from crs_mujoco.metrics import summarize
from crs_mujoco.moves import EVADER_MOVES, PURSUER_MOVES
from crs_mujoco.policies import greedy, uniform

Policy = Callable[[Observation, np.random.Generator], np.ndarray]
FIXED_POLICIES = ("rule", "random")


def fixed_policy(name: str, side: str) -> Policy:
    """A fixed policy for `side` ('pursuer' or 'evader'): 'rule' or 'random'."""
    if name not in FIXED_POLICIES:
        raise ValueError(f"unknown {side} policy {name!r}; expected one of {FIXED_POLICIES}")
    if side == "pursuer":
        if name == "rule":
            return lambda obs, rng: greedy(
                obs.pursuer_aim, obs.pursuer_mask.astype(bool), PURSUER_MOVES, flee=False
            )
        return lambda obs, rng: uniform(obs.pursuer_mask.astype(bool), rng)
    if name == "rule":
        return lambda obs, rng: greedy(
            obs.evader_aim, obs.evader_mask.astype(bool), EVADER_MOVES, flee=True
        )
    return lambda obs, rng: uniform(obs.evader_mask.astype(bool), rng)


def play(
    config: EnvConfig,
    pursuer_policy: Policy,
    evader_policy: Policy,
    episodes: int,
    num_envs: int = 64,
    seed: int = 0,
    progress: bool = True,
) -> tuple[list[dict], dict]:
    """Run `episodes` episodes; returns (per-episode records, SPEC summary)."""
    if episodes < 1:
        raise ValueError(f"episodes={episodes} is invalid: expected >= 1")
    num_envs = max(1, min(num_envs, episodes))
    per_env = math.ceil(episodes / num_envs)
    env = BatchedPursuit(config, num_envs)
    obs, _ = env.reset(seed=seed)
    # Policies' own randomness is independent of the start-position streams.
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2**31,)))
    p_return = np.zeros((num_envs, config.n_pursuers))
    e_return = np.zeros((num_envs, config.n_evaders))
    records: dict[tuple[int, int], dict] = {}
    bar = tqdm(total=num_envs * per_env, desc="episodes", unit="ep", disable=not progress)
    while len(records) < num_envs * per_env:
        r = env.step(pursuer_policy(obs, rng), evader_policy(obs, rng))
        p_return += r.pursuer_reward
        e_return += r.evader_reward
        info = r.info
        for b in np.flatnonzero(info["done"]):
            e = int(info["episode"][b])
            if e < per_env:
                records[(e, int(b))] = {
                    "env": int(b),
                    "episode": e,
                    "length": int(info["t"][b]),
                    "outcome": OUTCOME_NAMES[info["outcome"][b]],
                    "success": bool(info["success"][b]),
                    "steps": int(info["episode_steps"][b]),
                    "evader_exit": bool(info["evader_exit"][b]),
                    "pursuer_mean_reward": float(p_return[b].mean()),
                    "evader_mean_reward": float(e_return[b].mean()),
                }
                bar.update(1)
        p_return[info["done"]] = 0.0
        e_return[info["done"]] = 0.0
        obs = r.obs
    bar.close()
    kept = [records[k] for k in sorted(records)][:episodes]
    summary = summarize(
        [x["success"] for x in kept], [x["steps"] for x in kept], [x["evader_exit"] for x in kept]
    )
    return kept, summary
