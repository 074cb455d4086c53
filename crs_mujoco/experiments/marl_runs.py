"""Run folders and sweep chunks of runs whose sides BenchMARL trains (docs/marl.md).

Needs BenchMARL (`.venv-benchmarl`); `runs.train` and `sweep.train_chunk` come here for
such runs. The training phase is BenchMARL's (`marl.MarlTraining`, the runs one after
the other); everything after it is the CRS-DQN runs' own code: the test phase is a
`Trainer`'s, with the trained actors played frozen (`learn.actor.ActorLearner`) on the
runs' test seeds, so a run's test episodes are a CRS-DQN run's of the same config and
seed; the cross-play games are `learn.crossplay`'s; `episodes.csv`, TensorBoard, the
MCAP logs of the test episodes, `policy.pt`, `summary.json` and the sweep's rows are
written by the same code as a CRS-DQN run's.

A checkpoint (`checkpoint.pt`, a sweep chunk's) holds the test Trainer's state (as a
CRS-DQN run's checkpoint does) and, under "marl", the training's
(`MarlTraining.state_dict`); it is written every `checkpoint_every` training episodes
of the run in training (after the iteration in which they end), when a run's training
ends, and when SIGINT or SIGTERM stops the work (after the iteration in flight).
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Callable
from pathlib import Path

from tqdm.auto import tqdm

from crs_mujoco.experiments import checkpoints, interrupts
from crs_mujoco.experiments.marl import MarlTraining
from crs_mujoco.experiments.progress import EpisodeCsv, TensorBoardLog
from crs_mujoco.files import write_json
from crs_mujoco.learn.crossplay import crossplay, crossplay_records
from crs_mujoco.learn.run import RunConfig
from crs_mujoco.learn.trainer import Trainer


def test_cell(run: RunConfig) -> RunConfig:
    """The run as its test phase plays it: no training, every side frozen."""
    return dataclasses.replace(run, train_episodes=0, frozen=("pursuer", "evader"))


def state_of(trainer: Trainer, training: MarlTraining) -> dict:
    """A checkpoint's state: the test Trainer's, with the training's under "marl"."""
    return {**trainer.state_dict(), "marl": training.state_dict()}


def load_state(trainer: Trainer, training: MarlTraining, state: dict) -> None:
    if "marl" not in state:
        raise ValueError("checkpoint holds no BenchMARL training: it is not this run's")
    training.load_state_dict(state["marl"])
    trainer.load_state_dict(state)


def hand_over(trainer: Trainer, training: MarlTraining) -> None:
    """Give the test Trainer the trained actors."""
    for side, networks in training.policy_state().items():
        trainer.sides[side].learner.load_policy_state(networks)


def drive_training(
    training: MarlTraining,
    every: int,
    progress: bool,
    sinks: tuple = (),
    save: Callable[[], str] | None = None,
    on_episodes: Callable[[int, int], None] | None = None,
    minutes: float | None = None,
) -> None:
    """Train every run of `training` to its budget. `sinks` get the training episodes as
    they end and the losses; `save()` writes a checkpoint and returns its path: every
    `every` episodes of the run in training and at each run's end, or every `minutes`
    where given (a sweep chunk's), and when a signal came (inside `interrupts.deferred()`;
    then `interrupts.Interrupted` is raised). `on_episodes(run, episodes)` says how many
    training episodes a run has ended so far."""
    names = " + ".join(sorted(set(training.cells[0].marl_sides.values())))
    bar = tqdm(
        total=training.budget(),
        initial=training.frames_done(),
        unit="frame",
        unit_scale=True,
        disable=not progress,
        desc=f"train ({names})",
    )
    seen, losses_seen, frames = len(training.records), len(training.losses), bar.n
    mark = None if training.finished() else int(training.done_count[training.k]) // every
    last_save = time.perf_counter()
    while not training.finished():
        k = training.k
        training.advance()
        new = training.records[seen:]
        for sink in sinks:
            sink.add(new)
            if hasattr(sink, "add_losses"):
                sink.add_losses(training.losses[losses_seen:])
        seen, losses_seen = len(training.records), len(training.losses)
        if on_episodes is not None:
            on_episodes(k, int(training.done_count[k]))
        done = training.frames_done()
        bar.update(done - frames)
        frames = done
        bar.set_postfix(run=f"{min(training.k + 1, training.K)}/{training.K}", refresh=False)
        if save is None:
            continue
        if interrupts.pending() is not None:
            saved = save()
            bar.close()
            interrupts.stop(saved)
        ended = training.k != k
        if minutes is not None:
            due = time.perf_counter() - last_save > 60 * minutes
        else:
            now = None if training.finished() else int(training.done_count[training.k]) // every
            due = ended or (now is not None and mark is not None and now > mark)
            mark = now
        if due:
            save()
            last_save = time.perf_counter()
    bar.close()


# -- a run folder ----------------------------------------------------------------------------
def train_run(
    run, out: Path, meta: dict, progress: bool, logger, tensorboard: bool, drive, write_results
) -> dict:
    """`runs.train`'s work for a BenchMARL run inside its held folder (see the module
    docstring), with the CRS-DQN runs' own test-phase loop (`drive`, `runs._drive`) and
    writer of the results (`runs.write_results`); returns the summary."""
    ckpt = out / "checkpoint.pt"
    trainer = Trainer(test_cell(run))
    training = MarlTraining([run], trainer.members)
    state = checkpoints.load(ckpt, trainer.device) if ckpt.is_file() else None
    if state is not None:
        load_state(trainer, training, state)
        print(f"resuming from {ckpt}: {len(training.records) + len(trainer.records)} episodes done")
    write_json(out / "config.json", meta)
    records = training.records + trainer.records
    sinks = [EpisodeCsv(out / "episodes.csv", records)]
    if tensorboard:
        steps = [*training.frames, *[0] * (training.K - len(training.frames))]
        if training.current is not None:
            steps[training.k] = training.current.frames
        sinks.append(TensorBoardLog(out / "tensorboard", trainer.K, records, steps))

    def save(extra: dict | None = None) -> str:
        checkpoints.save(ckpt, {**state_of(trainer, training), **(extra or {})})
        return str(ckpt)

    def test_checkpoint(state: dict) -> None:  # _drive's checkpoint of the test phase
        state["marl"] = training.state_dict()
        if logger is not None:
            state["log"] = logger.state_dict()

    try:
        with interrupts.deferred():
            try:
                drive_training(training, run.checkpoint_every, progress, tuple(sinks), save)
                hand_over(trainer, training)
                if logger is not None:
                    logger.attach(trainer)
                    if state is not None:
                        logger.load_state_dict(state.get("log"))
                        logger.repair_index()
                drive(trainer, out, progress, 10**9, test_checkpoint, tuple(sinks), "test")
            finally:
                training.close()
                if logger is not None:
                    logger.close()
                for sink in sinks:
                    sink.close()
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
        if stop.saved is None and (stop.at_rest or trainer.finished()):
            stop.saved = save()
        raise
    final = state_of(trainer, training)
    if games is not None:
        final["crossplay"] = games
    checkpoints.save(ckpt, final)
    trainer.records = training.records + trainer.records
    extra = {"training": training_summary(run, training)}
    return write_results(out, run, trainer, training.policy_state(), games, extra)


def training_summary(run: RunConfig, training: MarlTraining) -> dict:
    """What `summary.json` says of a BenchMARL training: the algorithms, the budget rule's
    env steps, the env steps each run trained for (whole iterations) and its episodes."""
    return {
        "algorithms": dict(run.marl_sides),
        "budget_env_steps": run.marl_budget(),
        "env_steps": list(training.frames),
        "episodes": [int(n) for n in training.done_count],
    }


# -- a sweep chunk ---------------------------------------------------------------------------
def train_chunk(chunk, members, state, on_row, on_episodes, checkpoint, minutes, emit) -> int:
    """`sweep.train_chunk`'s work for a chunk of BenchMARL cells: `members` [(cell,
    seed)] the runs to train, `state` a checkpoint's state of them (or None); rows are
    made by `emit(trainer, cells, games, start, frames)` (frames: the env steps each run
    trained for). Returns the env steps taken."""
    start = time.perf_counter()
    keys = [f"{c.cell_id}-s{s}" for c, s in members]
    order: dict[str, list[int]] = {}
    by_id = {}
    for c, s in members:
        order.setdefault(c.cell_id, []).append(s)
        by_id[c.cell_id] = c
    cells = [by_id[cid] for cid in order]
    runs = [dataclasses.replace(c.run, seeds=tuple(order[c.cell_id])) for c in cells]
    trainer = Trainer([test_cell(r) for r in runs])
    training = MarlTraining(runs, trainer.members)
    if state is not None:
        load_state(trainer, training, state)
    reported = [0] * training.K

    def save() -> str:
        checkpoints.save(checkpoint, {"members": keys, "state": state_of(trainer, training)})
        return str(checkpoint)

    def episodes(k: int, count: int) -> None:
        # the sweep's bar counts train_episodes per run: a run's episodes up to that many
        target = training.cells[training.members[k][0]].train_episodes
        now = target if k < training.k else min(count, target)
        if on_episodes is not None and now > reported[k]:
            on_episodes(now - reported[k])
        reported[k] = max(reported[k], now)

    saving = checkpoint is not None
    seen = len(trainer.records)
    try:
        with interrupts.deferred() if saving else contextlib.nullcontext():
            try:
                drive_training(training, 1, False, (), save if saving else None, episodes, minutes)
            finally:
                training.close()
            hand_over(trainer, training)
            last_save = time.perf_counter()
            while trainer.advance():
                if on_episodes is not None and len(trainer.records) != seen:
                    on_episodes(len(trainer.records) - seen)
                    seen = len(trainer.records)
                if not saving:
                    continue
                if interrupts.pending() is not None:
                    interrupts.stop(save())
                if time.perf_counter() - last_save > 60 * minutes:
                    save()
                    last_save = time.perf_counter()
        games = crossplay_records(trainer)
    except interrupts.Interrupted as stop:
        if saving and stop.saved is None and (stop.at_rest or trainer.finished()):
            stop.saved = save()
        raise
    trained = sum(training.frames)
    trainer.records = training.records + trainer.records
    emit(trainer, cells, games, start, training.frames)
    if saving and checkpoint.is_file():
        checkpoint.unlink()
    played = sum(r["length"] for each in games.values() for records in each for r in records)
    tested = sum(r["length"] for r in trainer.records if r["phase"] == "test")
    return int(trained + tested + played)
