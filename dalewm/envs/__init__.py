"""The four tasks of the paper behind one constructor, ``make(name, resolution=...)``."""

from __future__ import annotations

import importlib

from dalewm.envs.base import Task, check_action, check_state, check_states, rollout_batch, task_states, wrap_angle

# name -> (module, class). Modules are imported on first use so that the 2-D tasks need no MuJoCo.
_REGISTRY: dict[str, tuple[str, str]] = {
    "pusht": ("dalewm.envs.pusht", "PushT"),
    "tworoom": ("dalewm.envs.tworoom", "TwoRoom"),
    "reacher": ("dalewm.envs.reacher", "Reacher"),
    "cube": ("dalewm.envs.cube", "Cube"),
}

TASK_NAMES: tuple[str, ...] = tuple(_REGISTRY)


def task_class(name: str) -> type:
    if name not in _REGISTRY:
        raise ValueError(f"unknown task {name!r}; known tasks: {', '.join(TASK_NAMES)}")
    module, cls = _REGISTRY[name]
    return getattr(importlib.import_module(module), cls)


def make(name: str, resolution: int = 64, **kwargs) -> Task:
    """A fresh task instance rendering at ``resolution`` x ``resolution`` pixels."""
    if not isinstance(resolution, int) or resolution < 8:
        raise ValueError(f"resolution must be an integer >= 8, got {resolution!r}")
    return task_class(name)(resolution=resolution, **kwargs)


__all__ = ["TASK_NAMES", "Task", "make", "task_class", "check_action", "check_state", "check_states", "rollout_batch",
           "task_states", "wrap_angle"]
