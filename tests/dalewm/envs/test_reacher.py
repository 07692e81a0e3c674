"""Reacher: exact state round trips, the joint-position goal rules, frames, bad inputs."""

from __future__ import annotations

import numpy as np
import pytest

from dalewm.envs import make, rollout_batch
from dalewm.envs.reacher import JOINT_ANGLES, Reacher


@pytest.fixture(scope="module")
def reacher():
    task = Reacher(resolution=64)
    yield task
    task.close()


def _random_walk(task, seed: int, steps: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    task.reset(seed)
    for _ in range(steps):
        task.step(rng.uniform(-1, 1, 2))
    return task.get_state()


def test_make_builds_a_reacher_with_the_protocol_shapes():
    task = make("reacher", resolution=32)
    try:
        assert isinstance(task, Reacher)
        assert (task.state_dim, task.task_state_dim, task.action_dim) == (9, 2, 2)
        np.testing.assert_array_equal(task.action_low, [-1, -1])
        np.testing.assert_array_equal(task.action_high, [1, 1])
        assert task.render().shape == (32, 32, 3)
    finally:
        task.close()


def test_state_layout_matches_the_simulator(reacher):
    reacher.reset(5)
    s = reacher.step(np.array([0.7, -0.3]))
    data = reacher._data
    assert s[0] == data.time
    np.testing.assert_array_equal(s[JOINT_ANGLES], data.qpos)
    np.testing.assert_array_equal(s[3:5], data.qvel)
    np.testing.assert_array_equal(s[5:7], data.qacc_warmstart)
    np.testing.assert_array_equal(s[7:9], [0.7, -0.3])


def test_reset_is_random_at_rest_and_determined_by_the_seed(reacher):
    a, b, c = reacher.reset(11), reacher.reset(11), reacher.reset(12)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[JOINT_ANGLES], c[JOINT_ANGLES])
    assert a[0] == 0.0 and np.all(a[3:5] == 0.0)  # time 0, joint velocities 0
    angles = np.array([reacher.reset(s)[JOINT_ANGLES] for s in range(50)])
    assert np.all(np.abs(angles[:, 0]) <= np.pi) and np.all(np.abs(angles[:, 1]) <= np.radians(160))
    assert angles[:, 0].std() > 1.0  # spread over the circle, not a fixed start


def test_one_raw_step_is_two_physics_steps(reacher):
    s = reacher.reset(0)
    assert reacher.step(np.zeros(2))[0] - s[0] == pytest.approx(0.04)


def test_fresh_instance_reproduces_steps_and_frames_bit_for_bit(reacher):
    start = _random_walk(reacher, 3, 25)
    actions = np.random.default_rng(4).uniform(-1.5, 1.5, (100, 2))
    frame0 = reacher.render()
    states = [reacher.step(a) for a in actions]
    frame1 = reacher.render()

    fresh = Reacher(resolution=64)
    try:
        fresh.reset(999)
        fresh.set_state(start)
        np.testing.assert_array_equal(fresh.get_state(), start)
        np.testing.assert_array_equal(fresh.render(), frame0)
        for a, expected in zip(actions, states):
            np.testing.assert_array_equal(fresh.step(a), expected)
        np.testing.assert_array_equal(fresh.render(), frame1)
    finally:
        fresh.close()


def test_state_carries_velocity(reacher):
    moving = _random_walk(reacher, 5, 10)
    assert np.any(moving[3:5] != 0.0)
    still = moving.copy()
    still[3:5] = 0.0
    reacher.set_state(moving)
    a = reacher.step(np.zeros(2))
    reacher.set_state(still)
    b = reacher.step(np.zeros(2))
    assert not np.array_equal(a[JOINT_ANGLES], b[JOINT_ANGLES])


def test_out_of_range_actions_are_clipped(reacher):
    s = _random_walk(reacher, 6, 5)
    reacher.set_state(s)
    big = reacher.step(np.array([7.0, -3.0]))
    reacher.set_state(s)
    unit = reacher.step(np.array([1.0, -1.0]))
    np.testing.assert_array_equal(big, unit)


@pytest.mark.parametrize("bad", [np.zeros(8), np.zeros((9, 1)), np.full(9, np.nan)])
def test_bad_states_raise(reacher, bad):
    with pytest.raises(ValueError):
        reacher.set_state(bad)
    with pytest.raises(ValueError):
        reacher.task_state(bad)
    with pytest.raises(ValueError):
        reacher.render_state(bad)


@pytest.mark.parametrize("bad", [np.zeros(3), np.zeros((1, 2)), np.array([np.nan, 0.0]), np.array([0.0, np.inf])])
def test_bad_actions_raise(reacher, bad):
    reacher.reset(0)
    with pytest.raises(ValueError):
        reacher.step(bad)


def test_success_is_max_wrapped_joint_error_below_005(reacher):
    base = reacher.reset(1)
    goal = reacher.with_joint_angles(base, [0.3, -0.2])
    at = lambda q: reacher.with_joint_angles(base, q)  # noqa: E731
    assert reacher.success(goal, goal)
    assert reacher.success(at([0.3 + 0.049, -0.2 - 0.049]), goal)
    assert not reacher.success(at([0.3 + 0.051, -0.2]), goal)
    assert not reacher.success(at([0.3, -0.2 + 0.051]), goal)
    # The shoulder is unlimited: a full turn is the same pose, and errors wrap across +-pi.
    assert reacher.success(at([0.3 + 2 * np.pi, -0.2]), goal)
    near_pi = reacher.with_joint_angles(base, [np.pi - 0.01, 0.0])
    assert reacher.success(at([-np.pi + 0.01, 0.0]), near_pi)


def test_task_cost_is_l2_of_the_wrapped_joint_difference(reacher):
    base = reacher.reset(2)
    goal = reacher.with_joint_angles(base, [1.0, 0.5])
    assert reacher.task_cost(goal, goal) == 0.0
    assert reacher.task_cost(reacher.with_joint_angles(base, [1.03, 0.54]), goal) == pytest.approx(0.05)
    assert reacher.task_cost(reacher.with_joint_angles(base, [1.03 - 4 * np.pi, 0.54]), goal) == pytest.approx(0.05)
    far = reacher.with_joint_angles(base, [1.0 + np.pi - 1e-3, 0.5])
    assert reacher.task_cost(far, goal) == pytest.approx(np.pi - 1e-3)


def test_task_state_is_the_joint_angles_with_the_shoulder_wrapped(reacher):
    s = reacher.with_joint_angles(reacher.reset(0), [3 * np.pi + 0.25, -1.0])
    np.testing.assert_allclose(reacher.task_state(s), [-np.pi + 0.25, -1.0])


@pytest.mark.parametrize("resolution", [64, 224])
def test_render_shape_and_dtype(resolution):
    task = Reacher(resolution=resolution)
    try:
        frame = task.render()
        assert frame.shape == (resolution, resolution, 3) and frame.dtype == np.uint8
        assert frame.std() > 0  # not a blank image
    finally:
        task.close()


def test_frames_follow_the_arm_and_render_state_leaves_the_simulator_alone(reacher):
    s = reacher.reset(4)
    frame = reacher.render()
    moved = reacher.with_joint_angles(s, s[JOINT_ANGLES] + [0.5, -0.5])
    other = reacher.render_state(moved)
    assert not np.array_equal(frame, other)
    np.testing.assert_array_equal(reacher.get_state(), s)
    np.testing.assert_array_equal(reacher.render(), frame)
    reacher.set_state(moved)
    np.testing.assert_array_equal(reacher.render(), other)


def test_frames_do_not_show_dm_controls_random_target(reacher):
    reacher.reset(8)
    frame = reacher.render()
    target = reacher._model.geom("target").id
    saved = reacher._model.geom_pos[target].copy()
    try:
        reacher._model.geom_pos[target] = [0.15, -0.1, 0.01]
        reacher.set_state(reacher.get_state())
        np.testing.assert_array_equal(reacher.render(), frame)
    finally:
        reacher._model.geom_pos[target] = saved


def test_rollout_batch_matches_stepping_and_restores_the_state(reacher):
    starts = np.stack([reacher.reset(s) for s in (1, 2)])
    actions = np.random.default_rng(0).uniform(-1, 1, (2, 4, 2))
    current = reacher.reset(3)
    out = rollout_batch(reacher, starts, actions)
    np.testing.assert_array_equal(reacher.get_state(), current)
    reacher.set_state(starts[1])
    for t in range(4):
        np.testing.assert_array_equal(out[1, t], reacher.step(actions[1, t]))
