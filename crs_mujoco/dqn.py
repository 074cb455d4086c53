"""The learner: ensembles of masked DQNs, one member per independent run.

Every run (a configuration and a seed) has one Q-network per side (the paper's θA for
the pursuers and θT for the evaders, shared by all agents of the side; with
`share_network=False` each agent has its own). The networks of all runs are stacked
into one `EnsembleMLP` whose forward pass is a batched matmul, so that one update step
updates every run. Nothing couples two members: each has its own weights, replay
buffer, random stream, Adam moments and step counters, and the loss is the sum of the
members' own losses, so each member follows exactly the algorithm it would follow
alone (up to the floating-point order of the batched matmul).

One update, for every active member (the paper's eqs. 15-17 and 23-25):
  sample      a batch of (s, a, r, s', allowed', terminal) from the member's buffer
  target      y = r + γ (1 - terminal) max_{a' allowed in s'} Q_target(s', a')
              (Double DQN: the online net picks a', the target net scores it)
  loss        mean over the batch of (Q(s, a) - y)^2 (MSE; Huber as an option)
  step        Adam on the member's weights
  sync        Q_target <- Q every `target_sync` updates of the member
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

LOSSES = ("mse", "huber")
SUBSET_BELOW = 0.25
"""An update computes only its active members when fewer than this fraction are active
(runs done with their phase wait for the slowest). Measured at 220 members on 2 CPU
threads: 10% active 13 ms alone against 22 ms for all members, 30% 20 against 23, 50%
and more no gain (gathering the weights costs what the idle members would)."""


@dataclass(frozen=True)
class DQNConfig:
    """Hyper-parameters of the learner (the paper's where it gives them)."""

    hidden: tuple[int, ...] = (64, 64)
    """Hidden layer widths of the Q-network MLP (ReLU)."""
    lr: float = 1e-4
    """Adam learning rate α (paper: 1e-4)."""
    gamma: float = 0.95
    """Discount factor γ (paper: 0.95)."""
    target_sync: int = 1000
    """Training steps between copies of the online weights into the target net (paper: 1000)."""
    batch_size: int = 64
    """Transitions per update."""
    buffer_size: int = 20_000
    """Replay capacity per run and side, in transitions."""
    learning_starts: int = 1000
    """Env steps of a run before its first update."""
    loss: str = "mse"
    """'mse' (the paper's eq. 17) or 'huber'."""
    double: bool = False
    """Double DQN: the online net chooses the bootstrap move, the target net scores it."""
    eps_start: float = 1.0
    """ε at the first training episode."""
    eps_end: float = 0.05
    """ε after the decay."""
    eps_decay_episodes: int = 500
    """Training episodes over which ε falls linearly from eps_start to eps_end."""
    share_network: bool = True
    """One network per side shared by its agents (the paper); False gives each agent its own."""
    adam_eps: float = 1e-8
    """Adam's ε (torch's default)."""

    def __post_init__(self) -> None:
        hidden = tuple(self.hidden) if isinstance(self.hidden, list) else self.hidden
        object.__setattr__(self, "hidden", hidden)
        if not all(isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in hidden):
            raise ValueError(
                f"DQNConfig.hidden={self.hidden!r} is invalid: expected positive integers"
            )
        for name in ("target_sync", "batch_size", "buffer_size", "eps_decay_episodes"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"DQNConfig.{name}={value!r} is invalid: expected an integer >= 1")
        if not isinstance(self.learning_starts, int) or self.learning_starts < 0:
            raise ValueError(
                f"DQNConfig.learning_starts={self.learning_starts!r} is invalid: expected an integer >= 0"
            )
        if not (isinstance(self.lr, (int, float)) and math.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"DQNConfig.lr={self.lr!r} is invalid: expected a finite number > 0")
        if not (isinstance(self.gamma, (int, float)) and 0 <= self.gamma <= 1):
            raise ValueError(f"DQNConfig.gamma={self.gamma!r} is invalid: expected 0 <= gamma <= 1")
        for name in ("eps_start", "eps_end"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0 <= value <= 1):
                raise ValueError(
                    f"DQNConfig.{name}={value!r} is invalid: expected 0 <= {name} <= 1"
                )
        if self.loss not in LOSSES:
            raise ValueError(f"DQNConfig.loss={self.loss!r} is invalid: expected one of {LOSSES}")
        if self.batch_size > self.buffer_size:
            raise ValueError(
                f"DQNConfig.batch_size={self.batch_size} is invalid: larger than buffer_size={self.buffer_size}"
            )

    def epsilon(self, episode: np.ndarray) -> np.ndarray:
        """ε for a run in its training episode `episode` (0-based): linear decay, then flat."""
        frac = np.clip(np.asarray(episode, dtype=np.float64) / self.eps_decay_episodes, 0.0, 1.0)
        return self.eps_start + frac * (self.eps_end - self.eps_start)


class EnsembleMLP(torch.nn.Module):
    """`members` independent MLPs evaluated together: (M, N, in) -> (M, N, out).

    Member m's initial weights are drawn from `torch.Generator().manual_seed(seeds[m])`
    as `torch.nn.Linear` draws them (uniform in ±1/sqrt(fan_in)), so a member built alone
    with the same seed starts from the same weights.

    Members may have narrower inputs than `in_dim` (`in_dims[m]`, for runs of other team
    sizes batched together): member m's first layer is drawn as for `in_dims[m]` inputs
    and padded with zero rows, and its inputs are padded with zeros. A zero row meets
    only zero inputs, so it adds exact zeros to the products, gets exact zero gradients
    and stays zero under Adam: the member computes what it computes alone.
    """

    def __init__(
        self,
        seeds: list[int],
        in_dim: int,
        out_dim: int,
        hidden: tuple[int, ...],
        in_dims: list[int] | None = None,
    ) -> None:
        super().__init__()
        in_dims = [in_dim] * len(seeds) if in_dims is None else list(in_dims)
        if len(in_dims) != len(seeds) or not all(1 <= d <= in_dim for d in in_dims):
            raise ValueError(
                f"in_dims must give {len(seeds)} input widths in 1..{in_dim}; got {in_dims}"
            )
        self.weights = torch.nn.ParameterList()
        self.biases = torch.nn.ParameterList()
        gens = [torch.Generator().manual_seed(int(s)) for s in seeds]
        sizes = [None, *hidden, out_dim]
        for layer, fan_out in enumerate(sizes[1:]):
            ws, bs = [], []
            for g, d in zip(gens, in_dims):
                fan_in = d if layer == 0 else sizes[layer]
                bound = 1.0 / math.sqrt(fan_in)
                w = (torch.rand(fan_in, fan_out, generator=g) * 2 - 1) * bound
                if layer == 0 and d < in_dim:
                    w = torch.cat([w, torch.zeros(in_dim - d, fan_out)])
                ws.append(w)
                bs.append((torch.rand(1, fan_out, generator=g) * 2 - 1) * bound)
            self.weights.append(torch.nn.Parameter(torch.stack(ws)))
            self.biases.append(torch.nn.Parameter(torch.stack(bs)))

    @property
    def members(self) -> int:
        return self.weights[0].shape[0]

    def forward(self, x: torch.Tensor, members: slice | torch.Tensor | None = None) -> torch.Tensor:
        """x: (M, N, in) for every member, or for the members `members` only (a slice,
        or an index tensor: gradients reach those members' weights alone)."""
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            if isinstance(members, torch.Tensor):
                w, b = w.index_select(0, members), b.index_select(0, members)
            elif members is not None:
                w, b = w[members], b[members]
            x = torch.baddbmm(b, x, w)
            if i < last:
                x = x.relu_()  # in place: baddbmm's backward does not need its output
        return x


def masked_argmax(q: torch.Tensor, allowed: torch.Tensor) -> torch.Tensor:
    """Best allowed move (ties: lowest index). q: (..., A) float; allowed: (..., A) bool."""
    return q.masked_fill(~allowed, -torch.inf).argmax(-1)


def masked_max(q: torch.Tensor, allowed: torch.Tensor) -> torch.Tensor:
    """Largest Q over the allowed moves. Every row allows at least one move (hover)."""
    return q.masked_fill(~allowed, -torch.inf).amax(-1)


class ReplayBuffer:
    """One ring buffer per member, stored as (M, capacity, ...) tensors."""

    def __init__(
        self, members: int, capacity: int, obs_dim: int, n_moves: int, device: torch.device
    ) -> None:
        self.capacity = capacity
        self.device = device
        self.obs = torch.zeros(members, capacity, obs_dim, device=device)
        self.action = torch.zeros(members, capacity, dtype=torch.int64, device=device)
        self.reward = torch.zeros(members, capacity, device=device)
        self.next_obs = torch.zeros(members, capacity, obs_dim, device=device)
        self.next_allowed = torch.zeros(members, capacity, n_moves, dtype=torch.bool, device=device)
        self.terminal = torch.zeros(members, capacity, device=device)
        self.ptr = np.zeros(members, dtype=np.int64)
        self.size = np.zeros(members, dtype=np.int64)

    def add(
        self, member: np.ndarray, obs, action, reward, next_obs, next_allowed, terminal
    ) -> None:
        """Append transitions; `member` (n,) says whose buffer each of the n rows joins."""
        if len(member) == 0:
            return
        order = np.argsort(member, kind="stable")
        member = member[order]
        counts = np.bincount(member, minlength=len(self.ptr))
        start = np.concatenate([[0], np.cumsum(counts)[:-1]])
        rank = np.arange(len(member)) - start[member]
        slot = (self.ptr[member] + rank) % self.capacity
        m = torch.as_tensor(member, device=self.device)
        s = torch.as_tensor(slot, device=self.device)
        idx = torch.as_tensor(order, device=self.device)
        self.obs[m, s] = torch.as_tensor(obs, device=self.device)[idx]
        self.action[m, s] = torch.as_tensor(action, device=self.device)[idx]
        self.reward[m, s] = torch.as_tensor(reward, dtype=torch.float32, device=self.device)[idx]
        self.next_obs[m, s] = torch.as_tensor(next_obs, device=self.device)[idx]
        self.next_allowed[m, s] = torch.as_tensor(next_allowed, device=self.device)[idx]
        self.terminal[m, s] = torch.as_tensor(terminal, dtype=torch.float32, device=self.device)[
            idx
        ]
        self.ptr = (self.ptr + counts) % self.capacity
        self.size = np.minimum(self.size + counts, self.capacity)

    def sample(
        self, uniforms: np.ndarray, members: np.ndarray | None = None
    ) -> tuple[torch.Tensor, ...]:
        """uniforms: (M, batch) in [0, 1): member m's batch is rows floor(u * size_m).

        With `members` (indices), only those members' batches, from their rows of
        `uniforms`: (len(members), batch, ...)."""
        if members is None:
            members = np.arange(len(self.size))
            u = uniforms
        else:
            u = uniforms[members]
        size = self.size[members]
        rows = np.minimum((u * size[:, None]).astype(np.int64), np.maximum(size - 1, 0)[:, None])
        total = len(self.size) * self.capacity
        M, batch = rows.shape
        # one flat index per row: index_select on (M * capacity, ...) views beats 2-D indexing
        flat = torch.as_tensor(
            (members[:, None] * self.capacity + rows).reshape(-1), device=self.device
        )

        def take(t: torch.Tensor) -> torch.Tensor:
            return t.view(total, *t.shape[2:]).index_select(0, flat).view(M, batch, *t.shape[2:])

        return (
            take(self.obs),
            take(self.action),
            take(self.reward),
            take(self.next_obs),
            take(self.next_allowed),
            take(self.terminal),
        )


class MemberAdam:
    """Adam over ensemble parameters, stepping only the members marked active.

    `torch.optim.Adam`'s update (no weight decay, no amsgrad), computed by torch's fused
    Adam kernel (one pass over the weights instead of a chain of elementwise ops), with
    one step count per member, so a member that sits out a step is left exactly as it
    was, as it would be had it been trained alone. The kernel takes one step count per
    tensor, so members are stepped in groups of equal count (in lockstep training every
    active member has the same count: one group).
    """

    def __init__(
        self, params: list[torch.nn.Parameter], lr: float, eps: float, betas=(0.9, 0.999)
    ) -> None:
        self.params = list(params)
        self.lr, self.eps = lr, eps
        self.b1, self.b2 = betas
        members = self.params[0].shape[0]
        self.step_count = torch.zeros(members, device=self.params[0].device)
        self.m = [torch.zeros_like(p) for p in self.params]
        self.v = [torch.zeros_like(p) for p in self.params]

    @torch.no_grad()
    def step(self, active: torch.Tensor) -> None:
        """active: (M,) bool."""
        active = active.to(self.step_count.device)
        self.step_count += active.float()
        grads = [p.grad if p.grad is not None else torch.zeros_like(p) for p in self.params]
        for count in torch.unique(self.step_count[active]).tolist():
            group = active & (self.step_count == count)
            self._fused_step(grads, group, count)

    def _fused_step(self, grads: list[torch.Tensor], group: torch.Tensor, count: float) -> None:
        # The kernel steps every member; the others are put back, so a member's numbers
        # never depend on which others step with it.
        others = ~group
        some_others = bool(others.any())
        if some_others:
            kept = [(t[others].clone()) for t in (*self.params, *self.m, *self.v)]
        steps = [torch.tensor(float(count), device=p.device) for p in self.params]
        torch._fused_adam_(
            self.params,
            grads,
            self.m,
            self.v,
            [],
            steps,
            amsgrad=False,
            lr=self.lr,
            beta1=self.b1,
            beta2=self.b2,
            weight_decay=0.0,
            eps=self.eps,
            maximize=False,
            grad_scale=None,
            found_inf=None,
        )
        if some_others:
            for t, k in zip((*self.params, *self.m, *self.v), kept):
                t[others] = k

    def state_dict(self) -> dict:
        return {"step_count": self.step_count, "m": self.m, "v": self.v}

    def load_state_dict(self, state: dict) -> None:
        self.step_count.copy_(state["step_count"])
        for dst, src in zip(self.m, state["m"]):
            dst.copy_(src)
        for dst, src in zip(self.v, state["v"]):
            dst.copy_(src)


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
