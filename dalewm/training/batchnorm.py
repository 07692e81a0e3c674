"""BatchNorm running statistics recomputed for the weights a checkpoint stores.

BatchNorm's running statistics are an exponential average over the last ~10 training steps, taken
while the weights were still moving. At the CPU presets' learning rate (1e-3) the pre-BatchNorm mean
drifts by several standard deviations over that window, so an eval-mode model (the one planning and
the diagnostics use) sees shifted latents. Measured on TwoRoom with the small preset after 362 steps:
eval-mode prediction loss 6.3 against 0.08 in train mode, 0.066 after recalibration. So before every
checkpoint (and before validation) the statistics are recomputed as exact averages over a fixed,
seeded set of training batches with the final weights, the same remedy as SWA's ``update_bn``.
"""

from __future__ import annotations

from collections.abc import Iterable

import lightning as L
import numpy as np
import torch
from torch import nn

from dalewm.model.world_model import LeWorldModel
from dalewm.training.data import ClipBatches


@torch.no_grad()
def recalibrate_batchnorm(model: LeWorldModel, batches: Iterable[dict[str, torch.Tensor]],
                          device: torch.device | str) -> int:
    """Replace every BatchNorm's running statistics by their average over ``batches``; returns the count.

    Only BatchNorm layers run in training mode (dropout stays off, so no random numbers are drawn);
    the encoder and the teacher-forced predictor see the clips as in training.
    """
    norms = [m for m in model.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    if not norms:
        return 0
    was_training = model.training
    momenta = [m.momentum for m in norms]
    model.eval()
    for m in norms:
        m.reset_running_stats()
        m.momentum = None  # cumulative average
        m.train()
    count = 0
    try:
        for batch in batches:
            z = model.encode_pixels(batch["pixels"].to(device))
            model.predict(z[:, :-1], batch["actions"].to(device))
            count += 1
    finally:
        for m, momentum in zip(norms, momenta):
            m.momentum = momentum
        model.train(was_training)
    if count == 0:
        raise ValueError("BatchNorm recalibration needs at least one batch")
    return count


class BatchNormRecalibration(L.Callback):
    """Recalibrates before each epoch's validation and, at the latest, before its checkpoint.

    The batches are a fixed seeded subset of the training clips (the same for every epoch and every
    variant of one seed), assembled without a DataLoader so that no random stream is touched. In a
    data-parallel run (``world`` > 1) process ``rank`` takes its shard of each batch and the global
    BatchNorm (``global_batchnorm``) sees the whole batch: the statistics of one process, computed once.
    """

    def __init__(self, clips: ClipBatches, batch_size: int, num_batches: int, seed: int, rank: int = 0,
                 world: int = 1):
        n = min(len(clips), int(batch_size) * int(num_batches))
        order = np.random.default_rng(np.random.SeedSequence([int(seed), 0xB7])).permutation(len(clips))[:n]
        bs = min(int(batch_size), n)
        self.clips = clips
        self.chunks = [order[i:i + bs].tolist() for i in range(0, n - bs + 1, bs)]
        if world > 1:
            per = bs // world
            self.chunks = [c[rank * per:(rank + 1) * per] for c in self.chunks]
        self._done_epoch = -1

    def _run(self, trainer: L.Trainer, pl_module) -> None:
        if self._done_epoch == trainer.current_epoch:
            return
        recalibrate_batchnorm(pl_module.model, (self.clips.__getitems__(c) for c in self.chunks), pl_module.device)
        self._done_epoch = trainer.current_epoch

    def on_validation_start(self, trainer: L.Trainer, pl_module) -> None:
        self._run(trainer, pl_module)

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module) -> None:
        self._run(trainer, pl_module)
