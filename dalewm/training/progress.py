"""A progress bar on stderr (one per epoch, with the running loss), so stdout keeps the summary lines."""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from lightning.pytorch.callbacks import Callback, ProgressBar
from tqdm import tqdm


class StderrProgressBar(ProgressBar):
    def __init__(self):
        super().__init__()
        self._enabled = True
        self._bar: tqdm | None = None

    def disable(self) -> None:
        self._enabled = False

    def enable(self) -> None:
        self._enabled = True

    def on_train_epoch_start(self, trainer, pl_module) -> None:
        if self._enabled:
            self._bar = tqdm(total=int(trainer.num_training_batches), desc=f"epoch {trainer.current_epoch + 1}",
                             unit="step", file=sys.stderr, leave=False, dynamic_ncols=True)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if self._bar is not None:
            self._bar.update(1)
            steps = max(1, pl_module.steps)
            self._bar.set_postfix(loss=f"{pl_module.sums['loss_total'] / steps:.4g}", refresh=False)

    def on_train_epoch_end(self, trainer, pl_module) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def on_exception(self, trainer, pl_module, exception) -> None:
        self.on_train_epoch_end(trainer, pl_module)


class ProgressFile(Callback):
    """Writes {epoch, step, steps, loss} to a small JSON file every few seconds (replaced atomically).

    A training job runs in another process (a Ray task, maybe on another node); the orchestrator's live
    view reads this file beside the checkpoints to show the step within the epoch.
    """

    def __init__(self, path, every_s: float = 2.0):
        super().__init__()
        self.path, self.every_s, self._last = Path(path), float(every_s), 0.0

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        now = time.monotonic()
        if now - self._last < self.every_s:
            return
        self._last = now
        steps = max(1, pl_module.steps)
        record = {"epoch": trainer.current_epoch + 1, "step": batch_idx + 1,
                  "steps": int(trainer.num_training_batches), "loss": pl_module.sums["loss_total"] / steps}
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(record))
        os.replace(tmp, self.path)


def read_progress(path) -> dict | None:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
