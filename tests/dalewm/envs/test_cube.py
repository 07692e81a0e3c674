"""Cube: exact state round trips over a long trajectory, the 4 cm success rule, frames, bad inputs.

Cube frames cost tens of milliseconds each and an instance about two seconds to build, so the
instances are shared per module and only a few frames are rendered.
"""

from __future__ import annotations

import numpy as np
import pytest

from dalewm.envs import make
from dalewm.envs.cube import CUBE_XYZ, GOAL_XYZ, SUCCESS_DISTANCE, Cube


@pytest.fixture(scope="module")
def cube():
    task = Cube(resolution=64)
    yield task
    task.close()


@pytest.fixture(scope="module")
def fresh_cube():
    """A second instance, for restoring states that another instance produced."""
    task = Cube(resolution=64)
    yield task
    task.close()


def _random_walk(task, seed: int, steps: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    task.reset(seed)
    for _ in range(steps):
        task.step(rng.uniform(-1, 1, 5))
    return task.get_state()


def test_protocol_shapes_and_state_layout(cube):
    assert (cube.state_dim, cube.task_state_dim, cube.action_dim) == (76, 3, 5)
    np.testing.assert_array_equal(cube.action_low, -np.ones(5))
    np.testing.assert_array_equal(cube.action_high, np.ones(5))
    s = cube.reset(3)
    data = cube._data
    assert (CUBE_XYZ, GOAL_XYZ) == (slice(15, 18), slice(69, 72))
    np.testing.assert_array_equal(s[1:22], data.qpos)
    np.testing.assert_array_equal(cube.task_state(s), data.qpos[14:17])
    np.testing.assert_array_equal(cube.goal_xyz(s), data.mocap_pos[0])
    np.testing.assert_array_equal(s[72:76], data.mocap_quat[0])
    np.testing.assert_array_equal(s[62:69], data.ctrl)


def test_reset_draws_cube_and_goal_from_the_seed(cube):
    a, b, c = cube.reset(21), cube.reset(21), cube.reset(22)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(cube.task_state(a), cube.task_state(c))
    assert not np.array_equal(cube.goal_xyz(a), cube.goal_xyz(c))
    for s in (a, c):
        xyz, goal = cube.task_state(s), cube.goal_xyz(s)
        assert xyz[2] == pytest.approx(0.02) and goal[2] == pytest.approx(0.02)  # on the table
        assert 0.3 <= xyz[0] <= 0.55 and -0.3 <= xyz[1] <= 0.3
        assert 0.3 <= goal[0] <= 0.55 and -0.3 <= goal[1] <= 0.3


def test_fresh_instance_reproduces_a_long_trajectory_and_its_frames(cube, fresh_cube):
    start = _random_walk(cube, 7, 20)
    actions = np.random.default_rng(8).uniform(-1.2, 1.2, (200, 5))
    frame0 = cube.render()
    states = [cube.step(a) for a in actions]
    frame1 = cube.render()
    assert np.linalg.norm(states[-1][1:7] - start[1:7]) > 0.1  # the arm really moved

    fresh_cube.reset(12345)
    fresh_cube.set_state(start)
    np.testing.assert_array_equal(fresh_cube.get_state(), start)
    np.testing.assert_array_equal(fresh_cube.render(), frame0)
    for t, (a, expected) in enumerate(zip(actions, states)):
        got = fresh_cube.step(a)
        assert np.array_equal(got, expected), f"state differs after step {t}"
    np.testing.assert_array_equal(fresh_cube.render(), frame1)


def test_a_restored_grasp_continues_exactly(cube, fresh_cube):
    """Contacts and a held cube are part of the state too: restore mid-lift and replay the rest."""
    from dalewm.data.experts.cube import CubeExpert

    expert = CubeExpert(seed=0, noise=0.0)
    s = cube.reset(1)
    expert.reset(cube, 1)
    while cube.task_state(s)[2] < 0.05:  # the expert grasps and lifts the cube within ~30 steps
        s = cube.step(expert.act(cube, s))
        assert s[0] < 5.0, "the expert never lifted the cube"
    lifted = s
    actions = [expert.act(cube, s)]
    states = [cube.step(actions[0])]
    for _ in range(24):
        actions.append(expert.act(cube, states[-1]))
        states.append(cube.step(actions[-1]))
    fresh_cube.set_state(lifted)
    for a, expected in zip(actions, states):
        np.testing.assert_array_equal(fresh_cube.step(a), expected)


def test_out_of_range_actions_are_clipped(cube):
    s = _random_walk(cube, 9, 3)
    cube.set_state(s)
    big = cube.step(np.array([4.0, -2.0, 1.5, -9.0, 3.0]))
    cube.set_state(s)
    unit = cube.step(np.array([1.0, -1.0, 1.0, -1.0, 1.0]))
    np.testing.assert_array_equal(big, unit)


@pytest.mark.parametrize("bad", [np.zeros(75), np.zeros((76, 1)), np.full(76, np.nan)])
def test_bad_states_raise(cube, bad):
    for call in (cube.set_state, cube.task_state, cube.render_state, cube.goal_xyz):
        with pytest.raises(ValueError):
            call(bad)


@pytest.mark.parametrize("bad", [np.zeros(4), np.zeros((1, 5)), np.array([0, 0, np.nan, 0, 0.0])])
def test_bad_actions_raise(cube, bad):
    cube.reset(0)
    with pytest.raises(ValueError):
        cube.step(bad)


def test_success_is_cube_distance_at_most_4cm(cube):
    s = cube.reset(4)
    goal_xyz = np.array([0.45, 0.1, 0.02])
    goal = cube.with_cube(s, goal_xyz)
    assert cube.success(goal, goal) and cube.task_cost(goal, goal) == 0.0
    for offset, ok in (([0.0399, 0, 0], True), ([0, -0.0399, 0], True), ([0.03, 0.0, 0.025], True),
                       ([0.0401, 0, 0], False), ([0.03, 0.03, 0], False), ([0, 0, 0.05], False)):
        state = cube.with_cube(s, goal_xyz + np.array(offset))
        assert cube.success(state, goal) is ok, offset
        assert cube.task_cost(state, goal) == pytest.approx(np.linalg.norm(offset))
    assert SUCCESS_DISTANCE == 0.04


def test_the_goal_marker_affects_neither_physics_nor_frames(cube):
    s = _random_walk(cube, 5, 5)
    moved_goal = cube.with_goal(s, cube.goal_xyz(s) + [0.1, -0.1, 0.05])
    frame = cube.render()
    np.testing.assert_array_equal(cube.render_state(moved_goal), frame)
    a = np.random.default_rng(1).uniform(-1, 1, 5)
    cube.set_state(s)
    plain = cube.step(a)
    cube.set_state(moved_goal)
    other = cube.step(a)
    np.testing.assert_array_equal(np.delete(plain, np.r_[GOAL_XYZ]), np.delete(other, np.r_[GOAL_XYZ]))


def test_frames_follow_the_cube_and_render_state_leaves_the_simulator_alone(cube):
    s = cube.reset(6)
    frame = cube.render()
    moved = cube.with_cube(s, cube.task_state(s) + [0.08, 0.08, 0.0])
    other = cube.render_state(moved)
    assert not np.array_equal(frame, other)
    np.testing.assert_array_equal(cube.get_state(), s)
    np.testing.assert_array_equal(cube.render(), frame)


def test_render_at_224_and_the_arm_shows_in_frames():
    task = make("cube", resolution=224)
    try:
        s = task.reset(2)
        frame = task.render()
        assert frame.shape == (224, 224, 3) and frame.dtype == np.uint8 and frame.std() > 0
        task.step(np.array([1.0, 1.0, 0.0, 0.0, 0.0]))
        task.step(np.array([1.0, 1.0, 0.0, 0.0, 0.0]))
        assert not np.array_equal(task.render(), frame)  # only the arm moved
        # The cube only settles into the table (tens of micrometres).
        np.testing.assert_allclose(task.task_state(task.get_state()), task.task_state(s), atol=1e-4)
    finally:
        task.close()


def test_oracle_info_of_another_state_leaves_the_simulator_alone(cube):
    a = cube.reset(1)
    b = cube.with_cube(a, [0.5, 0.2, 0.02])
    info = cube.oracle_info(b)
    np.testing.assert_array_equal(info["privileged/block_0_pos"], [0.5, 0.2, 0.02])
    np.testing.assert_array_equal(info["privileged/target_block_pos"], cube.goal_xyz(a))
    np.testing.assert_array_equal(cube.get_state(), a)
