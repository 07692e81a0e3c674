"""A progress bar on stderr (one per epoch, with the running loss), so stdout keeps the summary lines."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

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


class ProgressReports(Callback):
    """Calls ``report({epoch, epochs, step, steps, loss, steps_per_second, cpu_share})`` every few seconds and
    at each epoch's end: the rate is over the epoch so far, and ``cpu_share`` is the process's CPU seconds per
    wall second over it (about ``threads`` when the training has its cores; well under when it waits for them).

    A resumed training adds ``resumed_at``, the optimiser step it continued from; its rate counts only
    the steps trained since.

    A training job runs in another process (a Ray task, maybe on another node): its caller passes a
    ``report`` that sends the record to the orchestrator (through Ray, never through a shared file).
    """

    def __init__(self, report: Callable[[dict], None], every_s: float = 2.0):
        super().__init__()
        self.report, self.every_s, self._last = report, float(every_s), 0.0
        self._epoch_start = (time.monotonic(), time.process_time())
        self.resumed_at = 0

    def on_train_start(self, trainer, pl_module) -> None:
        self.resumed_at = int(trainer.global_step)   # > 0 only for a resumed run (restored before this hook)
        self._epoch_start = (time.monotonic(), time.process_time())

    def on_train_epoch_start(self, trainer, pl_module) -> None:
        self._epoch_start = (time.monotonic(), time.process_time())

    def _send(self, trainer, pl_module, step: int) -> None:
        self._last = time.monotonic()
        steps = max(1, pl_module.steps)
        wall = max(self._last - self._epoch_start[0], 1e-9)
        record = {"epoch": trainer.current_epoch + 1, "epochs": int(trainer.max_epochs), "step": step,
                  "steps": int(trainer.num_training_batches), "loss": pl_module.sums["loss_total"] / steps,
                  "steps_per_second": (step - pl_module.steps_before) / wall,
                  "cpu_share": (time.process_time() - self._epoch_start[1]) / wall}
        if self.resumed_at:
            record["resumed_at"] = self.resumed_at
        self.report(record)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if time.monotonic() - self._last >= self.every_s:
            self._send(trainer, pl_module, batch_idx + 1)

    def on_train_epoch_end(self, trainer, pl_module) -> None:
        self._send(trainer, pl_module, int(trainer.num_training_batches))
