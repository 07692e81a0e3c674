"""Goal-head start: the goal-action head's block as every solver's initial mean and one candidate per round."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from dalewm.data.normalization import ActionNormalizer
from dalewm.observations import Observations
from dalewm.planning.cem import CEMConfig, cem
from dalewm.planning.gradient import GradientConfig, gradient
from dalewm.planning.icem import ICEMConfig, icem
from dalewm.planning.model_cost import goal_head
from dalewm.planning.mppi import MPPIConfig, mppi
from dalewm.planning.planner import plan_requests
from dalewm.planning.projection import project_blocks
from dalewm.planning.requests import PlanRequest

from tests.dalewm.planning.tiny_models import tiny_model

H, D = 3, 10   # 3 blocks of 5 raw 2-D actions
SOLVERS = {
    "cem": (cem, CEMConfig(samples=24, iterations=4, elites=4, horizon=H, receding_horizon=H, goal_start=True)),
    "icem": (icem, ICEMConfig(samples=24, iterations=4, elites=4, horizon=H, receding_horizon=H, goal_start=True)),
    "mppi": (mppi, MPPIConfig(samples=24, iterations=4, elites=4, temperature=0.5, horizon=H, receding_horizon=H,
                              goal_start=True)),
    "gradient": (gradient, GradientConfig(restarts=4, steps=4, lr=0.05, horizon=H, receding_horizon=H,
                                          goal_start=True)),
}
ROUNDS = 4
# z-scores beyond about +-1.2 decode outside the box [-1, 1]: the head's block needs projecting
NORMALIZER = ActionNormalizer(np.array([0.1, -0.2]), np.array([0.7, 0.8]), -np.ones(2), np.ones(2))


def quadratic(targets: torch.Tensor):
    """cost = squared distance of each candidate (R, S, H, D) to its request's target (R, H, D); row-wise."""
    return lambda c: ((c - targets[:, None]) ** 2).sum((-1, -2))


def targets_for(r: int) -> torch.Tensor:
    return torch.randn(r, H, D, generator=torch.Generator().manual_seed(4))


def clamp(c: torch.Tensor) -> torch.Tensor:
    return c.clamp(-0.5, 0.5)


def injected(name: str, cfg, it: int) -> int:
    """Where the goal plan sits in round ``it``: the last sample; in iCEM the last fresh one, before the
    kept elites of the previous round (none at round 0 without carried elites)."""
    return -(cfg.kept_elites + 1) if name == "icem" and it > 0 else -1


@pytest.mark.parametrize("name", SOLVERS)
def test_the_goal_plan_is_the_first_mean_and_the_last_candidate_of_every_round(name):
    solve, cfg = SOLVERS[name]
    block = torch.linspace(-2.0, 2.0, 2 * D).reshape(2, D)          # partly outside the box
    cost = quadratic(targets_for(2))
    out = solve(cost, [3, 4], D, cfg, goal_block=block, project=clamp, snapshot_iters=range(ROUNDS))
    expected = clamp(block[:, None, :].expand(2, H, D))
    assert torch.equal(out.snapshots[0][0][:, 0], expected)           # round 0 starts at the goal plan
    for it in range(ROUNDS if name != "gradient" else 1):             # the gradient moves its restarts
        assert torch.equal(out.snapshots[it][0][:, injected(name, cfg, it)], expected)
    # a warm start keeps the mean, the goal plan is still a candidate
    warm = torch.full((2, H, D), 0.25)
    out = solve(cost, [3, 4], D, cfg, goal_block=block, project=clamp, init_mean=warm, snapshot_iters=(0,))
    assert torch.equal(out.snapshots[0][0][:, 0], warm) and torch.equal(out.snapshots[0][0][:, -1], expected)


@pytest.mark.parametrize("name", SOLVERS)
def test_goal_start_is_batch_invariant_and_off_changes_nothing(name):
    solve, cfg = SOLVERS[name]
    block = torch.randn(3, D, generator=torch.Generator().manual_seed(1))
    targets = targets_for(3)
    batch = solve(quadratic(targets), [5, 6, 7], D, cfg, goal_block=block, snapshot_iters=(0, ROUNDS - 1))
    for r, seed in enumerate([5, 6, 7]):
        alone = solve(quadratic(targets[r:r + 1]), [seed], D, cfg, goal_block=block[r:r + 1],
                      snapshot_iters=(0, ROUNDS - 1))
        assert torch.equal(alone.plan[0], batch.plan[r]) and torch.equal(alone.elites[0], batch.elites[r])
        for it in (0, ROUNDS - 1):
            assert torch.equal(alone.snapshots[it][0][0], batch.snapshots[it][0][r])
    off = cfg.model_copy(update={"goal_start": False})
    plain = solve(quadratic(targets), [5, 6, 7], D, off, snapshot_iters=(0,))
    assert not torch.equal(plain.snapshots[0][0][:, -1], batch.snapshots[0][0][:, -1])


@pytest.mark.parametrize("name", SOLVERS)
def test_a_goal_block_goes_with_goal_start_only(name):
    solve, cfg = SOLVERS[name]
    with pytest.raises(ValueError, match="goal_start needs"):
        solve(quadratic(targets_for(1)), [0], D, cfg)
    with pytest.raises(ValueError, match="goal_start is off"):
        solve(quadratic(targets_for(1)), [0], D, cfg.model_copy(update={"goal_start": False}),
              goal_block=torch.zeros(1, D))
    with pytest.raises(ValueError, match="goal_block has shape"):
        solve(quadratic(targets_for(1)), [0], D, cfg, goal_block=torch.zeros(1, D + 1))


@pytest.fixture(scope="module")
def dalewm_model():
    return tiny_model("dalewm")


def requests(n: int, cfg, seed0: int = 10) -> list[PlanRequest]:
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, size=(2 * n, 32, 32, 3), dtype=np.uint8)
    obs = Observations(frames, rng.normal(size=(2 * n, 3)))
    return [PlanRequest(start=obs.take([i]), goal=obs.take([n + i]), seed=seed0 + i, solver=cfg,
                        normalizer=NORMALIZER, snapshot_iters=tuple(range(cfg.rounds))) for i in range(n)]


@pytest.mark.parametrize("name", SOLVERS)
def test_the_injected_candidate_is_the_heads_block_after_projection(dalewm_model, name):
    cfg = SOLVERS[name][1]
    req = requests(1, cfg)[0]
    head = goal_head(dalewm_model)
    with torch.no_grad():
        block = head(torch.cat([dalewm_model.encode(req.start), dalewm_model.encode(req.goal)], dim=-1)).numpy()
    expected = project_blocks(np.repeat(block[:, None], H, axis=1), NORMALIZER)[0]
    assert not np.array_equal(expected[0], block[0]), "the head's block must reach beyond the box for this test"
    out = plan_requests(dalewm_model, [req], requests_per_call=1)[0]
    assert np.array_equal(out.snapshots[0][0][0], expected)           # the first mean
    for it in range(ROUNDS if name != "gradient" else 1):
        assert np.array_equal(out.snapshots[it][0][injected(name, cfg, it)], expected)
    # the block is in the planner's units: decoding it gives the raw actions the head predicts, clipped
    raw = np.clip(block.reshape(5, 2) * NORMALIZER.std + NORMALIZER.mean, -1, 1)
    np.testing.assert_allclose(NORMALIZER.to_raw(expected[:1]), raw, atol=1e-6)


def test_a_model_without_a_goal_head_is_refused(perturbed_tiny_model):
    lewm = perturbed_tiny_model()
    assert goal_head(lewm) is None
    with pytest.raises(ValueError, match="goal-action head"):
        plan_requests(lewm, requests(1, SOLVERS["cem"][1]), requests_per_call=1)


def test_plans_with_goal_start_are_bit_identical_whatever_the_batch(dalewm_model):
    cfg = SOLVERS["cem"][1]
    reqs = requests(3, cfg)
    reqs[1] = replace(reqs[1], init_mean=np.full((H, D), 0.3, np.float32))   # a warm start beside cold ones
    batch = plan_requests(dalewm_model, reqs, requests_per_call=1)
    for i in range(3):
        alone = plan_requests(dalewm_model, [reqs[i]], requests_per_call=1)[0]
        assert np.array_equal(alone.plan, batch[i].plan) and np.array_equal(alone.elites, batch[i].elites)
        assert all(np.array_equal(alone.snapshots[k][j], batch[i].snapshots[k][j]) for k in alone.snapshots
                   for j in (0, 1))
    assert np.array_equal(batch[1].snapshots[0][0][0], project_blocks(reqs[1].init_mean, NORMALIZER))


def test_the_goal_head_control_plans_exactly_the_heads_projected_block(dalewm_model):
    """The goal-head control: no search, the plan is the head's block repeated, projected, scored once."""
    from dalewm.planning.solver_configs import GoalHeadConfig
    from dalewm.planning.solvers import SolverConfig
    from pydantic import TypeAdapter

    cfg = TypeAdapter(SolverConfig).validate_python({"kind": "goal_head", "horizon": H, "receding_horizon": 1})
    assert isinstance(cfg, GoalHeadConfig) and cfg.goal_start and cfg.rounds == 1 and cfg.candidates_per_plan == 1
    assert GoalHeadConfig().horizon == 1 and GoalHeadConfig().receding_horizon == 1   # the head as a policy
    with pytest.raises(ValueError, match="cannot be turned off"):
        GoalHeadConfig(goal_start=False)
    reqs = requests(3, cfg)
    head = goal_head(dalewm_model)
    out = plan_requests(dalewm_model, reqs, requests_per_call=2)
    for req, res in zip(reqs, out):
        with torch.no_grad():
            block = head(torch.cat([dalewm_model.encode(req.start), dalewm_model.encode(req.goal)], dim=-1)).numpy()
        expected = project_blocks(np.repeat(block[:, None], H, axis=1), NORMALIZER)[0]
        np.testing.assert_allclose(res.plan, expected, atol=1e-5)   # encoded two requests per call
        assert res.elites.shape == (1, H, D) and np.array_equal(res.elites[0], res.plan)
        assert np.isfinite(res.elite_costs).all()
    # the seeds draw nothing: another seed plans the same
    again = plan_requests(dalewm_model, requests(3, cfg, seed0=99), requests_per_call=2)
    assert all(np.array_equal(a.plan, b.plan) for a, b in zip(out, again))
    with pytest.raises(ValueError, match="goal-action head"):
        plan_requests(tiny_model("lewm"), reqs[:1], requests_per_call=1)


def test_the_goal_head_control_runs_mpc_episodes_asking_the_head_every_block(tiny_tworoom):
    """In an MPC evaluation the control executes the head's block and asks again after receding_horizon
    blocks: a 50-step budget is 10 plans of one block."""
    from dalewm.data.dataset import split_episodes
    from dalewm.envs import make
    from dalewm.planning.actions import task_normalizer
    from dalewm.planning.mpc import evaluation_episodes, run_episodes
    from dalewm.planning.planner import LocalPlanner
    from dalewm.planning.solver_configs import GoalHeadConfig

    ds = tiny_tworoom
    specs = evaluation_episodes(ds, split_episodes(ds.num_episodes, seed=0), eval_seed=0, n=3)
    task = make("tworoom", resolution=ds.resolution)
    model = tiny_model("dalewm")
    norm = ds.norm_stats(split_episodes(ds.num_episodes, seed=0).train)
    results = run_episodes(task, specs, task_normalizer(task, norm), GoalHeadConfig(), LocalPlanner(model), budget=50)
    again = run_episodes(task, specs, task_normalizer(task, norm), GoalHeadConfig(), LocalPlanner(model), budget=50)
    assert results == again   # nothing random: the same episodes play the same
    for r in results:
        assert r.plans == (10 if not r.success else -(-r.steps_to_success // 5))
