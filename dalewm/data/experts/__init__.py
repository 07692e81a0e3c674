"""Data-collection policies by (task, policy) name: ``make_policy(task, policy, seed)``.

A policy has ``reset(task, episode_seed)`` and ``act(task, state) -> raw action`` (np.ndarray), and
optionally ``done(task, state)`` (end the episode early) and ``succeeded(task, state)``. To add one,
add a line to ``POLICIES``: (task name, policy name) -> "module:Class", a class taking ``seed=``.
Modules are imported on first use, so a 2-D task's policy needs no MuJoCo.
"""

from __future__ import annotations

import importlib
from typing import Protocol

import numpy as np


class Policy(Protocol):
    def reset(self, task, episode_seed: int) -> None: ...

    def act(self, task, state: np.ndarray) -> np.ndarray: ...


_RANDOM = "dalewm.data.experts.random_policy:RandomPolicy"

POLICIES: dict[tuple[str, str], str] = {
    ("pusht", "expert"): "dalewm.data.experts.pusht:PushTExpert",
    ("tworoom", "expert"): "dalewm.data.experts.tworoom:TwoRoomExpert",
    ("cube", "expert"): "dalewm.data.experts.cube:CubeExpert",
    ("pusht", "random"): _RANDOM,
    ("tworoom", "random"): _RANDOM,
    ("reacher", "random"): _RANDOM,
    ("cube", "random"): _RANDOM,
}

# Default episode length (raw steps) per task.
EPISODE_LIMITS: dict[str, int] = {
    "pusht": 600,    # the PushT expert (pace 0.35) succeeds in about 160 steps and then stops (its done())
    "tworoom": 100,  # two or three room-to-room walks
    "reacher": 200,
    "cube": 200,     # OGBench's cube-single episode length
}


def known_policies() -> list[str]:
    return [f"{t}/{p}" for t, p in POLICIES]


def make_policy(task_name: str, policy_name: str, seed: int = 0) -> Policy:
    """A fresh policy for ``task_name``; ValueError listing the known (task, policy) pairs otherwise."""
    target = POLICIES.get((task_name, policy_name))
    if target is None:
        raise ValueError(f"unknown policy {policy_name!r} for task {task_name!r}; "
                         f"known task/policy pairs: {', '.join(known_policies())}")
    module, cls = target.split(":")
    return getattr(importlib.import_module(module), cls)(seed=seed)


def episode_limit(task_name: str) -> int:
    if task_name not in EPISODE_LIMITS:
        raise ValueError(f"unknown task {task_name!r}; known tasks: {', '.join(EPISODE_LIMITS)}")
    return EPISODE_LIMITS[task_name]


__all__ = ["POLICIES", "EPISODE_LIMITS", "Policy", "episode_limit", "known_policies", "make_policy"]
