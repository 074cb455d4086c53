"""Per-env parameters (`game/params.py`): one list of fields, built and subset generically."""

from __future__ import annotations

import dataclasses

import numpy as np

from crs_mujoco import EnvConfig
from crs_mujoco.game.params import (
    DERIVED_FIELDS,
    PER_ENV_FIELDS,
    SHAPE_FIELDS,
    Params,
    as_params,
    batch_params,
)


def test_every_envconfig_field_is_either_shared_by_a_batch_or_per_env():
    """Each field is a shape field, a per-env field, or read through a derived per-env
    value (an EnvConfig property)."""
    fields = {f.name for f in dataclasses.fields(EnvConfig)}
    read = {name for sources in DERIVED_FIELDS.values() for name in sources}
    per_env = set(PER_ENV_FIELDS) - set(DERIVED_FIELDS)
    assert set(SHAPE_FIELDS) | per_env | (read - per_env - set(SHAPE_FIELDS)) == fields
    assert not set(SHAPE_FIELDS) & set(PER_ENV_FIELDS)
    assert set(DERIVED_FIELDS) <= set(PER_ENV_FIELDS) and not set(DERIVED_FIELDS) & fields
    assert all(isinstance(getattr(EnvConfig, name), property) for name in DERIVED_FIELDS)


def test_a_uniform_batch_keeps_scalars_of_the_config():
    config = EnvConfig(rc=7, tau=3, boundary="wall", scenario=2)
    params = as_params(config)
    assert params.uniform and params.take(np.array([0, 0])) is params
    for name in PER_ENV_FIELDS:
        assert (
            getattr(params, name) == getattr(config, name) and np.ndim(getattr(params, name)) == 0
        )
    assert params.wall is True and params.history_len == 4


def test_a_mixed_batch_holds_one_value_per_env_and_subsets_them():
    configs = [
        EnvConfig(rc=5.0, rd=9.0, tau=1, boundary="wall", pursuer_mask="halfplane"),
        EnvConfig(),
        EnvConfig(tau=7, max_steps=40, scenario=2, tau_dist="geometric", tau_max=9),
    ]
    params = batch_params(configs, 3)
    assert not params.uniform and params.history_len == 10  # the geometric cap, 9, + 1
    assert params.max_delay.tolist() == [1, 5, 9]
    for name in PER_ENV_FIELDS:
        column = getattr(params, name)
        assert list(column) == [getattr(c, name) for c in configs], name
    assert params.wall.tolist() == [True, False, False]
    sub = params.take(np.array([2, 0]))
    assert isinstance(sub, Params) and sub.configs == (configs[2], configs[0])
    for name in PER_ENV_FIELDS:
        assert list(getattr(sub, name)) == [getattr(configs[2], name), getattr(configs[0], name)]
    assert sub.history_len == params.history_len  # states of the subset fit the batch
    assert Params.col(params.rc, 3).shape == (3, 1, 1)
