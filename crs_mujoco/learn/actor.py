"""A BenchMARL side's trained actor, played by torch alone: `ActorLearner`.

A run trained through BenchMARL (`experiments.marl`, docs/marl.md) stores its side's
actor in `policy.pt` as plain data, so that the file loads without BenchMARL (in the main
env too) and, read by `checkpoints.load`, runs no code:

    {"format": ACTOR_FORMAT, "actors": [one per run (seed), in the run order]}
    actor = {"algorithm": "mappo", "activation": "tanh",
             "weights": [(A, out, in) float32 tensors, first layer first],
             "biases": [(A, out) float32 tensors]}

the layers of BenchMARL's MLP (`torch.nn.Linear`'s `x @ W.T + b`, the activation between
two layers, none after the last), A = 1 for parameters shared by the side's agents
(BenchMARL's default) or A = the side's agents, agent i's own in row i. The input is the
agent's observation vector; the outputs are one number per move: the logits of MAPPO's,
IPPO's and MASAC's policies, the Q-values of QMIX's, VDN's and IQL's.

`ActorLearner` is the side of a Trainer's K runs that plays them (`protocol.Learner`,
frozen: the Trainer's test phase, cross-play, eval): greedily, each agent's move the
allowed move of the largest output (ties: the lowest index), as BenchMARL's
deterministic evaluation picks it and as the paper tests CRS-DQN; it draws nothing. It
never learns: BenchMARL trains it, outside the lockstep.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from crs_mujoco.game.moves import HOVER
from crs_mujoco.learn.ensemble import masked_argmax

ACTOR_FORMAT = "mlp-actor"
ACTIVATIONS: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {
    "tanh": torch.tanh,
    "relu": torch.relu,
    "elu": torch.nn.functional.elu,
    "gelu": torch.nn.functional.gelu,
    "silu": torch.nn.functional.silu,
    "sigmoid": torch.sigmoid,
    "softplus": torch.nn.functional.softplus,
    "leaky_relu": torch.nn.functional.leaky_relu,
    "identity": lambda x: x,
}
"""The activations an actor may name (torch.nn's classes, lower-case with underscores:
`torch.nn.LeakyReLU` is "leaky_relu"), each at torch's default arguments."""


def check_actor(actor, obs_dim: int, n_agents: int, n_moves: int) -> None:
    """A ValueError saying what is wrong where `actor` is not an actor of the module
    docstring's form for `n_agents` agents with `obs_dim` inputs and `n_moves` moves."""
    if not (isinstance(actor, dict) and {"activation", "weights", "biases"} <= set(actor)):
        raise ValueError("actor is not an actor (activation, weights and biases)")
    if actor["activation"] not in ACTIVATIONS:
        raise ValueError(
            f"actor's activation {actor['activation']!r} is unknown: expected one of "
            f"{sorted(ACTIVATIONS)}"
        )
    weights, biases = actor["weights"], actor["biases"]
    if not (isinstance(weights, list) and isinstance(biases, list) and weights):
        raise ValueError("actor's weights and biases are not lists of layers")
    if len(weights) != len(biases):
        raise ValueError(f"actor has {len(weights)} weight matrices and {len(biases)} biases")
    width = obs_dim
    agents = None
    for i, (w, b) in enumerate(zip(weights, biases)):
        if not (isinstance(w, torch.Tensor) and isinstance(b, torch.Tensor)):
            raise ValueError(f"actor's layer {i} is not tensors")
        if w.dim() != 3 or b.dim() != 2 or not (w.is_floating_point() and b.is_floating_point()):
            raise ValueError(
                f"actor's layer {i} has weights {tuple(w.shape)} and biases {tuple(b.shape)}: "
                "expected float (agents, out, in) and (agents, out)"
            )
        agents = w.shape[0] if agents is None else agents
        if w.shape[0] != agents or b.shape != (agents, w.shape[1]) or w.shape[2] != width:
            raise ValueError(
                f"actor's layer {i} has weights {tuple(w.shape)} and biases {tuple(b.shape)}, "
                f"which do not follow from {width} inputs and {agents} agent row(s)"
            )
        width = w.shape[1]
    if agents not in (1, n_agents):
        raise ValueError(
            f"actor has parameters for {agents} agents: expected 1 (shared) or {n_agents}"
        )
    if width != n_moves:
        raise ValueError(f"actor has {width} outputs: expected one per move, {n_moves}")


class _Stack:
    """The actors of some runs with one architecture, stacked for batched matmuls:
    member m of the stack is (run, agent row)."""

    def __init__(self, runs: list[int], actors: list[dict], device: torch.device) -> None:
        self.runs = np.asarray(runs)
        first = actors[0]
        self.agents = first["weights"][0].shape[0]
        self.activation = ACTIVATIONS[first["activation"]]
        self.weights = []  # (R * A, in, out)
        self.biases = []  # (R * A, 1, out)
        for layer in range(len(first["weights"])):
            w = torch.stack([a["weights"][layer] for a in actors]).to(device, torch.float32)
            b = torch.stack([a["biases"][layer] for a in actors]).to(device, torch.float32)
            R, A, out, inp = w.shape
            self.weights.append(w.reshape(R * A, out, inp).transpose(1, 2).contiguous())
            self.biases.append(b.reshape(R * A, 1, out))

    @torch.no_grad()
    def outputs(self, x: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """(R', N, out) outputs of the stack's runs `rows` (indices into `runs`) on their
        observations x (R', N, in); with one agent row the agents are a batch."""
        R, N, _ = x.shape
        if self.agents == 1:
            members = rows
        else:  # member (run, agent): each agent its own row
            members = (rows[:, None] * self.agents + torch.arange(N, device=x.device)).reshape(-1)
            x = x.reshape(R * N, 1, -1)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = torch.baddbmm(b.index_select(0, members), x, w.index_select(0, members))
            if i < last:
                x = self.activation(x)
        return x.reshape(R, N, -1)


def signature(actor: dict) -> tuple:
    """What two actors must share to be stacked."""
    shapes = tuple(tuple(w.shape) for w in actor["weights"])
    return actor["activation"], shapes


class ActorLearner:
    """One side of K runs played by the actors BenchMARL trained (see the module
    docstring): a frozen `protocol.Learner`. Build it, then `load_policy_state`."""

    def __init__(
        self,
        policy: str,
        obs_dims: list[int],
        agents: list[int],
        n_moves: int,
        device: torch.device,
    ) -> None:
        """policy: the side's algorithm ('mappo', ...); obs_dims / agents: each run's
        observation width and number of agents of this side."""
        self.policy = policy
        self.obs_dims = list(obs_dims)
        self.agents = list(agents)
        self.n_moves = n_moves
        self.device = torch.device(device)
        self._state: dict | None = None
        self._stacks: list[_Stack] = []
        self._where = np.zeros((len(self.obs_dims), 2), dtype=np.int64)
        """Each run's (stack, row in the stack)."""

    # -- acting ---------------------------------------------------------------------------
    def exploration(self, episode: np.ndarray) -> np.ndarray:
        return np.zeros(np.shape(episode))

    def _loaded(self) -> None:
        if self._state is None:
            raise ValueError(
                f"the {self.policy} actor has no weights: load a trained run's (load_policy_state)"
            )

    def greedy(self, vec: np.ndarray, allowed: np.ndarray, runs: slice) -> np.ndarray:
        """(K, N) best allowed moves of the runs `runs` from their (K, N, D) observations."""
        self._loaded()
        K, N = allowed.shape[:2]
        x = torch.as_tensor(np.ascontiguousarray(vec, dtype=np.float32), device=self.device)
        ok = torch.as_tensor(allowed, device=self.device)
        where = self._where[runs]
        moves = torch.zeros((K, N), dtype=torch.int64, device=self.device)
        for s, stack in enumerate(self._stacks):
            local = np.flatnonzero(where[:, 0] == s)
            if not local.size:
                continue
            pick = torch.as_tensor(local, device=self.device)
            rows = torch.as_tensor(where[local, 1], device=self.device)
            q = stack.outputs(x.index_select(0, pick), rows)
            moves[pick] = masked_argmax(q, ok.index_select(0, pick))
        return moves.cpu().numpy()

    def act(self, obs, allowed, runs, active, rngs, explore) -> np.ndarray:
        """Greedy over the allowed moves (`explore` is ignored: it is 0 in every phase a
        frozen side plays); idle runs hover. Draws nothing."""
        moves = self.greedy(obs, allowed, runs)
        return np.where(active[:, None], moves, HOVER)

    def moves_of(self, run: int, vec: np.ndarray, allowed: np.ndarray) -> np.ndarray:
        """(B, N) best allowed moves of run `run`'s actor in B games ((B, N, D), (B, N, M))."""
        self._loaded()
        s, row = self._where[run]
        stack = self._stacks[s]
        x = torch.as_tensor(np.ascontiguousarray(vec, dtype=np.float32), device=self.device)
        B, N, D = x.shape
        if stack.agents == 1:  # the B games' agents as one batch
            q = stack.outputs(x.reshape(1, B * N, D), torch.tensor([row], device=self.device))
        else:  # each game a row of the run's members
            rows = torch.full((B,), int(row), device=self.device)
            q = stack.outputs(x, rows)
        q = q.reshape(B, N, -1)
        return masked_argmax(q, torch.as_tensor(allowed, device=self.device)).cpu().numpy()

    # -- learning: BenchMARL's, not the lockstep's ----------------------------------------
    def _never(self, *args, **kwargs):
        raise RuntimeError(
            f"a {self.policy} side learns through BenchMARL (experiments.marl), not in the "
            "lockstep trainer: freeze it (RunConfig.frozen) to play it there"
        )

    observe = update = _never

    # -- state ------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """{"policy": the actors, or None before any are loaded}."""
        return {"policy": self._state}

    def load_state_dict(self, state: dict) -> None:
        if state["policy"] is not None:
            self.load_policy_state(state["policy"])

    def policy_state(self) -> dict:
        self._loaded()
        return self._state

    def load_policy_state(self, state: dict) -> None:
        """Take the actors of `state` (the module docstring's form, one per run); a
        ValueError (`networks do not fit ...`) says what does not fit."""
        if not (isinstance(state, dict) and state.get("format") == ACTOR_FORMAT):
            raise ValueError(
                f"networks do not fit this configuration: they are not {self.policy} actors "
                f"(no format {ACTOR_FORMAT!r}; a CRS-DQN side's networks?)"
            )
        actors = state.get("actors")
        if not isinstance(actors, list) or len(actors) != len(self.obs_dims):
            have = len(actors) if isinstance(actors, list) else None
            raise ValueError(
                f"networks do not fit this configuration: {have} actors for "
                f"{len(self.obs_dims)} runs"
            )
        for k, actor in enumerate(actors):
            try:
                check_actor(actor, self.obs_dims[k], self.agents[k], self.n_moves)
            except ValueError as err:
                raise ValueError(
                    f"networks do not fit this configuration: run {k}'s {err}"
                ) from None
        groups: dict[tuple, list[int]] = {}
        for k, actor in enumerate(actors):
            groups.setdefault(signature(actor), []).append(k)
        self._stacks = []
        for s, runs in enumerate(groups.values()):
            self._stacks.append(_Stack(runs, [actors[k] for k in runs], self.device))
            for row, k in enumerate(runs):
                self._where[k] = (s, row)
        self._state = {
            "format": ACTOR_FORMAT,
            "actors": [
                {
                    **{k: v for k, v in a.items() if k not in ("weights", "biases")},
                    "weights": [w.detach().cpu() for w in a["weights"]],
                    "biases": [b.detach().cpu() for b in a["biases"]],
                }
                for a in actors
            ],
        }
