"""The oracle world model: its latent is the task state, its rollout the simulator, its cost the real cost."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from dalewm.data.normalization import NormStats
from dalewm.envs import make, rollout_batch
from dalewm.observations import Observations
from dalewm.planning.cem import CEMConfig
from dalewm.planning.oracle import OracleWorldModel
from dalewm.planning.planner import plan_requests
from dalewm.planning.protocol import latent_goal_cost
from dalewm.planning.requests import PlanRequest

NORM = NormStats(action_mean=np.array([0.1, -0.2]), action_std=np.array([0.5, 0.4]),
                 task_state_mean=np.zeros(2), task_state_std=np.ones(2))


@pytest.fixture
def oracle():
    return OracleWorldModel("tworoom", 32, NORM)


def obs_of(task, states: np.ndarray) -> Observations:
    return Observations(np.stack([task.render_state(s) for s in states]), states)


def test_latent_is_the_task_state_not_the_pixels(oracle):
    states = np.array([[40.0, 50.0], [180.0, 100.0]])
    obs = obs_of(oracle.task, states)
    blank = Observations(np.zeros_like(obs.pixels), states)
    assert torch.equal(oracle.encode(obs), torch.from_numpy(states))
    assert torch.equal(oracle.encode(blank), oracle.encode(obs))
    assert oracle.latent_dim == 2 and oracle.block_dim == 10


def test_rollout_is_the_simulator_on_the_decoded_actions(oracle):
    rng = np.random.default_rng(0)
    states = np.array([[40.0, 50.0], [150.0, 170.0]])
    blocks = rng.normal(size=(2, 3, 4, 10)).astype(np.float32)
    pred = oracle.rollout(oracle.context(obs_of(oracle.task, states)), torch.from_numpy(blocks))
    assert pred.shape == (2, 3, 4, 2) and pred.dtype == torch.float64
    task = make("tworoom", resolution=32)
    for r in range(2):
        for s in range(3):
            raw = np.clip(blocks[r, s].astype(np.float64).reshape(20, 2) * NORM.action_std + NORM.action_mean, -1, 1)
            traj = rollout_batch(task, states[r:r + 1], raw[None])[0]
            assert np.array_equal(pred[r, s].numpy(), traj[4::5])


def test_latent_cost_is_the_squared_real_cost(oracle):
    rng = np.random.default_rng(1)
    start = np.array([[60.0, 60.0]])
    goal = np.array([[80.0, 40.0]])
    blocks = torch.from_numpy(rng.normal(size=(1, 16, 2, 10)).astype(np.float32))
    pred = oracle.rollout(oracle.context(obs_of(oracle.task, start)), blocks)
    latent = latent_goal_cost(pred, oracle.encode(obs_of(oracle.task, goal))).numpy()[0]
    real = np.array([oracle.task.task_cost(p, goal[0]) for p in pred[0, :, -1].numpy()])
    np.testing.assert_allclose(latent, real ** 2, rtol=1e-12)
    assert np.array_equal(np.argsort(latent, kind="stable"), np.argsort(real ** 2, kind="stable"))


def test_oracle_plans_are_bit_identical_whatever_the_batch(oracle):
    task = oracle.task
    starts = np.array([[40.0, 40.0], [60.0, 180.0], [170.0, 60.0]])
    goals = starts + np.array([[30.0, 20.0], [25.0, -30.0], [-20.0, 35.0]])
    cfg = CEMConfig(samples=32, iterations=4, elites=5, horizon=2, receding_horizon=2)
    reqs = [PlanRequest(obs_of(task, starts[i:i + 1]), obs_of(task, goals[i:i + 1]), seed=7 + i, solver=cfg,
                        snapshot_iters=(1,), normalizer=oracle.normalizer) for i in range(3)]
    batch = plan_requests(oracle, reqs, requests_per_call=None)  # even with one call for all requests
    for i in range(3):
        alone = plan_requests(OracleWorldModel("tworoom", 32, NORM), [reqs[i]])[0]
        assert np.array_equal(alone.plan, batch[i].plan)
        assert np.array_equal(alone.elite_costs, batch[i].elite_costs)
        assert np.array_equal(alone.snapshots[1][1], batch[i].snapshots[1][1])
    # the elite latents are where the elites really end
    r = batch[0]
    np.testing.assert_allclose(((r.elite_latents - goals[0]) ** 2).sum(-1), r.elite_costs, rtol=1e-12)


def test_oracle_refuses_mismatched_inputs(oracle):
    with pytest.raises(ValueError, match="columns"):
        oracle.encode(Observations(np.zeros((1, 32, 32, 3), np.uint8), np.zeros((1, 3))))
    with pytest.raises(ValueError, match="actions"):
        oracle.rollout(torch.zeros(1, 2, dtype=torch.float64), torch.zeros(1, 2, 2, 4))
    bad = NormStats(np.zeros(3), np.ones(3), np.zeros(2), np.ones(2))
    with pytest.raises(ValueError, match="action statistics"):
        OracleWorldModel("tworoom", 32, bad)


def _pusht_population(oracle, seed: int, n: int = 256):
    """A PushT start with the agent beside the block, a goal state from elsewhere, and ``n`` random
    candidates: (start, goal, predicted latents, final simulator states)."""
    from dalewm.envs.pusht import pose_latent  # noqa: F401  (the latent under test)

    task = oracle.task
    rng = np.random.default_rng(seed)
    start = task.reset(seed)
    start[:2] = start[2:4] + 45.0 * np.array([math.cos(start[4] + 1.0), math.sin(start[4] + 1.0)])
    start[5:] = rng.normal(0.0, 50.0, 2)
    goal = task.reset(seed + 100)
    goal[5:] = rng.normal(0.0, 50.0, 2)
    blocks = rng.normal(size=(1, n, 3, oracle.block_dim)).astype(np.float32)
    pred = oracle.rollout(oracle.context(obs_of(task, start[None])), torch.from_numpy(blocks))
    raw = np.clip(blocks[0].astype(np.float64).reshape(n, -1, 2) * NORM.action_std + NORM.action_mean, -1, 1)
    finals = rollout_batch(task, np.repeat(start[None], n, axis=0), raw)[:, -1]
    return start, goal, pred, finals


def test_pusht_oracle_ranks_candidates_exactly_as_the_pose_cost():
    from scipy.stats import spearmanr

    oracle = OracleWorldModel("pusht", 32, NORM)
    assert oracle.cost == "pose" and oracle.latent_dim == 6
    start, goal, pred, finals = _pusht_population(oracle, seed=2)
    latent = latent_goal_cost(pred, oracle.encode(obs_of(oracle.task, goal[None])), oracle).numpy()[0]
    pose = oracle.task.pose_cost_batch(finals, np.repeat(goal[None], len(finals), axis=0))
    np.testing.assert_allclose(latent, pose ** 2, rtol=1e-9)
    assert spearmanr(latent, pose).statistic == pytest.approx(1.0, abs=1e-12)
    moved = np.abs(finals[:, 4] - start[4]) > 1e-3  # the population turns the block: the angle is ranked too
    assert moved.mean() > 0.25 and np.ptp(finals[:, 4]) > 0.1
    paper = np.array([oracle.task.task_cost(f, goal) for f in finals])
    assert spearmanr(latent, paper).statistic < 0.999  # it is not the paper's ranking


def test_pusht_oracle_with_the_paper_cost_is_the_squared_seven_d_l2():
    oracle = OracleWorldModel("pusht", 32, NORM, cost="paper")
    assert oracle.latent_cost is None and oracle.latent_dim == 7
    start, goal, pred, finals = _pusht_population(oracle, seed=3, n=64)
    np.testing.assert_array_equal(pred[0, :, -1].numpy(), finals)
    latent = latent_goal_cost(pred, oracle.encode(obs_of(oracle.task, goal[None])), oracle).numpy()[0]
    np.testing.assert_allclose(latent, ((finals - goal) ** 2).sum(1), rtol=1e-12)
    with pytest.raises(ValueError, match="unknown real cost"):
        OracleWorldModel("tworoom", 32, NORM, cost="pose")
