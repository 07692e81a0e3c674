"""Batches of training clips in a seeded order that is the same for every variant of one seed.

``EpochShuffle`` draws epoch e's order from (data seed, e) alone, so data order is matched across
variants and independent of model, heads and SIGReg. ``ClipBatches`` assembles a whole batch of
ClipDataset items with vectorised indexing (the same values as stacking ``clips[i]``, plus ``index``,
the clip indices), which keeps the data path cheap without worker processes on a 2-core machine.
``GlobalBatchShard`` gives one process of a data-parallel run its share of every global batch of that
same order, so the processes' batches, concatenated in rank order, are one process's batches.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from dalewm.data.clips import ClipDataset, legacy_proxies


class EpochShuffle(Sampler[int]):
    """A permutation of range(n) per epoch, drawn from SeedSequence([seed, epoch]).

    ``resume_at(epoch, skip)`` makes the next iteration the rest of that epoch's order after its first
    ``skip`` indices (a resumed training continues the interrupted epoch with the clips it had not seen).
    """

    def __init__(self, n: int, seed: int):
        self.n, self.seed, self.epoch = int(n), int(seed), 0
        self._resume: tuple[int, int] | None = None

    def set_epoch(self, epoch: int) -> None:  # Lightning calls this at the start of every epoch
        self.epoch = int(epoch)

    def resume_at(self, epoch: int, skip: int) -> None:
        self.epoch, self._resume = int(epoch), (int(epoch), int(skip))

    def order(self, epoch: int) -> np.ndarray:
        return np.random.default_rng(np.random.SeedSequence([self.seed, int(epoch)])).permutation(self.n)

    def _next_order(self) -> np.ndarray:
        """The order this iteration runs through: the epoch's, or the rest of a resumed one."""
        if self._resume is not None:
            (epoch, skip), self._resume = self._resume, None
            return self.order(epoch)[skip:]
        return self.order(self.epoch)

    def __iter__(self):
        return iter(self._next_order().tolist())

    def __len__(self) -> int:
        return self.n


class GlobalBatchShard(EpochShuffle):
    """Process ``rank`` of ``world``: clips [rank * b, (rank + 1) * b) of every complete global batch of
    EpochShuffle's order, b = global_batch / world (the incomplete last global batch is dropped)."""

    def __init__(self, n: int, seed: int, global_batch: int, rank: int, world: int):
        super().__init__(n, seed)
        if global_batch % world or not 0 <= rank < world:
            raise ValueError(f"a global batch of {global_batch} does not split into {world} shards (rank {rank})")
        self.global_batch, self.rank, self.world = int(global_batch), int(rank), int(world)
        self.per_process = self.global_batch // self.world

    def __iter__(self):
        order = self._next_order()   # skips whole global batches when resumed
        full = (len(order) // self.global_batch) * self.global_batch
        batches = order[:full].reshape(-1, self.world, self.per_process)
        return iter(batches[:, self.rank].reshape(-1).tolist())

    def __len__(self) -> int:
        return (self.n // self.global_batch) * self.per_process


class ClipBatches(Dataset):
    """Map-style view of a ClipDataset whose ``__getitems__`` returns one collated batch dict."""

    def __init__(self, clips: ClipDataset):
        self.clips = clips
        rows = [clips.rows(i) for i in range(len(clips))]
        self._frame_rows = np.stack([r[0] for r in rows])    # (N, F) global rows of the clip's frames
        self._action_rows = np.stack([r[1] for r in rows])   # (N, span) global rows of its raw actions
        self._mean, self._std = clips.stats.action_mean, clips.stats.action_std

    def __len__(self) -> int:
        return len(self.clips)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return self.clips[i]

    def __getitems__(self, indices: list[int]) -> dict[str, torch.Tensor]:
        idx = np.asarray(indices, dtype=np.int64)
        ds, c = self.clips.ds, self.clips
        frame_rows, action_rows = self._frame_rows[idx], self._action_rows[idx]
        raw = ds.action[action_rows]                                          # (B, span, A)
        z = (raw - self._mean) / self._std
        blocks = z.reshape(len(idx), c.num_frames - 1, c.frameskip * raw.shape[-1])
        ts = ds.task_state[frame_rows]                                        # (B, F, Dt)
        reward, value = legacy_proxies(ts)
        return {
            "index": torch.from_numpy(idx),
            "pixels": torch.from_numpy(ds.pixels[frame_rows]),
            "actions": torch.from_numpy(blocks.astype(np.float32)),
            "task_state": torch.from_numpy(ts.astype(np.float32)),
            "reward": torch.from_numpy(reward.astype(np.float32)),
            "value": torch.from_numpy(value.astype(np.float32)),
        }


def _identity(batch):
    return batch


class ResumableLoader(DataLoader):
    """The training DataLoader with the state Lightning saves in a checkpoint and hands back on resume
    (its ``state_dict`` / ``load_state_dict`` protocol): the epoch and how many of its batches were
    trained. ``mark(epoch, batches)`` sets that position just before a resumable state is saved (the
    loader itself runs ahead of training by the batch Lightning prefetches)."""

    def mark(self, epoch: int, batches: int) -> None:
        self._position = (int(epoch), int(batches))

    @property
    def global_batch(self) -> int:
        """Clips per step over all processes (this loader's batch is one process's shard of it)."""
        return int(self.batch_size) * int(getattr(self.sampler, "world", 1))

    def state_dict(self) -> dict:
        epoch, batches = getattr(self, "_position", (self.sampler.epoch, 0))
        return {"epoch": epoch, "batches": batches, "batch_size": self.global_batch}

    def load_state_dict(self, state: dict) -> None:
        if int(state["batch_size"]) != self.global_batch:
            raise ValueError(f"resumable state of batch size {state['batch_size']}, this loader's is {self.global_batch}")
        self.sampler.resume_at(int(state["epoch"]), int(state["batches"]) * self.global_batch)


def train_loader(clips: ClipDataset, batch_size: int, seed: int, num_workers: int = 0, rank: int = 0,
                 world: int = 1) -> ResumableLoader:
    """Shuffled batches in the seeded order; the last incomplete batch is dropped (fixed SIGReg batch size).
    ``batch_size`` is the global batch; with ``world`` > 1 process ``rank`` gets its shard of each."""
    batch_size = min(int(batch_size), len(clips))
    if world == 1:
        sampler, per_process = EpochShuffle(len(clips), seed), batch_size
    else:
        sampler = GlobalBatchShard(len(clips), seed, batch_size, rank, world)
        per_process = sampler.per_process
    return ResumableLoader(ClipBatches(clips), batch_size=per_process, sampler=sampler,
                           drop_last=True, collate_fn=_identity, num_workers=num_workers,
                           persistent_workers=num_workers > 0)


def val_loader(clips: ClipDataset, batch_size: int, num_workers: int = 0) -> DataLoader:
    return DataLoader(ClipBatches(clips), batch_size=min(int(batch_size), len(clips)), shuffle=False,
                      drop_last=False, collate_fn=_identity, num_workers=num_workers,
                      persistent_workers=num_workers > 0)
