"""Ensembles of MLPs: one member per independent run, evaluated by batched matmuls.

Nothing couples two members: each has its own weights, drawn from its own seed, and a
loss that is a sum of the members' own losses gives each member the gradient it would
get alone. `masked_argmax` / `masked_max` choose among the allowed moves only.
"""

from __future__ import annotations

import math

import torch

PAD_OUTPUTS_TO = 16
"""A layer with fewer outputs than this is computed as if it had this many (zero columns,
sliced off again). MKL's batched matmul is slow on the narrow last layer (64 -> 9 moves,
64 -> 13): measured at 100 members, batch 64, one thread, its forward took about 0.9 ms,
as long as the 64 -> 64 layer's with a seventh of the multiply-adds; padded to 16 outputs
it runs about 3.8x faster, and a training lockstep of 100 runs 1.09x faster (median of
12 rounds alternated in one process; every round 1.04-1.27x). The real outputs are the same dot products, but MKL
may sum them in another order: they agree with the unpadded product to rounding, not
bit for bit (results before this padding differ from today's at that level)."""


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
        or an index tensor: gradients reach those members' weights alone).

        A layer narrower than `PAD_OUTPUTS_TO` outputs is computed padded to it: the extra
        columns hold zero weights, are sliced off, and get no gradient."""
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            if isinstance(members, torch.Tensor):
                w, b = w.index_select(0, members), b.index_select(0, members)
            elif members is not None:
                w, b = w[members], b[members]
            pad = PAD_OUTPUTS_TO - w.shape[-1]
            if pad > 0:
                x = torch.baddbmm(
                    torch.nn.functional.pad(b, (0, pad)), x, torch.nn.functional.pad(w, (0, pad))
                )[..., : w.shape[-1]]
            else:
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
