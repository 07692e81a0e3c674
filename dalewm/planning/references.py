"""Model-free reference controllers: the floors a learned world model's planner must clear.

A learned model whose planner solves fewer episodes than a controller that knows nothing is no
evidence of planning. So every evaluation runs, on the very same episodes (start, goal, budget,
success rule of ``dalewm.planning.mpc``), the references of ``REFERENCES``:

* ``random`` (floor): uniform raw actions in the task's action box, drawn from a generator seeded by
  (evaluation seed, episode) alone, so its results do not depend on the worker that runs an episode.
* ``greedy`` (floor): one proportional step per raw step straight at the goal, scaled into the
  action box with its direction kept; no planning and no knowledge of obstacles or contacts. What it
  steers toward is the part of the goal the agent itself controls:

  - PushT: the agent's xy toward the goal state's agent xy (a raw action moves the PD target by 100 a px);
  - TwoRoom: the agent's xy toward the goal state's xy (a raw action moves it 5 a px, walls aside);
  - Cube: the gripper's pinch point toward the goal state's cube position (a raw action moves the
    end-effector target by up to 0.05 m per axis; yaw and gripper are left alone);
  - Reacher: the two joint angles toward the goal angles (the shoulder error wrapped, the wrist
    limited so its plain difference), as motor commands ``REACHER_GAIN * error`` (the action is a
    torque: the arm swings through the goal, and success counts at any step).

* ``oracle`` (ceiling): not a controller but the simulator as world model under the same CEM planner
  (``dalewm.planning.oracle``); it runs through the model-server path like any model.

Each controller acts on one raw step at a time; ``run_controller_episodes`` runs episodes with it and
returns the MPC evaluation's ``EpisodeResult`` (``plans`` is 0: nothing is planned).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from dalewm.envs.base import wrap_angle

if TYPE_CHECKING:  # the names are imported by the CLI, which must not pay for torch (mpc imports the CEM)
    from dalewm.planning.mpc import EpisodeResult, EpisodeSpec

REFERENCES = ("oracle", "greedy", "random")
CONTROLLERS = ("greedy", "random")   # the references that need no world model
ROLES = {"oracle": "ceiling", "greedy": "floor", "random": "floor"}

PUSHT_REACH = 100.0      # px: how far one raw action moves PushT's PD target (dalewm.envs.pusht)
TWOROOM_STEP = 5.0       # px per raw step at |a| = 1 (dalewm.envs.tworoom.STEP_SIZE)
REACHER_GAIN = 4.0       # motor command per rad of joint error
_RANDOM_STREAM = 0x7A4D  # keeps the random controller's stream apart from the planner's seeds


def into_box(v: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """``v`` scaled down (direction kept) until it lies in the box [low, high] around 0, then clipped."""
    v = np.asarray(v, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        limits = np.where(v > 0, high / v, np.where(v < 0, low / v, np.inf))
    scale = min(1.0, float(np.min(limits))) if v.size else 1.0
    return np.clip(v * scale, low, high)


def _pusht(task, state, goal_state) -> np.ndarray:
    return (np.asarray(goal_state)[:2] - np.asarray(state)[:2]) / PUSHT_REACH


def _tworoom(task, state, goal_state) -> np.ndarray:
    return (np.asarray(goal_state)[:2] - np.asarray(state)[:2]) / TWOROOM_STEP


def _reacher(task, state, goal_state) -> np.ndarray:
    from dalewm.envs.reacher import JOINT_ANGLES

    q, g = np.asarray(state)[JOINT_ANGLES], np.asarray(goal_state)[JOINT_ANGLES]
    return REACHER_GAIN * np.array([wrap_angle(g[0] - q[0]), g[1] - q[1]])


def _cube(task, state, goal_state) -> np.ndarray:
    env = task.ogbench_env
    effector = np.asarray(task.oracle_info(state)["proprio/effector_pos"], dtype=np.float64)
    out = np.zeros(task.action_dim)
    out[:3] = (task.task_state(goal_state) - effector) / np.asarray(env.action_high[:3], dtype=np.float64)
    return out


GREEDY_TARGETS: dict[str, Callable[[object, np.ndarray, np.ndarray], np.ndarray]] = {
    "pusht": _pusht, "tworoom": _tworoom, "reacher": _reacher, "cube": _cube,
}
"""task -> the unclipped proportional action toward the goal (in raw action units)."""


class GreedyController:
    name = "greedy"

    def start(self, task, episode: EpisodeSpec) -> None:
        if task.name not in GREEDY_TARGETS:
            raise ValueError(f"greedy controller: no rule for task {task.name!r}; known: {', '.join(GREEDY_TARGETS)}")

    def act(self, task, state: np.ndarray, goal_state: np.ndarray) -> np.ndarray:
        return into_box(GREEDY_TARGETS[task.name](task, state, goal_state), task.action_low, task.action_high)


class RandomController:
    name = "random"

    def __init__(self):
        self._rng: np.random.Generator | None = None

    def start(self, task, episode: EpisodeSpec) -> None:
        seq = np.random.SeedSequence([int(episode.eval_seed), int(episode.episode), _RANDOM_STREAM])
        self._rng = np.random.default_rng(seq)

    def act(self, task, state: np.ndarray, goal_state: np.ndarray) -> np.ndarray:
        if self._rng is None:
            raise RuntimeError("random controller: act before start")
        return self._rng.uniform(task.action_low, task.action_high)


def make_controller(name: str):
    """The model-free controller called ``name`` (``greedy`` or ``random``)."""
    if name == "greedy":
        return GreedyController()
    if name == "random":
        return RandomController()
    raise ValueError(f"unknown controller {name!r}; known: {', '.join(CONTROLLERS)}")


def run_controller_episodes(task, episodes: Sequence[EpisodeSpec], controller, budget: int | None = None,
                            on_done: Callable[[EpisodeResult], None] | None = None) -> list[EpisodeResult]:
    """Run ``episodes`` on ``task`` with ``controller``, one raw action per step; results in input order.

    The episode rules are the MPC evaluation's: start from the start row's state, at most ``budget``
    raw steps (None: the protocol's ``mpc.BUDGET``), success as soon as ``task.success`` holds after a
    step, final cost of the last state.
    """
    from dalewm.planning.mpc import BUDGET, EpisodeResult

    budget = BUDGET if budget is None else int(budget)
    if budget < 1:
        raise ValueError(f"budget must be a positive number of raw steps, got {budget}")
    results = []
    for e in episodes:
        controller.start(task, e)
        state = np.asarray(e.start_state, dtype=np.float64).copy()
        task.set_state(state)
        steps, solved_at = 0, -1
        while steps < budget:
            state = task.step(controller.act(task, state, e.goal_state))
            steps += 1
            if task.success(state, e.goal_state):
                solved_at = steps
                break
        result = EpisodeResult(eval_seed=e.eval_seed, episode=e.episode, success=solved_at > 0,
                               steps_to_success=solved_at, final_cost=float(task.task_cost(state, e.goal_state)),
                               steps=steps, plans=0)
        results.append(result)
        if on_done is not None:
            on_done(result)
    return results
