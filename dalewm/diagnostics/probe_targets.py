"""What the state probe predicts on each task: named outputs, grouped, marked by what one frame can hold.

Why: the paper's state probe regresses the raw diagnostic state and averages R^2 over its outputs. On
PushT that mean has a ceiling far below 1: the agent's velocity is not in a single frame, and the
block's unwrapped angle (it accumulates turns) is no linear function of any image. So the state probe
predicts each task's state as a perfect encoder could hold it: angles as (cos, sin), every output named
and grouped (agent, block, ...), and outputs that a single frame cannot hold marked ``single_frame =
False``. The probes report R^2 per output and per group, beside the score of a perfect single-frame
encoder (``single_frame_features``: the single-frame outputs themselves), so a model is read against
what its input allows.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StateTargets:
    """The state probe's outputs on one task, computed from task states (``task.task_state``)."""

    names: tuple[str, ...]
    groups: tuple[str, ...]          # per output: what it describes (agent, block, velocity, ...)
    single_frame: tuple[bool, ...]   # per output: whether one frame determines it
    transform: Callable[[np.ndarray], np.ndarray]  # (M, Dt) task states -> (M, K)

    def __call__(self, task_state: np.ndarray) -> np.ndarray:
        out = np.asarray(self.transform(np.asarray(task_state, dtype=np.float64)), dtype=np.float64)
        if out.ndim != 2 or out.shape[1] != len(self.names):
            raise ValueError(f"state targets: expected (M, {len(self.names)}), got {out.shape}")
        return out

    def group_names(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(self.groups))

    def group_mask(self, group: str) -> np.ndarray:
        return np.asarray([g == group for g in self.groups])

    def single_frame_features(self, task_state: np.ndarray) -> np.ndarray:
        """A perfect single-frame encoder's latent: the outputs one frame determines."""
        return self(task_state)[:, np.asarray(self.single_frame)]


def _pusht(s: np.ndarray) -> np.ndarray:
    return np.column_stack([s[:, 0], s[:, 1], s[:, 2], s[:, 3], np.cos(s[:, 4]), np.sin(s[:, 4]), s[:, 5], s[:, 6]])


def _reacher(s: np.ndarray) -> np.ndarray:
    return np.column_stack([np.cos(s[:, 0]), np.sin(s[:, 0]), s[:, 1]])


STATE_TARGETS: dict[str, StateTargets] = {
    "pusht": StateTargets(("agent_x", "agent_y", "block_x", "block_y", "block_cos", "block_sin", "agent_vx",
                           "agent_vy"),
                          ("agent", "agent", "block", "block", "block", "block", "velocity", "velocity"),
                          (True, True, True, True, True, True, False, False), _pusht),
    "tworoom": StateTargets(("agent_x", "agent_y"), ("agent", "agent"), (True, True), lambda s: s[:, :2]),
    # the shoulder turns freely (wrapped angle: as cos, sin); the wrist is limited (its plain angle)
    "reacher": StateTargets(("shoulder_cos", "shoulder_sin", "wrist"), ("arm", "arm", "arm"), (True, True, True),
                            _reacher),
    "cube": StateTargets(("cube_x", "cube_y", "cube_z"), ("cube", "cube", "cube"), (True, True, True),
                         lambda s: s[:, :3]),
}


def state_targets(task: str, task_state_dim: int) -> StateTargets:
    """The state probe's outputs on ``task``; a task not listed probes its raw task state (one group)."""
    if task in STATE_TARGETS:
        return STATE_TARGETS[task]
    names = tuple(f"s{i}" for i in range(task_state_dim))
    return StateTargets(names, ("state",) * task_state_dim, (True,) * task_state_dim, lambda s: s)
