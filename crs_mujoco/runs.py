"""Training and evaluation runs on disk: presets, overrides, run folders, resume.

A run folder holds `config.json` (the RunConfig, package versions, git revision),
`checkpoint.pt` (everything needed to continue a killed training exactly: networks,
optimiser moments, replay buffers, random streams, env state, records), `policy.pt`
(the learned networks with their config), `episodes.csv` and `summary.json`. Every
file is written through a temporary file and a rename, so a killed run never leaves a
half-written file; a rerun into the same folder resumes from `checkpoint.pt`.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
from pathlib import Path
from typing import Any

import torch
from tqdm.auto import tqdm

from crs_mujoco.config import EnvConfig
from crs_mujoco.dqn import DQNConfig
from crs_mujoco.mcaplog import EpisodeLogger, LogSelection
from crs_mujoco.records import atomic_write, write_csv, write_json
from crs_mujoco.trainer import RunConfig, Trainer

PRESET_DIR = Path(__file__).resolve().parent.parent / "train"
SECTIONS = {"env": EnvConfig, "dqn": DQNConfig, "run": RunConfig}


def _is_grid(path: Path) -> bool:
    try:
        with path.open("rb") as f:
            return "grid" in tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError):
        return False


def preset_names() -> list[str]:
    """Training presets under `train/` (the files with a `[grid]` are sweep grids)."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml") if not _is_grid(p))


def read_preset_file(name_or_path: str, known: list[str]) -> tuple[Path, dict[str, Any]]:
    """(path, parsed TOML) of `train/NAME.toml` or a path; `known` names the presets
    listed when the name is unknown."""
    path = Path(name_or_path)
    if not path.suffix:
        path = PRESET_DIR / f"{name_or_path}.toml"
    if not path.is_file():
        raise ValueError(f"unknown preset {name_or_path!r}: no file {path}; presets: {known}")
    with path.open("rb") as f:
        try:
            return path, tomllib.load(f)
        except tomllib.TOMLDecodeError as err:
            raise ValueError(f"preset {path} is not valid TOML: {err}") from None


def load_preset(name_or_path: str) -> dict[str, dict[str, Any]]:
    """A preset's sections {'env': {...}, 'dqn': {...}, 'run': {...}} from `train/NAME.toml` or a path."""
    path, data = read_preset_file(name_or_path, preset_names())
    if "grid" in data:
        raise ValueError(
            f"preset {path} is an experiment grid (it has a [grid] section): run it with "
            f"`crs-mujoco sweep {path.stem if path.parent == PRESET_DIR else path}`; "
            f"training presets: {preset_names()}"
        )
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise ValueError(
            f"preset {path}: unknown section(s) {unknown}; sections: {sorted(SECTIONS)}"
        )
    return {name: dict(data.get(name, {})) for name in SECTIONS}


def _fields(cls) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)} - {"env", "dqn"}


def apply_override(sections: dict[str, dict[str, Any]], item: str) -> None:
    """`[section.]field=value`; a bare field must belong to exactly one section."""
    if "=" not in item:
        raise ValueError(f"--set expects field=value; got {item!r}")
    key, raw = item.split("=", 1)
    if "." in key:
        section, name = key.split(".", 1)
        if section not in SECTIONS or name not in _fields(SECTIONS[section]):
            raise ValueError(f"--set: {key!r} is not a field; sections {sorted(SECTIONS)}")
    else:
        owners = [s for s, cls in SECTIONS.items() if key in _fields(cls)]
        if len(owners) != 1:
            every = sorted(f"{s}.{n}" for s, cls in SECTIONS.items() for n in _fields(cls))
            raise ValueError(f"--set: {key!r} is not a field; fields: {every}")
        section, name = owners[0], key
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    sections[section][name] = value


def build_run(sections: dict[str, dict[str, Any]]) -> RunConfig:
    """RunConfig from preset sections; lists become tuples."""
    env = EnvConfig.from_dict(sections["env"])
    dqn_fields = {k: tuple(v) if isinstance(v, list) else v for k, v in sections["dqn"].items()}
    known = _fields(DQNConfig)
    bad = sorted(set(dqn_fields) - known)
    if bad:
        raise ValueError(f"DQNConfig: unknown field(s) {bad}; known: {sorted(known)}")
    dqn = DQNConfig(**dqn_fields)
    run_fields = dict(sections["run"])
    bad = sorted(set(run_fields) - _fields(RunConfig))
    if bad:
        raise ValueError(f"RunConfig: unknown field(s) {bad}; known: {sorted(_fields(RunConfig))}")
    return RunConfig(env=env, dqn=dqn, **run_fields)


def save_torch(path: Path, obj: Any) -> None:
    atomic_write(path, lambda f: torch.save(obj, f))


# -- training -------------------------------------------------------------------------
def _drive(trainer: Trainer, out: Path | None, progress: bool, every: int) -> None:
    run = trainer.run
    total = trainer.K * (run.train_episodes + run.test_episodes)
    bar = tqdm(
        total=total,
        initial=len(trainer.records),
        unit="ep",
        disable=not progress,
        desc="train+test",
    )
    last_ckpt = min(trainer.done_count) // every if trainer.phase == "train" else None
    seen = len(trainer.records)
    while trainer.advance():
        if len(trainer.records) != seen:
            bar.update(len(trainer.records) - seen)
            seen = len(trainer.records)
            if trainer.phase == "train":
                bar.set_postfix(
                    phase="train", eps=f"{run.dqn.epsilon(min(trainer.done_count)):.2f}"
                )
            else:
                bar.set_postfix(phase="test", refresh=False)
        if out is not None and trainer.phase == "train":
            mark = int(min(trainer.done_count)) // every
            if last_ckpt is not None and mark > last_ckpt:
                save_torch(out / "checkpoint.pt", trainer.state_dict())
                last_ckpt = mark
    bar.close()


def _logger(folder: Path, log: LogSelection | None, layout: str, labels: dict, provenance: dict):
    if log is None or log.empty:
        return None
    return EpisodeLogger(folder, log, layout, labels, provenance)


def train(
    run: RunConfig,
    out: Path,
    provenance: dict,
    progress: bool = True,
    log: LogSelection | None = None,
    log_layout: str = "episode",
) -> dict:
    """Train and test `run` into `out`, resuming from `out/checkpoint.pt` when present.

    `log` selects the episodes written as MCAP files under `out/logs/` (see
    `mcaplog.EpisodeLogger`).
    """
    out = Path(out)
    meta = {"run": run.to_dict(), **provenance}
    logger = _logger(
        out / "logs", log, log_layout, {"run_dir": str(out), "run": run.to_dict()}, provenance
    )
    trainer = Trainer(run)
    ckpt = out / "checkpoint.pt"
    if (out / "config.json").is_file():
        saved = json.loads((out / "config.json").read_text())
        if RunConfig.from_dict(saved["run"]) != run:
            raise ValueError(
                f"{out} holds a run with a different configuration; choose another --out "
                "or repeat that run's options to resume it"
            )
    if ckpt.is_file():
        trainer.load_state_dict(torch.load(ckpt, map_location=trainer.device, weights_only=False))
        print(f"resuming from {ckpt}: {len(trainer.records)} episodes done")
    write_json(out / "config.json", meta)
    if logger is not None:
        logger.attach(trainer)
    try:
        _drive(trainer, out, progress, run.checkpoint_every)
    except FloatingPointError as err:
        raise RuntimeError(
            f"training stopped: {err}. The last good checkpoint is kept in {ckpt}"
            if ckpt.is_file()
            else f"training stopped: {err} (before the first checkpoint)"
        ) from None
    finally:
        if logger is not None:
            logger.close()
    save_torch(ckpt, trainer.state_dict())
    save_torch(out / "policy.pt", {"run": run.to_dict(), "networks": trainer.policy_state()})
    write_csv(out / "episodes.csv", trainer.records)
    summary = trainer.summary("test") if run.test_episodes else trainer.summary("train")
    write_json(out / "summary.json", summary)
    return summary


def _check_same_shapes(saved: EnvConfig, wanted: EnvConfig, path: Path) -> None:
    """A network only fits a game with the agent counts and observation it was trained on."""
    for name in ("n_pursuers", "n_evaders", "observation", "arena_size"):
        if getattr(saved, name) != getattr(wanted, name):
            raise ValueError(
                f"{path} was trained with {name}={getattr(saved, name)!r}, but the run's config "
                f"has {name}={getattr(wanted, name)!r}: its networks do not fit"
            )


def evaluate(
    run_dir: Path,
    episodes: int | None,
    pursuer_policy: str | None,
    evader_policy: str | None,
    out: Path | None,
    provenance: dict,
    progress: bool = True,
    recorder=None,
    log: LogSelection | None = None,
    log_layout: str = "episode",
    save: bool = True,
) -> tuple[dict, Path]:
    """Test a saved run's networks (or fixed policies on its config) on its test seeds.

    `recorder` (a `trace.EpisodeRecorder`) records the episodes it selects; `log`
    selects test episodes written as MCAP files under `OUT/logs/`; `save=False` writes
    nothing (for videos).
    """
    run_dir = Path(run_dir)
    cfg_path = run_dir / "config.json"
    if not cfg_path.is_file():
        raise ValueError(f"{run_dir} is not a run folder: no config.json")
    trained = RunConfig.from_dict(json.loads(cfg_path.read_text())["run"])
    if episodes is not None and episodes < 1:
        raise ValueError(f"--episodes={episodes} is invalid: expected >= 1")
    p = pursuer_policy or trained.pursuer_policy
    e = evader_policy or trained.evader_policy
    run = dataclasses.replace(
        trained,
        pursuer_policy=p,
        evader_policy=e,
        train_episodes=0,
        test_episodes=trained.test_episodes if episodes is None else episodes,
        frozen=("pursuer", "evader"),
    )
    trainer = Trainer(run)
    networks = {}
    needs = [side for side in ("pursuer", "evader") if trainer.sides[side].learner is not None]
    if needs:
        policy_path = run_dir / "policy.pt"
        if not policy_path.is_file():
            raise ValueError(f"{run_dir} has no policy.pt: train it to the end first")
        stored = torch.load(policy_path, map_location=trainer.device, weights_only=False)
        _check_same_shapes(RunConfig.from_dict(stored["run"]).game, trained.game, policy_path)
        networks = stored["networks"]
    for side in needs:
        if (
            getattr(run, f"{side}_policy") != getattr(trained, f"{side}_policy")
            or side not in networks
        ):
            raise ValueError(
                f"{side} policy {getattr(run, f'{side}_policy')!r} was not trained in {run_dir} "
                f"(it trained {getattr(trained, f'{side}_policy')!r}); use 'rule' or 'random'"
            )
        learner = trainer.sides[side].learner
        try:
            learner.online.load_state_dict(networks[side])
        except RuntimeError as err:
            raise ValueError(f"{run_dir}'s {side} network does not fit its config: {err}") from None
    out = Path(out) if out is not None else run_dir / f"eval-{p}-vs-{e}"
    logger = _logger(
        out / "logs", log, log_layout, {"run_dir": str(run_dir), "run": run.to_dict()}, provenance
    )
    if logger is not None and recorder is not None:
        raise ValueError("evaluate: pass a recorder or a log selection, not both")
    if logger is not None:
        logger.attach(trainer)
    else:
        trainer.recorder = recorder
    try:
        _drive(trainer, None, progress, every=10**9)
    finally:
        if logger is not None:
            logger.close()
    summary = trainer.summary("test")
    if not save:
        return summary, out
    write_json(out / "config.json", {"run": run.to_dict(), "source": str(run_dir), **provenance})
    write_csv(out / "episodes.csv", trainer.records)
    write_json(out / "summary.json", summary)
    return summary, out
