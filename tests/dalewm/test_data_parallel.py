"""Data-parallel training: two gloo processes on 2 x 32 clips compute what one process computes on 64.

The unit tests start a real gloo process group on localhost with torch.multiprocessing; each process
also computes the one-process reference itself (no process group involved), and asserts. The end-to-end
test runs ``fit`` with devices=2 (Lightning's DDP in processes the launcher spawns).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from torch import nn
from torch.nn.parallel import DistributedDataParallel

from dalewm.errors import InputError
from dalewm.model.checkpoint import load_checkpoint
from dalewm.model.config import PRESETS
from dalewm.model.objective import VARIANTS
from dalewm.model.sigreg import SIGReg
from dalewm.model.world_model import LeWorldModel
from dalewm.train import TrainConfig, fit
from dalewm.training.data import EpochShuffle, GlobalBatchShard
from dalewm.training.data_parallel import free_port
from dalewm.training.global_batchnorm import GlobalBatchNorm1d, use_global_batchnorm
from tests.dalewm.test_train import write_dot_dataset

WORLD, SHARD = 2, 32
CLOSE = dict(rtol=1e-4, atol=1e-6)   # float32, another summation order


def _in_group(rank: int, port: int, fn, args) -> None:
    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=WORLD)
    torch.set_num_threads(1)
    try:
        fn(rank, *args)
    finally:
        dist.destroy_process_group()


def _spawn(fn, *args) -> None:
    """Run ``fn(rank, *args)`` in WORLD gloo processes; an assertion failing in one fails the test."""
    mp.spawn(_in_group, args=(free_port(), fn, args), nprocs=WORLD, join=True)


def _shard(x: torch.Tensor, rank: int, dim: int = 0) -> torch.Tensor:
    return x.narrow(dim, rank * SHARD, SHARD)


def _sigreg_rank(rank: int) -> None:
    z = torch.randn(4, WORLD * SHARD, 16, generator=torch.Generator().manual_seed(5))
    full = z.clone().requires_grad_(True)
    reference = SIGReg(num_directions=64, seed=3)(full)
    reference.backward()
    part = _shard(z, rank, dim=1).clone().requires_grad_(True)
    loss = SIGReg(num_directions=64, seed=3, over_processes=True)(part)
    loss.backward()
    torch.testing.assert_close(loss, reference, **CLOSE)
    # the all_reduce's backward sums the processes' gradients; DDP's averaging divides by WORLD
    torch.testing.assert_close(part.grad / WORLD, _shard(full.grad, rank, dim=1), **CLOSE)
    per_process = SIGReg(num_directions=64, seed=3)(_shard(z, rank, dim=1))   # LeWM's per-process statistic
    assert not torch.allclose(per_process, reference, rtol=1e-2)


def test_sigreg_over_two_processes_is_the_statistic_and_gradient_of_the_whole_batch():
    _spawn(_sigreg_rank)


def _batchnorm_rank(rank: int) -> None:
    x = torch.randn(WORLD * SHARD, 8, generator=torch.Generator().manual_seed(1)) * 3 + 2
    plain, synced = nn.BatchNorm1d(8), use_global_batchnorm(nn.Sequential(nn.BatchNorm1d(8)))[0]
    assert isinstance(synced, GlobalBatchNorm1d) and set(synced.state_dict()) == set(plain.state_dict())
    full = x.clone().requires_grad_(True)
    expected = plain(full)
    (expected * torch.arange(8.0)).sum().backward()
    part = _shard(x, rank).clone().requires_grad_(True)
    y = synced(part)
    (y * torch.arange(8.0)).sum().backward()
    torch.testing.assert_close(y, _shard(expected.detach(), rank), **CLOSE)
    torch.testing.assert_close(part.grad, _shard(full.grad, rank), **CLOSE)   # each shard's sum: the whole loss
    torch.testing.assert_close(synced.running_mean, plain.running_mean, **CLOSE)
    torch.testing.assert_close(synced.running_var, plain.running_var, **CLOSE)


class _Objective(nn.Module):
    """The world model's training objective as a forward, so that DDP wraps it as Lightning does."""

    def __init__(self, model: LeWorldModel, sigreg: SIGReg):
        super().__init__()
        self.model, self.sigreg = model, sigreg

    def forward(self, batch):
        return self.model.losses(batch, self.sigreg)


def _clip_batch(n: int, block_dim: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(11)
    return {"pixels": torch.randint(0, 256, (n, 4, 32, 32, 3), generator=g, dtype=torch.uint8),
            "actions": torch.randn(n, 3, block_dim, generator=g), "task_state": torch.randn(n, 4, 2, generator=g),
            "reward": torch.randn(n, 4, generator=g), "value": torch.randn(n, 4, generator=g)}


def _training_step_rank(rank: int, variant: str) -> None:
    # dropout off: its masks are drawn per process, the one thing a data-parallel step does not share
    cfg = dataclasses.replace(PRESETS["tiny"], predictor_dropout=0.0)
    batch = _clip_batch(WORLD * SHARD, 5 * 2)
    reference = LeWorldModel(cfg, 2, VARIANTS[variant], seed=0)
    ref_losses = reference.losses(batch, SIGReg(seed=7))
    ref_losses["loss_total"].backward()

    model = use_global_batchnorm(LeWorldModel(cfg, 2, VARIANTS[variant], seed=0))
    ddp = DistributedDataParallel(_Objective(model, SIGReg(seed=7, over_processes=True)))
    losses = ddp({k: _shard(v, rank) for k, v in batch.items()})
    losses["loss_total"].backward()
    for term, value in losses.items():   # the global batch's mean: the processes' means of equal shards
        mean = value.detach().clone()
        dist.all_reduce(mean)
        torch.testing.assert_close(mean / WORLD, ref_losses[term].detach(), **CLOSE, msg=term)
    grads = {n: p.grad for n, p in reference.named_parameters()}
    assert set(grads) == {n for n, _ in model.named_parameters()} and (variant == "lewm") == (not model.heads)
    # float32 through BatchNorm's mean subtraction: reordering the batch within one process moves the
    # largest gradient (0.22) by 7e-5, so the tolerance is 1e-3 of the largest gradient
    scale = max(float(g.abs().max()) for g in grads.values())
    for name, p in model.named_parameters():
        torch.testing.assert_close(p.grad, grads[name], rtol=1e-3, atol=1e-3 * scale, msg=name)
    for name, buffer in model.named_buffers():   # BatchNorm running statistics of the global batch
        torch.testing.assert_close(buffer.float(), dict(reference.named_buffers())[name].float(), **CLOSE, msg=name)


@pytest.mark.parametrize("variant", ["lewm", "dalewm"])
def test_one_training_step_in_two_processes_equals_one_process_on_the_whole_batch(variant):
    _spawn(_training_step_rank, variant)


def test_global_batchnorm_normalises_with_the_whole_batch():
    _spawn(_batchnorm_rank)


def test_each_process_gets_its_shard_of_every_global_batch_of_the_one_process_order():
    one = EpochShuffle(100, seed=4)
    one.set_epoch(3)
    shards = [GlobalBatchShard(100, 4, 32, rank, 2) for rank in range(2)]
    for s in shards:
        s.set_epoch(3)
    order = list(one)[:96]   # three complete global batches; the incomplete last one is dropped
    parts = [list(s) for s in shards]
    assert [len(s) for s in shards] == [48, 48]
    for k in range(3):
        assert parts[0][16 * k:16 * (k + 1)] + parts[1][16 * k:16 * (k + 1)] == order[32 * k:32 * (k + 1)]
    with pytest.raises(ValueError):
        GlobalBatchShard(100, 4, 30, 0, 4)


@pytest.fixture(scope="module")
def dots(tmp_path_factory):
    return write_dot_dataset(tmp_path_factory.mktemp("dots") / "data")


def test_fit_on_two_processes_trains_the_global_batches_and_writes_from_rank_zero(dots, tmp_path):
    base = dict(dataset=str(dots.path), preset="tiny", objective=VARIANTS["dalewm"], epochs=2, max_steps_per_epoch=3, threads=2)
    rows, progress = [], []
    two = fit(TrainConfig(**base, out=str(tmp_path / "two"), devices=2), on_epoch=rows.append,
              on_progress=progress.append)
    one = fit(TrainConfig(**base, out=str(tmp_path / "one")))
    assert sorted(two.checkpoints) == [1, 2] and all(p.is_file() for p in two.checkpoints.values())
    assert [r["epoch"] for r in rows] == [1, 2] and progress   # rank 0's events reached this process
    assert two.steps_per_epoch == one.steps_per_epoch == [3, 3]
    assert two.resolved["data_order"] == one.resolved["data_order"]   # the same global batches, in order
    assert two.resolved["batch_size_per_process"] == 16 and [r["clips"] for r in rows] == [96, 96]
    # the same training up to dropout masks (drawn per process) and float rounding
    for term in ("loss_pred", "loss_sigreg", "loss_inverse"):
        np.testing.assert_allclose(two.losses[term], one.losses[term], rtol=0.05)
    assert two.losses["loss_sigreg"][0] == pytest.approx(one.losses["loss_sigreg"][0], rel=2e-3)
    ckpt = load_checkpoint(two.checkpoints[2])
    assert ckpt.config["train"]["devices"] == 2 and ckpt.global_step == 6
    assert set(ckpt.model().state_dict()) == set(load_checkpoint(one.checkpoints[2]).model().state_dict())
    assert "devices" not in json.loads((tmp_path / "one" / "train_config.json").read_text())["config"]
    with open(tmp_path / "two" / "losses.csv") as f:
        assert len(f.read().splitlines()) == 3   # header and one row per epoch, written once


def test_a_batch_that_does_not_split_into_the_processes_is_refused(dots, tmp_path):
    with pytest.raises(ValueError, match="batch_size"):
        TrainConfig(dataset=str(dots.path), out=str(tmp_path / "x"), preset="tiny", batch_size=30, devices=4)
    with pytest.raises(ValueError, match="devices"):
        TrainConfig(dataset=str(dots.path), out=str(tmp_path / "x"), preset="tiny", devices=3)   # tiny: 32
    with pytest.raises(InputError, match="devices"):   # the batch, cut to the training clips, does not split
        fit(TrainConfig(dataset=str(dots.path), out=str(tmp_path / "y"), preset="tiny", batch_size=1000, devices=8))
    assert not (tmp_path / "y").exists()
