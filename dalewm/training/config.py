"""TrainConfig: one training job (a variant of the world model trained on one dataset)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from dalewm.errors import InputError
from dalewm.model.config import PRESETS, VARIANTS, LossWeights, ModelConfig, model_config, resolve_weights

DEVICES = ("auto", "cpu", "cuda")
PRECISIONS = ("auto", "32", "bf16-mixed")


@dataclass(frozen=True)
class TrainConfig:
    dataset: str
    """path of the Zarr dataset (dalewm.data.dataset) to train on"""
    out: str
    """output directory: epoch_NNN.ckpt per epoch, losses.csv, train_config.json, train_result.json"""
    variant: str = "dalewm"
    """lewm | no_sigreg | inverse_only | all_heads | dalewm (SPEC section 5)"""
    alpha: float | None = None
    """inverse-head weight; None: the variant's default (0.1 where the variant has the head)"""
    beta: float | None = None
    """goal-action-head weight; None: the variant's default (0.1 for all_heads and dalewm)"""
    lambda_sig: float | None = None
    """SIGReg weight; None: the variant's default (0.09; 0 for no_sigreg)"""
    preset: str = "small"
    """model size: paper (224 px) | small (64 px, CPU) | tiny (32 px, tests); must match the dataset"""
    epochs: int = 1
    """epochs to train (one checkpoint each)"""
    seed: int = 0
    """training seed: initialisation, data order, SIGReg directions and dropout (matched across variants)"""
    lr: float | None = None
    """peak learning rate; None: the preset's (paper 5e-5)"""
    batch_size: int | None = None
    """clips per step; None: the preset's (paper 128)"""
    max_steps_per_epoch: int | None = None
    """cap on optimiser steps per epoch (smoke runs, tests); None: every clip once per epoch"""
    max_val_steps: int | None = None
    """cap on validation batches per epoch; None: the whole held-out split; 0: no validation"""
    schedule_epochs: int | None = None
    """length of the warm-up + cosine schedule in epochs (e.g. 100 while training only 10); None: epochs"""
    bn_recalibration_batches: int = 32
    """training batches over which BatchNorm statistics are recomputed before each validation and
    checkpoint (dalewm.training.batchnorm); 0: keep the running averages of training"""
    split_seed: int = 0
    """seed of the trajectory-level train/val split (the same split the evaluation uses)"""
    val_fraction: float = 0.1
    """fraction of episodes held out"""
    device: str = "auto"
    """auto (cuda when available) | cpu | cuda"""
    precision: str = "auto"
    """auto (bf16-mixed on cuda, 32 on cpu) | 32 | bf16-mixed"""
    num_workers: int = 0
    """DataLoader worker processes (0 on a 2-core machine: batches are assembled vectorised in-process)"""
    threads: int | None = None
    """torch CPU threads for this process; None: leave torch's default"""
    progress: bool = False
    """show Lightning's progress bar"""
    overwrite: bool = False
    """replace the results of an earlier (finished or interrupted) run in ``out``"""
    init_from: str | None = None
    """checkpoint whose weights initialise the model (same sizes and action dim; shared heads are copied,
    the others keep their seeded initialisation); None: train from the seeded initialisation"""

    def __post_init__(self):
        where = "train config"
        if self.preset not in PRESETS:
            model_config(self.preset, where)
        if self.variant not in VARIANTS:
            resolve_weights(self.variant, where=where)
        self.weights()
        if self.epochs < 1:
            raise InputError(where, "epochs", f"must be at least 1, got {self.epochs}")
        for name in ("max_steps_per_epoch", "schedule_epochs", "batch_size"):
            value = getattr(self, name)
            if value is not None and int(value) < 1:
                raise InputError(where, name, f"must be at least 1, got {value}")
        if self.schedule_epochs is not None and self.schedule_epochs < self.epochs:
            raise InputError(where, "schedule_epochs",
                             f"must be at least epochs ({self.epochs}), got {self.schedule_epochs}")
        if self.max_val_steps is not None and self.max_val_steps < 0:
            raise InputError(where, "max_val_steps", f"must be >= 0, got {self.max_val_steps}")
        if self.lr is not None and not (math.isfinite(self.lr) and self.lr > 0):
            raise InputError(where, "lr", f"must be a positive number, got {self.lr}")
        if not 0.0 < self.val_fraction < 1.0:
            raise InputError(where, "val_fraction", f"must be in (0, 1), got {self.val_fraction}")
        if self.device not in DEVICES:
            raise InputError(where, "device", f"must be one of {', '.join(DEVICES)}, got {self.device!r}")
        if self.precision not in PRECISIONS:
            raise InputError(where, "precision", f"must be one of {', '.join(PRECISIONS)}, got {self.precision!r}")
        if self.bn_recalibration_batches < 0:
            raise InputError(where, "bn_recalibration_batches", f"must be >= 0, got {self.bn_recalibration_batches}")
        if self.num_workers < 0:
            raise InputError(where, "num_workers", f"must be >= 0, got {self.num_workers}")
        if self.threads is not None and self.threads < 1:
            raise InputError(where, "threads", f"must be at least 1, got {self.threads}")

    def weights(self) -> LossWeights:
        return resolve_weights(self.variant, self.alpha, self.beta, self.lambda_sig, where="train config")

    def model_config(self) -> ModelConfig:
        """The preset with this run's learning rate and batch size."""
        base = model_config(self.preset)
        return dataclasses.replace(base, lr=float(self.lr if self.lr is not None else base.lr),
                                   batch_size=int(self.batch_size if self.batch_size is not None else base.batch_size))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @staticmethod
    def from_dict(d: dict) -> "TrainConfig":
        names = {f.name for f in dataclasses.fields(TrainConfig)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise InputError("train config", unknown[0], "unknown field")
        missing = [n for n in ("dataset", "out") if n not in d]
        if missing:
            raise InputError("train config", missing[0], "required field is missing")
        return TrainConfig(**d)
