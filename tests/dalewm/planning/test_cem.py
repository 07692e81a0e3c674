"""The batched CEM solver on known costs: optimum, per-request seeding, batch invariance, snapshots, and bit
equality with a plain reference CEM (the solver runs on the sampling kit it shares with iCEM and MPPI)."""

from __future__ import annotations

import pytest
import torch

from dalewm.planning.cem import CEMConfig, cem


def quadratic(targets: torch.Tensor):
    """cost = squared distance of each candidate (R, S, H, A) to its request's target (R, H, A)."""
    return lambda c: ((c - targets[:, None]) ** 2).sum((-1, -2))


def test_paper_sizes_find_the_optimum_of_a_quadratic():
    targets = torch.randn(3, 5, 10, generator=torch.Generator().manual_seed(0)) * 0.7
    out = cem(quadratic(targets), [11, 12, 13], 10, CEMConfig())
    assert out.plan.shape == (3, 5, 10)
    assert out.elites.shape == (3, 30, 5, 10) and out.elite_costs.shape == (3, 30)
    assert (out.plan - targets).abs().max() < 0.05
    # the elites come cheapest first and their costs are the cost of the elites
    assert torch.all(out.elite_costs[:, 1:] >= out.elite_costs[:, :-1])
    assert torch.allclose(out.elite_costs, quadratic(targets)(out.elites))


def test_small_config_converges_to_an_offset_optimum():
    targets = torch.full((1, 2, 2), 1.5)
    out = cem(quadratic(targets), [0], 2, CEMConfig(samples=100, iterations=25, elites=10, horizon=2,
                                                      receding_horizon=2))
    assert (out.plan - targets).abs().max() < 1e-3


def test_a_request_plan_does_not_depend_on_its_batch():
    cfg = CEMConfig(samples=40, iterations=6, elites=6, horizon=3, receding_horizon=3)
    targets = torch.randn(4, 3, 4, generator=torch.Generator().manual_seed(1))
    batch = cem(quadratic(targets), [5, 6, 7, 8], 4, cfg, snapshot_iters=(0, 3))
    for r, seed in enumerate([5, 6, 7, 8]):
        alone = cem(quadratic(targets[r:r + 1]), [seed], 4, cfg, snapshot_iters=(0, 3))
        assert torch.equal(alone.plan[0], batch.plan[r])
        assert torch.equal(alone.elites[0], batch.elites[r])
        assert torch.equal(alone.snapshots[3][0][0], batch.snapshots[3][0][r])
    # and a different seed gives a different plan
    other = cem(quadratic(targets[:1]), [99], 4, cfg)
    assert not torch.equal(other.plan[0], batch.plan[0])


def test_snapshots_hold_the_population_of_the_asked_iterations():
    cfg = CEMConfig(samples=32, iterations=5, elites=4, horizon=2, receding_horizon=1, var_scale=0.5)
    targets = torch.zeros(2, 2, 3)
    seen = []

    def cost(c):
        seen.append(c.clone())
        return quadratic(targets)(c)

    out = cem(cost, [3, 4], 3, cfg, snapshot_iters=(0, 2, 4))
    assert sorted(out.snapshots) == [0, 2, 4]
    for it, (cands, costs) in out.snapshots.items():
        assert cands.shape == (2, 32, 2, 3) and costs.shape == (2, 32)
        assert torch.equal(cands, seen[it])
        assert torch.equal(costs, quadratic(targets)(seen[it]))
    # iteration 0: the mean (zeros) first, then var_scale times the request's own normal draws
    cands0 = out.snapshots[0][0]
    assert torch.equal(cands0[:, 0], torch.zeros(2, 2, 3))
    expected = 0.5 * torch.randn((32, 2, 3), generator=torch.Generator().manual_seed(4))
    assert torch.allclose(cands0[1, 1:], expected[1:])
    # the final elites are the cheapest candidates of the last population
    last_cands, last_costs = out.snapshots[4]
    best = torch.sort(last_costs, dim=1, stable=True).indices[:, :4]
    assert torch.equal(out.elites, torch.take_along_dim(last_cands, best[:, :, None, None], dim=1))


def test_ties_go_to_the_lower_index_and_nan_ranks_last():
    cfg = CEMConfig(samples=10, iterations=1, elites=3, horizon=1, receding_horizon=1, keep_mean=False)
    flat = torch.tensor([[5.0, 1.0, float("nan"), 1.0, 0.5, 1.0, 7.0, 8.0, 9.0, 1.0]])
    out = cem(lambda c: flat.clone(), [0], 2, cfg, snapshot_iters=(0,))
    cands = out.snapshots[0][0][0]
    assert torch.equal(out.elites[0], cands[[4, 1, 3]])
    assert out.elite_costs[0].tolist() == [0.5, 1.0, 1.0]
    everything_nan = cem(lambda c: torch.full((1, 10), float("nan")), [0], 2, cfg)
    assert torch.isinf(everything_nan.elite_costs).all()


@pytest.mark.parametrize("kwargs", [dict(samples=0), dict(elites=1), dict(samples=10, elites=11),
                                    dict(horizon=2, receding_horizon=3), dict(var_scale=0.0),
                                    dict(iterations=2.5)])
def test_bad_configurations_are_refused(kwargs):
    with pytest.raises(ValueError):
        CEMConfig(**kwargs)


def test_bad_calls_are_refused():
    cfg = CEMConfig(samples=8, iterations=2, elites=2, horizon=1, receding_horizon=1)
    with pytest.raises(ValueError, match="snapshot"):
        cem(lambda c: c.sum((-1, -2)), [0], 2, cfg, snapshot_iters=(2,))
    with pytest.raises(ValueError, match="shape"):
        cem(lambda c: c.sum(-1), [0], 2, cfg)
    with pytest.raises(ValueError, match="at least one"):
        cem(lambda c: c.sum((-1, -2)), [], 2, cfg)


def reference_cem(cost, seeds, block_dim, cfg, snapshot_iters=(), project=None, init_mean=None, goal_block=None):
    """The paper's CEM written out plainly, one request's generator each: (plan, elites, elite costs, snapshots)."""
    r, s, e, h = len(seeds), cfg.samples, cfg.elites, cfg.horizon
    generators = [torch.Generator().manual_seed(seed) for seed in seeds]
    goal = None if goal_block is None else goal_block[:, None, :].expand(-1, h, -1).contiguous()
    if init_mean is not None:
        mean = init_mean.clone()
    else:
        mean = goal.clone() if goal is not None else torch.zeros(r, h, block_dim)
    std = torch.full((r, h, block_dim), float(cfg.var_scale))
    snapshots = {}
    for it in range(cfg.iterations):
        eps = torch.stack([torch.randn((s, h, block_dim), generator=g, dtype=torch.float32) for g in generators])
        candidates = mean[:, None] + std[:, None] * eps
        if cfg.keep_mean:
            candidates[:, 0] = mean
        if goal is not None:
            candidates[:, -1] = goal
        if project is not None:
            candidates = project(candidates)
        costs = torch.nan_to_num(cost(candidates), nan=float("inf"))
        if it in snapshot_iters:
            snapshots[it] = (candidates.clone(), costs.clone())
        order = torch.sort(costs, dim=1, stable=True).indices[:, :e]
        elites = torch.take_along_dim(candidates, order[:, :, None, None], dim=1)
        elite_costs = torch.take_along_dim(costs, order, dim=1)
        mean, std = elites.mean(dim=1), elites.std(dim=1)
    if project is not None:
        mean = project(mean[:, None])[:, 0]
    return mean, elites, elite_costs, snapshots


def _half_nan(targets):
    """The quadratic, NaN wherever a candidate's first entry exceeds 0.5 (so NaN costs reach the elite cut)."""
    return lambda c: torch.where(c[..., 0, 0] > 0.5, torch.nan, quadratic(targets)(c))


@pytest.mark.parametrize("case", ["plain", "nan", "projected", "warm", "goal", "no_mean"])
def test_plans_are_bit_identical_to_a_plain_reference_cem(case):
    cfg = CEMConfig(samples=30, iterations=5, elites=5, horizon=4, receding_horizon=4,
                    keep_mean=case != "no_mean", goal_start=case == "goal", var_scale=0.8)
    gen = torch.Generator().manual_seed(2)
    targets = torch.randn(3, 4, 6, generator=gen)
    kwargs = {"project": (lambda c: c.clamp(-0.7, 0.7)) if case in ("projected", "goal") else None,
              "init_mean": torch.randn(3, 4, 6, generator=gen) if case == "warm" else None,
              "goal_block": torch.linspace(-0.6, 0.6, 18).reshape(3, 6) if case == "goal" else None}
    cost = _half_nan(targets) if case == "nan" else quadratic(targets)
    out = cem(cost, [4, 5, 6], 6, cfg, snapshot_iters=(0, 2, 4), **kwargs)
    plan, elites, elite_costs, snapshots = reference_cem(cost, [4, 5, 6], 6, cfg, (0, 2, 4), **kwargs)
    assert torch.equal(out.plan, plan) and torch.equal(out.elites, elites)
    assert torch.equal(out.elite_costs, elite_costs)
    assert sorted(out.snapshots) == sorted(snapshots)
    for it, (cands, costs) in snapshots.items():
        assert torch.equal(out.snapshots[it][0], cands) and torch.equal(out.snapshots[it][1], costs)
    if case == "nan":  # the NaN candidates did reach the population, and never the elites
        assert torch.isinf(out.snapshots[0][1]).any() and torch.isfinite(out.elite_costs).all()
