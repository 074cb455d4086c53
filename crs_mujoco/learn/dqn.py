"""CRS-DQN: masked DQNs for many independent runs, as one `Learner` per side.

Every run (a configuration and a seed) has one Q-network per side (the paper's θA for
the pursuers and θT for the evaders, shared by all agents of the side; with
`share_network=False` each agent has its own). The networks of all runs are members of
one `EnsembleMLP` whose forward pass is a batched matmul, so that one update step
updates every run. Nothing couples two members: each has its own weights, replay
buffer, random stream, Adam moments and step counters, and the loss is the sum of the
members' own losses, so each member follows exactly the algorithm it would follow
alone (up to the floating-point order of the batched matmul).

`DQNLearner` is the side of K runs that the trainer sees (`learn.protocol.Learner`):
it maps runs and agents onto members, explores ε-greedily, stores transitions and
starts updating after `learning_starts` env steps. `SideLearner` holds the tensors.

One update, for every active member (the paper's eqs. 15-17 and 23-25):
  sample      a batch of (s, a, r, s', allowed', terminal) from the member's buffer
  target      y = r + γ (1 - terminal) max_{a' allowed in s'} Q_target(s', a')
              (Double DQN: the online net picks a', the target net scores it)
  loss        mean over the batch of (Q(s, a) - y)^2 (MSE; Huber as an option)
  step        Adam on the member's weights
  sync        Q_target <- Q every `target_sync` updates of the member
"""

from __future__ import annotations

import numpy as np
import torch

from crs_mujoco.game.moves import HOVER
from crs_mujoco.learn.adam import MemberAdam
from crs_mujoco.learn.config import DQNConfig
from crs_mujoco.learn.ensemble import EnsembleMLP, masked_argmax, masked_max
from crs_mujoco.learn.policies import exploration_draws
from crs_mujoco.learn.protocol import Transitions
from crs_mujoco.learn.replay import ReplayBuffer

SUBSET_BELOW = 0.5
"""An update computes only its active members when fewer than this fraction are active
(runs done with their phase wait for the slowest). Measured at 220 members on 2 CPU
threads: 10% active 13 ms alone against 22 ms for all members, 30% 20 against 23, 50%
and more no gain (gathering the weights costs what the idle members would); at 100
members on one thread (how the full-protocol sweeps run: two one-thread shards),
medians of 40 updates, two runs: 50% active 8.6-9.3 ms alone against 12.4-13.1 for
all, 75% 9.2-10.6 against 11.2-11.6, all active the same. The two paths agree to
rounding (tests/test_dqn.py)."""


class SideLearner:
    """The Q-networks, target networks, replay buffers and optimiser of one side, all runs."""

    def __init__(
        self,
        config: DQNConfig,
        seeds: list[int],
        obs_dim: int,
        n_moves: int,
        device: torch.device,
        obs_dims: list[int] | None = None,
    ) -> None:
        """`obs_dims`: each member's own observation width, where narrower than `obs_dim`
        (its observations come zero-padded to `obs_dim`; see `EnsembleMLP`)."""
        self.config = config
        self.device = device
        self.n_moves = n_moves
        hidden = config.hidden
        self.online = EnsembleMLP(seeds, obs_dim, n_moves, hidden, obs_dims).to(device)
        self.target = EnsembleMLP(seeds, obs_dim, n_moves, hidden, obs_dims).to(device)
        self.target.load_state_dict(self.online.state_dict())
        self.target.requires_grad_(False)
        self.optim = MemberAdam(list(self.online.parameters()), config.lr, config.adam_eps)
        self.buffer = ReplayBuffer(len(seeds), config.buffer_size, obs_dim, n_moves, device)
        self.updates = np.zeros(len(seeds), dtype=np.int64)

    @torch.no_grad()
    def greedy(
        self, obs: torch.Tensor, allowed: torch.Tensor, members: slice | None = None
    ) -> torch.Tensor:
        """obs: (M, N, D); allowed: (M, N, A) bool. Returns (M, N) best allowed moves.

        With `members`, the rows are those members' only."""
        return masked_argmax(self.online(obs, members), allowed)

    def update(self, active: np.ndarray, uniforms: np.ndarray) -> torch.Tensor:
        """One update of every active member. uniforms: (M, batch) for sampling.

        Returns the (M,) per-member losses (0 for inactive members). Where fewer than
        SUBSET_BELOW of the members are active, only the active ones are computed; the
        numbers are the same either way.
        """
        cfg = self.config
        M = len(active)
        subset = None
        if active.sum() < SUBSET_BELOW * M:
            subset = np.flatnonzero(active)
        members = None if subset is None else torch.as_tensor(subset, device=self.device)
        # sample
        obs, action, reward, next_obs, next_allowed, terminal = self.buffer.sample(uniforms, subset)
        # target (eqs. 16 / 24): bootstrap over the next state's allowed moves only
        with torch.no_grad():
            q_next = self.target(next_obs, members)
            if cfg.double:
                choice = masked_argmax(self.online(next_obs, members), next_allowed)
                best = q_next.gather(-1, choice[..., None])[..., 0]
            else:
                best = masked_max(q_next, next_allowed)
            # a real transition allows hover at least; a row allowing nothing is an
            # empty slot (of a member not yet updating, or never: a padding agent)
            best = torch.where(next_allowed.any(-1), best, 0.0)
            y = reward + cfg.gamma * (1.0 - terminal) * best
        # loss (eqs. 17 / 25), per member
        q = self.online(obs, members).gather(-1, action[..., None])[..., 0]
        if cfg.loss == "mse":
            per_member = ((q - y) ** 2).mean(-1)
        else:
            per_member = torch.nn.functional.smooth_l1_loss(q, y, reduction="none").mean(-1)
        on = torch.as_tensor(active, device=self.device)
        if members is not None:  # back to (M,): the inactive members' losses are 0
            per_member = torch.zeros(M, device=self.device).index_put((members,), per_member)
        total = torch.where(on, per_member, 0.0).sum()
        # step
        for p in self.online.parameters():
            p.grad = None
        total.backward()
        self.optim.step(on)
        # sync
        self.updates += active
        due = active & (self.updates % cfg.target_sync == 0)
        if due.any():
            self.sync(due)
        return torch.where(on, per_member.detach(), 0.0)

    @torch.no_grad()
    def sync(self, members: np.ndarray) -> None:
        idx = torch.as_tensor(np.flatnonzero(members), device=self.device)
        for src, dst in zip(self.online.parameters(), self.target.parameters()):
            dst[idx] = src[idx]


class DQNLearner:
    """One side of K runs learning with (CRS-)DQN: a `learn.protocol.Learner`.

    Runs of several team sizes may share it: a member has room for the largest team's
    observation (`obs_dim`), and a run with a narrower one is fed its observations
    zero-padded (see `EnsembleMLP`); with `share_network=False` each run has `n_agents`
    (the largest team) members, of which its own team's first ones are used.
    """

    def __init__(
        self,
        config: DQNConfig,
        inits: list[int],
        obs_dims: list[int],
        agents: list[int],
        n_moves: int,
        device: torch.device,
    ) -> None:
        """inits: each run's network-init seed; obs_dims / agents: each run's observation
        width and number of agents of this side."""
        self.config = config
        self.device = device
        self.n_moves = n_moves
        self.agents = np.asarray(agents)
        """Each run's agents of this side."""
        self.n_agents = int(self.agents.max())
        self.obs_dim = max(obs_dims)
        self.shared = config.share_network
        if self.shared:
            members, widths = inits, list(obs_dims)
        else:
            members = [s * 131 + j for s in inits for j in range(self.n_agents)]
            widths = [d for d in obs_dims for _ in range(self.n_agents)]
        self.q = SideLearner(
            config,
            members,
            self.obs_dim,
            n_moves,
            device,
            None if min(widths) == self.obs_dim else widths,
        )

    # -- acting ---------------------------------------------------------------------------
    def exploration(self, episode: np.ndarray) -> np.ndarray:
        return self.config.epsilon(episode)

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

    def greedy(self, vec: np.ndarray, allowed: np.ndarray, runs: slice) -> np.ndarray:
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
        q = self.q.greedy(t.to(self.device), ok.to(self.device), self._member_rows(runs))
        return q.reshape(K, -1)[:, :N].cpu().numpy()

    def act(self, obs, allowed, runs, active, rngs, explore) -> np.ndarray:
        """ε-greedy over the allowed moves: each active run draws from its own stream
        (`policies.exploration_draws`), as it would alone; idle runs hover."""
        explore_u, random_moves = exploration_draws(allowed, active, rngs)
        q_moves = self.greedy(obs, allowed, runs)
        explored = explore_u < explore[:, None]
        return np.where(active[:, None], np.where(explored, random_moves, q_moves), HOVER)

    # -- learning -------------------------------------------------------------------------
    def observe(self, runs: slice, batch: Transitions) -> None:
        if not batch.moved.any():
            return
        k, i = np.nonzero(batch.moved)
        first = runs.start
        member = k + first if self.shared else (k + first) * self.n_agents + i
        self.q.buffer.add(
            member,
            self._padded(batch.obs[k, i]),
            batch.action[k, i],
            batch.reward[k, i],
            self._padded(batch.next_obs[k, i]),
            batch.next_allowed[k, i],
            batch.terminal[k, i],
        )

    def update(self, active, env_steps, rngs) -> np.ndarray:
        """One update of the active runs past `learning_starts` whose buffers hold a batch."""
        ready = active & (env_steps >= self.config.learning_starts)
        if not ready.any():
            return np.full(len(active), np.nan)
        learner = self.q
        batch = self.config.batch_size
        K = len(ready)
        per = 1 if self.shared else self.n_agents
        on = np.repeat(ready, per) & (learner.buffer.size >= batch)
        u = np.zeros((K, batch * per))
        for k in np.flatnonzero(ready):  # only the runs that update draw, as alone
            n = batch * (1 if self.shared else self.agents[k])  # a run's own agents only
            u[k, :n] = rngs[k].random(n)
        u = u.reshape(-1, batch)
        if not on.any():
            return np.full(K, np.nan)
        loss = learner.update(on, u).cpu().numpy().reshape(K, per)
        loss = loss[:, 0] if self.shared else loss.sum(-1) / self.agents
        if not np.isfinite(loss).all():
            bad = np.flatnonzero(~np.isfinite(loss))
            raise FloatingPointError(f"loss is not finite for run(s) {bad.tolist()}")
        return np.where(on.reshape(K, per).any(-1), loss, np.nan)

    # -- state ----------------------------------------------------------------------------
    BUFFER_KEYS = ("obs", "action", "reward", "next_obs", "next_allowed", "terminal", "ptr", "size")

    def state_dict(self) -> dict:
        q = self.q
        return {
            "online": q.online.state_dict(),
            "target": q.target.state_dict(),
            "optim": q.optim.state_dict(),
            "updates": q.updates.copy(),
            "buffer": {k: getattr(q.buffer, k) for k in self.BUFFER_KEYS},
        }

    def load_state_dict(self, state: dict) -> None:
        q = self.q
        self.load_policy_state(state["online"])
        try:
            q.target.load_state_dict(state["target"])
        except RuntimeError as err:
            raise ValueError(f"target networks do not fit this configuration: {err}") from None
        q.optim.load_state_dict(state["optim"])
        q.updates = state["updates"].copy()
        for key, value in state["buffer"].items():
            if isinstance(value, np.ndarray):
                setattr(q.buffer, key, value.copy())
            else:
                setattr(q.buffer, key, value.to(self.device).clone())

    def policy_state(self) -> dict:
        return self.q.online.state_dict()

    def load_policy_state(self, state: dict) -> None:
        try:
            self.q.online.load_state_dict(state)
        except RuntimeError as err:
            raise ValueError(f"networks do not fit this configuration: {err}") from None
