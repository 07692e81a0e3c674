"""Sums and gathers over the processes of a data-parallel run (torch.distributed's default group).

``sum_over_processes`` is autograd-aware (torch's functional all_reduce): its backward sums the
processes' gradients, so a process's gradient is the whole group's loss differentiated through its
own inputs, which DDP's averaging of parameter gradients turns into the global batch's gradient.
Used by SIGReg and the global BatchNorm; without a process group of two or more, nothing is reduced.
"""

from __future__ import annotations

import torch
import torch.distributed as dist


def world_size() -> int:
    """Processes of the default group (1 outside data-parallel training)."""
    return dist.get_world_size() if dist.is_available() and dist.is_initialized() else 1


def sum_over_processes(x: torch.Tensor) -> torch.Tensor:
    """The elementwise sum of ``x`` over all processes, differentiable."""
    if world_size() == 1:
        return x
    from torch.distributed import _functional_collectives as collectives

    return collectives.all_reduce(x, "sum", dist.group.WORLD)


def gather_over_processes(x: torch.Tensor) -> torch.Tensor:
    """The processes' ``x`` concatenated along dim 0 in rank order (no gradient)."""
    if world_size() == 1:
        return x
    out = x.new_empty((world_size() * x.shape[0], *x.shape[1:]))
    dist.all_gather_into_tensor(out, x.contiguous())
    return out
