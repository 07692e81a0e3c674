"""TwoRoom: motion, wall and door collisions, step_batch == step, success rule, rendering, input checks."""

from __future__ import annotations

import numpy as np
import pytest

from dalewm.envs import Task, make, rollout_batch
from dalewm.envs import tworoom as T
from dalewm.envs.tworoom import TwoRoom, distance_to_wall


def test_protocol_and_make():
    env = make("tworoom", resolution=64)
    assert isinstance(env, TwoRoom) and isinstance(env, Task)
    assert (env.name, env.state_dim, env.task_state_dim, env.action_dim, env.resolution) == ("tworoom", 2, 2, 2, 64)


def test_geometry_constants():
    assert T.WALL_BOXES[0][0] == 107.0 and T.WALL_BOXES[0][2] == 117.0
    assert T.WALL_BOXES[0][3] == 98.0 and T.WALL_BOXES[1][1] == 126.0  # door: y in (98, 126)


def test_reset_is_deterministic_and_in_free_space():
    a, b = TwoRoom(resolution=32), TwoRoom(resolution=32)
    np.testing.assert_array_equal(a.reset(3), b.reset(3))
    starts = np.stack([a.reset(s) for s in range(300)])
    assert len({tuple(x) for x in starts}) == 300
    assert np.all(distance_to_wall(starts) >= T.AGENT_RADIUS)
    assert np.all((starts >= 7.0) & (starts <= 217.0))
    assert 0.3 < np.mean(starts[:, 0] < 112.0) < 0.7  # both rooms


def test_free_motion_and_clipping():
    env = TwoRoom(resolution=32)
    env.set_state([50.0, 50.0])
    np.testing.assert_array_equal(env.step([1.0, 0.0]), [55.0, 50.0])
    np.testing.assert_array_equal(env.step([0.5, -1.0]), [57.5, 45.0])
    np.testing.assert_array_equal(env.step([7.0, -3.0]), [62.5, 40.0])  # clipped to (1, -1)
    env.set_state([10.0, 200.0])
    for _ in range(5):
        s = env.step([-1.0, 1.0])
    np.testing.assert_array_equal(s, [7.0, 217.0])  # the disc stays inside the field


def test_move_into_the_wall_stops_at_contact():
    env = TwoRoom(resolution=32)
    env.set_state([95.0, 50.0])
    for _ in range(10):
        s = env.step([1.0, 0.0])
    assert s[1] == 50.0 and s[0] == pytest.approx(100.0, abs=1e-5) and s[0] <= 100.0
    assert distance_to_wall(s[None])[0] >= 7.0


def test_diagonal_move_into_the_wall_slides():
    env = TwoRoom(resolution=32)
    env.set_state([99.0, 150.0])
    s = env.step([1.0, 1.0])
    assert s[0] == pytest.approx(100.0, abs=1e-5) and s[1] == 155.0


def test_cannot_cross_except_through_the_door():
    env = TwoRoom(resolution=32)
    rng = np.random.default_rng(0)
    crossings = 0
    for seed in range(40):
        s = env.reset(seed)
        for _ in range(300):
            # biased towards the wall so that the wall and the door are hit often
            a = np.clip(rng.normal(0, 1, 2) + np.array([np.sign(112.0 - s[0]) * 0.6, np.sign(112.0 - s[1]) * 0.3]), -1, 1)
            n = env.step(a)
            assert distance_to_wall(n[None])[0] >= 7.0
            if (s[0] < 112.0) != (n[0] < 112.0):
                crossings += 1
                assert abs(n[1] - 112.0) < 14.0 and abs(s[1] - 112.0) < 14.0
            s = n
    assert crossings > 5


def test_door_passage_straight_through():
    env = TwoRoom(resolution=32)
    env.set_state([80.0, 112.0])
    for _ in range(12):
        s = env.step([1.0, 0.0])
    np.testing.assert_array_equal(s, [140.0, 112.0])


def test_door_edge_deflects_a_grazing_agent():
    env = TwoRoom(resolution=32)
    env.set_state([95.0, 101.0])  # lined up just above the door's corner (the upper piece ends at y=98)
    for _ in range(6):
        s = env.step([1.0, 0.0])
        assert distance_to_wall(s[None])[0] >= 7.0
    assert s[0] > 112.0 and s[1] > 101.0  # pushed down round the corner and through


def test_step_batch_equals_step_bit_for_bit():
    env = TwoRoom(resolution=32)
    rng = np.random.default_rng(1)
    states = np.concatenate([
        rng.uniform(0.0, 224.0, size=(300, 2)),                                # anywhere, even inside the wall
        np.column_stack([rng.uniform(95, 130, 300), rng.uniform(80, 140, 300)]),  # around the door
    ])
    actions = rng.uniform(-1.5, 1.5, size=states.shape)
    batch = env.step_batch(states, actions)
    for i in range(0, len(states), 7):
        env.set_state(states[i])
        assert env.step(actions[i]).tobytes() == batch[i].tobytes()
    # a row's result does not depend on the batch it is in
    np.testing.assert_array_equal(env.step_batch(states[5:17], actions[5:17]), batch[5:17])
    assert np.all(distance_to_wall(batch) >= 7.0)


def test_rollout_batch_uses_step_batch_and_matches_step():
    env = TwoRoom(resolution=32)
    starts = np.stack([env.reset(s) for s in range(20)])
    acts = np.random.default_rng(2).uniform(-1, 1, size=(20, 15, 2))
    out = rollout_batch(env, starts, acts)
    for i in range(0, 20, 5):
        env.set_state(starts[i])
        for t in range(15):
            assert env.step(acts[i, t]).tobytes() == out[i, t].tobytes()


def test_state_round_trip_and_determinism():
    a, b = TwoRoom(resolution=64), TwoRoom(resolution=64)
    s = np.array([123.456789012345, 33.0000000001])
    a.set_state(s)
    assert a.get_state().tobytes() == s.tobytes()
    b.set_state(s)
    np.testing.assert_array_equal(a.render(), b.render())
    acts = np.random.default_rng(3).uniform(-1, 1, size=(50, 2))
    for act in acts:
        assert a.step(act).tobytes() == b.step(act).tobytes()


def test_success_rule_and_cost():
    env = TwoRoom(resolution=32)
    g = np.array([100.0, 50.0])
    assert env.success(np.array([100.0, 65.9]), g)
    assert not env.success(np.array([100.0, 66.1]), g)
    assert env.task_cost(np.array([103.0, 54.0]), g) == pytest.approx(5.0)
    np.testing.assert_array_equal(env.task_state(g), g)


@pytest.mark.parametrize("resolution", [32, 64, 96, 224])
def test_render_shape_dtype_changes_and_anti_aliasing(resolution):
    env = TwoRoom(resolution=resolution)
    env.set_state([50.0, 60.0])
    img = env.render()
    assert img.shape == (resolution, resolution, 3) and img.dtype == np.uint8
    other = env.render_state(np.array([170.0, 160.0]))
    assert np.any(other != img)
    np.testing.assert_array_equal(env.get_state(), [50.0, 60.0])
    flat = img.reshape(-1, 3).astype(int)
    if resolution >= 64:  # at 32 px neither the 10-unit wall nor the 14-unit dot covers a whole pixel
        assert np.any(np.all(flat == np.array(T.WALL_COLOUR, dtype=int), axis=1))
        assert np.any(np.all(flat == np.array(T.AGENT_COLOUR, dtype=int), axis=1))
    lo = np.minimum(T.AGENT_COLOUR, T.BACKGROUND)
    hi = np.maximum(T.AGENT_COLOUR, T.BACKGROUND)
    assert np.any(np.all((flat > lo) & (flat < hi), axis=1))  # soft edge of the dot
    # the door is open in the picture: the wall column is background at the door's centre row
    col, row = int(112 * resolution / 224), int(112 * resolution / 224)
    np.testing.assert_array_equal(img[row, col], np.array(T.BACKGROUND, dtype=np.uint8))
    wall_px = img[int(30 * resolution / 224), col].astype(int)
    assert np.all(wall_px < np.array(T.BACKGROUND) - 100)  # the wall, away from the door


def test_bad_inputs_raise_value_error():
    env = TwoRoom(resolution=32)
    env.reset(0)
    good = env.get_state()
    for bad in ([1.0], [1.0, 2.0, 3.0], [np.nan, 0.0]):
        with pytest.raises(ValueError, match="tworoom: action"):
            env.step(bad)
        with pytest.raises(ValueError, match="tworoom: state"):
            env.set_state(bad)
        with pytest.raises(ValueError, match="tworoom: state"):
            env.render_state(bad)
        with pytest.raises(ValueError, match="tworoom: state"):
            env.success(bad, good)
    with pytest.raises(ValueError, match="step_batch"):
        env.step_batch(np.zeros((3, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="step_batch"):
        env.step_batch(np.full((3, 2), np.nan), np.zeros((3, 2)))
    np.testing.assert_array_equal(env.get_state(), good)
