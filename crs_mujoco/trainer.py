"""CRS-DQN training and evaluation of many independent runs in lockstep.

A run is one configuration and one seed. A `Trainer` advances K runs together: the
runs of each team size are the envs of one `BatchedPursuit`, and the Q-networks of all
runs are `dqn.EnsembleMLP` members, so one env step per team size and one update step
serve every run. Each
run has its own random streams (start positions, exploration, replay sampling), so a
run trained in a batch makes the same draws as the run trained alone; see README
("Many runs at once") for what is and is not bitwise identical.

The protocol (the paper's section 5.1, every number a knob of `RunConfig`):
`train_episodes` training episodes with ε-greedy exploration, then `test_episodes`
test episodes with ε = 0 and no learning, on a separate start-position stream
(`test_seed`) that is the same for every policy evaluated on that seed.

One lockstep, for every run still in its phase:
  act     each side: learned (ε-greedy over the allowed moves) or fixed (rule/random)
  step    the batched env; finished episodes restart by themselves
  store   every learning side's transitions of the agents that moved
  learn   one batch update per side for runs past `learning_starts`
  record  finished episodes (returns, length, outcome, SPEC metrics)
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from crs_mujoco import core
from crs_mujoco.batched import BatchedPursuit
from crs_mujoco.config import EnvConfig
from crs_mujoco.dqn import DQNConfig, SideLearner
from crs_mujoco.metrics import summarize
from crs_mujoco.moves import EVADER_MOVES, HOVER, N_EVADER_MOVES, N_PURSUER_MOVES, PURSUER_MOVES
from crs_mujoco.policies import greedy
from crs_mujoco.rules import SHAPE_FIELDS

POLICIES = ("crs-dqn", "dqn", "rule", "random")
"""'crs-dqn': learned, masked; 'dqn': learned over all moves (mask 'none'); 'rule': the
greedy rule; 'random': uniform over the allowed moves."""
LEARNED = ("crs-dqn", "dqn")
SIDES = ("pursuer", "evader")
TEST_SEED_OFFSET = 1_000_003
"""Test episodes of seed s are episodes 0.. of the env seed s + TEST_SEED_OFFSET."""


AUTO_THREADS_MIN_RUNS = 8
"""With torch_threads=0, batches of at least this many runs use every core. Measured on
the quiet 2-core machine, walled arena, 2 threads against 1: K = 8 and 16 train 9-39%
faster, K = 20-58 (the sweep's chunks) 13-28%, K = 220 48%; a single run is within
noise (+-10%). On a machine loaded by other jobs set torch_threads=1."""


def auto_threads(requested: int, runs: int) -> int:
    """torch CPU threads for a trainer of `runs` runs (`requested` 0 means auto)."""
    if requested:
        return requested
    return (os.cpu_count() or 1) if runs >= AUTO_THREADS_MIN_RUNS else 1


def test_seed(seed: int) -> int:
    """The start-position seed of a run's test episodes."""
    return int(seed) + TEST_SEED_OFFSET


@dataclass(frozen=True)
class RunConfig:
    """Everything a training run needs; written to `config.json` of its folder."""

    env: EnvConfig = field(default_factory=EnvConfig)
    """The game."""
    dqn: DQNConfig = field(default_factory=DQNConfig)
    """The learner."""
    pursuer_policy: str = "crs-dqn"
    """Pursuers' policy: 'crs-dqn', 'dqn', 'rule' or 'random'."""
    evader_policy: str = "crs-dqn"
    """Evaders' policy: 'crs-dqn', 'dqn', 'rule' or 'random'."""
    frozen: tuple[str, ...] = ()
    """Learned sides that act greedily and never update ('pursuer', 'evader')."""
    train_episodes: int = 1000
    """Training episodes per run (paper: 1000)."""
    test_episodes: int = 500
    """Test episodes per run, ε = 0 (paper: 500)."""
    seeds: tuple[int, ...] = (0,)
    """One run per seed, all trained together."""
    device: str = "auto"
    """'auto' (CUDA when torch sees it, else CPU), 'cpu' or 'cuda'."""
    checkpoint_every: int = 100
    """Training episodes (of the slowest run) between checkpoints."""
    torch_threads: int = 0
    """CPU threads for torch; 0 = auto: 1 below AUTO_THREADS_MIN_RUNS runs (small matmuls
    are fastest on one thread), all cores from there on."""

    def __post_init__(self) -> None:
        for name in ("seeds", "frozen"):
            value = getattr(self, name)
            if isinstance(value, list):
                object.__setattr__(self, name, tuple(value))
        for side in SIDES:
            policy = getattr(self, f"{side}_policy")
            if policy not in POLICIES:
                raise ValueError(
                    f"RunConfig.{side}_policy={policy!r} is invalid: expected one of {POLICIES}"
                )
        for side in self.frozen:
            if side not in SIDES:
                raise ValueError(f"RunConfig.frozen has {side!r}: expected sides among {SIDES}")
        for name, least in (
            ("train_episodes", 0),
            ("test_episodes", 0),
            ("checkpoint_every", 1),
            ("torch_threads", 0),
        ):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < least:
                raise ValueError(
                    f"RunConfig.{name}={value!r} is invalid: expected an integer >= {least}"
                )
        if not self.seeds or not all(
            isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in self.seeds
        ):
            raise ValueError(
                f"RunConfig.seeds={self.seeds!r} is invalid: expected non-negative integers"
            )
        if len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"RunConfig.seeds={self.seeds!r} is invalid: seeds repeat")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(
                f"RunConfig.device={self.device!r} is invalid: expected 'auto', 'cpu' or 'cuda'"
            )

    @property
    def game(self) -> EnvConfig:
        """The env config the runs play: a 'dqn' side plays without a mask."""
        cfg = self.env
        if self.pursuer_policy == "dqn":
            cfg = dataclasses.replace(cfg, pursuer_mask="none")
        if self.evader_policy == "dqn":
            cfg = dataclasses.replace(cfg, evader_mask="none")
        return cfg

    def learns(self, side: str) -> bool:
        return getattr(self, f"{side}_policy") in LEARNED and side not in self.frozen

    def torch_device(self) -> torch.device:
        if self.device == "auto":
            return torch.device("cuda" if torch.cuda.is_available() else "cpu")
        if self.device == "cuda" and not torch.cuda.is_available():
            raise ValueError("RunConfig.device='cuda' but torch sees no CUDA device")
        return torch.device(self.device)

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["env"] = self.env.to_dict()
        out["dqn"]["hidden"] = list(self.dqn.hidden)
        out["seeds"] = list(self.seeds)
        out["frozen"] = list(self.frozen)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunConfig:
        data = dict(data)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"RunConfig: unknown field(s) {unknown}; known: {sorted(known)}")
        if "env" in data:
            data["env"] = EnvConfig.from_dict(data["env"])
        if "dqn" in data:
            dq = dict(data["dqn"])
            known_dqn = {f.name for f in dataclasses.fields(DQNConfig)}
            bad = sorted(set(dq) - known_dqn)
            if bad:
                raise ValueError(f"DQNConfig: unknown field(s) {bad}; known: {sorted(known_dqn)}")
            data["dqn"] = DQNConfig(**dq)
        return cls(**data)


def _run_streams(seed: int) -> tuple[np.random.Generator, int]:
    """A run's exploration / replay stream and its network-init seed, from its seed."""
    seq = np.random.SeedSequence(int(seed), spawn_key=(7,))
    init_seed = int(seq.generate_state(1, np.uint32)[0])
    return np.random.default_rng(seq), init_seed


class Side:
    """How one side of every run chooses its moves (and learns, if it does).

    `games` is each run's game. Runs of several team sizes share one ensemble: a member
    has room for the largest team's observation (`obs_dim`), and a run with a
    narrower one is fed its observations zero-padded (see `dqn.EnsembleMLP`); with
    `share_network=False` each run has `n_agents` (the largest team) members, of
    which its own team's first ones are used.
    """

    def __init__(
        self,
        run: RunConfig,
        side: str,
        inits: list[int],
        device: torch.device,
        games: Sequence[EnvConfig],
    ) -> None:
        self.side = side
        self.policy = getattr(run, f"{side}_policy")
        self.learning = run.learns(side)
        self.table = PURSUER_MOVES if side == "pursuer" else EVADER_MOVES
        self.n_moves = N_PURSUER_MOVES if side == "pursuer" else N_EVADER_MOVES
        agents = [g.n_pursuers if side == "pursuer" else g.n_evaders for g in games]
        dims = [g.pursuer_obs_dim if side == "pursuer" else g.evader_obs_dim for g in games]
        self.agents = np.array(agents)
        """Each run's agents of this side."""
        self.n_agents = max(agents)
        self.obs_dim = max(dims)
        self.shared = run.dqn.share_network
        self.learner = None
        if self.policy in LEARNED:
            if self.shared:
                members, widths = inits, dims
            else:
                members = [s * 131 + j for s in inits for j in range(self.n_agents)]
                widths = [d for d in dims for _ in range(self.n_agents)]
            self.learner = SideLearner(
                run.dqn,
                members,
                self.obs_dim,
                self.n_moves,
                device,
                None if min(widths) == self.obs_dim else widths,
            )
        self.device = device

    def _obs(self, obs: core.Observation) -> tuple[np.ndarray, np.ndarray]:
        if self.side == "pursuer":
            return obs.pursuer, obs.pursuer_mask.astype(bool)
        return obs.evader, obs.evader_mask.astype(bool)

    def _padded(self, vec: np.ndarray) -> np.ndarray:
        """Observation vectors (..., D) as float32 (..., obs_dim), zero-padded."""
        if vec.shape[-1] == self.obs_dim:
            return vec.astype(np.float32)
        out = np.zeros((*vec.shape[:-1], self.obs_dim), dtype=np.float32)
        out[..., : vec.shape[-1]] = vec
        return out

    def _member_rows(self, runs: slice) -> slice:
        per = 1 if self.shared else self.n_agents
        return slice(runs.start * per, runs.stop * per)

    def _greedy(self, vec: np.ndarray, allowed: np.ndarray, runs: slice) -> np.ndarray:
        """Greedy moves (K, N) of the runs `runs` from their (K, N, D) observations."""
        K, N = allowed.shape[:2]
        x = self._padded(vec)
        if self.shared:  # a member per run, its agents as rows
            t, ok = torch.as_tensor(x), torch.as_tensor(allowed)
        else:  # a member per agent: (K * n_agents, 1, ...), a smaller team padded
            if N < self.n_agents:
                x = np.concatenate([x, np.zeros((K, self.n_agents - N, self.obs_dim), x.dtype)], 1)
                allowed = np.concatenate(
                    [allowed, np.ones((K, self.n_agents - N, self.n_moves), bool)], 1
                )
            t = torch.as_tensor(x).reshape(K * self.n_agents, 1, self.obs_dim)
            ok = torch.as_tensor(allowed).reshape(K * self.n_agents, 1, self.n_moves)
        q = self.learner.greedy(t.to(self.device), ok.to(self.device), self._member_rows(runs))
        return q.reshape(K, -1)[:, :N].cpu().numpy()

    def act(
        self,
        obs: core.Observation,
        eps: np.ndarray,
        rngs: list[np.random.Generator],
        active: np.ndarray,
        runs: slice | None = None,
    ) -> np.ndarray:
        """Moves (K, N) for the K runs `runs` (default: all) of `obs`; eps: (K,) per run.

        Only the runs in `active` ((K,) bool) draw from their streams (`rngs`, one per
        run of `runs`), as each would alone; the others (idle until the slowest run
        ends its phase) hover.
        """
        vec, allowed = self._obs(obs)
        if self.policy == "rule":
            aim = obs.pursuer_aim if self.side == "pursuer" else obs.evader_aim
            return greedy(aim, allowed, self.table, flee=self.side == "evader")
        K, N = allowed.shape[:2]
        # per agent, from each active run's own stream: one explore draw, then move weights
        u = np.zeros((K, N * (1 + self.n_moves)))
        for k in np.flatnonzero(active):
            u[k] = rngs[k].random(N * (1 + self.n_moves))
        explore_u = u[:, :N]
        weights = u[:, N:].reshape(K, N, self.n_moves)
        random_moves = (weights * allowed).argmax(-1)  # uniform over the allowed moves
        if self.policy == "random":
            return np.where(active[:, None], random_moves, HOVER)
        q_moves = self._greedy(vec, allowed, slice(0, K) if runs is None else runs)
        explore = explore_u < eps[:, None]
        return np.where(active[:, None], np.where(explore, random_moves, q_moves), HOVER)

    def store(self, runs: np.ndarray, obs, actions, result, final_obs, first: int = 0) -> None:
        """Transitions of the agents that moved, for the runs in `runs` ((K,) bool), the
        runs first .. first + K - 1 of the trainer."""
        info = result.info
        moved = info[f"{self.side}_moved"] & runs[:, None]
        if not moved.any():
            return
        vec, _ = self._obs(obs)
        next_vec, next_allowed = self._obs(final_obs)
        reward = result.pursuer_reward if self.side == "pursuer" else result.evader_reward
        # an agent's transition is terminal when it left play or the episode terminated;
        # truncation bootstraps
        terminal = info[f"{self.side}_left"] | result.terminated[:, None]
        k, i = np.nonzero(moved)
        member = k + first if self.shared else (k + first) * self.n_agents + i
        self.learner.buffer.add(
            member,
            self._padded(vec[k, i]),
            actions[k, i],
            reward[k, i],
            self._padded(next_vec[k, i]),
            next_allowed[k, i],
            terminal[k, i],
        )

    def learn(self, active_runs: np.ndarray, rngs: list[np.random.Generator]) -> np.ndarray:
        """One update for the active runs; returns per-run losses (nan where inactive)."""
        learner = self.learner
        batch = learner.config.batch_size
        K = len(active_runs)
        per = 1 if self.shared else self.n_agents
        active = np.repeat(active_runs, per) & (learner.buffer.size >= batch)
        u = np.zeros((K, batch * per))
        for k in np.flatnonzero(active_runs):  # only the runs that update draw, as alone
            n = batch * (1 if self.shared else self.agents[k])  # a run's own agents only
            u[k, :n] = rngs[k].random(n)
        u = u.reshape(-1, batch)
        if not active.any():
            return np.full(K, np.nan)
        loss = learner.update(active, u).cpu().numpy().reshape(K, per)
        loss = loss[:, 0] if self.shared else loss.sum(-1) / self.agents
        if not np.isfinite(loss).all():
            bad = np.flatnonzero(~np.isfinite(loss))
            raise FloatingPointError(f"{self.side} loss is not finite for run(s) {bad.tolist()}")
        return np.where(active.reshape(K, per).any(-1), loss, np.nan)


def _episode_record(
    run: int,
    cell: int,
    seed: int,
    phase: str,
    index: int,
    info: dict,
    b: int,
    p_return: np.ndarray,
    e_return: np.ndarray,
    eps: float,
) -> dict:
    return {
        "run": run,
        "cell": cell,
        "seed": seed,
        "phase": phase,
        "episode": index,
        "length": int(info["t"][b]),
        "outcome": core.OUTCOME_NAMES[info["outcome"][b]],
        "success": bool(info["success"][b]),
        "steps": int(info["episode_steps"][b]),
        "evader_exit": bool(info["evader_exit"][b]),
        "pursuer_mean_reward": float(p_return[b].mean()),
        "evader_mean_reward": float(e_return[b].mean()),
        "epsilon": float(eps),
    }


COMMON_FIELDS = (
    "dqn",
    "pursuer_policy",
    "evader_policy",
    "frozen",
    "train_episodes",
    "test_episodes",
    "device",
    "checkpoint_every",
    "torch_threads",
)
"""RunConfig fields that every cell of one Trainer shares (cells differ in env and seeds)."""

TEAM_FIELDS = ("n_pursuers", "n_evaders")
"""Shape fields in which the cells of one Trainer may differ: each team size plays in a
`BatchedPursuit` of its own, and all share the learners (see `Side`)."""


class Trainer:
    """Runs trained and tested in lockstep: every seed of every cell. See the module docstring.

    `run` is one RunConfig (its seeds are the runs) or a sequence of them ("cells":
    configurations x seeds), which must agree on COMMON_FIELDS and whose envs must
    share the shape fields of `rules.SHAPE_FIELDS` other than the team sizes
    (TEAM_FIELDS). Runs of one team size are one group, stepped by one `BatchedPursuit`;
    `members` lists the runs group by group (the cells' order within a group), and
    every group's runs update together in one ensemble step per lockstep.
    """

    def __init__(self, run: RunConfig | Sequence[RunConfig]) -> None:
        self.cells = [run] if isinstance(run, RunConfig) else list(run)
        if not self.cells:
            raise ValueError("Trainer needs at least one RunConfig")
        for c, cell in enumerate(self.cells):
            for name in COMMON_FIELDS:
                if getattr(cell, name) != getattr(self.cells[0], name):
                    raise ValueError(
                        f"cells of one Trainer must share {name}: cell 0 has "
                        f"{getattr(self.cells[0], name)!r}, cell {c} has {getattr(cell, name)!r}"
                    )
        run = self.run = self.cells[0]
        shape_of = [tuple(getattr(cell.game, f) for f in SHAPE_FIELDS) for cell in self.cells]
        for c, cell in enumerate(self.cells):
            for name in SHAPE_FIELDS:
                if name not in TEAM_FIELDS and getattr(cell.game, name) != getattr(run.game, name):
                    raise ValueError(
                        f"cells of one Trainer must share env.{name}: cell 0 has "
                        f"{getattr(run.game, name)!r}, cell {c} has {getattr(cell.game, name)!r}"
                    )
        self.members: list[tuple[int, int]] = []
        """(cell index, seed) of each run, group by group: the trainer's run order."""
        self.groups: list[slice] = []
        """The runs of each team size, as slices of the run order."""
        for shape in dict.fromkeys(shape_of):  # in order of first appearance
            start = len(self.members)
            self.members += [
                (c, s)
                for c, cell in enumerate(self.cells)
                if shape_of[c] == shape
                for s in cell.seeds
            ]
            self.groups.append(slice(start, len(self.members)))
        self.games = [self.cells[c].game for c, _ in self.members]
        self.device = run.torch_device()
        if self.device.type == "cpu":
            torch.set_num_threads(auto_threads(run.torch_threads, len(self.members)))
        seeds = [s for _, s in self.members]
        streams = [_run_streams(s) for s in seeds]
        self.rngs = [rng for rng, _ in streams]
        inits = [init for _, init in streams]
        self.sides = {
            "pursuer": Side(run, "pursuer", inits, self.device, self.games),
            "evader": Side(run, "evader", [i + 1 for i in inits], self.device, self.games),
        }
        self.K = len(seeds)
        self.records: list[dict] = []
        self.losses: list[dict] = []
        self.phase = "train"
        self.envs: list[BatchedPursuit] | None = None
        """One env per group, built at the first lockstep."""
        self.done_count = np.zeros(self.K, dtype=np.int64)
        self.env_steps = np.zeros(self.K, dtype=np.int64)
        self.p_return = [
            np.zeros((g.stop - g.start, self.games[g.start].n_pursuers)) for g in self.groups
        ]
        self.e_return = [
            np.zeros((g.stop - g.start, self.games[g.start].n_evaders)) for g in self.groups
        ]
        """Each group's running episode returns (runs, agents)."""
        self.recorder = None
        """An optional `trace.EpisodeRecorder`: sees every reset and step (its `select`
        gets (run index, episode index within the phase); `phase` says which phase).
        Only for a trainer of one team size."""

    @property
    def env(self) -> BatchedPursuit | None:
        """The env of a trainer of one team size (None before the first lockstep)."""
        if len(self.groups) > 1:
            raise ValueError(f"this trainer has {len(self.groups)} team sizes: use envs")
        return None if self.envs is None else self.envs[0]

    def _build_envs(self) -> list[BatchedPursuit]:
        return [BatchedPursuit(self.games[g], g.stop - g.start) for g in self.groups]

    # -- phases -------------------------------------------------------------------------
    def _start_phase(self, phase: str) -> None:
        self.phase = phase
        seeds = [s for _, s in self.members]
        if phase != "train":
            seeds = [test_seed(s) for s in seeds]
        if self.recorder is not None and len(self.groups) > 1:
            raise ValueError("episode logging needs a trainer of one team size")
        if self.envs is None:
            self.envs = self._build_envs()
        for g, env in zip(self.groups, self.envs):
            env.reset(seed=seeds[g])
        if self.recorder is not None:
            self.recorder.start(self.envs[0])
        self.done_count[:] = 0
        for returns in (*self.p_return, *self.e_return):
            returns[:] = 0.0

    def target(self) -> int:
        return self.run.train_episodes if self.phase == "train" else self.run.test_episodes

    def finished(self) -> bool:
        return self.phase == "done"

    def advance(self) -> bool:
        """One lockstep. Returns False once every run has finished both phases."""
        if self.phase == "done":
            return False
        if self.envs is None:
            self._start_phase("train")
        if (self.done_count >= self.target()).all():
            if self.phase == "train":
                self._start_phase("test")
                if self.run.test_episodes == 0:
                    self.phase = "done"
                    return False
            else:
                self.phase = "done"
                return False
        self._lockstep()
        return True

    def _lockstep(self) -> None:
        run = self.run
        training = self.phase == "train"
        active = self.done_count < self.target()
        learning = training and any(side.learning for side in self.sides.values())
        eps_now = run.dqn.epsilon(self.done_count) if learning else np.zeros(self.K)
        idle = np.zeros(self.K)
        eps = {
            name: eps_now if training and side.learning else idle
            for name, side in self.sides.items()
        }
        # act and step, group by group
        steps = []
        for g, env in zip(self.groups, self.envs):
            obs = env.obs
            rngs = self.rngs[g]
            actions = {
                name: side.act(obs, eps[name][g], rngs, active[g], g)
                for name, side in self.sides.items()
            }
            result = env.step(actions["pursuer"], actions["evader"])
            if self.recorder is not None:
                self.recorder.record(env, obs, actions["pursuer"], actions["evader"], result)
            steps.append((obs, actions, result))
        # store and learn
        if training:
            self.env_steps += active
            ready = active & (self.env_steps >= run.dqn.learning_starts)
            for name, side in self.sides.items():
                if side.learning:
                    for g, (obs, actions, result) in zip(self.groups, steps):
                        side.store(active[g], obs, actions[name], result, result.final_obs, g.start)
                    if ready.any():
                        loss = side.learn(ready, self.rngs)
                        if self.env_steps.max() % 100 == 0:
                            self.losses.append(
                                {
                                    "side": name,
                                    "env_step": int(self.env_steps.max()),
                                    "loss": [None if math.isnan(x) else float(x) for x in loss],
                                }
                            )
        # record
        for g, (_, _, result), p_return, e_return in zip(
            self.groups, steps, self.p_return, self.e_return
        ):
            p_return += result.pursuer_reward
            e_return += result.evader_reward
            info = result.info
            for b in np.flatnonzero(info["done"] & active[g]):
                k = g.start + b
                self.records.append(
                    _episode_record(
                        k,
                        self.members[k][0],
                        self.members[k][1],
                        self.phase,
                        int(self.done_count[k]),
                        info,
                        b,
                        p_return,
                        e_return,
                        eps_now[k],
                    )
                )
                self.done_count[k] += 1
            p_return[info["done"]] = 0.0
            e_return[info["done"]] = 0.0

    # -- results ------------------------------------------------------------------------
    def summary(self, phase: str = "test") -> dict:
        """SPEC metrics over the phase's episodes of every run (and per run)."""
        rows = [r for r in self.records if r["phase"] == phase]
        out = summarize(
            [r["success"] for r in rows],
            [r["steps"] for r in rows],
            [r["evader_exit"] for r in rows],
        )
        per_run = []
        for k, (cell, seed) in enumerate(self.members):
            mine = [r for r in rows if r["run"] == k]
            if mine:
                per_run.append(
                    {
                        "cell": cell,
                        "seed": seed,
                        **summarize(
                            [r["success"] for r in mine],
                            [r["steps"] for r in mine],
                            [r["evader_exit"] for r in mine],
                        ),
                    }
                )
        out["per_run"] = per_run
        out["phase"] = phase
        return out

    # -- checkpoints --------------------------------------------------------------------
    def state_dict(self) -> dict:
        learners = {}
        for name, side in self.sides.items():
            if side.learner is not None:
                ln = side.learner
                learners[name] = {
                    "online": ln.online.state_dict(),
                    "target": ln.target.state_dict(),
                    "optim": ln.optim.state_dict(),
                    "updates": ln.updates.copy(),
                    "buffer": {
                        k: getattr(ln.buffer, k)
                        for k in (
                            "obs",
                            "action",
                            "reward",
                            "next_obs",
                            "next_allowed",
                            "terminal",
                            "ptr",
                            "size",
                        )
                    },
                }
        return {
            "runs": [cell.to_dict() for cell in self.cells],
            "learners": learners,
            "rngs": [rng.bit_generator.state for rng in self.rngs],
            "phase": self.phase,
            "envs": None if self.envs is None else [env.snapshot() for env in self.envs],
            "done_count": self.done_count.copy(),
            "env_steps": self.env_steps.copy(),
            "p_return": [r.copy() for r in self.p_return],
            "e_return": [r.copy() for r in self.e_return],
            "records": list(self.records),
            "losses": list(self.losses),
        }

    def load_state_dict(self, state: dict) -> None:
        if "runs" not in state:
            raise ValueError("checkpoint was written by an older crs-mujoco and cannot be resumed")
        saved = [RunConfig.from_dict(d) for d in state["runs"]]
        if saved != self.cells:
            raise ValueError("checkpoint was written by a different run configuration")
        for name, side in self.sides.items():
            if side.learner is None:
                continue
            if name not in state["learners"]:
                raise ValueError(f"checkpoint has no {name} networks")
            src, ln = state["learners"][name], side.learner
            try:
                ln.online.load_state_dict(src["online"])
                ln.target.load_state_dict(src["target"])
            except RuntimeError as err:
                raise ValueError(
                    f"checkpoint's {name} networks do not fit this configuration: {err}"
                ) from None
            ln.optim.load_state_dict(src["optim"])
            ln.updates = src["updates"].copy()
            for key, value in src["buffer"].items():
                setattr(
                    ln.buffer,
                    key,
                    value.copy()
                    if isinstance(value, np.ndarray)
                    else value.to(self.device).clone(),
                )
        for rng, st in zip(self.rngs, state["rngs"]):
            rng.bit_generator.state = st
        self.phase = state["phase"]
        if "env" in state:  # written before trainers held several team sizes: one group
            env = state["env"]
            state = {
                **state,
                "envs": None if env is None else [env],
                "p_return": [state["p_return"]],
                "e_return": [state["e_return"]],
            }
        if state["envs"] is not None:
            self.envs = self._build_envs()
            for env, snap in zip(self.envs, state["envs"], strict=True):
                env.restore(snap)
        self.done_count = state["done_count"].copy()
        self.env_steps = state["env_steps"].copy()
        self.p_return = [r.copy() for r in state["p_return"]]
        self.e_return = [r.copy() for r in state["e_return"]]
        self.records = list(state["records"])
        self.losses = list(state["losses"])

    def policy_state(self) -> dict:
        """The learned networks alone (for `eval` and for fixed opponents)."""
        return {
            name: side.learner.online.state_dict()
            for name, side in self.sides.items()
            if side.learner is not None
        }
