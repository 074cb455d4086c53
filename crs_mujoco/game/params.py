"""The rule parameters of each env of a batch: one `EnvConfig` for all, or one per env.

Envs of one batch may differ in the `EnvConfig` fields that are `Params` fields marked
`per_env` (the radii, the delay, R0, the episode length, the scenario, the boundary,
the mask modes); they must share the shape fields (`SHAPE_FIELDS`). A uniform batch
keeps scalars (the fast path); a mixed one holds (B,) arrays (tuples for text), which
`col` broadcasts. The `per_env` fields are the one list: a new per-env field is one
line here, and building, subsetting and validating batches follow from it.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from crs_mujoco.game.arena import Arena
from crs_mujoco.game.config import PHYSICAL_DEFAULTS, EnvConfig

SHAPE_FIELDS = (
    "arena_size",
    "n_pursuers",
    "n_evaders",
    "observation",
    "dynamics",
    "physics_substeps",
    "invalid_moves",
    *PHYSICAL_DEFAULTS,
)
"""Fields every env of one batch must share: those that fix array shapes or the model
(the physical knobs among them), and `invalid_moves` (what `BatchedPursuit.step` does with a move the mask forbids is one
choice per batch)."""


PER_PURSUER = "per pursuer"
"""The dtype mark of a per-env field that may also differ between the pursuers (rc, rd)."""


def per_env(dtype: Any) -> Any:
    """A field that may differ between the envs of a batch; `dtype` is its (B,) array's
    (`str` fields are kept as tuples)."""
    return field(metadata={"dtype": dtype})


@dataclass(frozen=True, eq=False)
class Params:
    """Per-env parameters; each is a scalar (same for every env) or a (B,) array."""

    shape: EnvConfig
    """The first env's config; every env shares its SHAPE_FIELDS."""
    configs: tuple[EnvConfig, ...]
    """One config per env, or `(shape,)` when the batch is uniform."""
    history_len: int
    """max(tau) + 1: length of the evader-position ring buffer."""
    rc: float | np.ndarray = per_env(PER_PURSUER)
    """A scalar (every env and pursuer), (B,) per env, or, when some env's pursuers
    differ in their radii, (B, NP) per env and pursuer ((1, NP) for a uniform batch):
    read it through `Params.per_pursuer` / `Params.per_agent`."""
    rd: float | np.ndarray = per_env(PER_PURSUER)
    tau: int | np.ndarray = per_env(np.int64)
    r0: float | np.ndarray = per_env(np.float64)
    max_steps: int | np.ndarray = per_env(np.int64)
    scenario: int | np.ndarray = per_env(np.int64)
    boundary: str | tuple[str, ...] = per_env(str)
    pursuer_mask: str | tuple[str, ...] = per_env(str)
    evader_mask: str | tuple[str, ...] = per_env(str)
    tau_dist: str | tuple[str, ...] = per_env(str)
    tau_min: int | np.ndarray = per_env(np.int64)
    max_delay: int | np.ndarray = per_env(np.int64)
    """EnvConfig.max_delay (tau_max resolved)."""
    packet_loss: float | np.ndarray = per_env(np.float64)
    loss_in_fresh: bool | np.ndarray = per_env(np.bool_)
    max_report_age: int | np.ndarray = per_env(np.int64)
    known_start: bool | np.ndarray = per_env(np.bool_)

    @property
    def uniform(self) -> bool:
        return len(self.configs) == 1

    @functools.cached_property
    def wall(self) -> bool | np.ndarray:
        """boundary == 'wall', per env."""
        if isinstance(self.boundary, str):
            return self.boundary == "wall"
        return np.array([b == "wall" for b in self.boundary])

    @functools.cached_property
    def arena(self) -> Arena:
        """The arena's geometry (every env of a batch shares the arena size; the boundary is
        `wall`'s)."""
        return self.shape.arena

    def config_of(self, env: int) -> EnvConfig:
        return self.configs[0] if self.uniform else self.configs[env]

    def take(self, envs: np.ndarray) -> Params:
        """The parameters of the envs `envs` (indices), for functions applied to those envs
        only. The ring-buffer length stays the batch's, so states of the subset fit the batch.
        """
        if self.uniform:
            return self

        def pick(value):
            return tuple(value[b] for b in envs) if isinstance(value, tuple) else value[envs]

        return dataclasses.replace(
            self,
            configs=tuple(self.configs[b] for b in envs),
            **{name: pick(getattr(self, name)) for name in PER_ENV_FIELDS},
        )

    @staticmethod
    def per_pursuer(value, ndim: int):
        """rc or rd broadcasting against (B, NP, ...) of `ndim` dims: a scalar as it is,
        (B,) as (B, 1, ...), (B, NP) as (B, NP, 1, ...)."""
        if np.ndim(value) == 2:
            return np.reshape(value, np.shape(value) + (1,) * (ndim - 2))
        return Params.col(value, ndim)

    @staticmethod
    def per_agent(value, n_evaders: int):
        """rc or rd per agent, broadcasting against (B, NP + NE): each pursuer its own,
        each evader the mean over the pursuers (docs/rules.md: Heterogeneous teams); a
        scalar or (B,) value as `col(value, 2)`."""
        if np.ndim(value) == 2:
            mean = np.mean(value, axis=1, keepdims=True)
            return np.concatenate([value, np.repeat(mean, n_evaders, axis=1)], axis=1)
        return Params.col(value, 2)

    @staticmethod
    def col(value, ndim: int):
        """A scalar as it is; a (B,) array reshaped to broadcast against (B, ...) of `ndim` dims."""
        if isinstance(value, (int, float)) or np.ndim(value) == 0:  # a uniform batch's scalar
            return value
        return np.reshape(value, (-1,) + (1,) * (ndim - 1))


# -- reductions over a short last axis ------------------------------------------------
# numpy reduces a (B, K) array row by row: with K a handful of agents that costs tens of
# microseconds at B = 1024 and more than an elementwise operation at B = 1, so the
# exact (boolean, integer) reductions over agents are K - 1 elementwise operations.


def by_mode(modes: str | tuple[str, ...], compute: Callable[[str], np.ndarray]) -> np.ndarray:
    """`compute(mode)` for a per-env string field (`Params.pursuer_mask`, `tau_dist`):
    one call when every env has the mode `modes` (a str), else one per mode present,
    env b's rows taken from `compute(modes[b])` (arrays (B, ...))."""
    if isinstance(modes, str):
        return compute(modes)
    modes_arr = np.asarray(modes)
    out = None
    for mode in sorted(set(modes)):
        value = compute(mode)
        where = (modes_arr == mode).reshape((-1,) + (1,) * (np.ndim(value) - 1))
        out = value if out is None else np.where(where, value, out)
    return out


PER_ENV_FIELDS = tuple(f.name for f in dataclasses.fields(Params) if "dtype" in f.metadata)
"""The EnvConfig fields (and `max_delay`, the property `tau_max` is read through) that
may differ between the envs of one batch."""
DERIVED_FIELDS = {"max_delay": ("tau_dist", "tau", "tau_max")}
"""Per-env values computed from EnvConfig fields (EnvConfig properties), by what they
read: `tau_max` reaches a batch only through `max_delay`."""
_DTYPES = {f.name: f.metadata["dtype"] for f in dataclasses.fields(Params) if "dtype" in f.metadata}


def _scalar(value: Any, dtype: Any) -> Any:
    if dtype is PER_PURSUER:
        if isinstance(value, tuple):
            return np.asarray(value, dtype=np.float64)[None]  # (1, NP)
        return np.float64(value).item()
    return value if dtype is str else dtype(value).item()


@functools.lru_cache(maxsize=256)
def _uniform(config: EnvConfig) -> Params:
    return Params(
        shape=config,
        configs=(config,),
        history_len=config.history_len,
        **{name: _scalar(getattr(config, name), _DTYPES[name]) for name in PER_ENV_FIELDS},
    )


def as_params(config: EnvConfig | Params) -> Params:
    """The parameters of an EnvConfig (cached), or the Params themselves."""
    return config if isinstance(config, Params) else _uniform(config)


def batch_params(configs: EnvConfig | Sequence[EnvConfig], num_envs: int) -> Params:
    """Parameters for `num_envs` envs: one config for all, or a sequence of one per env."""
    if isinstance(configs, EnvConfig):
        return _uniform(configs)
    configs = tuple(configs)
    if len(configs) != num_envs or not all(isinstance(c, EnvConfig) for c in configs):
        raise ValueError(
            f"expected one EnvConfig or {num_envs} EnvConfigs (one per env); got {len(configs)} items"
        )
    first = configs[0]
    for b, c in enumerate(configs):
        for name in SHAPE_FIELDS:
            if getattr(c, name) != getattr(first, name):
                raise ValueError(
                    f"the envs of one batch must share {name}: env 0 has {getattr(first, name)!r}, "
                    f"env {b} has {getattr(c, name)!r}"
                )
    if len(set(configs)) == 1:
        return _uniform(first)

    def column(name: str) -> Any:
        values = [getattr(c, name) for c in configs]
        dtype = _DTYPES[name]
        if dtype is PER_PURSUER:
            if any(isinstance(v, tuple) for v in values):
                n = first.n_pursuers
                return np.stack([np.broadcast_to(np.asarray(v, np.float64), (n,)) for v in values])
            return np.array(values, dtype=np.float64)
        return tuple(values) if dtype is str else np.array(values, dtype=dtype)

    return Params(
        shape=first,
        configs=configs,
        history_len=max(c.history_len for c in configs),
        **{name: column(name) for name in PER_ENV_FIELDS},
    )
