"""The scripted Cube expert: it reaches the episode goal, deterministically, without global RNG use."""

from __future__ import annotations

import numpy as np
import pytest

from dalewm.data.experts.cube import EPISODE_LIMIT, CubeExpert
from dalewm.envs.cube import Cube


@pytest.fixture(scope="module")
def cube():
    task = Cube(resolution=32)
    yield task
    task.close()


def _episode(task, expert, seed: int, limit: int = EPISODE_LIMIT):
    state = task.reset(seed)
    expert.reset(task, seed)
    actions = []
    for _ in range(limit):
        actions.append(expert.act(task, state))
        state = task.step(actions[-1])
        if expert.done(task, state):
            break
    return np.array(actions), state


def test_expert_places_the_cube_at_the_episode_goal(cube):
    expert = CubeExpert(seed=0)
    results = []
    for seed in (10, 11, 12):
        actions, final = _episode(cube, expert, seed)
        assert actions.shape[1] == 5 and np.all(np.abs(actions) <= 1.0)
        start = cube.reset(seed)
        moved = np.linalg.norm(cube.task_state(final) - cube.task_state(start))
        results.append((expert.succeeded(cube, final), moved, len(actions)))
    assert sum(ok for ok, _, _ in results) >= 2, results
    assert max(moved for _, moved, _ in results) > 0.05, results  # it carries the cube, not just starts near
    assert all(n < EPISODE_LIMIT for _, _, n in results), results  # and says when it is done


def test_expert_is_determined_by_its_seeds_and_leaves_numpy_global_rng_alone(cube):
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    a, _ = _episode(cube, CubeExpert(seed=3), 5, limit=30)
    assert np.array_equal(np.random.get_state()[1], before)
    b, _ = _episode(cube, CubeExpert(seed=3), 5, limit=30)
    c, _ = _episode(cube, CubeExpert(seed=4), 5, limit=30)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_succeeded_uses_the_goal_stored_in_the_state(cube):
    expert = CubeExpert(seed=0)
    s = cube.reset(2)
    assert expert.succeeded(cube, cube.with_cube(s, cube.goal_xyz(s) + [0.03, 0.0, 0.0]))
    assert not expert.succeeded(cube, cube.with_cube(s, cube.goal_xyz(s) + [0.05, 0.0, 0.0]))


def test_act_before_reset_is_an_error(cube):
    with pytest.raises(RuntimeError):
        CubeExpert(seed=0).act(cube, cube.reset(0))
