"""PushT: exact state round trips, determinism, physics conventions, success rules, rendering, input checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dalewm.envs import Task, make, rollout_batch
from dalewm.envs import pusht as P
from dalewm.envs.pusht import PushT


def _pushing_trajectory(seed: int, steps: int, noise: float = 0.5, frames: list | None = None):
    """A trajectory that keeps running into the block (many contact steps) from reset(seed);
    appends the continuing simulator's frames to ``frames`` if given."""
    env = PushT(resolution=64)
    s = env.reset(seed)
    rng = np.random.default_rng(seed)
    states, actions = [s], []
    for _ in range(steps):
        if frames is not None:
            frames.append(env.render())
        a = np.clip((s[2:4] - s[:2]) / 100.0 + rng.normal(0.0, noise, 2), -1.0, 1.0)
        s = env.step(a)
        actions.append(a)
        states.append(s)
    return states, actions


@pytest.fixture(scope="module")
def trajectory():
    """(states, actions, successors, frames) along four long pushing trajectories of the continuing
    simulator (frames[i] is the frame of states[i])."""
    states, actions, succ, frames = [], [], [], []
    for seed in range(4):
        s, a = _pushing_trajectory(seed, 150, frames=frames)
        states += s[:-1]
        actions += a
        succ += s[1:]
    return tuple(states), tuple(actions), tuple(succ), tuple(frames)


def test_protocol_and_make():
    env = make("pusht", resolution=64)
    assert isinstance(env, PushT) and isinstance(env, Task)
    assert (env.name, env.state_dim, env.task_state_dim, env.action_dim, env.resolution) == ("pusht", 7, 7, 2, 64)
    np.testing.assert_array_equal(env.action_low, [-1, -1])
    np.testing.assert_array_equal(env.action_high, [1, 1])


def test_trajectory_has_many_contacts(trajectory):
    states, _, succ, _ = trajectory
    moved = sum(not np.array_equal(a[2:5], b[2:5]) for a, b in zip(states, succ))
    assert moved > 150  # the exactness tests below are about contact steps, not free motion


def test_set_state_round_trip_and_next_step_exact_in_fresh_instance(trajectory):
    states, actions, succ, _ = trajectory
    for s, a, nxt in zip(states, actions, succ):
        fresh = PushT(resolution=64)
        fresh.set_state(s)
        got = fresh.get_state()
        assert got.dtype == np.float64 and got.tobytes() == s.tobytes()
        assert fresh.step(a).tobytes() == nxt.tobytes()


def test_render_after_set_state_equals_original(trajectory):
    states, _, _, frames = trajectory
    for s, frame in zip(states, frames):
        fresh = PushT(resolution=64)
        fresh.set_state(s)
        np.testing.assert_array_equal(fresh.render(), frame)


def test_reset_is_deterministic_and_random():
    a, b = PushT(resolution=32), PushT(resolution=32)
    np.testing.assert_array_equal(a.reset(7), b.reset(7))
    starts = np.stack([a.reset(s) for s in range(50)])
    assert len({tuple(x) for x in starts}) == 50
    assert np.all((starts[:, :2] >= 50) & (starts[:, :2] <= 450))
    assert np.all((starts[:, 2:4] >= 100) & (starts[:, 2:4] <= 400))
    assert np.all((starts[:, 4] >= -math.pi) & (starts[:, 4] < math.pi))
    np.testing.assert_array_equal(starts[:, 5:], 0.0)
    for s in starts:  # agent clear of the block
        c, sn = math.cos(s[4]), math.sin(s[4])
        assert P._distance_to_block(s[0], s[1], s[2], s[3], c, sn) > P.AGENT_RADIUS


def test_trajectories_are_deterministic():
    s1, _ = _pushing_trajectory(3, 80)
    s2, _ = _pushing_trajectory(3, 80)
    assert all(a.tobytes() == b.tobytes() for a, b in zip(s1, s2))


def test_cffi_engine_equals_public_pymunk_api(trajectory):
    """The fast engine makes exactly the Chipmunk calls of the public-API reference."""
    if P.simulate_step is P.simulate_step_reference:
        pytest.skip("pymunk's cffi binding is not available: the reference engine is in use")
    states, actions = trajectory[:2]
    for s, a in list(zip(states, actions))[::3]:
        st = tuple(float(v) for v in s)
        tx = min(max(st[0] + a[0] * 100.0, 0.0), 512.0)
        ty = min(max(st[1] + a[1] * 100.0, 0.0), 512.0)
        path = P.agent_path(st[0], st[1], st[5], st[6], tx, ty)
        for walls in ([], [0, 1, 2, 3]):
            assert P.simulate_step(st, path, 0.0, walls) == P.simulate_step_reference(st, path, 0.0, walls)


def test_shortcuts_change_no_number(trajectory):
    """Leaving out walls out of reach, and skipping pymunk when no contact is possible, are exact."""
    states, actions = list(trajectory[0]), list(trajectory[1])
    rng = np.random.default_rng(5)
    env = PushT(resolution=32)
    for seed in range(40):  # plus random-action states, mostly far from the block
        states.append(env.reset(seed))
        actions.append(rng.uniform(-1, 1, 2))
        for _ in range(5):
            states.append(env.step(rng.uniform(-1, 1, 2)))
            actions.append(rng.uniform(-1, 1, 2))
    skipped = 0
    for s, a in zip(states, actions):
        st = tuple(float(v) for v in s)
        tx = min(max(st[0] + a[0] * 100.0, 0.0), 512.0)
        ty = min(max(st[1] + a[1] * 100.0, 0.0), 512.0)
        path = P.agent_path(st[0], st[1], st[5], st[6], tx, ty)
        walls = P.walls_in_reach(st[2], st[3], 80.0)
        full = P.simulate_step(st, path, 0.0, [0, 1, 2, 3])
        assert P.simulate_step(st, path, 0.0, walls) == full
        if not walls and not P.contact_possible((st[0], st[1]), path, st[2], st[3], st[4]):
            skipped += 1
            assert full == (st[2], st[3], st[4])
    assert skipped > 20


def test_agent_motion_pd_and_relative_actions():
    env = PushT(resolution=32)
    env.set_state([100.0, 100.0, 400.0, 400.0, 0.0, 0.0, 0.0])
    s = env.step([1.0, 0.0])
    assert 29.0 < s[0] - 100.0 < 30.5 and s[1] == 100.0  # a quarter-ish of the 100 px target offset
    assert s[5] > 300.0 and s[6] == 0.0
    np.testing.assert_array_equal(s[2:5], [400.0, 400.0, 0.0])  # block untouched
    # gym-pusht's PD loop, substep by substep
    x, v = 100.0, 0.0
    for _ in range(10):
        v = v + (100.0 * (200.0 - x) + 20.0 * (0.0 - v)) * 0.01
        x = x + v * 0.01
    assert s[0] == x and s[5] == v


def test_out_of_range_actions_are_clipped():
    a, b = PushT(resolution=32), PushT(resolution=32)
    a.reset(1)
    b.reset(1)
    np.testing.assert_array_equal(a.step([5.0, -7.0]), b.step([1.0, -1.0]))


def test_target_is_clipped_to_the_workspace():
    env = PushT(resolution=32)
    env.set_state([480.0, 30.0, 200.0, 250.0, 0.0, 0.0, 0.0])
    for _ in range(30):
        s = env.step([1.0, -1.0])
    assert 505.0 < s[0] <= 512.5 and -0.5 <= s[1] < 7.0


def test_block_moves_when_pushed_and_only_then():
    env = PushT(resolution=32)
    env.set_state([256.0, 150.0, 256.0, 256.0, 0.0, 0.0, 0.0])  # agent above the bar (bar top at y=211)
    before = env.get_state()
    for _ in range(6):
        s = env.step([0.0, 0.3])
    assert s[3] > before[3] + 5.0  # pushed down
    assert abs(s[2] - 256.0) < 1.0 and abs(s[4]) < 0.05  # central push: little sideways motion or turn
    env.step([0.0, -1.0])  # pull away (the first substep may still resolve the last overlap) ...
    s_away = env.step([0.0, -1.0])
    for _ in range(3):  # ... and the block stays where it is (damping 0: no coasting)
        np.testing.assert_array_equal(env.step([0.3, 0.0])[2:5], s_away[2:5])


def test_off_centre_push_rotates():
    env = PushT(resolution=32)
    env.set_state([216.0, 150.0, 256.0, 256.0, 0.0, 0.0, 0.0])  # above the bar, 40 left of the CoG
    for _ in range(8):
        s = env.step([0.0, 0.3])
    assert s[4] < -0.1  # pushing the left end down turns the T counter-clockwise on screen


def test_block_stays_in_the_workspace_when_squeezed_against_a_wall():
    env = PushT(resolution=32)
    s = env.reset(5)
    rng = np.random.default_rng(0)
    for _ in range(400):  # chase the block and ram it towards the top wall
        a = np.clip((s[2:4] - s[:2]) / 100.0 + np.array([0.0, -0.3]) + rng.normal(0, 0.3, 2), -1, 1)
        s = env.step(a)
    assert 0.0 < s[2] < 512.0 and 0.0 < s[3] < 512.0


def test_block_xy_is_gym_pusht_centre_of_gravity():
    """Our T at CoG pose (x, y, a) is gym-pusht's T (origin at the bar's top edge, CoG (0, 45)) at the
    same angle, and pymunk rotates it about (x, y)."""
    import pymunk

    x, y, a = 300.0, 200.0, 0.7
    body = pymunk.Body(1.0, P.BLOCK_MOMENT)
    bar = pymunk.Poly(body, P._GYM_BAR)
    stem = pymunk.Poly(body, P._GYM_STEM)
    body.center_of_gravity = (bar.center_of_gravity + stem.center_of_gravity) / 2  # as gym-pusht
    assert tuple(body.center_of_gravity) == (0.0, P.COG_OFFSET) == (0.0, 45.0)
    body.angle = a
    body.position = pymunk.Vec2d(x, y) - pymunk.Vec2d(0.0, 45.0).rotated(a)  # its origin
    cog = body.local_to_world(body.center_of_gravity)
    assert cog.x == pytest.approx(x, abs=1e-9) and cog.y == pytest.approx(y, abs=1e-9)
    ours = P.block_polygons(x, y, a, parts=(np.array(P.BAR), np.array(P.STEM)))
    for shape, poly in zip((bar, stem), ours):
        gym = np.array([body.local_to_world(v) for v in shape.get_vertices()])
        assert sorted(map(tuple, np.round(gym, 9))) == sorted(map(tuple, np.round(poly, 9)))
    assert P.BLOCK_MOMENT == 3000.0  # gym-pusht adds the bar's moment about its origin twice


def test_success_rule():
    env = PushT(resolution=32)
    g = np.array([100.0, 100.0, 256.0, 256.0, math.pi / 4, 0.0, 0.0])
    s = g.copy()
    assert env.success(s, g)
    s[[0, 2]] += 19.9 / math.sqrt(2)  # 19.9 over the four coordinates
    assert env.success(s, g)
    s = g.copy()
    s[[1, 3]] += 20.1 / math.sqrt(2)
    assert not env.success(s, g)
    s = g.copy()
    s[5:] = [300.0, -200.0]  # velocity plays no part
    assert env.success(s, g)
    s = g.copy()
    s[4] += math.pi / 9 + 0.01
    assert not env.success(s, g)
    s[4] = g[4] - math.pi / 9 + 0.01
    assert env.success(s, g)
    # wrap-around near +-pi, and whole turns
    a, b = g.copy(), g.copy()
    a[4], b[4] = math.pi - 0.1, -math.pi + 0.1
    assert env.success(a, b) and env.success(b, a)
    a[4], b[4] = math.pi - 0.2, -math.pi + 0.2
    assert not env.success(a, b)
    b[4] = g[4] + 4 * math.pi
    assert env.success(g, b)


def test_task_cost_is_l2_over_all_seven_coordinates():
    env = PushT(resolution=32)
    s = np.array([1.0, 2.0, 3.0, 4.0, 0.5, 6.0, 7.0])
    g = np.array([1.0, 2.0, 3.0, 4.0, 0.0, 9.0, 3.0])
    assert env.task_cost(s, g) == pytest.approx(math.sqrt(0.25 + 9.0 + 16.0))
    np.testing.assert_array_equal(env.task_state(s), s)


def test_block_at_goal():
    env = PushT(resolution=32)
    s = np.array([10.0, 10.0, 256.0 + 19.0, 256.0, math.pi / 4 + 0.3, 0.0, 0.0])
    assert env.block_at_goal(s)
    s[2] = 256.0 + 21.0
    assert not env.block_at_goal(s)


@pytest.mark.parametrize("resolution", [32, 64, 96, 224])
def test_render_shape_dtype_and_changes(resolution):
    env = PushT(resolution=resolution)
    env.set_state([100.0, 100.0, 300.0, 300.0, 0.2, 0.0, 0.0])
    img = env.render()
    assert img.shape == (resolution, resolution, 3) and img.dtype == np.uint8
    moved_block = env.render_state(np.array([100.0, 100.0, 330.0, 300.0, 0.2, 0.0, 0.0]))
    moved_agent = env.render_state(np.array([140.0, 100.0, 300.0, 300.0, 0.2, 0.0, 0.0]))
    assert np.any(moved_block != img) and np.any(moved_agent != img)
    np.testing.assert_array_equal(env.render(), img)  # render_state left the state alone
    np.testing.assert_array_equal(env.get_state(), [100.0, 100.0, 300.0, 300.0, 0.2, 0.0, 0.0])


def test_render_colours_and_anti_aliasing():
    env = PushT(resolution=224)  # the 4-unit walls cover whole pixels only from about 128 px up
    env.set_state([100.0, 100.0, 380.0, 380.0, 0.7, 0.0, 0.0])
    img = env.render().reshape(-1, 3).astype(int)
    pure = np.array([P.BACKGROUND, P.GOAL_COLOUR, P.WALL_COLOUR, P.BLOCK_COLOUR, P.AGENT_COLOUR], dtype=int)
    for colour in pure:  # every layer is visible
        assert np.any(np.all(img == colour, axis=1)), colour
    is_pure = np.any(np.all(img[:, None, :] == pure[None], axis=2), axis=1)
    assert (~is_pure).sum() > 100  # edge pixels between colours
    # pixels between the block colour and the background, strictly
    lo, hi = np.minimum(P.BLOCK_COLOUR, P.BACKGROUND), np.maximum(P.BLOCK_COLOUR, P.BACKGROUND)
    between = np.all((img > lo) & (img < hi), axis=1)
    assert between.sum() > 20


def test_goal_marker_is_drawn_at_the_goal_pose():
    env = PushT(resolution=64)
    env.set_state([30.0, 30.0, 460.0, 460.0, 0.0, 0.0, 0.0])
    img = env.render()
    goal_px = np.all(img == np.array(P.GOAL_COLOUR, dtype=np.uint8), axis=2)
    ys, xs = np.nonzero(goal_px)
    # the T's CoG is the goal position (256, 256) -> pixel 32; its area-centroid lies ~4.3 units from it
    assert abs(xs.mean() + 0.5 - 32.0) < 1.5 and abs(ys.mean() + 0.5 - 32.0) < 1.5


def test_bad_inputs_raise_value_error():
    env = PushT(resolution=32)
    env.reset(0)
    good = env.get_state()
    for bad_action in ([1.0], [1.0, 2.0, 3.0], [[1.0, 0.0]], [np.nan, 0.0], [0.0, np.inf]):
        with pytest.raises(ValueError, match="pusht: action"):
            env.step(bad_action)
    bad_states = (good[:6], np.append(good, 0.0), np.where(np.arange(7) == 3, np.nan, good))
    for bad in bad_states:
        with pytest.raises(ValueError, match="pusht: state"):
            env.set_state(bad)
        with pytest.raises(ValueError, match="pusht: state"):
            env.render_state(bad)
        with pytest.raises(ValueError, match="pusht: state"):
            env.success(bad, good)
        with pytest.raises(ValueError, match="pusht: state"):
            env.task_cost(good, bad)
    np.testing.assert_array_equal(env.get_state(), good)  # failed calls changed nothing


def test_rollout_batch_matches_sequential_steps():
    env = PushT(resolution=32)
    starts = np.stack([env.reset(s) for s in range(3)])
    acts = np.random.default_rng(0).uniform(-1, 1, size=(3, 6, 2))
    env.reset(9)
    current = env.get_state()
    out = rollout_batch(env, starts, acts)
    np.testing.assert_array_equal(env.get_state(), current)
    for i in range(3):
        other = PushT(resolution=32)
        other.set_state(starts[i])
        for t in range(6):
            np.testing.assert_array_equal(out[i, t], other.step(acts[i, t]))


def _t_points(spacing: float = 1.0) -> np.ndarray:
    """Cell centres of a ``spacing`` grid over the T (bar and stem, CoG frame): a uniform area sample."""
    pts = []
    for cx, cy, hx, hy in (P.BAR_BOX, P.STEM_BOX):
        xs = np.arange(cx - hx + spacing / 2, cx + hx, spacing)
        ys = np.arange(cy - hy + spacing / 2, cy + hy, spacing)
        pts.append(np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2))
    return np.concatenate(pts)


def _brute_pose_cost(s: np.ndarray, g: np.ndarray, pts: np.ndarray) -> float:
    """Agent distance plus the RMS distance of the T's sample points placed at the two block poses
    (the same body-to-world map as the renderer's ``block_polygons``)."""
    def place(st):
        c, sn = math.cos(st[4]), math.sin(st[4])
        return pts @ np.array([[c, sn], [-sn, c]]) + st[2:4]

    rms = math.sqrt(np.mean(np.sum((place(s) - place(g)) ** 2, axis=1)))
    return math.hypot(s[0] - g[0], s[1] - g[1]) + rms


def _random_states(rng, n: int) -> np.ndarray:
    return np.column_stack([rng.uniform(0, 512, (n, 4)), rng.uniform(-4 * math.pi, 4 * math.pi, n),
                            rng.normal(0, 300, (n, 2))])


def test_pose_cost_is_agent_distance_plus_rms_distance_over_the_t():
    env = PushT(resolution=32)
    rng = np.random.default_rng(3)
    pts = _t_points()
    assert len(pts) == 120 * 30 + 30 * 90  # the T's area at one point per unit square
    states, goals = _random_states(rng, 40), _random_states(rng, 40)
    goals[:10, 2:4] = states[:10, 2:4]  # pure rotations
    goals[10:20, 4] = states[10:20, 4]  # pure translations
    brute = np.array([_brute_pose_cost(s, g, pts) for s, g in zip(states, goals)])
    batch = env.pose_cost_batch(states, goals)
    np.testing.assert_allclose(batch, brute, rtol=1e-4)
    assert [env.pose_cost(s, g) for s, g in zip(states, goals)] == pytest.approx(batch, rel=1e-12)
    # a pure translation moves every point of the T by the same vector
    d = np.hypot(*(states[10:20, :2] - goals[10:20, :2]).T) + np.hypot(*(states[10:20, 2:4] - goals[10:20, 2:4]).T)
    np.testing.assert_allclose(batch[10:20], d, rtol=1e-12)


def test_block_and_agent_costs_are_the_pose_cost_terms():
    from dalewm.envs.real_costs import real_cost, real_costs_batch

    env = PushT(resolution=32)
    rng = np.random.default_rng(5)
    pts = _t_points()
    states, goals = _random_states(rng, 30), _random_states(rng, 30)
    block = real_costs_batch(env, "block", states, goals)
    agent = real_costs_batch(env, "agent", states, goals)
    np.testing.assert_allclose(agent, np.hypot(*(states[:, :2] - goals[:, :2]).T), rtol=1e-12)
    brute_block = [_brute_pose_cost(s, g, pts) - math.hypot(s[0] - g[0], s[1] - g[1]) for s, g in zip(states, goals)]
    np.testing.assert_allclose(block, brute_block, rtol=1e-4)
    np.testing.assert_allclose(agent + block, env.pose_cost_batch(states, goals), rtol=1e-12)
    assert real_cost(env, "block", states[0], goals[0]) == pytest.approx(block[0], rel=1e-12)
    # the block cost ignores the agent entirely
    moved = states.copy()
    moved[:, :2] = rng.uniform(0, 512, (30, 2))
    np.testing.assert_allclose(real_costs_batch(env, "block", moved, goals), block, rtol=1e-12)
    assert env.real_costs == ("paper", "pose", "block") and env.reference_costs == ("agent",)


def test_pose_cost_is_zero_for_equal_poses_and_ignores_velocity():
    env = PushT(resolution=32)
    rng = np.random.default_rng(4)
    states = _random_states(rng, 20)
    other = states.copy()
    other[:, 5:] = rng.normal(0, 500, (20, 2))
    np.testing.assert_allclose(env.pose_cost_batch(states, states), 0.0, atol=1e-9)
    np.testing.assert_allclose(env.pose_cost_batch(other, states), 0.0, atol=1e-9)
    goals = _random_states(rng, 20)
    np.testing.assert_allclose(env.pose_cost_batch(other, goals), env.pose_cost_batch(states, goals), rtol=1e-12)
    assert env.task_cost(other[0], states[0]) > 0  # the paper's cost sees the velocity


def test_pose_cost_wraps_the_angle():
    env = PushT(resolution=32)
    rng = np.random.default_rng(5)
    states = _random_states(rng, 20)
    turned = states.copy()
    turned[:, 4] += 2 * math.pi * rng.integers(-3, 4, 20)
    np.testing.assert_allclose(env.pose_cost_batch(turned, states), 0.0, atol=1e-9)
    goals = _random_states(rng, 20)
    np.testing.assert_allclose(env.pose_cost_batch(turned, goals), env.pose_cost_batch(states, goals), rtol=1e-9)
    # a rotation by a and by a - 2 pi cost the same, and a half turn more than a quarter turn
    s = np.array([100.0, 100.0, 256.0, 256.0, 0.3, 0.0, 0.0])
    quarter, half, back = s.copy(), s.copy(), s.copy()
    quarter[4] += math.pi / 2
    half[4] += math.pi
    back[4] -= 3 * math.pi / 2
    assert env.pose_cost(s, quarter) == pytest.approx(env.pose_cost(s, back), rel=1e-12)
    assert env.pose_cost(s, half) > env.pose_cost(s, quarter) > 0
    # about the CoG a quarter turn moves the T's points by sqrt(2 (|centroid|^2 + gyration^2)) RMS
    assert env.pose_cost(s, quarter) == pytest.approx(math.sqrt(2 * (math.hypot(*P.T_CENTROID) ** 2 + P.T_GYRATION ** 2)),
                                                      rel=1e-12)
    assert "pose" in env.real_costs and "paper" in env.real_costs
