"""The iCEM, MPPI and gradient solvers on known costs: optimum, batch invariance, seeds, projection, warm start."""

from __future__ import annotations

import pytest
import torch

from dalewm.planning.gradient import GradientConfig, gradient
from dalewm.planning.icem import ICEMConfig, gaussian_noise, icem
from dalewm.planning.mppi import MPPIConfig, mppi

H, D = 4, 2
SOLVERS = {
    "icem": (icem, ICEMConfig(samples=200, iterations=15, elites=10, horizon=H, receding_horizon=H)),
    "mppi": (mppi, MPPIConfig(samples=100, iterations=15, elites=10, temperature=0.1, noise_sigma=0.3, horizon=H,
                              receding_horizon=H)),
    "gradient": (gradient, GradientConfig(restarts=6, steps=60, lr=0.05, horizon=H, receding_horizon=H)),
}
ROUNDS = {"icem": 15, "mppi": 15, "gradient": 60}


def quadratic(targets: torch.Tensor):
    """cost = squared distance of each candidate (R, S, H, D) to its request's target (R, H, D); row-wise."""
    return lambda c: ((c - targets[:, None]) ** 2).sum((-1, -2))


def targets_for(r: int, seed: int = 0) -> torch.Tensor:
    return torch.randn(r, H, D, generator=torch.Generator().manual_seed(seed)) * 0.5


@pytest.mark.parametrize("name", SOLVERS)
def test_reaches_the_optimum_of_a_quadratic(name):
    solve, cfg = SOLVERS[name]
    targets = targets_for(2)
    out = solve(quadratic(targets), [1, 2], D, cfg)
    assert out.plan.shape == (2, H, D)
    random_cost = quadratic(targets)(torch.randn(2, 100, H, D, generator=torch.Generator().manual_seed(9)))
    plan_cost = quadratic(targets)(out.plan[:, None])[:, 0]
    assert torch.all(plan_cost < 0.01 * random_cost.median(dim=1).values)
    assert (out.plan - targets).abs().max() < 0.15
    # elites cheapest first, with their own costs
    assert torch.all(out.elite_costs[:, 1:] >= out.elite_costs[:, :-1])
    assert torch.allclose(out.elite_costs, quadratic(targets)(out.elites))


@pytest.mark.parametrize("name", SOLVERS)
def test_a_request_does_not_depend_on_its_batch_and_seeds_reproduce(name):
    solve, cfg = SOLVERS[name]
    targets = targets_for(3, seed=1)
    snaps = (0, ROUNDS[name] - 1)
    batch = solve(quadratic(targets), [5, 6, 7], D, cfg, snapshot_iters=snaps)
    for r, seed in enumerate([5, 6, 7]):
        alone = solve(quadratic(targets[r:r + 1]), [seed], D, cfg, snapshot_iters=snaps)
        assert torch.equal(alone.plan[0], batch.plan[r])
        assert torch.equal(alone.elites[0], batch.elites[r])
        assert torch.equal(alone.elite_costs[0], batch.elite_costs[r])
        for it in snaps:
            assert torch.equal(alone.snapshots[it][0][0], batch.snapshots[it][0][r])
            assert torch.equal(alone.snapshots[it][1][0], batch.snapshots[it][1][r])
    again = solve(quadratic(targets), [5, 6, 7], D, cfg)
    assert torch.equal(again.plan, batch.plan) and torch.equal(again.elites, batch.elites)
    other = solve(quadratic(targets[:1]), [99], D, cfg, snapshot_iters=(0,))
    assert not torch.equal(other.snapshots[0][0][0], batch.snapshots[0][0][0])


@pytest.mark.parametrize("name", SOLVERS)
def test_every_scored_candidate_and_the_plan_are_projected(name):
    solve, cfg = SOLVERS[name]
    targets = torch.full((2, H, D), 2.0)                         # optimum outside the box [-0.5, 0.5]
    seen = []

    def cost(c):
        seen.append(c.detach().clone())
        return quadratic(targets)(c)

    out = solve(cost, [0, 1], D, cfg, project=lambda c: c.clamp(-0.5, 0.5))
    assert seen and all(c.abs().max() <= 0.5 for c in seen)
    assert out.plan.abs().max() <= 0.5 and out.elites.abs().max() <= 0.5
    assert torch.allclose(out.plan, torch.full_like(out.plan, 0.5), atol=0.1)   # the optimum in the box


@pytest.mark.parametrize("name", SOLVERS)
def test_one_round_stays_near_the_warm_start(name):
    solve, cfg = SOLVERS[name]
    rounds = {"steps": 1} if name == "gradient" else {"iterations": 1}
    spread = {"noise_sigma": 0.3} if name == "mppi" else {"var_scale": 0.3}
    one = cfg.model_copy(update={**rounds, **spread})
    init = torch.full((2, H, D), 3.0)
    out = solve(quadratic(torch.zeros(2, H, D)), [0, 1], D, one, init_mean=init, snapshot_iters=(0,))
    cands = out.snapshots[0][0]
    assert torch.equal(cands[:, 0], init)                       # the first candidate is the initial mean
    assert (cands.mean(dim=(1, 2, 3)) - 3.0).abs().max() < 0.2
    assert (out.plan - init).abs().max() < 1.0                  # one round cannot go far towards the optimum 0


def test_snapshot_shapes():
    targets = torch.zeros(2, H, D)
    cfg = SOLVERS["icem"][1]
    out = icem(quadratic(targets), [0, 1], D, cfg, snapshot_iters=range(cfg.iterations))
    sizes = [cfg.population(i) for i in range(cfg.iterations)]
    assert sizes[0] == 200 + 3 and sizes[-1] == 20 + 3 and sizes == sorted(sizes, reverse=True)
    assert sum(sizes) == cfg.candidates_per_plan
    for it, (cands, costs) in out.snapshots.items():
        assert cands.shape == (2, sizes[it], H, D) and costs.shape == (2, sizes[it])
        assert torch.equal(costs, quadratic(targets)(cands))
    cfg = SOLVERS["mppi"][1]
    out = mppi(quadratic(targets), [0, 1], D, cfg, snapshot_iters=(0, 14))
    assert sorted(out.snapshots) == [0, 14]
    assert out.snapshots[14][0].shape == (2, 100, H, D) and out.snapshots[14][1].shape == (2, 100)
    assert out.elites.shape == (2, 10, H, D) and cfg.candidates_per_plan == 1500
    cfg = SOLVERS["gradient"][1]
    out = gradient(quadratic(targets), [0, 1], D, cfg, snapshot_iters=(0, 59))
    assert out.snapshots[0][0].shape == (2, 6, H, D) and out.snapshots[59][1].shape == (2, 6)
    assert out.elites.shape == (2, 6, H, D) and cfg.candidates_per_plan == 360
    # the last round's candidates are the final restarts, and the plan is the cheapest of them
    assert torch.equal(out.plan, out.snapshots[59][0][torch.arange(2), out.snapshots[59][1].argmin(dim=1)])
    with pytest.raises(ValueError, match="snapshot"):
        gradient(quadratic(targets), [0, 1], D, cfg, snapshot_iters=(60,))


def test_icem_carries_init_elites_into_its_first_population():
    cfg = ICEMConfig(samples=20, iterations=2, elites=10, keep_elites_fraction=0.3, horizon=H, receding_horizon=H)
    assert cfg.kept_elites == 3
    carried = torch.full((1, 5, H, D), 0.25)
    out = icem(quadratic(torch.zeros(1, H, D)), [0], D, cfg, init_elites=carried, snapshot_iters=(0, 1))
    first = out.snapshots[0][0]
    assert first.shape[1] == cfg.population(0) == 23
    assert torch.equal(first[0, -3:], carried[0, :3])
    # the next population ends with the kept elites of iteration 0
    kept = torch.sort(out.snapshots[0][1], dim=1, stable=True).indices[0, :3]
    assert torch.equal(out.snapshots[1][0][0, -3:], first[0, kept])


def test_icem_noise_colour():
    g = torch.Generator().manual_seed(0)
    white = gaussian_noise([g], 4000, 16, 3, torch.device("cpu"), beta=0.0)[0]
    red = gaussian_noise([g], 4000, 16, 3, torch.device("cpu"), beta=2.0)[0]

    def lag1(x):
        return float((x[:, 1:] * x[:, :-1]).mean() / (x * x).mean())

    assert abs(lag1(white)) < 0.03
    assert lag1(red) > 0.6
    assert abs(float(red.var()) - 1.0) < 0.05                      # still unit variance per entry
    # horizon 1 is white whatever beta
    one = gaussian_noise([torch.Generator().manual_seed(3)], 5, 1, 2, torch.device("cpu"), beta=2.0)
    assert torch.equal(one[0], torch.randn((5, 1, 2), generator=torch.Generator().manual_seed(3)))


def test_mppi_ignores_infinite_and_nan_costs():
    cfg = MPPIConfig(samples=10, iterations=1, elites=3, horizon=1, receding_horizon=1, keep_mean=False)
    flat = torch.tensor([[float("inf"), 1.0, float("nan"), 1.0] + [float("inf")] * 6])
    out = mppi(lambda c: flat.clone(), [0], 2, cfg, snapshot_iters=(0,))
    cands = out.snapshots[0][0][0]
    assert torch.allclose(out.plan[0], (cands[1] + cands[3]) / 2)
    assert torch.equal(out.elites[0, :2], cands[[1, 3]])
    nothing = mppi(lambda c: torch.full((1, 10), float("inf")), [0], 2, cfg, init_mean=torch.ones(1, 1, 2))
    assert torch.equal(nothing.plan, torch.ones(1, 1, 2))


def test_gradient_refuses_a_non_differentiable_cost():
    cfg = GradientConfig(restarts=2, steps=2, horizon=1, receding_horizon=1)
    with pytest.raises(TypeError, match="differentiable cost"):
        gradient(lambda c: c.detach().sum((-1, -2)), [0], 2, cfg)
    with pytest.raises(ValueError, match="shape"):
        gradient(lambda c: c.sum(-1), [0], 2, cfg)


@pytest.mark.parametrize("config, kwargs, field", [
    (MPPIConfig, dict(temperature=0.0), "MPPIConfig.temperature"),
    (MPPIConfig, dict(noise_sigma=-1.0), "MPPIConfig.noise_sigma"),
    (MPPIConfig, dict(samples=10, elites=11), "MPPIConfig.elites"),
    (GradientConfig, dict(lr=-0.1), "GradientConfig.lr"),
    (GradientConfig, dict(lr=0.0), "GradientConfig.lr"),
    (GradientConfig, dict(restarts=0), "GradientConfig.restarts"),
    (GradientConfig, dict(horizon=2, receding_horizon=3), "GradientConfig.receding_horizon"),
    (ICEMConfig, dict(noise_beta=5.0), "ICEMConfig.noise_beta"),
    (ICEMConfig, dict(population_decay=0.9), "ICEMConfig.population_decay"),
    (ICEMConfig, dict(momentum=1.0), "ICEMConfig.momentum"),
    (ICEMConfig, dict(keep_elites_fraction=1.5), "ICEMConfig.keep_elites_fraction"),
    (ICEMConfig, dict(samples=50, elites=30), "ICEMConfig.samples"),
    (ICEMConfig, dict(elites=1), "ICEMConfig.elites"),
    (ICEMConfig, dict(var_scale=0.0), "ICEMConfig.var_scale"),
])
def test_bad_configurations_name_the_field(config, kwargs, field):
    with pytest.raises(ValueError, match=field):
        config(**kwargs)


def test_defaults_and_budgets():
    icem_cfg, mppi_cfg, grad_cfg = ICEMConfig(), MPPIConfig(), GradientConfig()
    assert (icem_cfg.kind, mppi_cfg.kind, grad_cfg.kind) == ("icem", "mppi", "gradient")
    assert icem_cfg.population(0) == 300 + 9 and icem_cfg.population(29) == 60 + 9
    assert mppi_cfg.candidates_per_plan == 9000 and grad_cfg.candidates_per_plan == 480
    for name in SOLVERS:
        with pytest.raises(ValueError, match="at least one"):
            SOLVERS[name][0](quadratic(torch.zeros(0, H, D)), [], D, SOLVERS[name][1])
