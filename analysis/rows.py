"""Result rows as the analysis reads them: from sweep folders and row files, checked, merged.

A source is a sweep folder (`grid.json` + `rows/`, written by `crs-mujoco sweep`) or a
consolidated row file (`rows.jsonl.gz`, written by `write_rows`). Every field the
analysis reads is checked (`ROW_FIELDS`, `check_row`) before it is used, so that a
damaged or foreign row is a one-line error naming its file and the field; a (cell, seed)
found twice is kept once; settings are read under today's names; and a row counts in
every experiment whose grid holds its configuration (`load_rows`).
"""

from __future__ import annotations

import gzip
import io
import json
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np


def _rows_of(source: Path) -> list[tuple[str, dict]]:
    """(where, row) of every row of `source`: `where` names the row's file (a sweep
    folder's `rows/NAME.json`) or the row file and its place in it (`FILE: row 3`)."""
    from crs_mujoco.files import read_json, read_rows

    source = Path(source)
    if source.is_dir() and (source / "rows").is_dir():
        return [(str(p), read_json(p)) for p in sorted((source / "rows").glob("*.json"))]
    rows = read_rows(source)
    file = source / "rows.jsonl.gz" if source.is_dir() else source
    return [(f"{file}: row {i}", row) for i, row in enumerate(rows, 1)]


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _field(row: dict, where: str, path: str, kind: str):
    """The field `path` ('test.success_rate') of `row`, checked to be of `kind`: 'text',
    'list', 'table', 'count' (an integer >= 0), 'episodes' (an integer >= 1), 'rate' (a
    number in [0, 1]), 'steps' (a number >= 0), 'number' (finite), 'curve' (a list of
    finite numbers). A missing or bad field is a ValueError naming the row and field."""
    value = row
    for i, name in enumerate(path.split(".")):
        if not isinstance(value, dict) or name not in value:
            missing = ".".join(path.split(".")[: i + 1])
            raise ValueError(
                f"{where}: no field {missing!r} (the analysis reads {path}): not a result "
                "row of crs-mujoco sweep, or a damaged one"
            )
        value = value[name]
    expected = {
        "text": "a string",
        "list": "a list",
        "table": "a JSON object",
        "count": "an integer >= 0",
        "episodes": "an integer >= 1",
        "rate": "a number in [0, 1]",
        "steps": "a number >= 0",
        "number": "a finite number",
        "curve": "a list of finite numbers",
    }[kind]
    if kind == "text":
        ok = isinstance(value, str)
    elif kind == "list":
        ok = isinstance(value, list)
    elif kind == "table":
        ok = isinstance(value, dict)
    elif kind in ("count", "episodes"):
        ok = isinstance(value, int) and not isinstance(value, bool)
        ok = ok and value >= (1 if kind == "episodes" else 0)
    elif kind == "curve":
        ok = isinstance(value, list) and all(_number(v) for v in value)
        ok = ok and bool(np.isfinite(np.asarray(value, dtype=np.float64)).all())
    else:
        ok = _number(value) and bool(np.isfinite(value))
        ok = ok and (kind != "rate" or 0 <= value <= 1) and (kind != "steps" or value >= 0)
    if not ok:
        shown = "NaN" if isinstance(value, float) and np.isnan(value) else repr(value)
        if kind == "curve" and isinstance(value, list):
            shown = f"a list of {len(value)} holding {next(v for v in value if not _finite(v))!r}"
        raise ValueError(f"{where}: {path} is {shown[:80]}: expected {expected}")
    return value


def _finite(value) -> bool:
    return _number(value) and bool(np.isfinite(value))


ROW_FIELDS = (
    ("cell_id", "text"),
    ("seed", "count"),
    ("setting", "text"),
    ("experiments", "list"),
    ("axes", "table"),
    ("run.env.scenario", "count"),
    ("run.env.n_pursuers", "episodes"),
    ("run.env.n_evaders", "episodes"),
    ("run.env.max_steps", "episodes"),
    ("test.episodes", "episodes"),
    ("test.success_rate", "rate"),
    ("test.mean_steps", "steps"),
    ("test.exit_rate", "rate"),
    ("train.episodes", "count"),
)
"""The fields of a result row the analysis reads, and what each must hold."""


def check_row(row, where: str) -> dict:
    """`row`, once every field the analysis reads is there and valid (ValueError naming
    `where` and the field otherwise; e.g. a NaN success rate or no `test`)."""
    if not isinstance(row, dict):
        raise ValueError(f"{where}: a row is a JSON object, not {type(row).__name__}")
    for path, kind in ROW_FIELDS:
        _field(row, where, path, kind)
    if "steps_sd" in row["test"]:
        _field(row, where, "test.steps_sd", "steps")
    for side in ("pursuer_reward", "evader_reward"):
        if side in row["train"]:
            _field(row, where, f"train.{side}", "curve")
    for key, game in (row.get("crossplay") or {}).items():
        if isinstance(game, dict) and game.get("success_rate") is not None:
            _field(row, where, f"crossplay.{key}.success_rate", "rate")
            if "episodes" in game:
                _field(row, where, f"crossplay.{key}.episodes", "episodes")
    return row


def load_rows(sources: Iterable[Path]) -> list[dict]:
    """Rows of every source; a (cell, seed) found twice is kept once (the first), in the
    experiments of both (two sweeps whose grids share a configuration, e.g. the baselines'
    CRS-DQN cell and the delay grid's tau = 5). Settings are read under today's names
    (`literal` is `exit-paper`, `walled` is `walled-halfplane`). A row missing a field the
    analysis reads, or holding a bad value (a NaN success rate), is a ValueError naming
    its file and the field (`check_row`)."""
    from crs_mujoco.experiments.grid import setting_name

    seen: dict[tuple[str, int], dict] = {}
    for src in sources:
        for where, row in _rows_of(src):
            check_row(row, where)
            # settings named by an earlier version are read under today's names
            row["setting"] = setting_name(row["setting"])
            for point in row["axes"].values():
                if "setting" in point:
                    point["setting"] = setting_name(point["setting"])
            key = (row["cell_id"], row["seed"])
            if key not in seen:
                seen[key] = row
                continue
            first = seen[key]
            first["axes"] = {**row["axes"], **first["axes"]}
            first["experiments"] = sorted(set(first["experiments"]) | set(row["experiments"]))
    rows = [seen[k] for k in sorted(seen)]
    _tag_shared_cells(rows)
    return rows


def _tag_shared_cells(rows: list[dict]) -> None:
    """A row counts in every experiment whose grid (at the paper's protocol, in the row's
    setting) holds its configuration: e.g. the delay grid's tau = 5 cells are the
    effectiveness cells (Figs. 7-8), and its 2P/1E ones at tau = 5 the r0 grid's R0 = 100
    cells, so a delay sweep's rows also give those figures their points. A cell's id
    names its whole configuration, so equal ids are equal configurations."""
    from crs_mujoco.experiments import grid

    by_setting: dict[str, dict[str, object]] = {}
    for row in rows:
        setting = row["setting"]
        if setting not in grid.SETTINGS:
            continue
        if setting not in by_setting:
            by_setting[setting] = {
                c.cell_id: c for c in grid.expand(list(grid.ALL_PRESETS), setting)
            }
        cell = by_setting[setting].get(row["cell_id"])
        if cell is None:
            continue
        row["experiments"] = sorted(set(row["experiments"]) | set(cell.experiments))
        row["axes"] = {**cell.axes, **row["axes"]}


def write_rows(path: Path, rows: Sequence[dict]) -> None:
    """Consolidated rows, one JSON per line, gzip (deterministic: no time stamp)."""
    from crs_mujoco.files import atomic_write

    text = "".join(json.dumps(r, sort_keys=True, separators=(",", ":")) + "\n" for r in rows)
    buf = io.BytesIO()
    with gzip.GzipFile(fileobj=buf, mode="wb", mtime=0) as gz:
        gz.write(text.encode())
    atomic_write(path, lambda f: f.write(buf.getvalue()))
