"""TrainSettings and TrainConfig: how one world-model variant is trained on one dataset.

``TrainSettings`` holds what a sweep sets for all its training jobs (epochs, optimiser, schedule,
caps); ``TrainConfig`` adds what one run needs besides (dataset, output, the objective, preset, seed,
device). A sweep's ``train`` section embeds ``TrainSettings``, a training job carries it, and
``orchestrator train`` generates its flags from ``TrainConfig``: each field is declared once, here.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

from pydantic import Field, model_validator

from dalewm.config import Config
from dalewm.errors import InputError
from dalewm.model.config import ModelConfig, model_config
from dalewm.model.objective import VARIANTS, Objective

DEVICES = ("auto", "cpu", "cuda")
PRECISIONS = ("auto", "32", "bf16-mixed")
LOGGERS = ("csv", "tensorboard")
DEFAULT_RESUME_EVERY_STEPS = 100
RUN_ONLY_FIELDS = frozenset({"device", "overwrite", "progress", "threads", "resume", "resume_every_steps"})
"""TrainConfig fields that say how a run executes, not what it trains: a finished or interrupted run of
another value of these is the same training"""
PLACE_FIELDS = frozenset({"dataset", "out"})
"""where a run's files are: a moved store keeps its runs (the data is compared by content)"""


class TrainSettings(Config):
    """The optimisation of a training run: what a sweep's ``train`` section sets for every job."""

    epochs: int = 1
    """epochs to train (one checkpoint each)"""
    lr: float | None = None
    """peak learning rate; None: the preset's (paper 5e-5)"""
    batch_size: int | None = None
    """clips per optimiser step, over all processes (the global batch); None: the preset's (paper 128)"""
    weight_decay: float | None = None
    """AdamW weight decay; None: the preset's (1e-3)"""
    max_steps_per_epoch: int | None = None
    """cap on optimiser steps per epoch (smoke runs, tests); None: every clip once per epoch"""
    max_val_steps: int | None = None
    """cap on validation batches per epoch; None: the whole held-out split; 0: no validation"""
    schedule_epochs: int | None = None
    """length of the warm-up + cosine schedule in epochs (e.g. 100 while training only 10); None: epochs"""
    bn_recalibration_batches: int = 32
    """training batches over which BatchNorm statistics are recomputed before each validation and
    checkpoint (dalewm.training.batchnorm); 0: keep the running averages of training"""
    resume_every_steps: int | None = Field(None, exclude_if=lambda value: value is None)
    """optimiser steps between the resumable training states saved in the output directory
    (``resume.ckpt``; one is also saved at every epoch end), from which a rerun of an interrupted
    training continues; None: every 100 steps; 0: at epoch ends only. How a run survives, not what it
    trains: left out of the job's identity while None"""
    devices: int = Field(1, exclude_if=lambda value: value == 1)
    """processes training one model data-parallel on one node (one GPU each on cuda; gloo processes on
    the CPU, for tests): each takes batch_size / devices clips of every global batch; 1: one process.
    Left out of the dump at 1, so existing job ids and checkpoints are unchanged"""
    logger: Literal[LOGGERS] = "csv"
    """where the per-epoch losses go besides losses.csv: csv (only losses.csv) | tensorboard (also
    TensorBoard event files under the output directory; needs the tensorboard extra)"""

    @model_validator(mode="after")
    def _check_settings(self):
        if self.epochs < 1:
            raise ValueError(f"epochs: must be at least 1, got {self.epochs}")
        for name in ("max_steps_per_epoch", "schedule_epochs", "batch_size"):
            value = getattr(self, name)
            if value is not None and int(value) < 1:
                raise ValueError(f"{name}: must be at least 1, got {value}")
        if self.devices < 1:
            raise ValueError(f"devices: must be at least 1, got {self.devices}")
        if self.batch_size is not None and self.batch_size % self.devices:
            raise ValueError(f"batch_size: {self.batch_size} clips do not split into {self.devices} equal "
                             f"per-process batches (devices)")
        if self.schedule_epochs is not None and self.schedule_epochs < self.epochs:
            raise ValueError(f"schedule_epochs: must be at least epochs ({self.epochs}), got {self.schedule_epochs}")
        if self.max_val_steps is not None and self.max_val_steps < 0:
            raise ValueError(f"max_val_steps: must be >= 0, got {self.max_val_steps}")
        if self.lr is not None and not (math.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"lr: must be a positive number, got {self.lr}")
        if self.weight_decay is not None and not (math.isfinite(self.weight_decay) and self.weight_decay >= 0):
            raise ValueError(f"weight_decay: must be a finite number >= 0, got {self.weight_decay}")
        if self.resume_every_steps is not None and self.resume_every_steps < 0:
            raise ValueError(f"resume_every_steps: must be >= 0, got {self.resume_every_steps}")
        if self.bn_recalibration_batches < 0:
            raise ValueError(f"bn_recalibration_batches: must be >= 0, got {self.bn_recalibration_batches}")
        return self


class TrainConfig(TrainSettings):
    """One training run: a variant of the world model trained on one dataset into one directory."""

    dataset: str
    """path of the Zarr dataset (dalewm.data.dataset) to train on"""
    out: str
    """output directory: epoch_NNN.ckpt per epoch, losses.csv, train_config.json, train_result.json"""
    objective: Objective = Field(default_factory=lambda: VARIANTS["dalewm"])
    """the variant and its loss weights (``Objective.of(variant, beta=...)``; default: dalewm's)"""
    preset: str = "small"
    """model size: paper (224 px) | small (64 px, CPU) | tiny (32 px, tests); must match the dataset"""
    seed: int = 0
    """training seed: initialisation, data order, SIGReg directions and dropout (matched across variants)"""
    split_seed: int = 0
    """seed of the trajectory-level train/val split (the same split the evaluation uses)"""
    val_fraction: float = 0.1
    """fraction of episodes held out"""
    device: Literal[DEVICES] = "auto"
    """auto (cuda when available) | cpu | cuda"""
    precision: Literal[PRECISIONS] = "auto"
    """auto (bf16-mixed on cuda, 32 on cpu) | 32 | bf16-mixed"""
    num_workers: int = 0
    """DataLoader worker processes (0 on a 2-core machine: batches are assembled vectorised in-process)"""
    threads: int | None = None
    """torch CPU threads for this process (with devices > 1: shared out among the processes); None: leave
    torch's default"""
    progress: bool = False
    """show Lightning's progress bar"""
    overwrite: bool = False
    """replace the results of an earlier (finished or interrupted) run in ``out``"""
    resume: bool = True
    """continue an interrupted run of this same configuration in ``out`` from its last resumable state
    (bit for bit on CPU); --no-resume starts it again from step 0 (with overwrite)"""
    init_from: str | None = None
    """checkpoint whose weights initialise the model (same sizes and action dim; shared heads are copied,
    the others keep their seeded initialisation); None: train from the seeded initialisation"""

    @model_validator(mode="after")
    def _check_run(self):
        try:
            model_config(self.preset, "train config")
        except InputError as exc:
            raise ValueError(f"{exc.field}: {exc.reason}") from None
        if not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"val_fraction: must be in (0, 1), got {self.val_fraction}")
        if self.num_workers < 0:
            raise ValueError(f"num_workers: must be >= 0, got {self.num_workers}")
        if self.threads is not None and self.threads < 1:
            raise ValueError(f"threads: must be at least 1, got {self.threads}")
        if self.batch_size is None and model_config(self.preset).batch_size % self.devices:
            raise ValueError(f"devices: the {self.preset} preset's batch of {model_config(self.preset).batch_size} "
                             f"clips does not split into {self.devices} equal per-process batches (set batch_size)")
        return self

    def resume_interval(self) -> int:
        """Optimiser steps between mid-epoch resumable states (0: epoch ends only)."""
        return DEFAULT_RESUME_EVERY_STEPS if self.resume_every_steps is None else int(self.resume_every_steps)

    def world_model_config(self) -> ModelConfig:
        """The preset with this run's learning rate, batch size and weight decay."""
        base = model_config(self.preset)
        return dataclasses.replace(
            base, lr=float(self.lr if self.lr is not None else base.lr),
            batch_size=int(self.batch_size if self.batch_size is not None else base.batch_size),
            weight_decay=float(self.weight_decay if self.weight_decay is not None else base.weight_decay))

    def training(self) -> dict:
        """What this run trains, without how it executes or where its files are (two runs with equal
        values on datasets of equal content train the same model)."""
        return self.model_dump(exclude=RUN_ONLY_FIELDS | PLACE_FIELDS)

    @staticmethod
    def from_dict(d: dict) -> "TrainConfig":
        return TrainConfig.model_validate(d)
