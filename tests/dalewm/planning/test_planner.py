"""plan_requests with a learned model: batch invariance, elite latents, snapshots per request."""

from __future__ import annotations

import numpy as np
import pytest

from dalewm.data.normalization import ActionNormalizer
from dalewm.observations import Observations
from dalewm.planning.cem import CEMConfig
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
    return [PlanRequest(start=starts.take([i]), goal=goals.take([i]), seed=seed0 + i, cem=cfg,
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
    with pytest.raises(ValueError, match="share one CEM configuration"):
        plan_requests(model, reqs)
    planner = LocalPlanner(model)
    res = planner(reqs)
    assert [r.plan.shape for r in res] == [(3, 10), (3, 10), (2, 10)]
    assert np.array_equal(res[2].plan, plan_requests(model, reqs[2:])[0].plan)
    assert planner.batch_sizes == [3]
    assert plan_mixed(model, []) == []
