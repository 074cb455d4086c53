"""Play fixed policies on `BatchedPursuit` and collect per-episode records.

Episodes are chosen by index, not by completion time: env b contributes its episodes
0 .. k-1 with k = ceil(episodes / num_envs), and the first `episodes` of them in
(episode, env) order are kept, so short episodes are not over-represented.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.core import Observation
from crs_mujoco.game.metrics import LINK_COLUMNS, episode_record, link_counts, summarize
from crs_mujoco.game.sides import SIDES
from crs_mujoco.sim.batched import BatchedPursuit

Policy = Callable[[Observation, np.random.Generator], np.ndarray]
FIXED_POLICIES = ("rule", "random")


def fixed_policy(name: str, side: str) -> Policy:
    """A fixed policy for `side` ('pursuer' or 'evader'): 'rule' or 'random'."""
    if name not in FIXED_POLICIES:
        raise ValueError(f"unknown {side} policy {name!r}; expected one of {FIXED_POLICIES}")
    spec = SIDES[side]
    if name == "rule":
        return lambda obs, rng: spec.rule_moves(obs)
    return lambda obs, rng: spec.random_moves(obs, rng)


def envs_used(num_envs: int, episodes: int) -> int:
    """The envs `play` steps together: no more than the episodes asked for."""
    if num_envs < 1:
        raise ValueError(f"num_envs={num_envs} is invalid: expected >= 1")
    return min(num_envs, episodes)


def play(
    config: EnvConfig,
    pursuer_policy: Policy,
    evader_policy: Policy,
    episodes: int,
    num_envs: int = 64,
    seed: int = 0,
    progress: bool = True,
) -> tuple[list[dict], dict]:
    """Run `episodes` episodes; returns (per-episode records, summary of the metrics of docs/rules.md)."""
    if episodes < 1:
        raise ValueError(f"episodes={episodes} is invalid: expected >= 1")
    num_envs = envs_used(num_envs, episodes)
    per_env = math.ceil(episodes / num_envs)
    env = BatchedPursuit(config, num_envs)
    obs, _ = env.reset(seed=seed)
    # Policies' own randomness is independent of the start-position streams.
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2**31,)))
    p_return = np.zeros((num_envs, config.n_pursuers))
    e_return = np.zeros((num_envs, config.n_evaders))
    links = np.zeros((num_envs, len(LINK_COLUMNS)))
    records: dict[tuple[int, int], dict] = {}
    bar = tqdm(total=num_envs * per_env, desc="episodes", unit="ep", disable=not progress)
    while len(records) < num_envs * per_env:
        r = env.step(pursuer_policy(obs, rng), evader_policy(obs, rng))
        p_return += r.pursuer_reward
        e_return += r.evader_reward
        info = r.info
        links += link_counts(obs.perception, info["pursuer_moved"], info["evader_moved"])
        for b in np.flatnonzero(info["done"]):
            e = int(info["episode"][b])
            if e < per_env:
                records[(e, int(b))] = {
                    "env": int(b),
                    "episode": e,
                    **episode_record(info, b, p_return[b], e_return[b], links[b]),
                }
                bar.update(1)
        p_return[info["done"]] = 0.0
        e_return[info["done"]] = 0.0
        links[info["done"]] = 0.0
        obs = r.obs
    bar.close()
    kept = [records[k] for k in sorted(records)][:episodes]
    summary = summarize(
        [x["success"] for x in kept], [x["steps"] for x in kept], [x["evader_exit"] for x in kept]
    )
    return kept, summary


def rollout(
    config: EnvConfig,
    pursuer_policy: str,
    evader_policy: str,
    episodes: int,
    num_envs: int,
    seed: int,
    out: Path | None,
    provenance: dict,
    progress: bool = True,
) -> tuple[list[dict], dict]:
    """`crs-mujoco rollout`: `play` the named fixed policies ('rule' or 'random') of each
    side and, with `out`, write `config.json`, `episodes.csv` and `summary.json` there,
    holding the folder (`lock.hold`) from the first look at it to the last file.

    Bad options are a ValueError naming the option before anything is played or written;
    so is a folder another command made, or one holding other results."""
    from crs_mujoco.experiments.lock import hold
    from crs_mujoco.files import (
        refuse_foreign_folder,
        refuse_other_results,
        remove_stale_temporaries,
        write_csv,
        write_json,
    )

    if episodes < 1:
        raise ValueError(f"--episodes={episodes} must be >= 1")
    if num_envs < 1:
        raise ValueError(f"--num-envs={num_envs} must be >= 1")
    if seed < 0:
        raise ValueError(f"--seed={seed} is invalid: expected an integer >= 0")
    policies = fixed_policy(pursuer_policy, "pursuer"), fixed_policy(evader_policy, "evader")
    if out is None:
        return play(config, *policies, episodes, num_envs, seed, progress=progress)
    out = Path(out)
    identity = {
        "config": config.to_dict(),
        "seed": seed,
        "pursuer_policy": pursuer_policy,
        "evader_policy": evader_policy,
        "episodes": episodes,
        "num_envs": envs_used(num_envs, episodes),
    }

    def check() -> None:
        refuse_foreign_folder(out, "rollout")
        refuse_other_results(out, "rollout", identity)

    with hold(out, "rollout", check=check):
        remove_stale_temporaries(out)
        records, summary = play(config, *policies, episodes, num_envs, seed, progress=progress)
        write_json(out / "config.json", {**identity, **provenance})
        write_csv(out / "episodes.csv", records)
        write_json(out / "summary.json", summary)
    return records, summary
