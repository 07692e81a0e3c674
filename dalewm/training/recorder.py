"""Per-epoch bookkeeping: mean losses, validation loss and throughput to CSV, and one checkpoint per epoch."""

from __future__ import annotations

import csv
from collections.abc import Callable
from pathlib import Path

import lightning as L

from dalewm.training.module import WorldModelModule

CSV_NAME = "losses.csv"


class EpochRecorder(L.Callback):
    """At every epoch end: checkpoint via ``save(epoch, global_step, means)``, a CSV row, ``on_epoch(row)``."""

    def __init__(self, out: Path, columns: list[str], save: Callable[[int, int, dict], Path],
                 on_epoch: Callable[[dict], None] | None = None):
        self.csv_path = Path(out) / CSV_NAME
        self.columns = ["epoch", "steps", "clips", "clips_per_second", "cpu_seconds", *columns]
        self.save, self.on_epoch = save, on_epoch
        self.rows: list[dict] = []
        self.checkpoints: dict[int, Path] = {}
        with open(self.csv_path, "w", newline="") as f:
            csv.writer(f).writerow(self.columns)

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: WorldModelModule) -> None:
        epoch = trainer.current_epoch + 1
        means = pl_module.epoch_means()
        row = {"epoch": epoch, "steps": pl_module.steps, "clips": pl_module.clips,
               "clips_per_second": pl_module.clips_per_second(), "cpu_seconds": pl_module.cpu_seconds(),
               "data_order": pl_module.data_order(), **means}
        if "val_loss_pred" in means:
            row["val_clips"] = pl_module.val_clips
        self.checkpoints[epoch] = self.save(epoch, trainer.global_step, means)
        with open(self.csv_path, "a", newline="") as f:
            csv.writer(f).writerow([row.get(c, "") for c in self.columns])
        self.rows.append(row)
        if self.on_epoch is not None:
            self.on_epoch(row)
