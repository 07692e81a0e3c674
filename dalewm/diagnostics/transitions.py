"""Held-out transitions at frame-skip 5, the sample unit of the probes and the displacement signature.

A transition is (episode e, raw step t) of a held-out episode: frames t and t + 5, the z-scored block
a_t of the 5 raw actions between them (what the model is conditioned on), the task state s_t, and,
when ``goal_offset`` is given, the goal frame t + goal_offset with the paper's legacy reward / value
proxies of the clip frames t, t + 5, ..., t + goal_offset (goal = the clip's final frame, as in
training: ``dalewm.data.clips.legacy_proxies``). Every t of every episode that fits is used (stride
1), subsampled by a seeded draw when there are more than ``max_count``; frames are encoded once each.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dalewm.data.clips import legacy_proxies
from dalewm.data.dataset import Dataset
from dalewm.data.normalization import NormStats
from dalewm.diagnostics.pairs import observations

FRAMESKIP = 5
ENCODE_BATCH = 256
IN_FLIGHT = 4


@dataclass(frozen=True)
class Transitions:
    episode: np.ndarray     # (M,) int64
    step: np.ndarray        # (M,) int64, raw step t inside the episode
    rows: np.ndarray        # (M,) global row of frame t
    next_rows: np.ndarray   # (M,) global row of frame t + 5
    goal_rows: np.ndarray | None  # (M,) global row of the goal frame, or None
    block: np.ndarray       # (M, 5 * A) z-scored action block a_t
    task_state: np.ndarray  # (M, Dt) s_t
    reward: np.ndarray | None   # (M,) legacy reward proxy r_t (goal = the goal frame)
    value: np.ndarray | None    # (M,) legacy value proxy V_t

    def __len__(self) -> int:
        return len(self.rows)


def held_out_transitions(ds: Dataset, episodes: np.ndarray, norm: NormStats, *, max_count: int, seed: int,
                         goal_offset: int | None = None) -> Transitions:
    """Every fitting transition of ``episodes`` (at most ``max_count``, a seeded subsample beyond that)."""
    if max_count < 1:
        raise ValueError(f"max_count must be positive, got {max_count}")
    span = FRAMESKIP if goal_offset is None else int(goal_offset)
    if span < FRAMESKIP or span % FRAMESKIP:
        raise ValueError(f"goal_offset must be a positive multiple of {FRAMESKIP}, got {goal_offset}")
    ep, st = [], []
    for e in np.asarray(episodes, dtype=np.int64):
        n = int(ds.episode_length[e]) - span  # t + span must be a row of the episode
        if n > 0:
            ep.append(np.full(n, e))
            st.append(np.arange(n))
    if not ep:
        raise ValueError(f"no held-out episode is longer than {span} raw steps")
    episode, step = np.concatenate(ep), np.concatenate(st)
    if len(episode) > max_count:
        keep = np.sort(np.random.default_rng(np.random.SeedSequence([int(seed), 0xD15A])).choice(
            len(episode), size=max_count, replace=False))
        episode, step = episode[keep], step[keep]
    rows = ds.episode_offset[episode] + step
    raw = ds.action[rows[:, None] + np.arange(FRAMESKIP)]            # (M, 5, A)
    block = ((raw - norm.action_mean) / norm.action_std).reshape(len(rows), -1)
    goal_rows = reward = value = None
    if goal_offset is not None:
        goal_rows = rows + span
        clip = ds.task_state[rows[:, None] + np.arange(0, span + 1, FRAMESKIP)]  # (M, F, Dt)
        r, v = legacy_proxies(clip)
        reward, value = r[:, 0], v[:, 0]
    return Transitions(episode, step, rows, rows + FRAMESKIP, goal_rows, block, ds.task_state[rows].copy(),
                       reward, value)


def encode_rows(ds: Dataset, rows: np.ndarray, encode: Callable, batch: int = ENCODE_BATCH,
                in_flight: int = IN_FLIGHT, progress: Callable[[int, int], None] | None = None) -> np.ndarray:
    """Latents of the frames at ``rows`` (any order, repeats allowed), each distinct frame encoded once.

    ``encode(obs)`` returns a Pending (B, D) array. Up to ``in_flight`` batches are submitted before the
    oldest is awaited (a model server can overlap them without holding every frame at once);
    ``progress(done, total)`` counts encoded frames.
    """
    rows = np.asarray(rows, dtype=np.int64)
    unique, inverse = np.unique(rows, return_inverse=True)
    parts: list[np.ndarray] = []
    queue: list = []

    def collect():
        parts.append(np.asarray(queue.pop(0).result(), dtype=np.float64))
        if progress:
            progress(sum(len(p) for p in parts), len(unique))

    for i in range(0, len(unique), batch):
        queue.append(encode(observations(ds, unique[i:i + batch])))
        if len(queue) >= in_flight:
            collect()
    while queue:
        collect()
    return np.concatenate(parts)[inverse]
