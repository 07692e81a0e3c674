"""Resumable training: the state a killed training continues from, saved beside its checkpoints.

Every ``resume_every_steps`` optimiser steps and at every epoch end, ``SaveResumeState`` writes
``out/resume.ckpt`` (atomically: a temporary file renamed over the last one) through Lightning's own
checkpoint: model, optimiser and scheduler states, Lightning's loop progress, the training loader's
position (``ResumableLoader``), the finished epochs' rows (``EpochRecorder``) and the running epoch's
sums and random streams (``WorldModelModule``). A rerun of the same configuration into the same ``out``
(``resume_state`` says whether one applies) hands it to ``Trainer.fit(ckpt_path=...)``; on CPU the
resumed run's checkpoints and losses equal an uninterrupted run's bit for bit. The file is removed when
the training finishes (``train_result.json`` then tells the finished run).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import lightning as L

from dalewm.training.config import TrainConfig

RESUME_NAME = "resume.ckpt"


def resume_path(out: str | os.PathLike) -> Path:
    return Path(out) / RESUME_NAME


def resume_state(out: Path, cfg: TrainConfig, config_name: str) -> Path | None:
    """The resumable state in ``out`` that ``cfg`` may continue from, or None: there is none, or the
    interrupted run trained another configuration (its ``train_config.json`` says which)."""
    state, written = resume_path(out), out / config_name
    if not (state.is_file() and written.is_file()):
        return None
    try:
        earlier = TrainConfig.from_dict(json.loads(written.read_text())["config"])
    except (OSError, ValueError, KeyError):
        return None
    return state if earlier.training() == cfg.training() else None


class SaveResumeState(L.Callback):
    """Writes the resumable state every ``every`` steps within an epoch (0: never mid-epoch) and at every
    epoch end; it goes last among the callbacks, after the epoch's checkpoint and row are written."""

    def __init__(self, out: Path, every: int):
        self.path, self.every = resume_path(out), int(every)

    def _save(self, trainer: L.Trainer, epoch: int, batches: int) -> None:
        trainer.train_dataloader.mark(epoch, batches)
        tmp = self.path.with_name(f".{self.path.name}.tmp")
        trainer.save_checkpoint(tmp)   # collective in a data-parallel run: rank 0 writes, after a barrier
        if trainer.is_global_zero:
            os.replace(tmp, self.path)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        done = batch_idx + 1
        if self.every and trainer.global_step % self.every == 0 and done < trainer.num_training_batches:
            self._save(trainer, trainer.current_epoch, done)

    def on_train_epoch_end(self, trainer, pl_module) -> None:
        if trainer.current_epoch + 1 >= trainer.max_epochs:
            return   # the last epoch: its checkpoint is written, the result follows at once
        pl_module.reset_epoch()   # the state of a finished epoch: the next one starts from zero sums
        self._save(trainer, trainer.current_epoch + 1, 0)
