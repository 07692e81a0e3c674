"""The task protocol every simulator implements, and the input checks they share.

A task holds one simulator instance. Its *state* (``get_state``) is the full simulator state, a float64
vector from which ``set_state`` restores the simulator exactly: the next ``step`` and ``render`` are bit
for bit those of the simulator that produced it. Its *task state* (``task_state(state)``) is the low
dimensional diagnostic state of SPEC section 3 (PushT 7-D, TwoRoom 2-D, Reacher 2-D, Cube 3-D) on which
``task_cost`` (unweighted L2) and ``success`` are defined. For PushT and TwoRoom the two coincide.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Task(Protocol):
    name: str
    resolution: int
    state_dim: int        # length of get_state()
    task_state_dim: int   # length of task_state(state)
    action_dim: int       # raw action dimension
    action_low: np.ndarray   # (action_dim,) raw actions are clipped to [action_low, action_high]
    action_high: np.ndarray

    def reset(self, seed: int) -> np.ndarray:
        """Random start drawn from ``seed`` alone; returns the state."""

    def get_state(self) -> np.ndarray: ...

    def set_state(self, state: np.ndarray) -> None: ...

    def step(self, raw_action: np.ndarray) -> np.ndarray:
        """Apply one raw action (clipped to the action box); returns the new state."""

    def render(self) -> np.ndarray:
        """The current frame, uint8 (resolution, resolution, 3)."""

    def render_state(self, state: np.ndarray) -> np.ndarray:
        """The frame of ``state`` (a goal image, say) without changing the simulator's current state."""

    def task_state(self, state: np.ndarray) -> np.ndarray: ...

    def success(self, state: np.ndarray, goal_state: np.ndarray) -> bool: ...

    def task_cost(self, state: np.ndarray, goal_state: np.ndarray) -> float: ...

    def close(self) -> None: ...


def check_state(task_name: str, state, dim: int) -> np.ndarray:
    """The state as a float64 vector, or a ValueError naming the task and what is wrong."""
    arr = np.asarray(state, dtype=np.float64)
    if arr.shape != (dim,):
        raise ValueError(f"{task_name}: state must have shape ({dim},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{task_name}: state contains NaN or Inf: {arr.tolist()}")
    return arr


def check_action(task_name: str, action, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """The raw action clipped to [low, high], or a ValueError for a wrong shape or NaN."""
    arr = np.asarray(action, dtype=np.float64)
    if arr.shape != low.shape:
        raise ValueError(f"{task_name}: action must have shape {low.shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{task_name}: action contains NaN or Inf: {arr.tolist()}")
    return np.clip(arr, low, high)


def wrap_angle(a):
    """Angle difference wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def rollout_batch(task: Task, states: np.ndarray, raw_actions: np.ndarray) -> np.ndarray:
    """Roll each start state through its raw action sequence; returns the states after every step.

    ``states`` (N, state_dim), ``raw_actions`` (N, T, action_dim) -> (N, T, state_dim). A task with a
    vectorised ``step_batch(states, actions) -> states`` (TwoRoom) is stepped in one array operation;
    others are stepped one sequence at a time through ``set_state``/``step``. The task's current state
    is restored afterwards.
    """
    states = np.asarray(states, dtype=np.float64)
    raw_actions = np.asarray(raw_actions, dtype=np.float64)
    if states.ndim != 2 or raw_actions.ndim != 3 or raw_actions.shape[0] != states.shape[0]:
        raise ValueError(
            f"{task.name}: rollout_batch needs states (N, D) and actions (N, T, A), "
            f"got {states.shape} and {raw_actions.shape}"
        )
    n, horizon = raw_actions.shape[:2]
    out = np.empty((n, horizon, task.state_dim), dtype=np.float64)
    step_batch = getattr(task, "step_batch", None)
    if step_batch is not None:
        cur = states
        for t in range(horizon):
            cur = step_batch(cur, raw_actions[:, t])
            out[:, t] = cur
        return out
    saved = task.get_state()
    try:
        for i in range(n):
            task.set_state(states[i])
            for t in range(horizon):
                out[i, t] = task.step(raw_actions[i, t])
    finally:
        task.set_state(saved)
    return out


def task_states(task: Task, states: np.ndarray) -> np.ndarray:
    """``task.task_state`` of every row: (N, state_dim) -> (N, task_state_dim) float64.

    Uses the task's vectorised ``task_state_batch`` when it has one (the oracle and the diagnostics
    convert hundreds of thousands of states per CEM run).
    """
    states = np.asarray(states, dtype=np.float64)
    batch = getattr(task, "task_state_batch", None)
    if batch is not None:
        return np.asarray(batch(states), dtype=np.float64)
    return np.stack([np.asarray(task.task_state(s), dtype=np.float64) for s in states]) if len(states) else \
        np.zeros((0, task.task_state_dim))


def check_states(task_name: str, states, dim: int) -> np.ndarray:
    """A batch of states as float64 (N, dim), or a ValueError naming the task and what is wrong."""
    arr = np.asarray(states, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise ValueError(f"{task_name}: states must have shape (N, {dim}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{task_name}: states contain NaN or Inf")
    return arr
