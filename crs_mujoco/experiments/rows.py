"""Result rows of a sweep: one JSON file per finished run, `DIR/rows/<cell>-s<seed>.json`.

A row holds the run's cell, its test metrics, its cross-play results and its training
curves (`make_row`). Rows are written atomically and never rewritten; a damaged one is
set aside and its run trained again (`done_runs`); rows of other sweeps or committed
results can be adopted into a sweep so that it continues where they end (`adopt_rows`).
"""

from __future__ import annotations

import dataclasses
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from crs_mujoco.experiments.grid import Cell, Chunk
from crs_mujoco.files import read_json, read_rows, write_json

ROW_FORMAT = 1


# -- result rows ----------------------------------------------------------------------
def row_name(cid: str, seed: int) -> str:
    return f"{cid}-s{seed}.json"


def _curve(values: list[float]) -> list[float]:
    return [round(float(v), 3) for v in values]


def make_row(
    cell: Cell,
    seed: int,
    records: list[dict],
    chunk: Chunk,
    wall_s: float,
    crossplay: dict[str, dict] | None = None,
) -> dict:
    """The result of one finished run: its cell, test metrics, cross-play results
    (`learn.crossplay`) and training curves."""
    import numpy as np

    from crs_mujoco.game.metrics import summarize

    train = sorted((r for r in records if r["phase"] == "train"), key=lambda r: r["episode"])
    test = sorted((r for r in records if r["phase"] == "test"), key=lambda r: r["episode"])
    steps = np.array([r["steps"] for r in test], dtype=np.float64)
    summary = summarize(
        [r["success"] for r in test], steps.tolist(), [r["evader_exit"] for r in test]
    )
    summary["successes"] = int(sum(r["success"] for r in test))
    summary["exits"] = int(sum(r["evader_exit"] for r in test))
    summary["steps_sd"] = float(steps.std(ddof=1)) if len(steps) > 1 else 0.0
    summary["mean_length"] = float(np.mean([r["length"] for r in test])) if test else None
    run = dataclasses.replace(cell.run, seeds=(seed,))
    return {
        "format": ROW_FORMAT,
        "cell_id": cell.cell_id,
        "seed": seed,
        "setting": cell.setting,
        "experiments": cell.experiments,
        "axes": cell.axes,
        "run": run.to_dict(),
        "test": summary,
        "crossplay": crossplay or {},
        "train": {
            "episodes": len(train),
            "success_rate": float(np.mean([r["success"] for r in train])) if train else None,
            "pursuer_reward": _curve([r["pursuer_mean_reward"] for r in train]),
            "evader_reward": _curve([r["evader_mean_reward"] for r in train]),
            "length": [int(r["length"]) for r in train],
        },
        "env_steps": {
            "train": int(sum(r["length"] for r in train)),
            "test": int(sum(r["length"] for r in test)),
        },
        "chunk": {"id": chunk.chunk_id, "runs": len(chunk.members), "wall_s": round(wall_s, 2)},
    }


RESULT_KEYS = (
    "cell_id",
    "seed",
    "setting",
    "experiments",
    "axes",
    "run",
    "test",
    "crossplay",
    "train",
)
"""Row fields that are results (the rest says where and how fast it ran)."""


def result_part(row: dict) -> dict:
    """The result fields of a row (`crossplay` is empty in rows of earlier versions)."""
    return {k: row.get(k, {} if k == "crossplay" else None) for k in RESULT_KEYS}


ROW_KEYS = ("format", "cell_id", "seed", "test")
"""Fields every row has (a row without them is damaged)."""


def check_row(path: Path) -> dict:
    """The row in `path`; a ValueError naming the path when it is not a whole row of its
    file name's run (an empty or truncated file, or something else)."""
    row = read_json(path)
    if not isinstance(row, dict):
        raise ValueError(f"{path} holds {type(row).__name__}, not a result row")
    missing = [k for k in ROW_KEYS if k not in row]
    if missing:
        raise ValueError(f"{path} has no {', '.join(missing)}: not a result row")
    if row_name(row["cell_id"], row["seed"]) != path.name:
        raise ValueError(
            f"{path} holds the row of {row_name(row['cell_id'], row['seed'])}, not of its name"
        )
    return row


def done_runs(rows_dir: Path) -> set[tuple[str, int]]:
    """(cell id, seed) of every whole row in `rows_dir`. A damaged row is reported,
    set aside as `NAME.damaged` and left out, so its run is trained again."""
    done = set()
    for path in sorted(rows_dir.glob("*.json")) if rows_dir.is_dir() else []:
        try:
            row = check_row(path)
        except ValueError as err:
            reason = str(err).removeprefix(str(path)).lstrip(": ")
            damaged = path.with_name(path.name + ".damaged")
            print(
                f"warning: {path} is damaged ({reason}): training its run again "
                f"(the file is kept as {damaged.name})",
                file=sys.stderr,
            )
            os.replace(path, damaged)
            continue
        done.add((row["cell_id"], int(row["seed"])))
    return done


def adopt_rows(
    sources: Sequence[Path], cells: Sequence[Cell], seeds: Sequence[int], rows_dir: Path
) -> int:
    """Write into `rows_dir` the rows of `sources` (consolidated `rows.jsonl.gz` files, as
    committed under analysis/results/, or other sweep folders) that are runs of this grid
    and missing there, so that a sweep continues where those rows end, on any machine,
    and a run another sweep made is not made again. A row keeps its results; its
    experiments and axes become this grid's. Returns the rows written."""
    by_id = {c.cell_id: c for c in cells}
    wanted = set(seeds)
    written = 0
    rows_dir.mkdir(parents=True, exist_ok=True)
    for source in sources:
        source = Path(source)
        if source.is_dir() and source.resolve() == rows_dir.parent.resolve():
            continue  # this sweep's own folder
        if source.is_dir() and not (source / "rows").is_dir():
            raise ValueError(f"--rows-from {source}: a folder without rows/ (not a sweep folder)")
        try:
            rows = read_rows(source)
        except ValueError as err:
            raise ValueError(f"--rows-from: {err}") from None
        for row in rows:
            if not isinstance(row, dict) or not all(k in row for k in ROW_KEYS):
                raise ValueError(f"--rows-from {source}: holds something that is not a result row")
            cell = by_id.get(row["cell_id"])
            if cell is None or row["seed"] not in wanted:
                continue
            path = rows_dir / row_name(row["cell_id"], row["seed"])
            if path.exists():  # never rewrite a result row
                continue
            write_json(path, {**row, "experiments": list(cell.experiments), "axes": cell.axes})
            written += 1
    return written
