"""BatchNorm over the global batch of a data-parallel run, on the CPU (gloo) as on GPUs (NCCL).

The projectors' BatchNorm1d normalises each latent with its batch's statistics, so with per-process
statistics a run on several processes would train another model than one process on the same global
batch (and SIGReg, which reads those latents, would test differently normalised samples). torch's
SyncBatchNorm computes global statistics but refuses CPU tensors, which would leave the path the
tests check on the CPU different from the one GPUs run; ``GlobalBatchNorm1d`` is one path for both:
the mean and the variance (two passes, float32) are sums over every process's shard added with
an autograd-aware all_reduce (``dalewm.collectives``), divided by the global count (equal shards). Its
backward sums the processes' gradients, as SIGReg's does, which DDP's gradient averaging expects.
Outside a process group, or in eval mode, it is BatchNorm1d; its state dict is BatchNorm1d's.
"""

from __future__ import annotations

import torch
from torch import nn

from dalewm.collectives import sum_over_processes, world_size


class GlobalBatchNorm1d(nn.BatchNorm1d):
    """BatchNorm1d on (N, C) whose training statistics are those of all processes' batches together."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or world_size() == 1 or x.ndim != 2:
            return super().forward(x)
        count = x.shape[0] * world_size()
        xf = x.float()
        mean = sum_over_processes(xf.sum(0)) / count
        centred = xf - mean
        var = sum_over_processes(centred.square().sum(0)) / count
        y = centred * torch.rsqrt(var + self.eps)
        if self.affine:
            y = y * self.weight + self.bias
        if self.track_running_stats:
            self._update_running_stats(mean.detach(), var.detach(), count)
        return y.to(x.dtype)

    @torch.no_grad()
    def _update_running_stats(self, mean: torch.Tensor, var: torch.Tensor, count: int) -> None:
        """As BatchNorm1d: exponential (or, with momentum None, cumulative) average; unbiased variance."""
        self.num_batches_tracked.add_(1)
        factor = self.momentum if self.momentum is not None else 1.0 / float(self.num_batches_tracked)
        self.running_mean.mul_(1 - factor).add_(mean.to(self.running_mean.dtype), alpha=factor)
        unbiased = var * (count / max(1, count - 1))
        self.running_var.mul_(1 - factor).add_(unbiased.to(self.running_var.dtype), alpha=factor)


def use_global_batchnorm(module: nn.Module) -> nn.Module:
    """Replace every BatchNorm1d of ``module`` in place by a GlobalBatchNorm1d holding the same parameters
    and buffers (before an optimiser is built); returns ``module``."""
    for name, child in module.named_children():
        if type(child) is nn.BatchNorm1d:
            norm = GlobalBatchNorm1d(child.num_features, child.eps, child.momentum, child.affine,
                                     child.track_running_stats, device=child.running_mean.device
                                     if child.running_mean is not None else None)
            if child.affine:
                norm.weight, norm.bias = child.weight, child.bias
            if child.track_running_stats:
                norm.running_mean, norm.running_var = child.running_mean, child.running_var
                norm.num_batches_tracked = child.num_batches_tracked
            norm.train(child.training)
            setattr(module, name, norm)
        else:
            use_global_batchnorm(child)
    return module
