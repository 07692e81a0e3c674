"""Receding-horizon MPC episodes of the online evaluation (SPEC section 7, paper appendix A).

An episode starts from a held-out dataset row's full simulator state; its goal is the row start + 24
of the same trajectory (goal image = ``task.render_state(goal_state)``, which equals the stored
frame since rendering is deterministic). Within a budget of 50 raw steps the controller plans 5
blocks, executes the first ``receding_horizon`` blocks (25 raw actions, decoded by the model's
ActionNormalizer, which every plan request carries: the planner scores only candidates projected
onto the action box, so the plan decodes to the executed actions without clipping) and replans. Success means ``task.success(state, goal_state)`` held after
some executed raw step; the episode stops there (steps_to_success counts raw steps, 1-based).

``run_episodes`` steps many episodes in lock-step: all active episodes send their plan requests in
one call, then all execute. A model server can only batch requests that are in flight together, so
this is what lets it merge them. One task instance serves every episode: ``set_state`` is exact.
The solver seed of a plan derives from (evaluation seed, episode index, replan index) alone, so an
episode's course does not depend on which worker runs it or with which other episodes.

Warm starts (``warm_start``, off by default: the paper plans every step from scratch): each replan's
proposal starts at the previous plan shifted by the executed blocks, the blocks beyond it at 0 (the
prior's mean), for every solver alike.

Shifted elites (iCEM's ``shift_elites``, on by default as in Pinneri et al. 2020): each replan's first
population also holds the previous plan's ``kept_elites`` cheapest elites shifted the same way
(``shifted_elites``), their new end drawn by the solver. It is a setting of the solver, not of
``warm_start``: the elites are iCEM's own state, and the DA-LeWM paper's protocol (replan from
scratch) concerns the CEM it used. With the project's protocol (receding_horizon = horizon) a plan
executes every block it has, so nothing is carried and iCEM plans as before.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from dalewm.data.dataset import Dataset, Split
from dalewm.data.episodes import select_start_goals
from dalewm.data.normalization import ActionNormalizer
from dalewm.observations import Observations
from dalewm.planning.evaluation import BUDGET
from dalewm.planning.requests import PlanRequest, PlanResult
from dalewm.planning.solvers import SolverConfig

Planner = Callable[[Sequence[PlanRequest]], Sequence[PlanResult]]


@dataclass(frozen=True)
class EpisodeSpec:
    """One evaluation episode: where it comes from in the dataset and its start and goal states."""

    eval_seed: int
    episode: int             # index in the evaluation seed's episode list (the episode id)
    dataset_episode: int
    start: int               # step of the start row in that trajectory
    goal: int                # step of the goal row (start + 24)
    start_state: np.ndarray  # full simulator state of the start row
    goal_state: np.ndarray   # full simulator state of the goal row

    @property
    def key(self) -> tuple[int, int]:
        return (self.eval_seed, self.episode)


@dataclass(frozen=True)
class EpisodeResult:
    eval_seed: int
    episode: int
    success: bool
    steps_to_success: int  # raw steps until the first success, -1 if never
    final_cost: float      # task_cost of the last state (the success state for a solved episode)
    steps: int             # raw steps executed
    plans: int             # plans requested

    @property
    def key(self) -> tuple[int, int]:
        return (self.eval_seed, self.episode)


def evaluation_episodes(ds: Dataset, split: Split, eval_seed: int, n: int) -> list[EpisodeSpec]:
    """The fixed episode list of one evaluation seed: the same for every model evaluated on ``ds``."""
    pairs = select_start_goals(ds, split.val, n=n, seed=eval_seed, purpose="evaluate")
    return [EpisodeSpec(eval_seed=int(eval_seed), episode=i, dataset_episode=p.episode, start=p.start, goal=p.goal,
                        start_state=ds.state[ds.row(p.episode, p.start)].copy(),
                        goal_state=ds.state[ds.row(p.episode, p.goal)].copy())
            for i, p in enumerate(pairs)]


def plan_seed(eval_seed: int, episode: int, replan: int) -> int:
    """The CEM seed of an episode's ``replan``-th plan."""
    seq = np.random.SeedSequence([int(eval_seed), int(episode), int(replan), 0xCE77])
    return int(seq.generate_state(1, np.uint64)[0] >> np.uint64(1))


def shifted_plan(plan: np.ndarray, executed: int) -> np.ndarray:
    """A warm start: ``plan`` (H, block_dim) without its first ``executed`` blocks, zeros after it."""
    out = np.zeros_like(np.asarray(plan, dtype=np.float32))
    out[:len(out) - executed] = np.asarray(plan, dtype=np.float32)[executed:]
    return out


def shifted_elites(elites: np.ndarray, executed: int, keep: int) -> np.ndarray | None:
    """The elites a replan carries: the ``keep`` cheapest of ``elites`` (E, H, block_dim, cheapest first)
    without their first ``executed`` blocks, (K, H - executed, block_dim) float32 (the solver draws the
    missing end); None when nothing is left to carry (``keep`` 0, or every block executed)."""
    elites = np.asarray(elites, dtype=np.float32)
    if keep < 1 or executed >= elites.shape[1]:
        return None
    return elites[:keep, executed:].copy()


def run_episodes(task, episodes: Sequence[EpisodeSpec], normalizer: ActionNormalizer, solver: SolverConfig,
                 planner: Planner, budget: int = BUDGET,
                 on_done: Callable[[EpisodeResult], None] | None = None, *,
                 warm_start: bool = False) -> list[EpisodeResult]:
    """Run ``episodes`` in lock-step on ``task`` with plans from ``planner`` made by ``solver``; results in
    input order. ``warm_start``: every replan starts from the previous plan, shifted; an iCEM with
    ``shift_elites`` also carries its shifted elites (module doc)."""
    if budget < 1:
        raise ValueError(f"budget must be a positive number of raw steps, got {budget}")
    n = len(episodes)
    states = [np.asarray(e.start_state, dtype=np.float64).copy() for e in episodes]
    goal_obs = [Observations(task.render_state(e.goal_state)[None], np.asarray(e.goal_state, dtype=np.float64)[None])
                for e in episodes]
    steps = [0] * n
    plans = [0] * n
    solved_at = [-1] * n
    previous: list[np.ndarray | None] = [None] * n
    carried: list[np.ndarray | None] = [None] * n   # shifted elites of the last plan (iCEM's shift_elites)
    carry = bool(getattr(solver, "shift_elites", False))
    results: list[EpisodeResult | None] = [None] * n

    def finish(i: int) -> None:
        e = episodes[i]
        results[i] = EpisodeResult(eval_seed=e.eval_seed, episode=e.episode, success=solved_at[i] > 0,
                                   steps_to_success=solved_at[i],
                                   final_cost=float(task.task_cost(states[i], e.goal_state)),
                                   steps=steps[i], plans=plans[i])
        if on_done is not None:
            on_done(results[i])

    active = list(range(n))
    while active:
        requests = []
        for i in active:
            task.set_state(states[i])
            start = Observations(task.render()[None], states[i][None].copy())
            init = shifted_plan(previous[i], solver.receding_horizon) if previous[i] is not None else None
            requests.append(PlanRequest(start=start, goal=goal_obs[i], solver=solver, normalizer=normalizer,
                                        seed=plan_seed(episodes[i].eval_seed, episodes[i].episode, plans[i]),
                                        init_mean=init, init_elites=carried[i]))
        answers = planner(requests)
        if len(answers) != len(requests):
            raise RuntimeError(f"planner answered {len(answers)} of {len(requests)} requests")
        still = []
        for i, answer in zip(active, answers):
            plans[i] += 1
            if warm_start:
                previous[i] = np.asarray(answer.plan, dtype=np.float32)
            if carry:
                carried[i] = shifted_elites(answer.elites, solver.receding_horizon, solver.kept_elites)
            raw = normalizer.to_raw(np.asarray(answer.plan, dtype=np.float64)[:solver.receding_horizon])
            task.set_state(states[i])
            for action in raw[:budget - steps[i]]:
                states[i] = task.step(action)
                steps[i] += 1
                if task.success(states[i], episodes[i].goal_state):
                    solved_at[i] = steps[i]
                    break
            if solved_at[i] > 0 or steps[i] >= budget:
                finish(i)
            else:
                still.append(i)
        active = still
    return results  # type: ignore[return-value]
