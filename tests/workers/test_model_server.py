"""The model server as a real Ray actor: same plans as in-process, batching across callers, restarts."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from dalewm.data.dataset import split_episodes
from dalewm.envs import make
from dalewm.observations import Observations
from dalewm.planning.actions import task_normalizer
from dalewm.planning.cem import CEMConfig
from dalewm.planning.oracle import OracleWorldModel
from dalewm.planning.planner import plan_requests
from dalewm.planning.requests import PlanRequest

CFG = CEMConfig(samples=32, iterations=4, elites=5, horizon=2, receding_horizon=2)




def dataset_requests(ds, n: int, cfg: CEMConfig = CFG, seed0: int = 0, snapshot_iters=()) -> list[PlanRequest]:
    split = split_episodes(ds.num_episodes, seed=0)
    task = make(ds.task, resolution=ds.resolution)
    normalizer = task_normalizer(task, ds.norm_stats(split.train))  # what the server's models were fit with
    task.close()
    reqs = []
    for i in range(n):
        ep = int(split.val[i % len(split.val)])
        s, g = ds.row(ep, i), ds.row(ep, i + 24)
        start, goal = Observations(ds.pixels[[s]], ds.state[[s]]), Observations(ds.pixels[[g]], ds.state[[g]])
        reqs.append(PlanRequest(start, goal, seed=seed0 + i, solver=cfg, snapshot_iters=snapshot_iters,
                                normalizer=normalizer))
    return reqs


def same_result(a, b) -> bool:
    return (np.array_equal(a.plan, b.plan) and np.array_equal(a.elites, b.elites)
            and np.array_equal(a.elite_costs, b.elite_costs) and np.array_equal(a.elite_latents, b.elite_latents)
            and sorted(a.snapshots) == sorted(b.snapshots)
            and all(np.array_equal(a.snapshots[k][i], b.snapshots[k][i]) for k in a.snapshots for i in (0, 1)))


@pytest.fixture(scope="module")
def oracle_spec(tiny_tworoom):
    return {"kind": "oracle", "task": "tworoom", "dataset": str(tiny_tworoom.path)}


@pytest.fixture
def server_factory(ray_session):
    from workers.model_server import start_model_server

    made = []

    def make_server(models, **kwargs):
        made.append(start_model_server(models, **kwargs))
        return made[-1]

    yield make_server
    for actor in made:
        ray_session.kill(actor, no_restart=True)


def test_oracle_plans_equal_the_in_process_plans(ray_session, tiny_tworoom, oracle_spec, server_factory):
    server = server_factory({"oracle": oracle_spec})
    reqs = dataset_requests(tiny_tworoom, 3, snapshot_iters=(0, 3))
    remote = ray_session.get(server.plan.remote("oracle", reqs))
    local = plan_requests(OracleWorldModel.for_dataset(tiny_tworoom), reqs)
    assert all(same_result(a, b) for a, b in zip(remote, local))
    info = ray_session.get(server.info.remote("oracle"))
    assert (info.task, info.kind, info.latent_dim, info.block_dim) == ("tworoom", "oracle", 2, 10)
    stats = ray_session.get(server.stats.remote())
    assert (stats["device"], stats["gpu_ids"], stats["requests_per_call"]) == ("cpu", [], {"oracle": None})
    assert ray_session.get(server.ready.remote())["omp_wait_policy"] == "PASSIVE"


def test_concurrent_callers_are_merged_up_to_max_batch(ray_session, tiny_tworoom, oracle_spec, server_factory):
    server = server_factory({"oracle": oracle_spec}, max_batch=5, max_wait_ms=300.0)
    reqs = dataset_requests(tiny_tworoom, 6)
    refs = [server.plan.remote("oracle", reqs[2 * i:2 * i + 2]) for i in range(3)]  # three callers in flight
    answers = [res for ref in refs for res in ray_session.get(ref)]
    stats = ray_session.get(server.stats.remote())
    assert stats["plans_served"] == 6
    assert max(stats["batch_size_histogram"]) == 5  # merged across callers, capped at max_batch
    assert sum(k * v for k, v in stats["batch_size_histogram"].items()) == 6
    local = plan_requests(OracleWorldModel.for_dataset(tiny_tworoom), reqs)
    assert all(same_result(a, b) for a, b in zip(answers, local))  # merging changes no plan


def test_requests_with_other_configs_are_not_merged(ray_session, tiny_tworoom, oracle_spec, server_factory):
    server = server_factory({"oracle": oracle_spec}, max_wait_ms=300.0)
    other = CEMConfig(samples=16, iterations=2, elites=4, horizon=3, receding_horizon=1)
    a = server.plan.remote("oracle", dataset_requests(tiny_tworoom, 2))
    b = server.plan.remote("oracle", dataset_requests(tiny_tworoom, 3, cfg=other))
    ra, rb = ray_session.get([a, b])
    assert [r.plan.shape for r in ra + rb] == [(2, 10)] * 2 + [(3, 10)] * 3
    assert ray_session.get(server.stats.remote())["batch_size_histogram"] == {2: 1, 3: 1}


def test_direct_calls_agree_with_the_model(ray_session, tiny_tworoom, oracle_spec, server_factory):
    server = server_factory({"oracle": oracle_spec})
    reqs = dataset_requests(tiny_tworoom, 2)
    start = Observations.concat([r.start for r in reqs])
    goal = Observations.concat([r.goal for r in reqs])
    cands = np.random.default_rng(0).normal(size=(2, 7, 2, 10)).astype(np.float32)
    z = ray_session.get(server.encode.remote("oracle", goal))
    assert np.array_equal(z, goal.state)
    costs = ray_session.get(server.latent_costs.remote("oracle", start, goal, cands))
    final = ray_session.get(server.predict.remote("oracle", start, cands))
    assert costs.shape == (2, 7) and final.shape == (2, 7, 2)
    np.testing.assert_allclose(costs, ((final - goal.state[:, None]) ** 2).sum(-1), rtol=1e-12)
    task = make("tworoom", resolution=tiny_tworoom.resolution)
    real = np.array([[task.task_cost(final[r, s], goal.state[r]) for s in range(7)] for r in range(2)])
    np.testing.assert_allclose(costs, real ** 2, rtol=1e-12)
    with pytest.raises(Exception, match="no model 'nope'"):
        ray_session.get(server.encode.remote("nope", goal))


def test_learned_model_plans_are_batch_invariant_on_the_server(ray_session, tiny_tworoom, server_factory,
                                                               perturbed_tiny_model):
    model = perturbed_tiny_model()
    split = split_episodes(tiny_tworoom.num_episodes, seed=0)
    spec = {"kind": "instance", "model": model, "task": "tworoom", "norm": tiny_tworoom.norm_stats(split.train)}
    server = server_factory({"lewm": spec}, max_wait_ms=200.0)
    reqs = dataset_requests(tiny_tworoom, 4, snapshot_iters=(1,))
    assert ray_session.get(server.stats.remote())["requests_per_call"] == {"lewm": 1}  # the CPU default
    together = [ray_session.get(server.plan.remote("lewm", reqs[i:i + 2])) for i in (0, 2)]
    together = together[0] + together[1]
    alone = [ray_session.get(server.plan.remote("lewm", [r]))[0] for r in reqs]
    local = plan_requests(model, reqs, requests_per_call=1)
    assert all(same_result(a, b) for a, b in zip(together, alone))
    assert all(same_result(a, b) for a, b in zip(together, local))
    assert np.ptp(together[0].snapshots[1][1]) > 0  # costs vary: the comparison can fail
    c = ray_session.get(server.latent_costs.remote("lewm", reqs[0].start, reqs[0].goal,
                                                   together[0].elites[None]))
    np.testing.assert_allclose(c[0], together[0].elite_costs, rtol=1e-5)


def test_a_killed_server_restarts_and_reissues_in_flight_plans(ray_session, tiny_tworoom, oracle_spec, server_factory):
    server = server_factory({"oracle": oracle_spec}, max_restarts=2, max_task_retries=2)
    first = ray_session.get(server.ready.remote())
    reqs = dataset_requests(tiny_tworoom, 4, cfg=CEMConfig(samples=200, iterations=25, elites=10))
    ref = server.plan.remote("oracle", reqs)  # in flight while the actor dies
    ray_session.kill(server, no_restart=False)
    answers = ray_session.get(ref, timeout=120)
    local = plan_requests(OracleWorldModel.for_dataset(tiny_tworoom), reqs)
    assert all(same_result(a, b) for a, b in zip(answers, local))
    again = ray_session.get(server.ready.remote())
    assert again["pid"] != first["pid"] and again["models"] == ["oracle"]


def test_the_server_takes_the_gpu_ray_gives_it(ray_session, oracle_spec, server_factory):
    server = server_factory({"oracle": oracle_spec}, num_gpus=1)
    stats = ray_session.get(server.stats.remote())
    assert len(stats["gpu_ids"]) == 1
    assert stats["device"] == ("cuda" if torch.cuda.is_available() else "cpu")


def test_a_bad_request_fails_alone(ray_session, tiny_tworoom, oracle_spec, server_factory):
    server = server_factory({"oracle": oracle_spec}, max_wait_ms=300.0)
    good = dataset_requests(tiny_tworoom, 2)
    bad = dataset_requests(tiny_tworoom, 1, cfg=CFG, snapshot_iters=(9,))
    ok = server.plan.remote("oracle", good)
    with pytest.raises(Exception, match="snapshot iterations"):
        ray_session.get(server.plan.remote("oracle", bad))
    # a request that would be projected (and executed) with other action statistics than the model's
    other = dataset_requests(tiny_tworoom, 1)[0]
    dec = other.normalizer
    skewed = dataclasses.replace(other, normalizer=dataclasses.replace(dec, std=dec.std * 1.5))
    with pytest.raises(Exception, match="action statistics"):
        ray_session.get(server.plan.remote("oracle", [skewed]))
    assert len(ray_session.get(ok)) == 2


def test_a_checkpoint_plans_like_its_world_model(ray_session, tiny_tworoom, server_factory, tmp_path,
                                                 perturbed_tiny_model):
    from dalewm.model.checkpoint import load_checkpoint, save_checkpoint
    from dalewm.model.config import PRESETS
    from dalewm.model.objective import VARIANTS
    from dalewm.model.world_model import LeWorldModel

    split = split_episodes(tiny_tworoom.num_episodes, seed=0)
    module = perturbed_tiny_model(seed=2).model
    path = save_checkpoint(tmp_path / "tiny.ckpt", module, preset="tiny",
                           norm=tiny_tworoom.norm_stats(split.train), dataset=tiny_tworoom.identity(), task="tworoom",
                           epoch=1, global_step=1, train={"seed": 2}, split=split.to_dict())
    assert isinstance(module, LeWorldModel) and PRESETS["tiny"] == module.cfg and VARIANTS["lewm"] == module.objective
    server = server_factory({"ckpt": {"kind": "checkpoint", "path": str(path)}})
    reqs = dataset_requests(tiny_tworoom, 2, snapshot_iters=(0,))
    remote = ray_session.get(server.plan.remote("ckpt", reqs))
    local = plan_requests(load_checkpoint(path).world_model("cpu"), reqs)
    assert all(same_result(a, b) for a, b in zip(remote, local))
    info = ray_session.get(server.info.remote("ckpt"))
    assert (info.kind, info.name, info.task, info.resolution) == ("checkpoint", "lewm", "tworoom", 32)
