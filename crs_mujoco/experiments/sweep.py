"""Running a sweep: every chunk of a grid trained and tested, one result row per run.

A run's row (`rows`: atomically written, `DIR/rows/<cell>-s<seed>.json`) is written as
soon as its test episodes are done. `DIR/grid.json` describes the grid; a sweep into a
folder holding another grid is refused, and the folder is held (`lock.hold`) for the
whole sweep, shared only with the sweeps of the same grid (its shards). A rerun skips
every run whose row exists and never rewrites a row. A chunk's Trainer is checkpointed
every `checkpoint_minutes` (`DIR/checkpoints/`), and when SIGINT or SIGTERM stops the
sweep (`interrupts`), so a stopped or killed sweep resumes a chunk where its checkpoint
left it; runs of a chunk without a checkpoint are trained again from the start.

Backends: `local` trains the chunks one after another in this process; `ray` sends each
chunk to a Ray task (an existing cluster at `ray_address`, or a local Ray instance whose
servers listen on 127.0.0.1 only) and writes the rows as tasks finish. A run's result
does not depend on the other runs of its chunk (docs/batching.md), so both backends give
the same rows.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import socket
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from crs_mujoco.experiments import checkpoints, interrupts
from crs_mujoco.experiments.grid import (
    MAX_RUNS,
    Cell,
    Chunk,
    chunks,
    expand,
    parse_settings,
)
from crs_mujoco.experiments.lock import hold, run_key
from crs_mujoco.experiments.rows import (  # noqa: F401 (the rows' API, also reached from here)
    RESULT_KEYS,
    ROW_FORMAT,
    ROW_KEYS,
    adopt_rows,
    check_row,
    done_runs,
    make_row,
    result_part,
    row_name,
)
from crs_mujoco.files import (
    provenance,
    read_json,
    refuse_foreign_folder,
    remove_stale_temporaries,
    write_json,
)

BACKENDS = ("local", "ray")


# -- training one chunk ---------------------------------------------------------------
def train_chunk(
    chunk: Chunk,
    done: set[tuple[str, int]],
    on_row: Callable[[dict], None],
    on_episodes: Callable[[int], None] | None = None,
    checkpoint: Path | None = None,
    checkpoint_minutes: float = 10.0,
) -> int:
    """Train and test the chunk's runs not in `done`, then play their cross-play games
    (`learn.crossplay`); `on_row(row)` for each run at the end.

    Returns the env steps taken (cross-play games included). With `checkpoint`, the
    Trainer is saved there every `checkpoint_minutes`, and after the lockstep in flight
    when SIGINT or SIGTERM stops the sweep (`interrupts`: then Interrupted is raised),
    and resumed from it when it holds this chunk.
    """
    from crs_mujoco.learn.crossplay import crossplay_records
    from crs_mujoco.learn.trainer import Trainer

    start = time.perf_counter()
    by_key = {f"{c.cell_id}-s{s}": (c, s) for c, s in chunk.members}
    state = None
    members = [(c, s) for c, s in chunk.members if (c.cell_id, s) not in done]
    saved = _load_chunk_checkpoint(checkpoint, chunk) if checkpoint is not None else None
    # the checkpointed Trainer holds the runs that were pending when it started
    if saved is not None and saved.get("members") and set(saved["members"]) <= set(by_key):
        state = saved["state"]
        members = [by_key[k] for k in saved["members"]]
    if not members:
        return 0
    if members[0][0].run.marl_sides:  # a chunk's cells share their policies (grid.group_key)
        return _train_marl_chunk(
            chunk, members, state, done, on_row, on_episodes, checkpoint, checkpoint_minutes
        )
    keys = [f"{c.cell_id}-s{s}" for c, s in members]
    # one RunConfig per cell, holding the seeds of its runs in this chunk
    order: dict[str, list[int]] = {}
    by_id = {}
    for c, s in members:
        order.setdefault(c.cell_id, []).append(s)
        by_id[c.cell_id] = c
    runs = [dataclasses.replace(by_id[cid].run, seeds=tuple(seeds)) for cid, seeds in order.items()]
    trainer = Trainer(runs)
    if state is not None:
        trainer.load_state_dict(state)
    cells = [by_id[cid] for cid in order]
    written = {(cells[c].cell_id, s) for c, s in trainer.members} & done
    seen = len(trainer.records)
    last_save = time.perf_counter()

    def save() -> None:
        checkpoints.save(checkpoint, {"members": keys, "state": trainer.state_dict()})

    try:
        # with a checkpoint, a signal waits for the lockstep in flight (interrupts.deferred)
        with interrupts.deferred() if checkpoint is not None else contextlib.nullcontext():
            while trainer.advance():
                if len(trainer.records) != seen:
                    if on_episodes is not None:
                        on_episodes(len(trainer.records) - seen)
                    seen = len(trainer.records)
                if checkpoint is None:
                    continue
                if interrupts.pending() is not None:
                    save()
                    interrupts.stop(str(checkpoint))
                if time.perf_counter() - last_save > 60 * checkpoint_minutes:
                    save()
                    last_save = time.perf_counter()
        games = crossplay_records(trainer)
    except interrupts.Interrupted as stop:
        # between two locksteps, or after the last (cross-play changes no trainer state),
        # the trainer's state is whole: save it (a rerun plays the cross-play games)
        if checkpoint is not None and stop.saved is None and (stop.at_rest or trainer.finished()):
            save()
            stop.saved = str(checkpoint)
        raise
    rest = [
        k
        for k in range(trainer.K)
        if (cells[trainer.members[k][0]].cell_id, trainer.members[k][1]) not in written
    ]
    if rest:
        _emit(trainer, cells, rest, chunk, start, written, on_row, games)
    if checkpoint is not None and checkpoint.is_file():
        checkpoint.unlink()
    played = sum(r["length"] for runs in games.values() for records in runs for r in records)
    return int(sum(r["length"] for r in trainer.records) + played)


def _train_marl_chunk(
    chunk, members, state, done, on_row, on_episodes, checkpoint, checkpoint_minutes
) -> int:
    """`train_chunk` of BenchMARL cells (`marl_runs.train_chunk`): the same rows, each
    with the env steps its run trained for as `env_steps.train`."""
    from crs_mujoco.experiments.marl_runs import train_chunk as train_marl

    def emit(trainer, cells, games, start, frames) -> None:
        written = {(cells[c].cell_id, s) for c, s in trainer.members} & done
        rest = [
            k
            for k in range(trainer.K)
            if (cells[trainer.members[k][0]].cell_id, trainer.members[k][1]) not in written
        ]
        trained = {(cells[c].cell_id, s): frames[k] for k, (c, s) in enumerate(trainer.members)}

        def with_frames(row: dict) -> None:
            row["env_steps"]["train"] = int(trained[row["cell_id"], row["seed"]])
            on_row(row)

        if rest:
            _emit(trainer, cells, rest, chunk, start, written, with_frames, games)

    return train_marl(
        chunk, members, state, on_row, on_episodes, checkpoint, checkpoint_minutes, emit
    )


def _load_chunk_checkpoint(path: Path, chunk: Chunk) -> dict | None:
    """The chunk checkpoint at `path`, or None: none there, or a damaged one, which is
    reported, set aside as `NAME.damaged` (so that no rerun trips on it again) and
    replaced by training the chunk from its start."""
    if not path.is_file():
        return None
    try:
        saved = checkpoints.load(path, "cpu", "sweep chunk checkpoint")
        if not isinstance(saved, dict) or "state" not in saved:
            raise checkpoints.CheckpointError(f"{path} holds no chunk state")
        return saved
    except checkpoints.CheckpointError as err:
        damaged = path.with_name(path.name + ".damaged")
        reason = str(err).removeprefix(str(path)).lstrip(": ")
        print(
            f"warning: {path} is damaged ({reason}): training chunk {chunk.chunk_id} from "
            f"its start (the file is kept as {damaged.name})",
            file=sys.stderr,
        )
        os.replace(path, damaged)
        return None


def _emit(trainer, cells, runs: list[int], chunk: Chunk, start: float, written: set, on_row, games):
    from crs_mujoco.learn.crossplay import metrics_of

    wanted = set(runs)
    per_run: dict[int, list[dict]] = {k: [] for k in runs}
    for r in trainer.records:
        if r["run"] in wanted:
            per_run[r["run"]].append(r)
    wall = time.perf_counter() - start
    for k in runs:
        c, seed = trainer.members[k]
        crossplay = {key: metrics_of(each[k]) for key, each in games.items()}
        on_row(make_row(cells[c], seed, per_run[k], chunk, wall, crossplay))
        written.add((cells[c].cell_id, seed))


def _ray_chunk(chunk: Chunk, done: set[tuple[str, int]]) -> tuple[list[dict], int]:
    """A chunk's rows, computed in a Ray worker (no checkpoint: the worker's disk is its own)."""
    rows: list[dict] = []
    steps = train_chunk(chunk, done, rows.append)
    return rows, steps


# -- the sweep ------------------------------------------------------------------------
def grid_description(cells: Sequence[Cell], presets: Sequence[str], setting, quick: bool):
    return {
        "presets": list(presets),
        "setting": ",".join(parse_settings(setting)),
        "quick": quick,
        "cells": {
            c.cell_id: {"setting": c.setting, "axes": c.axes, "run": c.run.to_dict()} for c in cells
        },
    }


def take_chunk_lock(lock: Path) -> int | None:
    """Claim a chunk for this process: None when taken (the lock file now names this
    process), or the pid of another live process on this machine that holds it. A lock
    left by a process that is gone, or by another machine's (the host is in the file;
    a shared folder is split with --shard instead), is taken over."""
    lock.parent.mkdir(parents=True, exist_ok=True)
    me = f"{socket.gethostname()} {os.getpid()}\n"
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                host, pid = lock.read_text().split()
                pid = int(pid)
            except (OSError, ValueError):
                host, pid = "", -1
            if host == socket.gethostname() and pid != os.getpid() and _alive(pid):
                return pid
            lock.unlink(missing_ok=True)  # stale: its process is gone
            continue
        with os.fdopen(fd, "w") as f:
            f.write(me)
        return None
    return -1  # another process took it between our two tries


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def check_grid(out: Path, grid: dict) -> dict:
    """The grid.json to write: refuses a folder that holds a different grid."""
    path = out / "grid.json"
    if not path.is_file():
        if (out / "rows").is_dir() and any((out / "rows").glob("*.json")):
            raise ValueError(f"{out} holds result rows but no grid.json: choose another --out")
        return grid
    saved = read_json(path)
    if not isinstance(saved, dict):
        raise ValueError(f"{path} holds {type(saved).__name__}, not a grid description")
    old, new = set(saved.get("cells", {})), set(grid["cells"])
    if old != new:
        raise ValueError(
            f"{out} holds results of a different grid ({len(old - new)} of its {len(old)} cells "
            f"are not in this one, {len(new - old)} of these {len(new)} are new; presets "
            f"{saved.get('presets')}, setting {saved.get('setting')!r}, quick "
            f"{saved.get('quick')}): choose another --out"
        )
    return {**grid, "seeds": sorted(set(saved.get("seeds", [])) | set(grid.get("seeds", [])))}


def _connect_ray(address: str | None):
    try:
        import ray
    except ImportError:
        raise ValueError("--backend ray needs Ray: pip install 'crs-mujoco[ray]'") from None
    if address and "://" not in address and address != "auto":
        host, _, port = address.rpartition(":")
        try:
            socket.create_connection((host or "127.0.0.1", int(port)), timeout=5).close()
        except (OSError, ValueError) as err:
            raise ValueError(f"cannot reach a Ray cluster at {address!r}: {err}") from None
    try:
        if address:
            ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
        else:
            _init_local_ray(ray)
    except Exception as err:  # ray raises ConnectionError, RuntimeError, ValueError...
        raise ValueError(
            f"cannot start or reach Ray at {address or 'a local instance'}: {err}"
        ) from None
    return ray


LOOPBACK = ("127.0.0.1", "::1", "localhost")


def _init_local_ray(ray) -> None:
    """Start a Ray instance on this machine whose servers (GCS, raylet, object manager,
    workers, agents, the driver) listen on the loopback interface only.

    Ray binds its servers to the node's IP address, and on Linux it turns a node IP of
    127.0.0.1 into the machine's network address (for clusters); only where "clusters are
    off" (`ray_constants.ENABLE_RAY_CLUSTER`, the `RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER`
    switch, false by default on macOS and Windows) does it keep the loopback address. So
    that switch is off while the instance starts, and the node address is checked after:
    an instance that is not on the loopback interface is shut down and refused."""
    from ray._private import ray_constants

    saved = ray_constants.ENABLE_RAY_CLUSTER
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        ray.init(
            ignore_reinit_error=True,
            log_to_driver=False,
            include_dashboard=False,
            dashboard_host="127.0.0.1",
            _node_ip_address="127.0.0.1",
        )
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = saved
    node = ray.util.get_node_ip_address()
    if node not in LOOPBACK:
        ray.shutdown()
        raise RuntimeError(
            f"the local instance's node address is {node}, not 127.0.0.1: its servers would "
            "listen on the network (Ray "
            f"{ray.__version__}); use --backend local, or start a cluster bound as you "
            "choose and pass --ray-address"
        )


def run_sweep(
    presets: Sequence[str],
    out: Path,
    seeds: int = 1,
    setting: str | Sequence[str] = "grid",
    quick: bool = False,
    backend: str = "local",
    ray_address: str | None = None,
    overrides: Sequence[str] = (),
    train_episodes: int | None = None,
    test_episodes: int | None = None,
    max_runs: int = MAX_RUNS,
    checkpoint_minutes: float = 10.0,
    progress: bool = True,
    shard: tuple[int, int] = (0, 1),
    mix_teams: bool = False,
    rows_from: Sequence[Path] = (),
) -> dict:
    """Expand, train and test every missing (cell, seed) of the grid into `out`; a summary.

    `shard=(i, n)` trains only the chunks whose index is i modulo n, so that n processes
    (or machines sharing the folder) can split one grid; each writes its own rows.
    """
    from crs_mujoco.sim.mjcf import check_buildable

    if not (isinstance(checkpoint_minutes, (int, float)) and math.isfinite(checkpoint_minutes)) or (
        checkpoint_minutes < 0
    ):
        raise ValueError(
            f"--checkpoint-minutes={checkpoint_minutes!r} is invalid: expected a finite number >= 0"
        )
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}: expected one of {BACKENDS}")
    if seeds < 1:
        raise ValueError(f"--seeds={seeds} must be >= 1")
    out = Path(out)
    cells = expand(presets, setting, quick, overrides, train_episodes, test_episodes)
    seed_list = list(range(seeds))
    grid = {**grid_description(cells, presets, setting, quick), "seeds": seed_list}
    index, count = shard
    if not (count >= 1 and 0 <= index < count):
        raise ValueError(f"--shard {index}/{count} is invalid: expected I/N with 0 <= I < N")
    for game in dict.fromkeys(c.run.game for c in cells):
        check_buildable(game)
    marl_cells = [c for c in cells if c.run.marl_sides]
    if marl_cells:
        from crs_mujoco.experiments.runs import check_marl, require_benchmarl

        require_benchmarl(marl_cells[0].run, "sweep")
        for cell in marl_cells:
            check_marl(cell.run)

    def check() -> None:
        refuse_foreign_folder(out, "sweep")
        check_grid(out, grid)

    # the sweeps of this grid (its shards) share the folder; any other command is refused
    with hold(out, "sweep", run_key(sorted(grid["cells"])), check=check):
        remove_stale_temporaries(out)
        _warn_exploration(cells)
        return _sweep(
            cells,
            check_grid(out, grid),
            out,
            seed_list,
            shard,
            backend,
            ray_address,
            max_runs,
            mix_teams,
            rows_from,
            checkpoint_minutes,
            progress,
        )


def _warn_exploration(cells: Sequence[Cell]) -> None:
    """One line when some cells' exploration does not end within their training
    (`runs.exploration_warning`), naming how many."""
    from crs_mujoco.experiments.runs import exploration_warning

    short = [w for w in (exploration_warning(c.run) for c in cells) if w is not None]
    if short:
        print(f"{short[0]} (in {len(short)} of {len(cells)} cells)", file=sys.stderr)


def _sweep(
    cells: list[Cell],
    grid: dict,
    out: Path,
    seed_list: list[int],
    shard: tuple[int, int],
    backend: str,
    ray_address: str | None,
    max_runs: int,
    mix_teams: bool,
    rows_from: Sequence[Path],
    checkpoint_minutes: float,
    progress: bool,
) -> dict:
    from tqdm.auto import tqdm

    index, count = shard
    rows_dir = out / "rows"
    if rows_from:
        adopt_rows(rows_from, cells, seed_list, rows_dir)
    done = done_runs(rows_dir)
    work = [
        ch
        for i, ch in enumerate(chunks(cells, seed_list, max_runs, mix_teams))
        if i % count == index and any((c.cell_id, s) not in done for c, s in ch.members)
    ]
    ray = _connect_ray(ray_address) if backend == "ray" and work else None
    write_json(out / "grid.json", {**grid, "provenance": provenance()})
    total_runs = len(cells) * len(seed_list)
    pending = [(c, s) for ch in work for c, s in ch.members if (c.cell_id, s) not in done]
    if count > 1:
        total_runs = len(done) + len(pending)  # this shard's view
    episodes = sum(c.run.train_episodes + c.run.test_episodes for c, _ in pending)
    bar = tqdm(total=episodes, unit="ep", disable=not progress, desc="sweep", smoothing=0.05)
    new_rows = []

    def on_row(row: dict) -> None:
        path = rows_dir / row_name(row["cell_id"], row["seed"])
        if path.exists():  # never rewrite a result row
            return
        write_json(path, row)
        new_rows.append(row)
        bar.set_postfix(rows=f"{len(done) + len(new_rows)}/{total_runs}", refresh=False)

    start = time.perf_counter()
    env_steps = 0
    if backend == "local":
        for i, ch in enumerate(work):
            bar.set_description(f"sweep chunk {i + 1}/{len(work)} ({len(ch.members)} runs)")
            lock = out / "checkpoints" / f"{ch.chunk_id}.lock"
            owner = take_chunk_lock(lock)
            if owner is not None:
                print(
                    f"chunk {ch.chunk_id} is being trained by process {owner} on this machine: "
                    "skipping it (its rows will land when that process ends the chunk)",
                    file=sys.stderr,
                )
                continue
            # another process may have ended this chunk since the work list was made (it
            # held the lock then): its rows are in, and training it again would waste hours
            done |= done_runs(rows_dir)
            if all(key in done for key in ((c.cell_id, s) for c, s in ch.members)):
                lock.unlink(missing_ok=True)
                print(
                    f"chunk {ch.chunk_id} was ended by another process: skipping it",
                    file=sys.stderr,
                )
                continue
            try:
                env_steps += train_chunk(
                    ch,
                    done,
                    on_row,
                    bar.update,
                    out / "checkpoints" / f"{ch.chunk_id}.pt",
                    checkpoint_minutes,
                )
            finally:
                lock.unlink(missing_ok=True)
    elif work:
        remote = ray.remote(num_cpus=1)(_ray_chunk)
        tasks = {remote.remote(ch, done): ch for ch in work}
        while tasks:
            ready, _ = ray.wait(list(tasks), num_returns=1)
            ch = tasks.pop(ready[0])
            rows, steps = ray.get(ready[0])
            env_steps += steps
            for row in rows:
                on_row(row)
            bar.update(
                sum(
                    c.run.train_episodes + c.run.test_episodes
                    for c, s in ch.members
                    if (c.cell_id, s) not in done
                )
            )
    bar.close()
    wall = time.perf_counter() - start
    return {
        "out": str(out),
        "cells": len(cells),
        "runs": total_runs,
        "skipped": total_runs - len(pending),
        "new_rows": len(new_rows),
        "chunks": len(work),
        "wall_s": wall,
        "env_steps": env_steps,
        "env_steps_per_s": env_steps / wall if wall > 0 else math.nan,
        "rows": new_rows,
        "shard": list(shard),
    }
