"""What a user can watch while a run goes: `episodes.csv` as it grows, and TensorBoard.

Both take the trainer's episode records as they finish (`add(records)`), and both
restart cleanly when a killed training resumes from its checkpoint:

| sink               | while the run goes                                        | on resume |
|--------------------|-----------------------------------------------------------|-----------|
| `EpisodeCsv`       | `episodes.csv` gains a row as each episode ends (flushed)  | rewritten (atomically) with the checkpoint's records, then grows again |
| `TensorBoardLog`   | one scalar per metric and episode, a writer per run (`tensorboard/run000/`), the losses beside (`run000/losses/`) | each run's events written after the checkpoint are purged (`purge_step`) |

The finished run's `episodes.csv` is written once more, whole and atomically, so a
resumed run's file equals an uninterrupted run's.
"""

from __future__ import annotations

import csv
from pathlib import Path

from crs_mujoco.files import write_csv

SCALARS = (
    "success",
    "steps",
    "length",
    "evader_exit",
    "pursuer_mean_reward",
    "evader_mean_reward",
    "epsilon",
)
"""The per-episode record fields logged to TensorBoard, under `PHASE/FIELD`."""


class EpisodeCsv:
    """`episodes.csv` that grows by one row per finished episode."""

    def __init__(self, path: Path, records: list[dict]) -> None:
        """Start from `records` (a resumed run's, or none): the file is rewritten with them."""
        self.path = Path(path)
        write_csv(self.path, records)
        self._fields = list(records[0]) if records else None
        self._file = self.path.open("a", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=self._fields) if records else None

    def add(self, records: list[dict]) -> None:
        if not records:
            return
        if self._writer is None:
            self._fields = list(records[0])
            self._writer = csv.DictWriter(self._file, fieldnames=self._fields)
            self._writer.writeheader()
        self._writer.writerows(records)
        self._file.flush()

    def close(self) -> None:
        self._file.close()


class TensorBoardLog:
    """Per-episode metrics of every run as TensorBoard scalars (`tensorboard/runRRR/`).

    A run's step is its episode count across both phases (training episodes first), so
    its test episodes follow its training curve. The losses (`losses/td_pursuer`,
    `losses/td_evader`; a BenchMARL side's as `losses/loss_objective_pursuer`, ...) go to
    a writer of their own per run, stepped by the run's env steps, at each loss sample
    the trainer keeps (every 100 env steps; a BenchMARL side's every iteration).
    """

    def __init__(self, folder: Path, runs: int, records: list[dict], env_steps) -> None:
        """records: the episodes done so far (a resumed run's); env_steps: (runs,) the
        training env steps done so far."""
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            raise ValueError(
                "--tensorboard needs TensorBoard: pip install 'crs-mujoco[tensorboard]'"
            ) from None
        self.folder = Path(folder)
        self.count = [0] * runs
        for r in records:
            self.count[r["run"]] += 1
        # events at or after the resume point were written after the checkpoint: purge them
        self.writers = [
            SummaryWriter(str(self.folder / f"run{k:03d}"), purge_step=self.count[k] or None)
            for k in range(runs)
        ]
        self.loss_writers = [
            SummaryWriter(
                str(self.folder / f"run{k:03d}" / "losses"), purge_step=int(env_steps[k]) or None
            )
            for k in range(runs)
        ]

    def add(self, records: list[dict]) -> None:
        for r in records:
            k = r["run"]
            writer, step = self.writers[k], self.count[k]
            for name in SCALARS:
                writer.add_scalar(f"{r['phase']}/{name}", float(r[name]), step)
            self.count[k] += 1

    def add_losses(self, losses: list[dict]) -> None:
        """Loss samples of the trainer (`Trainer.losses` entries: side, env_step, loss per
        run, and the loss's name where it is not CRS-DQN's TD loss: BenchMARL's
        `loss_objective`, ...), as `losses/NAME_SIDE`."""
        for entry in losses:
            name = entry.get("name", "td")
            for k, value in enumerate(entry["loss"]):
                if value is not None:
                    self.loss_writers[k].add_scalar(
                        f"losses/{name}_{entry['side']}", value, entry["env_step"]
                    )

    def close(self) -> None:
        for writer in (*self.writers, *self.loss_writers):
            writer.close()
