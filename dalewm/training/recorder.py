"""Per-epoch bookkeeping: one checkpoint per epoch, and a row of mean losses, validation loss and
throughput handed to Lightning's loggers: ``losses.csv`` always, TensorBoard event files on request."""

from __future__ import annotations

import csv
import importlib.util
from collections.abc import Callable
from pathlib import Path

import lightning as L
from lightning.pytorch.loggers import CSVLogger, Logger, TensorBoardLogger
from torch import Tensor

from dalewm.errors import InputError
from dalewm.training.module import WorldModelModule

CSV_NAME = "losses.csv"
TENSORBOARD_DIR = "tensorboard"  # under ``out``: the event files of logger="tensorboard"
EPOCH_COLUMNS = ["epoch", "steps", "clips", "clips_per_second", "cpu_seconds"]


class _LossesFile:
    """The writer behind LossesCSVLogger: the header at creation, then the pending rows appended (and the
    file closed) at every ``save``, so the finished epochs' rows survive a crash later in the run."""

    def __init__(self, path: Path, columns: list[str], earlier: list[dict] = ()):
        self.path, self.columns = path, columns
        self.metrics: list[dict] = []  # rows logged but not yet saved
        with open(self.path, "w", newline="") as f:
            csv.writer(f).writerow(self.columns)
            csv.DictWriter(f, self.columns, restval="", extrasaction="ignore").writerows(earlier)

    def log_metrics(self, metrics: dict, step: int | None = None) -> None:
        self.metrics.append({k: v.item() if isinstance(v, Tensor) else v for k, v in metrics.items()})

    def save(self) -> None:
        if not self.metrics:
            return
        with open(self.path, "a", newline="") as f:
            csv.DictWriter(f, self.columns, restval="", extrasaction="ignore").writerows(self.metrics)
        self.metrics = []


class LossesCSVLogger(CSVLogger):
    """Lightning's CSV logger writing exactly ``out/losses.csv``: ``columns`` in this order (no step
    column, no version folder), one row per ``log_metrics`` call, written through at once."""

    def __init__(self, out: str | Path, columns: list[str], earlier: list[dict] = ()):
        super().__init__(out, name="", version="", flush_logs_every_n_steps=1)
        self.columns, self.earlier = list(columns), list(earlier)

    @property
    def log_dir(self) -> str:
        return self.save_dir

    @property
    def experiment(self) -> _LossesFile:
        if self._experiment is None:
            self._experiment = _LossesFile(Path(self.save_dir) / CSV_NAME, self.columns, self.earlier)
        return self._experiment

    def log_hyperparams(self, params=None) -> None:
        """Nothing: the run's configuration is in ``train_config.json``."""


def check_logger(kind: str) -> None:
    """Raise before any training if ``kind`` needs a package that is not installed."""
    if kind == "tensorboard" and not any(importlib.util.find_spec(p) for p in ("tensorboardX", "tensorboard")):
        raise InputError("train config", "logger",
                         "'tensorboard' needs the tensorboardX package, which the tensorboard extra installs "
                         "(pip install 'dalewm-lab[tensorboard]')")


def epoch_loggers(out: Path, columns: list[str], kind: str, earlier: list[dict] = ()) -> list[Logger]:
    """The Lightning loggers of a run: losses.csv, plus TensorBoard under ``out/tensorboard`` if asked.
    ``earlier``: the rows of the epochs a resumed run finished before (losses.csv is rewritten with them,
    so an epoch redone after an interruption has one row; TensorBoard's event files are appended to)."""
    check_logger(kind)
    loggers: list[Logger] = [LossesCSVLogger(out, columns, earlier)]
    if kind == "tensorboard":
        loggers.append(TensorBoardLogger(out, name="", version=TENSORBOARD_DIR, default_hp_metric=False))
    return loggers


class EpochRecorder(L.Callback):
    """At every epoch end: checkpoint via ``save(epoch, global_step, means)``, the epoch's row to every
    logger of the trainer (saved at once), then ``on_epoch(row)``. In a data-parallel run every process
    keeps the rows (the module's values are the global batch's already) and only rank 0 writes."""

    def __init__(self, columns: list[str], save: Callable[[int, int, dict], Path],
                 on_epoch: Callable[[dict], None] | None = None):
        self.columns = [*EPOCH_COLUMNS, *columns]
        self.save, self.on_epoch = save, on_epoch
        self.rows: list[dict] = []
        self.checkpoints: dict[int, Path] = {}

    def state_dict(self) -> dict:   # what a resumable state keeps of the finished epochs
        return {"rows": self.rows, "checkpoints": {str(e): str(p) for e, p in self.checkpoints.items()}}

    def load_state_dict(self, state: dict) -> None:
        self.rows = [dict(r) for r in state["rows"]]
        self.checkpoints = {int(e): Path(p) for e, p in state["checkpoints"].items()}

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: WorldModelModule) -> None:
        epoch = trainer.current_epoch + 1
        means = pl_module.epoch_means()
        row = {"epoch": epoch, "steps": pl_module.steps, "clips": pl_module.clips,
               "clips_per_second": pl_module.clips_per_second(), "cpu_seconds": pl_module.cpu_seconds(),
               "data_order": pl_module.data_order(), **means}
        if "val_loss_pred" in means:
            row["val_clips"] = pl_module.val_clips
        self.rows.append(row)
        if not trainer.is_global_zero:
            return
        self.checkpoints[epoch] = self.save(epoch, trainer.global_step, means)
        metrics = {c: row[c] for c in self.columns if c in row}
        for logger in trainer.loggers:
            logger.log_metrics(metrics, step=epoch)
            logger.save()
        if self.on_epoch is not None:
            self.on_epoch(row)
