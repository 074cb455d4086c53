"""Training and evaluation runs on disk: run folders, resume.

A run folder holds `config.json` (the RunConfig, package versions, git revision),
`checkpoint.pt` (everything needed to continue a killed training exactly: networks,
optimiser moments, replay buffers, random streams, env state, records), `policy.pt`
(the learned networks with their config), `episodes.csv` and `summary.json`. Every
file is written through a temporary file and a rename, so a killed run never leaves a
half-written file; a rerun into the same folder resumes from `checkpoint.pt`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from crs_mujoco.experiments import checkpoints, interrupts
from crs_mujoco.experiments.lock import hold
from crs_mujoco.experiments.progress import EpisodeCsv, TensorBoardLog
from crs_mujoco.files import (
    read_json,
    refuse_foreign_folder,
    refuse_other_results,
    remove_stale_temporaries,
    write_csv,
    write_json,
)
from crs_mujoco.game.config import EnvConfig
from crs_mujoco.learn.crossplay import crossplay
from crs_mujoco.learn.run import RunConfig
from crs_mujoco.learn.trainer import Trainer
from crs_mujoco.record.mcap.logger import EpisodeLogger
from crs_mujoco.record.mcap.selection import LogSelection


def read_run_config(run_dir: Path) -> RunConfig:
    """The RunConfig of a training run folder (its config.json's "run")."""
    saved = read_json(Path(run_dir) / "config.json")
    if not isinstance(saved, dict) or "run" not in saved:
        raise ValueError(
            f'{run_dir} is not a training run folder: its config.json has no "run" '
            "(a rollout folder?)"
        )
    return RunConfig.from_dict(saved["run"])


def _flat(data: Any, prefix: str = "") -> dict[str, Any]:
    """Nested dicts as one dict of dotted names (`dqn.gamma`)."""
    if not (isinstance(data, dict) and data):
        return {prefix: data}
    out: dict[str, Any] = {}
    for key, value in data.items():
        out.update(_flat(value, f"{prefix}.{key}" if prefix else str(key)))
    return out


def config_differences(there: RunConfig, here: RunConfig) -> str:
    """`field: A there, B here; ...` for every field in which two RunConfigs differ."""
    a, b = _flat(there.to_dict()), _flat(here.to_dict())
    names = [k for k in {**a, **b} if a.get(k) != b.get(k)]
    return "; ".join(f"{name}: {a.get(name)!r} there, {b.get(name)!r} here" for name in names)


# -- training -------------------------------------------------------------------------
def _drive(
    trainer: Trainer,
    out: Path | None,
    progress: bool,
    every: int,
    on_checkpoint: Callable[[dict], None] | None = None,
    sinks: tuple = (),
    desc: str = "train+test",
) -> None:
    """Advance `trainer` to its end, saving `out/checkpoint.pt` every `every` training
    episodes, and after the lockstep in flight when a signal came inside
    `interrupts.deferred()` (then raising `interrupts.Interrupted`);
    `on_checkpoint(state)` may add to each checkpoint's state before it is saved.
    `sinks` (`progress.EpisodeCsv`, `progress.TensorBoardLog`) get the records as they
    finish (and a TensorBoard log the trainer's loss samples)."""
    run = trainer.run
    total = trainer.K * (run.train_episodes + run.test_episodes)
    bar = tqdm(
        total=total,
        initial=len(trainer.records),
        unit="ep",
        disable=not progress,
        desc=desc,
    )
    last_ckpt = min(trainer.done_count) // every if trainer.phase == "train" else None

    def save() -> None:
        state = trainer.state_dict()
        if on_checkpoint is not None:
            on_checkpoint(state)
        checkpoints.save(out / "checkpoint.pt", state)

    seen = len(trainer.records)
    losses_seen = len(trainer.losses)
    while trainer.advance():
        if len(trainer.records) != seen:
            bar.update(len(trainer.records) - seen)
            for sink in sinks:
                sink.add(trainer.records[seen:])
            seen = len(trainer.records)
            if trainer.phase == "train":
                bar.set_postfix(
                    phase="train", eps=f"{run.dqn.epsilon(min(trainer.done_count)):.2f}"
                )
            else:
                bar.set_postfix(phase="test", refresh=False)
        if len(trainer.losses) != losses_seen:
            for sink in sinks:
                if hasattr(sink, "add_losses"):
                    sink.add_losses(trainer.losses[losses_seen:])
            losses_seen = len(trainer.losses)
        if out is not None and interrupts.pending() is not None:
            save()  # a signal came: the lockstep in flight is done, so stop here
            bar.close()
            interrupts.stop(str(out / "checkpoint.pt"))
        if out is not None and trainer.phase == "train":
            mark = int(min(trainer.done_count)) // every
            if last_ckpt is not None and mark > last_ckpt:
                save()
                last_ckpt = mark
    bar.close()


def exploration_warning(run: RunConfig) -> str | None:
    """A one-line warning when the ε-greedy schedule is cut short: the run trains fewer
    episodes than ε takes to decay (`--episodes 60` with the default decay over 500 ends
    at ε = 0.886), so the test measures a policy trained while still exploring. None
    when the decay ends within the training, or no side learns CRS-DQN."""
    dqn_sides = [s for s in ("pursuer", "evader") if run.learns(s) and s not in run.marl_sides]
    if not (run.train_episodes and dqn_sides):
        return None
    dqn = run.dqn
    if run.train_episodes >= dqn.eps_decay_episodes:
        return None
    last = float(dqn.epsilon(run.train_episodes - 1))
    return (
        f"warning: exploration ends at epsilon {last:.3f}, not dqn.eps_end={dqn.eps_end}: it "
        f"decays over dqn.eps_decay_episodes={dqn.eps_decay_episodes} training episodes and "
        f"this run trains {run.train_episodes}; to end it half-way, as the paper's protocol "
        f"does, add --set dqn.eps_decay_episodes={max(1, run.train_episodes // 2)}"
    )


BENCHMARL_SETUP = "bash scripts/setup_benchmarl.sh"


def require_benchmarl(run: RunConfig, command: str = "train") -> None:
    """Refuse, before any work, a run a BenchMARL algorithm trains where BenchMARL is not
    installed (it needs torchrl < 0.12 and has an env of its own, docs/marl.md): one
    line saying how to set that env up and run the command there."""
    import importlib.util

    sides = run.marl_sides
    if not sides or importlib.util.find_spec("benchmarl") is not None:
        return
    side, policy = next(iter(sides.items()))
    raise ValueError(
        f"{side}_policy={policy!r} trains through BenchMARL, which this env lacks (it needs "
        f"torchrl < 0.12: docs/marl.md); set up its env with `{BENCHMARL_SETUP}`, then run "
        f"`.venv-benchmarl/bin/crs-mujoco {command} ...` with the same options"
    )


def check_marl(run: RunConfig) -> None:
    """A BenchMARL run's checks before any work: BenchMARL is there (`require_benchmarl`)
    and the run's BenchMARL configs build (`marl.check_run`)."""
    if not run.marl_sides:
        return
    require_benchmarl(run)
    from crs_mujoco.experiments.marl import check_run

    check_run(run)


def check_log_episodes(log: LogSelection | None, run: RunConfig) -> None:
    """Refuse, before any work, a `--log-episodes` item that names an episode beyond the
    phase's episodes in `run` (`test:99` with 3 test episodes, `train:0-999` with 500):
    it would log nothing, or less than it says, without a word. `all` names every
    episode there is, however many."""
    for phase, first, last, _ in () if log is None else log.ranges:
        if phase == "train" and run.marl_sides:
            raise ValueError(
                f"--log-episodes train:...: the training episodes of "
                f"{'/'.join(run.marl_sides.values())} are played in BenchMARL's envs and "
                "are not logged; log test episodes (test:...)"
            )
        count = run.train_episodes if phase == "train" else run.test_episodes
        if last >= count:
            named = f"{phase}:{first}" if first == last else f"{phase}:{first}-{last}"
            have = f"episodes 0-{count - 1}" if count else "none"
            raise ValueError(
                f"--log-episodes {named} names {phase} episode {last}, but the run has "
                f"{count} {phase} episode(s) ({have}); episodes count from 0"
            )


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
    tensorboard: bool = False,
) -> dict:
    """Train and test `run` into `out`, resuming from `out/checkpoint.pt` when present.

    `log` selects the episodes written as MCAP files under `out/logs/` (see
    `record.mcap.logger.EpisodeLogger`); each checkpoint holds the logger's open traces
    (key "log"), so that a resumed training logs every episode an uninterrupted one logs.
    `episodes.csv` grows as episodes finish; `tensorboard` also logs them (and the
    losses) under `out/tensorboard/` (`progress.TensorBoardLog`). The folder is held
    (`lock.hold`) from the first look at it to the end. Inside `interrupts.handled()`
    (the command line), SIGINT or SIGTERM ends the lockstep in flight, writes the
    checkpoint and raises `interrupts.Interrupted`.
    """
    from crs_mujoco.sim.mjcf import check_buildable

    out = Path(out)
    if log is not None:
        log.check_runs(len(run.seeds))
    check_log_episodes(log, run)
    check_buildable(run.game)
    check_marl(run)
    with hold(out, "train", check=lambda: _check_train_folder(out, run)):
        remove_stale_temporaries(out)
        warning = exploration_warning(run)
        if warning is not None:
            print(warning, file=sys.stderr)
        return _train(run, out, provenance, progress, log, log_layout, tensorboard)


def _check_train_folder(out: Path, run: RunConfig) -> None:
    """Refuse a folder another command made, or one holding another configuration."""
    refuse_foreign_folder(out, "train")
    if (out / "config.json").is_file():
        try:
            saved = read_run_config(out)
        except ValueError as err:
            raise ValueError(f"{err}; choose another --out") from None
        if saved != run:
            raise ValueError(
                f"{out} holds a run with a different configuration "
                f"({config_differences(saved, run)}); choose another --out "
                "or repeat that run's options to resume it"
            )


def _train(
    run: RunConfig,
    out: Path,
    provenance: dict,
    progress: bool,
    log: LogSelection | None,
    log_layout: str,
    tensorboard: bool,
) -> dict:
    meta = {"run": run.to_dict(), **provenance}
    if run.marl_sides:  # BenchMARL trains, the rest is as below (experiments.marl_runs)
        from crs_mujoco.experiments.marl_runs import train_run

        labels = {"run_dir": str(out), "run": run.to_dict()}
        logger = _logger(out / "logs", log, log_layout, labels, provenance)
        return train_run(run, out, meta, progress, logger, tensorboard, _drive, write_results)
    ckpt = out / "checkpoint.pt"
    trainer = Trainer(run)
    state = checkpoints.load(ckpt, trainer.device) if ckpt.is_file() else None
    if state is not None:
        trainer.load_state_dict(state)
        print(f"resuming from {ckpt}: {len(trainer.records)} episodes done")
    logger = _logger(
        out / "logs", log, log_layout, {"run_dir": str(out), "run": run.to_dict()}, provenance
    )
    board = (
        TensorBoardLog(out / "tensorboard", trainer.K, trainer.records, trainer.env_steps)
        if tensorboard
        else None
    )
    write_json(out / "config.json", meta)
    if logger is not None:
        logger.attach(trainer)
        if state is not None:
            logger.load_state_dict(state.get("log"))
            logger.repair_index()
    sinks = [EpisodeCsv(out / "episodes.csv", trainer.records)]
    if board is not None:
        sinks.append(board)
    try:
        # a signal waits for the lockstep in flight, and for the logs to be closed
        with interrupts.deferred():
            try:
                _drive(
                    trainer,
                    out,
                    progress,
                    run.checkpoint_every,
                    None if logger is None else lambda state: state.update(log=logger.state_dict()),
                    tuple(sinks),
                )
            finally:
                if logger is not None:
                    logger.close()
                for sink in sinks:
                    sink.close()
        # cross-play games once (a rerun of a finished run finds them in its checkpoint)
        games = (state or {}).get("crossplay")
        if games is None and run.test_episodes:
            games = crossplay(trainer)
    except FloatingPointError as err:
        raise RuntimeError(
            f"training stopped: {err}. The last good checkpoint is kept in {ckpt}"
            if ckpt.is_file()
            else f"training stopped: {err} (before the first checkpoint)"
        ) from None
    except interrupts.Interrupted as stop:
        # between two locksteps, or after the last (cross-play changes no trainer state),
        # the trainer's state is whole: save it (a rerun plays the cross-play games)
        if stop.saved is None and (stop.at_rest or trainer.finished()):
            checkpoints.save(ckpt, trainer.state_dict())
            stop.saved = str(ckpt)
        raise
    final = trainer.state_dict()
    if games is not None:
        final["crossplay"] = games
    checkpoints.save(ckpt, final)
    return write_results(out, run, trainer, trainer.policy_state(), games)


def write_results(
    out: Path, run: RunConfig, trainer: Trainer, networks: dict, games, extra: dict | None = None
) -> dict:
    """The finished run's `policy.pt` ({"run", "networks"}), `episodes.csv` (every record
    of `trainer`), and `summary.json`: the test metrics (the training's without test
    episodes), with the cross-play `games` (`crossplay.crossplay`) and `extra`'s keys;
    returns the summary."""
    checkpoints.save(out / "policy.pt", {"run": run.to_dict(), "networks": networks})
    write_csv(out / "episodes.csv", trainer.records)
    summary = trainer.summary("test") if run.test_episodes else trainer.summary("train")
    if games is not None:
        per_run, pooled = games
        summary["crossplay"] = pooled
        for entry, mine in zip(summary["per_run"], per_run, strict=True):
            entry["crossplay"] = mine
    summary.update(extra or {})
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
    trained = read_run_config(run_dir)
    if episodes is not None and episodes < 1:
        raise ValueError(f"--episodes={episodes} is invalid: expected >= 1")
    if log is not None:
        log.check_runs(len(trained.seeds))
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
    check_log_episodes(log, run)
    trainer = Trainer(run)
    networks = {}
    needs = [side for side in ("pursuer", "evader") if trainer.sides[side].learner is not None]
    if needs:
        policy_path = run_dir / "policy.pt"
        if not policy_path.is_file():
            raise ValueError(f"{run_dir} has no policy.pt: train it to the end first")
        stored = checkpoints.load(policy_path, trainer.device, "policy")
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
        try:
            trainer.sides[side].learner.load_policy_state(networks[side])
        except ValueError as err:
            raise ValueError(f"{policy_path}: its {side} {err}") from None
    out = Path(out) if out is not None else run_dir / f"eval-{p}-vs-{e}"
    identity = {"run": run.to_dict(), "source": str(run_dir)}

    def check() -> None:
        refuse_foreign_folder(out, "eval")
        refuse_other_results(out, "eval", identity)

    with hold(out, "eval", check=check) if save else contextlib.nullcontext():
        if save:
            remove_stale_temporaries(out)
        return _evaluate(
            trainer, run_dir, out, identity, provenance, progress, recorder, log, log_layout, save
        )


def _evaluate(
    trainer: Trainer,
    run_dir: Path,
    out: Path,
    identity: dict,
    provenance: dict,
    progress: bool,
    recorder,
    log: LogSelection | None,
    log_layout: str,
    save: bool,
) -> tuple[dict, Path]:
    run = trainer.run
    logger = _logger(
        out / "logs", log, log_layout, {"run_dir": str(run_dir), "run": run.to_dict()}, provenance
    )
    if logger is not None and recorder is not None:
        raise ValueError("evaluate: pass a recorder or a log selection, not both")
    if logger is not None:
        logger.attach(trainer)
    else:
        trainer.recorder = recorder
    sinks = (EpisodeCsv(out / "episodes.csv", []),) if save else ()
    try:
        _drive(trainer, None, progress, every=10**9, sinks=sinks)
    finally:
        if logger is not None:
            logger.close()
        for sink in sinks:
            sink.close()
    summary = trainer.summary("test")
    if not save:
        return summary, out
    write_json(out / "config.json", {**identity, **provenance})
    write_csv(out / "episodes.csv", trainer.records)
    write_json(out / "summary.json", summary)
    return summary, out
