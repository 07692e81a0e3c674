"""Goal-head start and carried iCEM elites through the model server and a simulation worker: the same
plans and episodes as in-process, and a goal start on a model without a goal head refused alone."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dalewm.data.dataset import split_episodes
from dalewm.envs import make
from dalewm.observations import Observations
from dalewm.planning.actions import task_normalizer
from dalewm.planning.icem import ICEMConfig
from dalewm.planning.mpc import evaluation_episodes, run_episodes
from dalewm.planning.planner import LocalPlanner, plan_requests
from dalewm.planning.projection import project_blocks
from dalewm.planning.requests import PlanRequest

from tests.dalewm.planning.tiny_models import tiny_model

CFG = ICEMConfig(samples=24, iterations=3, elites=4, keep_elites_fraction=0.5, horizon=4, receding_horizon=2,
                 goal_start=True)


@pytest.fixture(scope="module")
def setup(ray_session, tiny_tworoom):
    from workers.model_server import start_model_server
    from workers.sim_worker import SimWorker

    norm = tiny_tworoom.norm_stats(split_episodes(tiny_tworoom.num_episodes, seed=0).train)
    models = {"dalewm": tiny_model("dalewm", seed=3), "lewm": tiny_model("lewm", seed=3)}
    server = start_model_server({k: {"kind": "instance", "model": m, "task": "tworoom", "norm": norm}
                                 for k, m in models.items()}, max_wait_ms=200.0)
    worker = SimWorker.remote(resolution=tiny_tworoom.resolution, seed=1)
    ray_session.get(worker.ready.remote())
    yield server, worker, models, norm
    ray_session.kill(worker, no_restart=True)
    ray_session.kill(server, no_restart=True)


def _requests(ds, norm, n: int) -> list[PlanRequest]:
    split = split_episodes(ds.num_episodes, seed=0)
    task = make(ds.task, resolution=ds.resolution)
    normalizer = task_normalizer(task, norm)
    task.close()
    out = []
    for i in range(n):
        ep = int(split.val[i])
        s, g = ds.row(ep, 0), ds.row(ep, 24)
        out.append(PlanRequest(Observations(ds.pixels[[s]], ds.state[[s]]), Observations(ds.pixels[[g]], ds.state[[g]]),
                               seed=i, solver=CFG, normalizer=normalizer, snapshot_iters=(0,)))
    rng = np.random.default_rng(0)
    elites = project_blocks(rng.normal(size=(CFG.kept_elites, 2, normalizer.block_dim)), normalizer)
    out[1] = replace(out[1], init_elites=elites)
    return out


def test_server_plans_equal_the_in_process_plans_and_a_missing_head_fails_alone(ray_session, tiny_tworoom, setup):
    server, _, models, norm = setup
    reqs = _requests(tiny_tworoom, norm, 3)
    ok = server.plan.remote("dalewm", reqs)
    with pytest.raises(Exception, match="has no goal-action head"):
        ray_session.get(server.plan.remote("lewm", reqs[:1]))
    remote = ray_session.get(ok)
    for req, res in zip(reqs, remote):
        alone = plan_requests(models["dalewm"], [req], requests_per_call=1)[0]
        assert np.array_equal(alone.plan, res.plan) and np.array_equal(alone.elites, res.elites)
        assert np.array_equal(alone.snapshots[0][0], res.snapshots[0][0])


def test_worker_episodes_carry_elites_like_the_local_run(ray_session, tiny_tworoom, setup):
    server, worker, models, norm = setup
    specs = evaluation_episodes(tiny_tworoom, split_episodes(tiny_tworoom.num_episodes, seed=0), eval_seed=1, n=3)
    out = ray_session.get(worker.run_episodes.remote("tworoom", server, "dalewm", specs, CFG, norm, 30))
    task = make("tworoom", resolution=tiny_tworoom.resolution)
    local = run_episodes(task, specs, task_normalizer(task, norm), CFG, LocalPlanner(models["dalewm"]), budget=30)
    task.close()
    assert [out[(1, i)] for i in range(3)] == local
    assert max(r.plans for r in local) > 1  # a replan carried elites
