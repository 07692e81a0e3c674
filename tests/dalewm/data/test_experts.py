"""Policy registry, random policy, and the PushT and TwoRoom experts actually solving their tasks."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from dalewm.data.experts import EPISODE_LIMITS, POLICIES, episode_limit, make_policy
from dalewm.data.experts.pusht import EPISODE_LIMIT as PUSHT_LIMIT
from dalewm.data.experts.pusht import PushTExpert, pose_error
from dalewm.data.experts.random_policy import RandomPolicy
from dalewm.data.experts.tworoom import TwoRoomExpert
from dalewm.envs.pusht import PushT
from dalewm.envs.tworoom import WALL_X, TwoRoom, distance_to_wall


def test_registry_makes_known_policies():
    assert isinstance(make_policy("pusht", "expert", 3), PushTExpert)
    assert isinstance(make_policy("tworoom", "expert", 3), TwoRoomExpert)
    for task in ("pusht", "tworoom", "reacher", "cube"):
        p = make_policy(task, "random", 5)
        assert isinstance(p, RandomPolicy) and p.seed == 5
    assert make_policy("pusht", "expert", 3).seed == 3


def test_registry_refuses_unknown_names_listing_known_ones():
    with pytest.raises(ValueError, match="pusht/expert") as e:
        make_policy("pusht", "oracle", 0)
    assert "tworoom/random" in str(e.value)
    with pytest.raises(ValueError, match="unknown policy"):
        make_policy("atari", "random", 0)
    with pytest.raises(ValueError, match="known tasks"):
        episode_limit("atari")


def test_registry_is_a_plain_dict_that_extends():
    assert ("pusht", "expert") in POLICIES
    POLICIES[("tworoom", "test_only")] = "dalewm.data.experts.random_policy:RandomPolicy"
    try:
        assert isinstance(make_policy("tworoom", "test_only", 1), RandomPolicy)
    finally:
        del POLICIES[("tworoom", "test_only")]


def test_episode_limits():
    assert episode_limit("pusht") == PUSHT_LIMIT == 600
    assert set(EPISODE_LIMITS) == {"pusht", "tworoom", "reacher", "cube"}
    assert all(episode_limit(t) > 25 for t in EPISODE_LIMITS)  # evaluation goals are 24 rows ahead


def test_random_policy_uniform_in_any_action_box_and_seeded():
    task = SimpleNamespace(action_low=np.array([-1.0, -2.0, 0.0, -1.0, 5.0]),
                           action_high=np.array([1.0, 2.0, 0.5, -0.5, 6.0]))  # e.g. a 5-D cube-like box
    p = RandomPolicy(seed=1)
    p.reset(task, 7)
    acts = np.stack([p.act(task, None) for _ in range(2000)])
    assert acts.shape == (2000, 5)
    assert np.all(acts >= task.action_low) and np.all(acts <= task.action_high)
    mid = (task.action_low + task.action_high) / 2
    np.testing.assert_allclose(acts.mean(axis=0), mid, atol=0.05 * (task.action_high - task.action_low).max())
    q = RandomPolicy(seed=1)
    q.reset(task, 7)
    np.testing.assert_array_equal(np.stack([q.act(task, None) for _ in range(2000)]), acts)
    q.reset(task, 8)
    assert not np.array_equal(q.act(task, None), acts[0])


def _run_pusht(seed: int, expert: PushTExpert, limit: int = PUSHT_LIMIT):
    env = PushT(resolution=32)
    s = env.reset(seed)
    expert.reset(env, seed)
    start = s.copy()
    for t in range(limit):
        s = env.step(expert.act(env, s))
        if expert.done(env, s):
            break
    return start, s, t + 1


def test_pusht_expert_reaches_the_goal_pose_from_random_starts():
    """Collection settings (default noise), 6 random starts: the block ends at the goal pose."""
    wins, turned = 0, 0
    for seed in range(100, 106):
        start, end, steps = _run_pusht(seed, PushTExpert(seed=0))
        wins += PushT(resolution=32).block_at_goal(end)
        da = (start[4] - math.pi / 4 + math.pi) % (2 * math.pi) - math.pi
        turned += abs(da) > 1.0  # starts that needed a big rotation
        assert pose_error(end) < pose_error(start)
    assert wins >= 5
    assert turned >= 1  # the sample includes starts that need rotation, and those succeed too


def test_pusht_expert_is_deterministic_per_episode_seed():
    a = _run_pusht(3, PushTExpert(seed=4), limit=40)[1]
    b = _run_pusht(3, PushTExpert(seed=4), limit=40)[1]
    c = _run_pusht(3, PushTExpert(seed=5), limit=40)[1]
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() != c.tobytes()  # the noise stream depends on the policy seed


def test_pusht_expert_done_and_succeeded():
    env = PushT(resolution=32)
    expert = PushTExpert(seed=0)
    at_goal = np.array([100.0, 100.0, 256.0, 256.0, math.pi / 4, 0.0, 0.0])
    far = np.array([100.0, 100.0, 150.0, 350.0, 0.0, 0.0, 0.0])
    expert.reset(env, 0)
    assert expert.succeeded(env, at_goal) and expert.done(env, at_goal)
    assert not expert.succeeded(env, far) and not expert.done(env, far)


def test_tworoom_expert_goes_through_the_door_to_the_other_room():
    env = TwoRoom(resolution=32)
    expert = TwoRoomExpert(seed=0, other_room=1.0)
    for seed in range(8):
        s = env.reset(seed)
        expert.reset(env, seed)
        goal = expert.goal.copy()
        assert (s[0] < WALL_X) != (goal[0] < WALL_X)
        path = [s]
        for _ in range(100):
            s = env.step(expert.act(env, s))
            path.append(s)
            if expert.goals_reached:
                break
        assert expert.goals_reached == 1 and np.linalg.norm(path[-2] - goal) < expert.reach
        path = np.stack(path)
        assert np.all(distance_to_wall(path) >= 7.0)
        cross = np.nonzero((path[:-1, 0] < WALL_X) != (path[1:, 0] < WALL_X))[0]
        assert len(cross) >= 1 and np.all(np.abs(path[cross, 1] - 112.0) < 14.0)


def test_tworoom_expert_keeps_walking_and_is_noisy_and_seeded():
    env = TwoRoom(resolution=32)
    runs = []
    for seed in (0, 0, 1):
        expert = TwoRoomExpert(seed=seed)
        s = env.reset(11)
        expert.reset(env, 11)
        acts = []
        for _ in range(100):
            a = expert.act(env, s)
            acts.append(a)
            s = env.step(a)
        runs.append(np.stack(acts))
        assert expert.goals_reached >= 1
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])
    assert np.all(np.abs(runs[0]) <= 1.0) and runs[0].std() > 0.3


def test_pusht_expert_pace_slows_the_agent_and_still_reaches_the_goal():
    """A slower pace moves the agent less per step; the pushes stay purposeful (the block ends at the goal)."""
    env = PushT(resolution=32)
    speeds = {}
    for pace in (1.0, 0.5):
        expert = PushTExpert(seed=0, noise=0.0, pace=pace)
        s = env.reset(101)
        expert.reset(env, 101)
        path = [s]
        for _ in range(PUSHT_LIMIT):
            s = env.step(expert.act(env, s))
            path.append(s)
            if expert.done(env, s):
                break
        assert env.block_at_goal(s)
        path = np.stack(path)
        speeds[pace] = np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1).mean()
    assert speeds[0.5] < 0.75 * speeds[1.0]
    with pytest.raises(ValueError, match="pace"):
        PushTExpert(pace=0.0)
