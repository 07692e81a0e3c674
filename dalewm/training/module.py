"""The Lightning module: one optimiser step per clip batch on the world model's objective.

It accumulates per-epoch sums of every loss term (one host transfer per step, which also serves the
non-finite check: a NaN or Inf term stops training with NonFiniteLossError naming the step and term).
In a data-parallel run every step's loss values are averaged over the processes (equal shards: the
global batch's means) and the clip indices gathered in rank order, so every process records the global
batch and stops at the same step when a term is not finite.
"""

from __future__ import annotations

import hashlib
import math
import time

import lightning as L
import torch
import torch.nn.functional as F

from dalewm.collectives import gather_over_processes
from dalewm.model.sigreg import SIGReg
from dalewm.model.world_model import LeWorldModel
from dalewm.training.schedule import warmup_cosine


class NonFiniteLossError(RuntimeError):
    """A loss term became NaN or Inf; ``step`` is the 1-based optimiser step, ``term`` the loss name."""

    def __init__(self, step: int, epoch: int, term: str, value: float):
        self.step, self.epoch, self.term, self.value = int(step), int(epoch), term, float(value)
        super().__init__(f"non-finite loss at step {self.step} (epoch {self.epoch}): {term} = {value}")

    def __reduce__(self):  # picklable with its fields (Ray ships it from the training task to the caller)
        return (NonFiniteLossError, (self.step, self.epoch, self.term, self.value))


class WorldModelModule(L.LightningModule):
    def __init__(self, model: LeWorldModel, sigreg: SIGReg | None, *, lr: float, weight_decay: float,
                 warmup_steps: int, total_steps: int):
        super().__init__()
        self.model, self.sigreg = model, sigreg
        self.lr, self.weight_decay = float(lr), float(weight_decay)
        self.warmup_steps, self.total_steps = int(warmup_steps), int(total_steps)
        self.terms = ["loss_total", "loss_pred"] + (["loss_sigreg"] if model.weights.lambda_sig > 0 else []) \
            + [f"loss_{h}" for h in model.heads]
        self.reset_epoch()

    # -- per-epoch accumulators ---------------------------------------------------------------------
    def reset_epoch(self) -> None:
        self.sums = {t: 0.0 for t in self.terms}
        self.steps = 0
        self.clips = 0
        self.val_sum, self.val_clips = 0.0, 0
        self.order_hash = hashlib.sha256()
        self.t_start = self.t_last = time.perf_counter()
        self.cpu_start = self.cpu_last = time.process_time()

    def on_train_epoch_start(self) -> None:
        self.reset_epoch()

    def epoch_means(self) -> dict[str, float]:
        out = {t: self.sums[t] / max(1, self.steps) for t in self.terms}
        if self.val_clips:
            out["val_loss_pred"] = self.val_sum / self.val_clips
        return out

    def data_order(self) -> str:
        """Fingerprint of the clip indices this epoch trained on, in order (matched across variants)."""
        return self.order_hash.hexdigest()[:16]

    def clips_per_second(self) -> float:
        """Training clips per wall-clock second of this epoch's steps (data loading included)."""
        return self.clips / max(1e-9, self.t_last - self.t_start)

    def cpu_seconds(self) -> float:
        """CPU time of this process over this epoch's steps (all threads)."""
        return self.cpu_last - self.cpu_start

    # -- steps -----------------------------------------------------------------------------------------
    def training_step(self, batch, batch_idx):
        out = self.model.losses(batch, self.sigreg)
        world = self.trainer.world_size
        stacked = torch.stack([out[t].detach().float() for t in self.terms])
        if world > 1:
            stacked = self.trainer.strategy.reduce(stacked, reduce_op="mean")
        values = dict(zip(self.terms, stacked.cpu().tolist()))
        for t in self.terms[1:] + self.terms[:1]:  # name the offending term before the total
            if not math.isfinite(values[t]):
                raise NonFiniteLossError(self.global_step + 1, self.current_epoch + 1, t, values[t])
        for t, v in values.items():
            self.sums[t] += v
        self.steps += 1
        self.clips += int(batch["actions"].shape[0]) * world
        if "index" in batch:
            index = gather_over_processes(batch["index"])   # the global batch's clips, in rank order
            self.order_hash.update(index.cpu().numpy().astype("<i8").tobytes())
        return out["loss_total"]

    def on_train_batch_end(self, outputs, batch, batch_idx) -> None:
        self.t_last = time.perf_counter()
        self.cpu_last = time.process_time()

    def validation_step(self, batch, batch_idx):
        z = self.model.encode_pixels(batch["pixels"])
        ctx = z.shape[1] - 1
        pred = self.model.predict(z[:, :ctx], batch["actions"])
        n = int(z.shape[0])
        self.val_sum += float(F.mse_loss(pred.float(), z[:, 1:].float())) * n
        self.val_clips += n

    def configure_optimizers(self):
        opt = torch.optim.AdamW(self.model.parameters(), lr=self.lr, weight_decay=self.weight_decay)
        sched = torch.optim.lr_scheduler.LambdaLR(
            opt, lambda step: warmup_cosine(step, self.warmup_steps, self.total_steps))
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}
