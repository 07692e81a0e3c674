"""plan_requests with a learned model: batch invariance, elite latents, snapshots per request."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dalewm.data.normalization import ActionNormalizer
from dalewm.observations import Observations
from dalewm.planning.cem import CEMConfig
from dalewm.planning.gradient import GradientConfig
from dalewm.planning.icem import ICEMConfig
from dalewm.planning.mppi import MPPIConfig
from dalewm.planning.planner import LocalPlanner, plan_mixed, plan_requests
from dalewm.planning.requests import PlanRequest

CFG = CEMConfig(samples=24, iterations=4, elites=4, horizon=3, receding_horizon=2)
# z-scores beyond about +-1.2 decode outside the box [-1, 1]: many N(0, I) candidates need projecting
NORMALIZER = ActionNormalizer(np.array([0.1, -0.2]), np.array([0.7, 0.8]), -np.ones(2), np.ones(2))



def random_obs(rng: np.random.Generator, n: int, res: int = 32) -> Observations:
    return Observations(rng.integers(0, 256, size=(n, res, res, 3), dtype=np.uint8), rng.normal(size=(n, 3)))


def requests(n: int, cfg: CEMConfig = CFG, snapshot_iters=(), seed0: int = 10) -> list[PlanRequest]:
    rng = np.random.default_rng(0)
    starts, goals = random_obs(rng, n), random_obs(rng, n)
    return [PlanRequest(start=starts.take([i]), goal=goals.take([i]), seed=seed0 + i, solver=cfg,
                        snapshot_iters=snapshot_iters, normalizer=NORMALIZER) for i in range(n)]


@pytest.fixture(scope="module")
def model(perturbed_tiny_model):
    return perturbed_tiny_model()


def test_plans_are_bit_identical_whatever_the_batch(model):
    reqs = requests(4, snapshot_iters=(0, 2))
    batch = plan_requests(model, reqs, requests_per_call=1)
    spread = batch[0].snapshots[0][1]
    assert spread.max() > spread.min() * 1.01, "the model's costs must vary across candidates for this test"
    for i in (0, 3):
        alone = plan_requests(model, [reqs[i]], requests_per_call=1)[0]
        assert np.array_equal(alone.plan, batch[i].plan)
        assert np.array_equal(alone.elites, batch[i].elites)
        assert np.array_equal(alone.elite_costs, batch[i].elite_costs)
        for it in (0, 2):
            assert np.array_equal(alone.snapshots[it][0], batch[i].snapshots[it][0])
            assert np.array_equal(alone.snapshots[it][1], batch[i].snapshots[it][1])
    # the other half of the batch, in another order, with another companion
    pair = plan_requests(model, [reqs[2], reqs[1]], requests_per_call=1)
    assert np.array_equal(pair[1].plan, batch[1].plan) and np.array_equal(pair[0].plan, batch[2].plan)


def test_one_call_for_all_requests_agrees_to_float_precision(model):
    reqs = requests(3, snapshot_iters=(0,))
    one_call = plan_requests(model, reqs, requests_per_call=None)
    per_request = plan_requests(model, reqs, requests_per_call=1)
    for a, b in zip(one_call, per_request):
        assert np.array_equal(a.snapshots[0][0], b.snapshots[0][0])  # same candidates: same seeds
        np.testing.assert_allclose(a.snapshots[0][1], b.snapshots[0][1], rtol=1e-4)


def test_elite_latents_are_the_predictions_behind_the_elite_costs(model):
    reqs = requests(2)
    res = plan_requests(model, reqs)
    for req, r in zip(reqs, res):
        assert r.plan.shape == (3, 10) and r.elites.shape == (4, 3, 10) and r.elite_latents.shape == (4, 32)
        goal = model.encode(req.goal).double().numpy()
        np.testing.assert_allclose(((r.elite_latents - goal) ** 2).sum(-1), r.elite_costs, rtol=1e-4)
        assert np.all(np.diff(r.elite_costs) >= 0)
        # the plan is the (projected) mean the elites were refit to
        np.testing.assert_allclose(r.plan, r.elites.mean(0), rtol=1e-5, atol=1e-6)


def test_each_request_gets_only_its_own_snapshots(model):
    a, b = requests(2)
    a = PlanRequest(a.start, a.goal, a.seed, CFG, snapshot_iters=(0,), normalizer=NORMALIZER)
    b = PlanRequest(b.start, b.goal, b.seed, CFG, snapshot_iters=(1, 3), normalizer=NORMALIZER)
    ra, rb = plan_requests(model, [a, b])
    assert sorted(ra.snapshots) == [0] and sorted(rb.snapshots) == [1, 3]
    cands, costs = rb.snapshots[3]
    assert cands.shape == (24, 3, 10) and costs.shape == (24,)
    # the returned elites are the cheapest candidates of the last iteration's population
    np.testing.assert_array_equal(rb.elites, cands[np.argsort(costs, kind="stable")[:4]])


def test_mixed_configurations_are_planned_separately(model):
    other = CEMConfig(samples=16, iterations=2, elites=3, horizon=2, receding_horizon=1)
    reqs = requests(2) + requests(1, cfg=other, seed0=50)
    with pytest.raises(ValueError, match="share one solver configuration"):
        plan_requests(model, reqs)
    planner = LocalPlanner(model)
    res = planner(reqs)
    assert [r.plan.shape for r in res] == [(3, 10), (3, 10), (2, 10)]
    assert np.array_equal(res[2].plan, plan_requests(model, reqs[2:])[0].plan)
    assert planner.batch_sizes == [3]
    assert plan_mixed(model, []) == []


@pytest.mark.parametrize("solver", [
    ICEMConfig(samples=24, iterations=3, elites=4, horizon=3, receding_horizon=2),
    MPPIConfig(samples=24, iterations=3, elites=4, horizon=3, receding_horizon=2, temperature=0.5),
    GradientConfig(restarts=4, steps=3, horizon=3, receding_horizon=2),
], ids=lambda c: c.kind)
def test_every_solver_plans_a_learned_model_bit_identically_whatever_the_batch(model, solver):
    """iCEM, MPPI and the gradient solver (through the model's autograd) behind the same planner: a
    request's plan, elites and snapshots do not depend on its batch; every scored candidate is executable;
    elites come cheapest first."""
    reqs = requests(3, cfg=solver, snapshot_iters=(0, 2))
    batch = plan_requests(model, reqs, requests_per_call=1)
    alone = plan_requests(model, [reqs[2]], requests_per_call=1)[0]
    assert np.array_equal(alone.plan, batch[2].plan) and np.array_equal(alone.elite_costs, batch[2].elite_costs)
    assert np.array_equal(alone.snapshots[2][0], batch[2].snapshots[2][0])
    raw = NORMALIZER.to_raw(batch[0].snapshots[2][0].astype(np.float64))
    assert raw.min() >= -1 - 1e-5 and raw.max() <= 1 + 1e-5  # projected onto the action box before scoring
    assert np.all(np.isfinite(batch[0].elite_costs)) and np.all(np.diff(batch[0].elite_costs) >= 0)


def test_a_warm_start_moves_the_proposal(model):
    """``init_mean`` is where the proposal starts: one CEM round from a far start plans near it."""
    one_round = CEMConfig(samples=8, iterations=1, elites=2, horizon=3, receding_horizon=2, var_scale=1e-3)
    far = np.full((3, NORMALIZER.block_dim), 0.8, dtype=np.float32)
    (req,) = requests(1, cfg=one_round)
    cold = plan_requests(model, [req], requests_per_call=1)[0]
    warm = plan_requests(model, [replace(req, init_mean=far)], requests_per_call=1)[0]
    assert np.abs(cold.plan).max() < 0.05 and np.abs(warm.plan - far).max() < 0.05
