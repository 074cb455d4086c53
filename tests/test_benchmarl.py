"""BenchMARL on the native TorchRL env (docs/marl.md).

BenchMARL 1.5.2 needs torchrl < 0.12 and the main env has 0.15, so these tests run in an
env of their own, `.venv-benchmarl` (scripts/setup_benchmarl.sh, the `benchmarl` extra);
scripts/test.sh runs this file there after the main suite. There (or wherever
CRS_BENCHMARL_REQUIRED=1) a missing benchmarl is an import error that fails the run; in
any other env the module is skipped, saying why.
"""

from __future__ import annotations

import importlib.metadata
import os
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
REQUIRED = (
    os.environ.get("CRS_BENCHMARL_REQUIRED") == "1" or Path(sys.prefix).name == ".venv-benchmarl"
)
if REQUIRED:
    import benchmarl
else:
    benchmarl = pytest.importorskip(
        "benchmarl",
        reason="benchmarl is not installed in this env: these tests run in .venv-benchmarl "
        "(bash scripts/test.sh runs them there; docs/marl.md)",
    )


def _pins() -> dict[str, str]:
    extra = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"
    ]["benchmarl"]
    pins = {}
    for requirement in extra:
        name, _, version = requirement.partition("==")
        assert version, f"the benchmarl extra pins every package exactly: {requirement!r}"
        pins[name] = version
    return pins


def test_the_env_has_the_extras_pins():
    pins = _pins()
    assert set(pins) == {"benchmarl", "torchrl", "tensordict", "torch"}
    installed = {name: importlib.metadata.version(name) for name in pins}
    # a local build tag (torch's "+cu128") is the same release
    assert {name: v.partition("+")[0] for name, v in installed.items()} == pins
    assert benchmarl.__version__ == pins["benchmarl"]


def test_torchrls_cpp_extension_loads_with_this_torch():
    """torchrl's C++ extension (prioritized replay buffers) is built against one torch; under
    another it fails to import (an undefined symbol) and torchrl only warns when it is used."""
    import torch
    import torchrl._torchrl  # noqa: F401  (an ImportError here is the failure)
    from torchrl.data import LazyTensorStorage, PrioritizedReplayBuffer

    buffer = PrioritizedReplayBuffer(alpha=0.7, beta=0.5, storage=LazyTensorStorage(8))
    buffer.extend(torch.arange(8.0))
    assert buffer.sample(4).shape == (4,)


def test_benchmarls_algorithms_import():
    from benchmarl.algorithms import (
        EnsembleAlgorithmConfig,
        IppoConfig,
        IqlConfig,
        MappoConfig,
        MasacConfig,
        QmixConfig,
        VdnConfig,
    )
    from benchmarl.experiment import Experiment, ExperimentConfig

    for config in (MappoConfig, IppoConfig, QmixConfig, VdnConfig, IqlConfig, MasacConfig):
        assert config.supports_discrete_actions(), config
    assert EnsembleAlgorithmConfig and Experiment
    assert ExperimentConfig.get_from_yaml().max_n_frames > 0
