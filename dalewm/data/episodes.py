"""Fixed (start, goal) selections from the held-out split: evaluation episodes and diagnostic pairs.

A selection depends only on the dataset, the split, its purpose and a seed, never on the model, so
every variant is evaluated on the same episodes and measured on the same pairs (paired tests).

Independent units: the units of one test (the episodes of an evaluation, pooled over its evaluation
seeds, or the pairs of one diagnostic) must not share a trajectory, or the paired tests count one
trajectory's windows as several independent observations. So each selection takes whole
trajectories: the eligible held-out trajectories (longer than the goal offset) are put in one fixed
order per purpose, seed ``s`` takes the ``n`` trajectories of slot ``s`` of that order (slots of
different seeds never overlap, whichever seeds a run uses), and each trajectory gives one start row
drawn from (seed, purpose, trajectory). When the held-out split has too few trajectories for that,
``select_start_goals`` raises a ValueError saying how many exist and how many are needed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dalewm.data.dataset import Dataset

GOAL_OFFSET = 24  # the goal is row start + 24 (the end-exclusive 25-row goal clip of the paper)

_PURPOSE = {"evaluate": 1, "plan_real": 2, "cem_stage": 3, "probes": 4, "disp_action": 5, "margin": 6,
            "elite_geometry": 7, "cost_range": 8}


@dataclass(frozen=True)
class StartGoal:
    """One (start, goal) pair: a held-out episode, its start step and goal step (start + offset)."""

    episode: int
    start: int
    goal: int


def eligible_trajectories(ds: Dataset, episodes: np.ndarray, offset: int = GOAL_OFFSET) -> np.ndarray:
    """The episodes of ``episodes`` long enough to hold a (start, start + offset) pair, sorted."""
    eps = np.unique(np.asarray(episodes, dtype=np.int64))
    return eps[np.asarray(ds.episode_length)[eps] > offset] if len(eps) else eps


def trajectories_needed(n: int, seed: int) -> int:
    """Held-out trajectories a selection of ``n`` units for ``seed`` needs (seeds 0..seed use disjoint slots)."""
    return (int(seed) + 1) * int(n)


def select_start_goals(ds: Dataset, episodes: np.ndarray, n: int, seed: int, purpose: str,
                       offset: int = GOAL_OFFSET) -> list[StartGoal]:
    """``n`` (start, goal) pairs from ``n`` distinct trajectories of ``episodes``, disjoint across seeds."""
    if purpose not in _PURPOSE:
        raise ValueError(f"unknown selection purpose {purpose!r}")
    if n <= 0:
        raise ValueError(f"the number of {purpose} pairs must be positive, got {n}")
    if seed < 0:
        raise ValueError(f"{purpose} seeds must be non-negative, got {seed}")
    eligible = eligible_trajectories(ds, episodes, offset)
    needed = trajectories_needed(n, seed)
    if len(eligible) < needed:
        held_out = len(np.unique(np.asarray(episodes)))
        raise ValueError(
            f"{purpose}: {n} units for seed {seed} need {needed} held-out trajectories longer than {offset} steps "
            f"(one unit per trajectory; seeds 0..{seed} use disjoint trajectories), but the held-out split has "
            f"{len(eligible)} (of {held_out} held-out and {ds.num_episodes} episodes); collect at least "
            f"{_episodes_for(needed, len(eligible), held_out, ds.num_episodes)} episodes or use fewer units or seeds")
    order = np.random.default_rng(np.random.SeedSequence([_PURPOSE[purpose], 0x7A]))
    slot = order.permutation(eligible)[seed * n:(seed + 1) * n]
    out = []
    for e in slot:
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), _PURPOSE[purpose], int(e)]))
        start = int(rng.integers(0, int(ds.episode_length[e]) - offset))
        out.append(StartGoal(int(e), start, start + offset))
    return out


def _episodes_for(needed: int, eligible: int, held_out: int, total: int) -> int:
    """A dataset size that should give ``needed`` eligible held-out trajectories, at this dataset's rates."""
    per_episode = max(eligible, 1) / max(total, 1)
    return int(np.ceil(needed / per_episode)) if eligible else int(np.ceil(needed * max(total, 1) / max(held_out, 1)))


def as_array(pairs: list[StartGoal]) -> np.ndarray:
    """(n, 3) int64 [episode, start, goal] rows, the form stored with every result."""
    return np.asarray([(p.episode, p.start, p.goal) for p in pairs], dtype=np.int64).reshape(-1, 3)
