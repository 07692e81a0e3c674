"""Dataset collection fanned out over Ray tasks; the caller's process is the single writer."""

from __future__ import annotations

import os
from pathlib import Path

import ray

from dalewm.data.collect import CollectConfig, chunk_indices, collect_range, write_dataset

_CHUNK_BYTES = 64 << 20


@ray.remote(num_cpus=1)
def _collect_chunk(cfg: dict, indices: list[int]):
    os.environ.setdefault("MUJOCO_GL", "egl")
    return indices, collect_range(CollectConfig(**cfg), indices)


def episodes_per_chunk(cfg: CollectConfig) -> int:
    frame = cfg.resolution * cfg.resolution * 3
    per_episode = frame * (cfg.resolved_max_steps() + 1)
    return max(1, min(16, _CHUNK_BYTES // per_episode))


def collect_dataset(cfg: CollectConfig, out: str | os.PathLike, *, workers: int = 1, overwrite: bool = False,
                    progress=None) -> Path:
    """Collect ``cfg`` with at most ``workers`` chunks in flight and write it to ``out`` atomically.

    ``progress(done_episodes)`` is called as episodes are written. Needs an initialised Ray.
    """
    chunks = chunk_indices(cfg.episodes, min(episodes_per_chunk(cfg), max(1, -(-cfg.episodes // workers))))
    payload = cfg.to_dict()

    def results():
        queued = list(chunks)
        in_flight = []
        while queued or in_flight:
            while queued and len(in_flight) < workers:
                in_flight.append(_collect_chunk.remote(payload, queued.pop(0)))
            done, in_flight = ray.wait(in_flight, num_returns=1)
            yield ray.get(done[0])

    return Path(write_dataset(cfg, out, results(), overwrite=overwrite, on_episode=progress))
