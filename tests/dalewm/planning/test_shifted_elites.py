"""iCEM elites carried across MPC steps: shifted by the executed blocks, new end drawn, batch invariance."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from dalewm.data.normalization import ActionNormalizer, NormStats
from dalewm.envs import make
from dalewm.observations import Observations
from dalewm.planning.actions import task_normalizer
from dalewm.planning.cem import CEMConfig
from dalewm.planning.icem import ICEMConfig, icem
from dalewm.planning.mpc import EpisodeSpec, run_episodes, shifted_elites
from dalewm.planning.planner import LocalPlanner, plan_requests
from dalewm.planning.projection import project_blocks
from dalewm.planning.requests import PlanRequest

from tests.dalewm.planning.tiny_models import tiny_model

H, D = 4, 10
CFG = ICEMConfig(samples=24, iterations=3, elites=4, keep_elites_fraction=0.5, horizon=H, receding_horizon=2)
NORMALIZER = ActionNormalizer(np.array([0.1, -0.2]), np.array([0.7, 0.8]), -np.ones(2), np.ones(2))


def test_shifted_elites_are_the_kept_elites_without_the_executed_blocks():
    elites = np.random.default_rng(0).normal(size=(6, H, D)).astype(np.float32)
    out = shifted_elites(elites, 2, 3)
    assert out.shape == (3, H - 2, D) and out.dtype == np.float32
    assert np.array_equal(out, elites[:3, 2:])                      # bit for bit
    assert shifted_elites(elites, H, 3) is None                     # the whole plan executed: nothing left
    assert shifted_elites(elites, 1, 0) is None                     # no elites kept


def test_icem_draws_the_missing_end_of_short_carried_elites():
    carried = torch.full((2, 3, H - 2, D), 0.25)
    cost = lambda c: (c ** 2).sum((-1, -2))                          # noqa: E731
    out = icem(cost, [0, 1], D, CFG, init_elites=carried, snapshot_iters=(0,))
    first = out.snapshots[0][0]
    assert first.shape[1] == CFG.population(0)
    kept = first[:, -CFG.kept_elites:]                              # the carried slots end the population
    assert torch.equal(kept[:, :, :H - 2], carried[:, :CFG.kept_elites])
    tail = kept[:, :, H - 2:]
    assert torch.isfinite(tail).all() and tail.std() > 0.3         # new samples of the unit-std proposal
    # the same seeds without carried elites draw other candidates, and a whole-horizon carry draws no end
    assert not torch.equal(icem(cost, [0, 1], D, CFG, snapshot_iters=(0,)).snapshots[0][0], first)
    full = torch.full((2, 3, H, D), 0.25)
    assert torch.equal(icem(cost, [0, 1], D, CFG, init_elites=full, snapshot_iters=(0,)).snapshots[0][0][:, -2:],
                       full[:, :2])
    with pytest.raises(ValueError, match="init_elites has shape"):
        icem(cost, [0, 1], D, CFG, init_elites=torch.zeros(2, 3, H + 1, D))


def test_a_request_carries_elites_only_for_a_solver_that_shifts_them():
    obs = Observations(np.zeros((1, 32, 32, 3), np.uint8), np.zeros((1, 2)))
    elites = np.zeros((2, H - 2, D), np.float32)
    PlanRequest(obs, obs, seed=0, solver=CFG, normalizer=NORMALIZER, init_elites=elites)
    for solver in (CEMConfig(horizon=H, receding_horizon=2), CFG.model_copy(update={"shift_elites": False})):
        with pytest.raises(ValueError, match="carries elites"):
            PlanRequest(obs, obs, seed=0, solver=solver, normalizer=NORMALIZER, init_elites=elites)
    with pytest.raises(ValueError, match="init_elites have shape"):
        PlanRequest(obs, obs, seed=0, solver=CFG, normalizer=NORMALIZER, init_elites=np.zeros((2, H + 1, D)))


class Recording:
    """A LocalPlanner that keeps every request and answer."""

    def __init__(self, model):
        self.local, self.requests, self.answers = LocalPlanner(model), [], []

    def __call__(self, requests):
        answers = self.local(requests)
        self.requests.append(list(requests))
        self.answers.append(answers)
        return answers


@pytest.fixture(scope="module")
def dalewm_model():
    return tiny_model("dalewm", seed=1)


def tworoom_episodes():
    return [EpisodeSpec(0, 0, 0, 0, 24, np.array([40.0, 60.0]), np.array([190.0, 180.0])),
            EpisodeSpec(0, 1, 0, 0, 24, np.array([30.0, 200.0]), np.array([60.0, 20.0]))]


@pytest.mark.parametrize("goal_start", [False, True])
def test_each_replan_carries_the_last_plans_elites_shifted_exactly(dalewm_model, goal_start):
    task = make("tworoom", resolution=32)
    normalizer = task_normalizer(task, NormStats(np.zeros(2), np.full(2, 0.6), np.zeros(2), np.ones(2)))
    cfg = CFG.model_copy(update={"goal_start": goal_start, "iterations": 2})
    planner = Recording(dalewm_model)
    run_episodes(task, tworoom_episodes(), normalizer, cfg, planner, budget=30)
    assert len(planner.requests) == 3                              # 30 steps, 10 per plan
    assert all(req.init_elites is None for req in planner.requests[0])
    for before, after in zip(planner.answers, planner.requests[1:]):
        for answer, req in zip(before, after):
            assert np.array_equal(req.init_elites, answer.elites[:cfg.kept_elites, cfg.receding_horizon:])
    # plans that carry nothing: the whole horizon executed, or shift_elites off
    for solver in (cfg.model_copy(update={"receding_horizon": H}), cfg.model_copy(update={"shift_elites": False})):
        planner = Recording(dalewm_model)
        run_episodes(task, tworoom_episodes(), normalizer, solver, planner, budget=30)
        assert all(req.init_elites is None for reqs in planner.requests for req in reqs)
    task.close()


def test_batch_invariance_with_goal_start_and_carried_elites(dalewm_model):
    cfg = CFG.model_copy(update={"goal_start": True})
    rng = np.random.default_rng(3)
    obs = Observations(rng.integers(0, 256, size=(8, 32, 32, 3), dtype=np.uint8), rng.normal(size=(8, 3)))
    reqs = [PlanRequest(obs.take([i]), obs.take([4 + i]), seed=20 + i, solver=cfg, normalizer=NORMALIZER,
                        snapshot_iters=(0, cfg.iterations - 1)) for i in range(4)]
    # a plan's elites are projected, so their shifted blocks are fixed points of the projection
    shifted = project_blocks(rng.normal(size=(4, cfg.elites, H - cfg.receding_horizon, D)), NORMALIZER)
    reqs[0] = replace(reqs[0], init_elites=shifted[0, :cfg.kept_elites])
    reqs[2] = replace(reqs[2], init_elites=shifted[2], init_mean=np.full((H, D), 0.2, np.float32))
    reqs[3] = replace(reqs[3], init_mean=np.full((H, D), -0.2, np.float32))
    batch = plan_requests(dalewm_model, reqs, requests_per_call=1)
    for i, req in enumerate(reqs):
        alone = plan_requests(dalewm_model, [req], requests_per_call=1)[0]
        assert np.array_equal(alone.plan, batch[i].plan) and np.array_equal(alone.elites, batch[i].elites)
        assert np.array_equal(alone.elite_costs, batch[i].elite_costs)
        assert all(np.array_equal(alone.snapshots[k][j], batch[i].snapshots[k][j]) for k in alone.snapshots
                   for j in (0, 1))
    first = batch[0].snapshots[0][0]
    assert np.array_equal(first[-cfg.kept_elites:, :H - cfg.receding_horizon], shifted[0, :cfg.kept_elites])
