"""Episodes from a policy, and a whole dataset from per-episode seeds.

Every episode has its own seed derived from (dataset seed, episode index), so a dataset is the same
whichever worker collects which episode and however many workers there are.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import model_validator

from dalewm.config import Config
from dalewm.envs import TASK_NAMES, make
from dalewm.version import code_version

if TYPE_CHECKING:   # the Zarr dataset is imported where episodes are built or written: the config reads without it
    from dalewm.data.dataset import EpisodeRecord


class CollectConfig(Config):
    """One dataset: which task, which collecting policy, how many episodes of which size."""

    task: Literal[TASK_NAMES]
    """the task (SPEC section 3)"""
    policy: str = "expert"
    """collecting policy: expert | random (dalewm.data.experts.POLICIES lists the pairs per task)"""
    episodes: int = 100
    """episodes to collect"""
    resolution: int = 64
    """frame size in pixels (square RGB)"""
    seed: int = 0
    """dataset seed: every episode's seed derives from it and the episode's index"""
    max_steps: int | None = None
    """episode step limit in raw steps; None: the task's limit (dalewm.data.experts.EPISODE_LIMITS)"""

    @model_validator(mode="after")
    def _check(self) -> "CollectConfig":
        from dalewm.data.experts import POLICIES, known_policies

        if (self.task, self.policy) not in POLICIES:
            raise ValueError(f"policy: unknown policy {self.policy!r} for task {self.task!r}; "
                             f"known task/policy pairs: {', '.join(known_policies())}")
        if self.episodes < 1:
            raise ValueError(f"episodes: must be at least 1, got {self.episodes}")
        if self.resolution < 8:
            raise ValueError(f"resolution: must be at least 8, got {self.resolution}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"max_steps: must be at least 1, got {self.max_steps}")
        return self

    def attrs(self) -> dict:
        return {"task": self.task, "policy": self.policy, "seed": self.seed, "resolution": self.resolution,
                "max_steps": self.resolved_max_steps(), "code_version": code_version()}

    def resolved_max_steps(self) -> int:
        from dalewm.data.experts import episode_limit

        return int(self.max_steps) if self.max_steps is not None else int(episode_limit(self.task))


def episode_seed(dataset_seed: int, index: int) -> int:
    return int(np.random.SeedSequence([int(dataset_seed), int(index)]).generate_state(1, np.uint32)[0])


def collect_episode(task, policy, seed: int, max_steps: int) -> EpisodeRecord:
    """Roll ``policy`` from ``task.reset(seed)``; stops early when the policy says it is done."""
    from dalewm.data.dataset import EpisodeRecord

    state = task.reset(seed)
    policy.reset(task, seed)
    frames, states, task_states, actions = [task.render()], [state], [task.task_state(state)], []
    done = getattr(policy, "done", None)
    for _ in range(max_steps):
        action = np.clip(np.asarray(policy.act(task, state), dtype=np.float64), task.action_low, task.action_high)
        state = task.step(action)
        actions.append(action)
        frames.append(task.render())
        states.append(state)
        task_states.append(task.task_state(state))
        if done is not None and done(task, state):
            break
    actions.append(np.full(task.action_dim, np.nan))
    succeeded = getattr(policy, "succeeded", None)
    return EpisodeRecord(
        pixels=np.stack(frames).astype(np.uint8), action=np.stack(actions), state=np.stack(states),
        task_state=np.stack(task_states), success=int(succeeded(task, state)) if succeeded else -1,
    )


def collect_range(cfg: CollectConfig, indices: Iterable[int]) -> list[EpisodeRecord]:
    """Episodes ``indices`` of the dataset ``cfg`` (one task instance, reused)."""
    from dalewm.data.experts import make_policy

    task = make(cfg.task, resolution=cfg.resolution)
    try:
        policy = make_policy(cfg.task, cfg.policy, cfg.seed)
        limit = cfg.resolved_max_steps()
        return [collect_episode(task, policy, episode_seed(cfg.seed, i), limit) for i in indices]
    finally:
        task.close()


def chunk_indices(n: int, chunk: int) -> list[list[int]]:
    return [list(range(i, min(n, i + chunk))) for i in range(0, n, chunk)]


def write_dataset(cfg: CollectConfig, out: str | os.PathLike, chunks: Iterator[tuple[list[int], list[EpisodeRecord]]],
                  *, overwrite: bool = False, on_episode: Callable[[int], None] | None = None) -> "os.PathLike":
    """Write episodes arriving as (indices, records) chunks in any order; episodes land in index order."""
    from dalewm.data.dataset import DatasetWriter

    writer = DatasetWriter(out, overwrite=overwrite)
    pending: dict[int, EpisodeRecord] = {}
    next_index = 0
    try:
        for indices, records in chunks:
            pending.update(zip(indices, records))
            while next_index in pending:
                writer.append(pending.pop(next_index))
                next_index += 1
                if on_episode:
                    on_episode(next_index)
        if next_index != cfg.episodes or pending:
            raise RuntimeError(f"collection produced {next_index} of {cfg.episodes} episodes in order")
        return writer.commit(cfg.attrs())
    except BaseException:
        writer.abort()
        raise
