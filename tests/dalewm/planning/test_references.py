"""Model-free reference controllers on real simulators: what each steers, the action box, reproducible
random actions, the evaluation's episode rules, and greedy above random on TwoRoom's evaluation episodes."""

from __future__ import annotations

import numpy as np
import pytest

from dalewm.data.dataset import split_episodes
from dalewm.envs import make
from dalewm.envs.base import wrap_angle
from dalewm.planning.mpc import EpisodeSpec, evaluation_episodes
from dalewm.planning.references import (CONTROLLERS, REFERENCES, GreedyController, RandomController, into_box,
                                        make_controller, run_controller_episodes)


def _spec(start, goal, eval_seed=0, episode=0) -> EpisodeSpec:
    return EpisodeSpec(eval_seed, episode, 0, 0, 24, np.asarray(start, float), np.asarray(goal, float))


def test_names():
    assert REFERENCES == ("oracle", "greedy", "random") and set(CONTROLLERS) < set(REFERENCES)
    with pytest.raises(ValueError, match="unknown controller 'oracle'"):
        make_controller("oracle")


def test_into_box_keeps_the_direction():
    low, high = -np.ones(2), np.ones(2)
    assert into_box(np.array([4.0, -2.0]), low, high).tolist() == [1.0, -0.5]
    assert into_box(np.array([0.3, -0.2]), low, high).tolist() == [0.3, -0.2]
    assert into_box(np.zeros(2), low, high).tolist() == [0.0, 0.0]


def test_random_actions_are_uniform_in_the_box_and_seeded_by_the_episode_alone():
    task = make("cube", resolution=16)
    try:
        state = task.get_state()

        def actions(eval_seed, episode, n=200):
            c = RandomController()
            c.start(task, _spec(state, state, eval_seed, episode))
            return np.stack([c.act(task, state, state) for _ in range(n)])

        a = actions(0, 3)
        assert a.shape == (200, 5) and np.all(a >= -1) and np.all(a <= 1)
        assert np.all(np.abs(a.mean(0)) < 0.15) and np.all(a.min(0) < -0.9) and np.all(a.max(0) > 0.9)
        assert np.array_equal(a, actions(0, 3))            # the same episode: the same actions
        assert not np.array_equal(a, actions(0, 4)) and not np.array_equal(a, actions(1, 3))
    finally:
        task.close()


def test_greedy_walks_the_tworoom_agent_straight_at_the_goal():
    task = make("tworoom", resolution=16)
    start, goal = np.array([40.0, 40.0]), np.array([80.0, 60.0])
    a = GreedyController().act(task, start, goal)
    assert a.tolist() == pytest.approx([1.0, 0.5])          # full speed, direction (40, 20)
    (res,) = run_controller_episodes(task, [_spec(start, goal)], GreedyController())
    assert res.success and res.plans == 0 and 1 <= res.steps_to_success == res.steps <= 50
    assert res.final_cost == pytest.approx(task.task_cost(task.get_state(), goal))


def test_greedy_moves_the_pusht_agent_toward_the_goal_agent_position():
    task = make("pusht", resolution=16)
    start = task.reset(3)
    goal = start.copy()
    goal[:2] = start[:2] + np.array([60.0, -40.0])
    state = start
    c = GreedyController()
    for _ in range(15):
        state = task.step(c.act(task, state, goal))
    assert np.linalg.norm(state[:2] - goal[:2]) < 0.3 * np.linalg.norm(start[:2] - goal[:2])


def test_greedy_turns_reacher_joints_the_short_way_round_and_reaches_the_goal():
    task = make("reacher", resolution=16)
    try:
        base = task.reset(0)
        start = task.with_joint_angles(base, [3.0, 0.0])
        goal = task.with_joint_angles(base, [-3.0, 0.2])   # 0.28 rad away across +-pi
        a = GreedyController().act(task, start, goal)
        assert a[0] > 0 and a[1] > 0 and np.all(np.abs(a) <= 1)
        (res,) = run_controller_episodes(task, [_spec(start, goal)], GreedyController())
        assert res.success
        assert np.max(np.abs(wrap_angle(task.task_state(task.get_state()) - task.task_state(goal)))) < 0.05
    finally:
        task.close()


def test_greedy_brings_the_cube_end_effector_to_the_goal_cube_position():
    task = make("cube", resolution=16)
    try:
        start = task.reset(1)
        goal = task.with_cube(start, task.task_state(start) + np.array([0.1, -0.1, 0.0]))
        target = task.task_state(goal)

        def reach(state):
            return np.linalg.norm(task.oracle_info(state)["proprio/effector_pos"] - target)

        state, c = start, GreedyController()
        for _ in range(25):
            action = c.act(task, state, goal)
            assert action[3:].tolist() == [0.0, 0.0] and np.all(np.abs(action) <= 1)
            state = task.step(action)
        assert reach(state) < 0.1 * reach(start)
    finally:
        task.close()


def test_greedy_beats_random_on_tworoom_evaluation_episodes(tiny_tworoom):
    """Measured on freshly collected datasets like this one (100 episodes, seeds 0..5): greedy solved 8-10
    of these 10 episodes, random 0-3."""
    task = make("tworoom", resolution=tiny_tworoom.resolution)
    split = split_episodes(tiny_tworoom.num_episodes, seed=0)
    episodes = [e for seed in (0, 1) for e in evaluation_episodes(tiny_tworoom, split, seed, 5)]
    greedy = run_controller_episodes(task, episodes, make_controller("greedy"))
    random = run_controller_episodes(task, episodes, make_controller("random"))
    assert [r.key for r in greedy] == [e.key for e in episodes] == [r.key for r in random]
    for r in greedy + random:
        assert (r.steps_to_success > 0) == r.success and (r.success or r.steps == 50)
    assert sum(r.success for r in greedy) > sum(r.success for r in random)
    # reproducible: a second run of the random controller takes the same actions
    assert random == run_controller_episodes(task, episodes, make_controller("random"))
