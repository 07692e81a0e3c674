"""The real costs a task can be measured against: the paper's, and on PushT the pose and block costs.

``paper`` is every task's ``task_cost`` (the paper's unweighted L2 of the diagnostic state, the
default everywhere). PushT adds ``pose`` (``PushT.pose_cost``): on random candidates the paper's 7-D
cost is 73% agent velocity and 0.001% block angle, so it cannot see the part of the state that
decides success; the pose cost weighs the T's pose by its own geometry and ignores velocity. Random
plans mostly move the agent, so the pose cost is still mostly the agent's term; PushT therefore also
has ``block`` (the pose cost's T term alone), the part a plan must get right to push the T.
The diagnostics measure against every real cost a task has and store each under ``real_cost``.

A task may also name reference costs (PushT: ``agent``, the agent's position term alone). They are
not measured against; the diagnostics score them like a latent cost, so every rank statistic has
beside it what a cost that sees only the agent would get (``dalewm.diagnostics.real_cost``).
"""

from __future__ import annotations

import numpy as np

PAPER = "paper"
POSE = "pose"
BLOCK = "block"
AGENT = "agent"
REAL_COST_NAMES: tuple[str, ...] = (PAPER, POSE, BLOCK)


def real_cost_names(task) -> tuple[str, ...]:
    """The real costs ``task`` defines, ``paper`` first."""
    return tuple(getattr(task, "real_costs", (PAPER,)))


def reference_cost_names(task) -> tuple[str, ...]:
    """The reference costs ``task`` defines (scored like a latent cost, never measured against)."""
    return tuple(getattr(task, "reference_costs", ()))


def check_real_cost(task, name: str) -> str:
    """``name`` if ``task`` can compute it (a real or a reference cost), else ValueError."""
    names = real_cost_names(task) + reference_cost_names(task)
    if name not in names:
        raise ValueError(f"{task.name}: unknown real cost {name!r}; this task has {', '.join(names)}")
    return name


def real_cost(task, name: str, state: np.ndarray, goal_state: np.ndarray) -> float:
    """One real cost of one state against a goal state."""
    check_real_cost(task, name)
    if name == PAPER:
        return float(task.task_cost(state, goal_state))
    single = getattr(task, f"{name}_cost", None)
    if single is not None:
        return float(single(state, goal_state))
    return float(getattr(task, f"{name}_cost_batch")(np.asarray(state)[None], np.asarray(goal_state)[None])[0])


def real_costs_batch(task, name: str, final_states: np.ndarray, goal_states: np.ndarray) -> np.ndarray:
    """(N, Ds), (N, Ds) -> (N,) float64; a task's vectorised ``<name>_cost_batch`` when it has one."""
    check_real_cost(task, name)
    final_states = np.asarray(final_states, dtype=np.float64)
    goal_states = np.asarray(goal_states, dtype=np.float64)
    if final_states.shape != goal_states.shape:
        raise ValueError(f"{task.name}: final and goal states differ in shape: {final_states.shape} vs {goal_states.shape}")
    batch = getattr(task, f"{name}_cost_batch", None)
    if batch is not None:
        return np.asarray(batch(final_states, goal_states), dtype=np.float64)
    return np.asarray([real_cost(task, name, s, g) for s, g in zip(final_states, goal_states)], dtype=np.float64)
