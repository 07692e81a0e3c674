"""The Lightning module: one optimiser step per clip batch on the world model's objective.

It accumulates per-epoch sums of every loss term (one host transfer per step, which also serves the
non-finite check: a NaN or Inf term stops training with NonFiniteLossError naming the step and term).
A resumable state (``dalewm.training.resume``) carries those sums, the random streams a step draws
from (dropout's global torch stream, SIGReg's directions) and the epoch's clip order so far, so a
resumed epoch ends with the same means, the same draws and the same data-order fingerprint.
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
        self.terms = ["loss_total", "loss_pred"] + (["loss_sigreg"] if model.objective.lambda_sig > 0 else []) \
            + [f"loss_{h}" for h in model.heads]
        self.reset_epoch()

    # -- per-epoch accumulators ---------------------------------------------------------------------
    def reset_epoch(self) -> None:
        self.sums = {t: 0.0 for t in self.terms}
        self.steps = 0
        self.clips = 0
        self.val_sum, self.val_clips = 0.0, 0
        self.indices: list[torch.Tensor] = []   # the clip indices trained this epoch, batch by batch
        self.t_start = self.t_last = time.perf_counter()
        self.cpu_start = self.cpu_last = time.process_time()
        self.steps_before = 0   # steps of this epoch trained before a resume (not in this process's rate)

    def on_train_epoch_start(self) -> None:
        if getattr(self, "_restored", False):   # a resumed epoch keeps the sums its state carried
            self._restored = False
            return
        self.reset_epoch()

    # -- resumable state -----------------------------------------------------------------------------
    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint["dalewm_epoch"] = {
            "sums": dict(self.sums), "steps": self.steps, "clips": self.clips,
            "indices": torch.cat(self.indices) if self.indices else torch.zeros(0, dtype=torch.int64),
            "torch_rng": torch.get_rng_state(),
            "cuda_rng": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
            "sigreg_rng": self.sigreg.state() if self.sigreg is not None else None,
        }

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        state = checkpoint["dalewm_epoch"]
        self.reset_epoch()
        self.sums = {t: float(state["sums"][t]) for t in self.terms}
        self.steps, self.clips, self.steps_before = int(state["steps"]), int(state["clips"]), int(state["steps"])
        self.indices = [state["indices"]] if len(state["indices"]) else []
        if self.sigreg is not None:
            self.sigreg.set_state(state["sigreg_rng"])
        self._restored = self.steps > 0   # restored mid-epoch: the next epoch start is this epoch's own
        # Dropout's stream is the global one, which every DataLoader iterator also draws its base seed
        # from when it starts. An epoch-end state is restored now, before the next epoch's iterator starts
        # (as in the run that saved it); a mid-epoch state right before the first resumed step, after the
        # iterator that the resumed run starts anew.
        self._pending_rng = (state["torch_rng"], state["cuda_rng"])
        if not self._restored:
            self._apply_rng()

    def _apply_rng(self) -> None:
        cpu, cuda = self._pending_rng
        torch.set_rng_state(cpu)
        if cuda:
            torch.cuda.set_rng_state_all(cuda)
        self._pending_rng = None

    def on_train_batch_start(self, batch, batch_idx) -> None:
        if getattr(self, "_pending_rng", None) is not None:
            self._apply_rng()

    def epoch_means(self) -> dict[str, float]:
        out = {t: self.sums[t] / max(1, self.steps) for t in self.terms}
        if self.val_clips:
            out["val_loss_pred"] = self.val_sum / self.val_clips
        return out

    def data_order(self) -> str:
        """Fingerprint of the clip indices this epoch trained on, in order (matched across variants)."""
        h = hashlib.sha256()
        for batch in self.indices:
            h.update(batch.numpy().astype("<i8").tobytes())
        return h.hexdigest()[:16]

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
            self.indices.append(gather_over_processes(batch["index"]).detach().cpu())   # the global batch's clips, in rank order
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
