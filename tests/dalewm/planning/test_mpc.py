"""Receding-horizon MPC episodes: episode lists, lock-step planning, success rule, oracle quality."""

from __future__ import annotations

import numpy as np
import pytest

from dalewm.data.dataset import split_episodes
from dalewm.data.normalization import NormStats
from dalewm.envs import make
from dalewm.planning.actions import task_normalizer
from dalewm.planning.cem import CEMConfig
from dalewm.planning.mpc import EpisodeSpec, evaluation_episodes, plan_seed, run_episodes
from dalewm.planning.oracle import OracleWorldModel
from dalewm.planning.planner import LocalPlanner
from dalewm.planning.requests import PlanResult

SMALL = CEMConfig(samples=48, iterations=5, elites=6)


def test_episode_lists_are_fixed_by_dataset_split_and_seed(tiny_tworoom):
    ds = tiny_tworoom
    split = split_episodes(ds.num_episodes, seed=0)
    a = evaluation_episodes(ds, split, eval_seed=0, n=6)
    b = evaluation_episodes(ds, split, eval_seed=0, n=6)
    other = evaluation_episodes(ds, split, eval_seed=1, n=6)
    key = [(e.dataset_episode, e.start, e.goal) for e in a]
    assert key == [(e.dataset_episode, e.start, e.goal) for e in b]
    # independent units: the two seeds' episodes come from 12 distinct held-out trajectories
    assert len({e.dataset_episode for e in a + other}) == 12
    task = make("tworoom", resolution=ds.resolution)
    for i, e in enumerate(a):
        assert e.episode == i and e.eval_seed == 0
        assert e.dataset_episode in split.val and e.goal == e.start + 24
        goal_row = ds.row(e.dataset_episode, e.goal)
        assert np.array_equal(e.start_state, ds.state[ds.row(e.dataset_episode, e.start)])
        assert np.array_equal(e.goal_state, ds.state[goal_row])
        assert np.array_equal(task.render_state(e.goal_state), ds.pixels[goal_row])  # the stored goal frame


def test_oracle_solves_most_tworoom_episodes_in_lock_step(tiny_tworoom):
    ds = tiny_tworoom
    split = split_episodes(ds.num_episodes, seed=0)
    specs = evaluation_episodes(ds, split, eval_seed=0, n=8)
    oracle = OracleWorldModel.for_dataset(ds)
    planner = LocalPlanner(oracle)
    task = make("tworoom", resolution=ds.resolution)
    results = run_episodes(task, specs, task_normalizer(task, oracle.norm), SMALL, planner)
    assert [r.episode for r in results] == list(range(8))
    assert sum(r.success for r in results) >= 6
    assert planner.batch_sizes[0] == 8  # every episode's first plan request in one call
    for r in results:
        if r.success:
            assert 1 <= r.steps_to_success <= 50 and r.steps == r.steps_to_success and r.final_cost < 16
            assert r.plans == (1 if r.steps_to_success <= 25 else 2)
        else:
            assert (r.steps_to_success, r.steps, r.plans) == (-1, 50, 2)
    # an episode's course does not depend on the episodes it runs with
    alone = run_episodes(task, [specs[5]], task_normalizer(task, oracle.norm), SMALL, LocalPlanner(oracle))[0]
    assert alone == results[5]


class FixedPlanner:
    """Always answers the same plan (isolates the episode logic from planning)."""

    def __init__(self, plan: np.ndarray):
        self.plan, self.seeds = plan, []

    def __call__(self, requests):
        self.seeds.append([r.seed for r in requests])
        return [PlanResult(self.plan, self.plan[None], np.zeros(1), np.zeros((1, 2))) for _ in requests]


def test_success_at_any_step_budget_and_seeds():
    task = make("tworoom", resolution=32)
    norm = NormStats(np.array([0.5, 0.0]), np.array([0.5, 1.0]), np.zeros(2), np.ones(2))
    normalizer = task_normalizer(task, norm)
    right = normalizer.to_blocks(np.tile([1.0, 0.0], (25, 1)))  # 5 px to the right per raw step
    specs = [
        EpisodeSpec(3, 0, 0, 0, 24, np.array([40.0, 60.0]), np.array([70.0, 60.0])),   # 30 px: success at step 3
        EpisodeSpec(3, 1, 0, 0, 24, np.array([20.0, 180.0]), np.array([20.0, 40.0])),  # never: moving away
        EpisodeSpec(3, 2, 0, 0, 24, np.array([20.0, 20.0]), np.array([178.0, 20.0])),  # wall in the way at x=100
    ]
    planner = FixedPlanner(right)
    results = run_episodes(task, specs, normalizer, CEMConfig(), planner)
    assert (results[0].success, results[0].steps_to_success, results[0].plans) == (True, 3, 1)
    assert results[0].final_cost == pytest.approx(15.0)
    assert (results[1].success, results[1].steps_to_success, results[1].steps, results[1].plans) == (False, -1, 50, 2)
    assert results[1].final_cost == pytest.approx(np.hypot(min(20.0 + 250.0, 100.0) - 20.0, 140.0))
    assert not results[2].success and results[2].final_cost == pytest.approx(178.0 - 100.0)
    # plan seeds: per (eval seed, episode, replan), the same whatever the batch
    assert planner.seeds == [[plan_seed(3, i, 0) for i in range(3)], [plan_seed(3, i, 1) for i in (1, 2)]]
    assert len({plan_seed(3, i, k) for i in range(3) for k in range(2)}) == 6
    # a budget that is not a multiple of the receding horizon stops on time
    short = run_episodes(task, specs[1:2], normalizer, CEMConfig(), FixedPlanner(right), budget=30)[0]
    assert (short.steps, short.plans) == (30, 2)


def test_a_warm_start_is_the_previous_plan_shifted_by_the_executed_blocks():
    from dalewm.planning.mpc import shifted_plan

    plan = np.arange(5 * 2, dtype=np.float32).reshape(5, 2)
    assert np.array_equal(shifted_plan(plan, 2), np.concatenate([plan[2:], np.zeros((2, 2), np.float32)]))
    assert np.array_equal(shifted_plan(plan, 5), np.zeros((5, 2), np.float32))
