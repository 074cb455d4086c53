"""crs-mujoco: multi-agent pursuit under communication delay and range limits, on MuJoCo.

The paper's grid rules (docs/rules.md) over a MuJoCo arena: `EnvConfig` configures a
game, `BatchedPursuit` steps many games in one MuJoCo model, and `PursuitEnv` is the
PettingZoo `ParallelEnv` over one of them, built as PettingZoo's own envs are by
`parallel_env(**kwargs)`, `env(**kwargs)` (AEC) and `raw_env(**kwargs)` (AEC, unwrapped).
`torchrl_env(num_envs, device="cpu", fixed=None, **kwargs)` is the TorchRL `EnvBase` over
a `BatchedPursuit` of `num_envs` envs (docs/env.md: TorchRL).

| layer                     | what lives there                                              |
|---------------------------|---------------------------------------------------------------|
| `crs_mujoco.game`         | the pure rules: config, moves, sensor, masks, rewards, core step |
| `crs_mujoco.sim`          | MuJoCo: MJCF composition and tiling (`sim.mjcf`), the dynamics behind one seam (`sim.dynamics`: `sim.grid`, `sim.physical`), `BatchedPursuit`, the PettingZoo env, the TorchRL env |
| `crs_mujoco.learn`        | the learner protocol, CRS-DQN, the lockstep trainer           |
| `crs_mujoco.record`       | episode traces, MCAP logs, offscreen videos                   |
| `crs_mujoco.experiments`  | presets, run folders, sweeps, rollouts                        |
| `crs_mujoco.cli`          | the `crs-mujoco` command line (entry point `crs_mujoco.cli:console_main`) |
"""

from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.core import OUTCOME_NAMES
from crs_mujoco.game.moves import EVADER_MOVES, HOVER, PURSUER_MOVES
from crs_mujoco.game.sensor import REGIME_NAMES, REGIMES
from crs_mujoco.sim.batched import BatchedPursuit, StepResult

__version__ = "0.2.0"

_PETTINGZOO_NAMES = ("PursuitEnv", "parallel_env", "env", "raw_env")
"""Exported from `crs_mujoco.sim.pettingzoo`, imported only when asked for (PettingZoo is
an optional extra)."""
_TORCHRL_NAMES = ("PursuitTorchEnv", "torchrl_env")
"""Exported from `crs_mujoco.sim.torchrl`, imported only when asked for (TorchRL is an
optional dependency, in the `test` extra)."""


def __getattr__(name: str):
    if name in _PETTINGZOO_NAMES:
        try:
            from crs_mujoco.sim import pettingzoo
        except ModuleNotFoundError as err:
            if err.name not in ("pettingzoo", "gymnasium"):
                raise
            raise ImportError(
                f"{name} needs PettingZoo and Gymnasium: pip install 'crs-mujoco[pettingzoo]'"
            ) from err
        return getattr(pettingzoo, name)
    if name in _TORCHRL_NAMES:
        try:
            from crs_mujoco.sim import torchrl
        except ModuleNotFoundError as err:
            if err.name not in ("torchrl", "tensordict"):
                raise
            raise ImportError(
                f"{name} needs TorchRL and TensorDict: pip install 'crs-mujoco[test]'"
            ) from err
        return getattr(torchrl, name)
    raise AttributeError(f"module 'crs_mujoco' has no attribute {name!r}")


__all__ = [
    "EVADER_MOVES",
    "HOVER",
    "OUTCOME_NAMES",
    "PURSUER_MOVES",
    "REGIMES",
    "REGIME_NAMES",
    "BatchedPursuit",
    "EnvConfig",
    "PursuitEnv",
    "PursuitTorchEnv",
    "StepResult",
    "env",
    "parallel_env",
    "raw_env",
    "torchrl_env",
]
