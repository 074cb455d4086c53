"""Files written by crs-mujoco 0.1 (before the package was split into subpackages) still work.

`tests/data/v0.1/` was made by `make_v01_fixture.py` and `make_v01_log.py` at git
revision 45b6fb4: a checkpoint taken mid-training, the finished run's episodes and
policy, and an MCAP log. Today's code must resume the checkpoint and finish the run
with exactly the episodes 0.1 recorded, load the policy, and re-simulate the log.
"""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

from crs_mujoco.experiments import checkpoints
from crs_mujoco.learn.run import RunConfig
from crs_mujoco.learn.trainer import Trainer
from crs_mujoco.record.mcap.reader import read_log
from crs_mujoco.record.mcap.verify import verify_log

DATA = Path(__file__).parent / "data" / "v0.1"


def _run() -> RunConfig:
    return RunConfig.from_dict(json.loads((DATA / "config.json").read_text())["run"])


def _csv_rows(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


def test_a_01_checkpoint_resumes_into_the_episodes_01_recorded():
    trainer = Trainer(_run())
    trainer.load_state_dict(checkpoints.load(DATA / "checkpoint.pt"))
    assert trainer.phase == "train" and 0 < len(trainer.records) < 18
    while trainer.advance():
        pass
    want = _csv_rows(DATA / "episodes.csv")
    got = [{k: str(r[k]) for k in want[0]} for r in trainer.records]
    assert got == want
    # the sensor columns came later: unknown for the episodes 0.1 recorded before the
    # checkpoint, counted for those after it
    from crs_mujoco.game.metrics import LINK_COLUMNS

    before = len(checkpoints.load(DATA / "checkpoint.pt")["records"])
    assert all(r[c] is None for r in trainer.records[:before] for c in LINK_COLUMNS)
    assert all(r["fresh_share"] is not None for r in trainer.records[before:])


def test_a_01_policy_loads_and_plays(tmp_path):
    from crs_mujoco.experiments.runs import evaluate

    run_dir = tmp_path / "run"
    shutil.copytree(DATA, run_dir)
    summary, out = evaluate(run_dir, 2, None, None, tmp_path / "eval", {}, progress=False)
    assert summary["episodes"] == 2 * len(_run().seeds)


def test_a_01_log_re_simulates_exactly():
    contents = read_log(DATA / "episodes.mcap")
    assert len(contents.traces) == 2
    assert verify_log(contents) == []


def test_committed_result_rows_keep_their_cell_ids():
    """Every committed row's cell id is what today's code computes for its configuration,
    so old sweeps resume and merge with new rows (fields added since are left out of the
    id at their defaults)."""
    import gzip

    from crs_mujoco.experiments.grid import cell_id

    results = Path(__file__).parent.parent / "analysis" / "results"
    files = sorted(results.glob("*/rows.jsonl.gz"))
    assert files
    for path in files:
        with gzip.open(path, "rt") as f:
            rows = [json.loads(line) for line in f if line.strip()]
        for row in rows[:: max(1, len(rows) // 200)]:
            assert cell_id(RunConfig.from_dict(row["run"])) == row["cell_id"], path


def test_a_field_added_since_names_another_cell_only_away_from_its_default():
    import dataclasses

    from crs_mujoco.experiments.grid import cell_id

    run = RunConfig()
    moved = dataclasses.replace(run, env=dataclasses.replace(run.env, invalid_moves="hover"))
    assert cell_id(moved) != cell_id(run)
    assert "invalid_moves" not in json.dumps(_id_data_of(run))


def _id_data_of(run):
    from crs_mujoco.experiments.grid import _id_data

    return _id_data(run)
