"""Simulation workers as real Ray actors: rollouts for the diagnostics, episodes against the server."""

from __future__ import annotations

import numpy as np
import pytest

from dalewm.data.dataset import split_episodes
from dalewm.envs import make, rollout_batch
from dalewm.planning.actions import task_normalizer
from dalewm.planning.cem import CEMConfig
from dalewm.planning.mpc import evaluation_episodes, run_episodes
from dalewm.planning.oracle import OracleWorldModel
from dalewm.planning.planner import LocalPlanner

CFG = CEMConfig(samples=32, iterations=4, elites=5)


@pytest.fixture(scope="module")
def actors(ray_session, tiny_tworoom):
    from workers.model_server import start_model_server
    from workers.sim_worker import SimWorker

    server = start_model_server({"oracle": {"kind": "oracle", "task": "tworoom", "dataset": str(tiny_tworoom.path)}},
                                max_wait_ms=50.0)
    worker = SimWorker.remote(resolution=tiny_tworoom.resolution, seed=3)
    ray_session.get(worker.ready.remote())
    yield server, worker
    ray_session.kill(worker, no_restart=True)
    ray_session.kill(server, no_restart=True)


def test_rollout_returns_the_simulator_states(ray_session, actors, tiny_tworoom):
    _, worker = actors
    rng = np.random.default_rng(0)
    states = tiny_tworoom.state[rng.choice(len(tiny_tworoom.state), 5)]
    actions = rng.uniform(-1.5, 1.5, size=(5, 12, 2))
    expected = rollout_batch(make("tworoom", resolution=32), states, actions)
    final = ray_session.get(worker.rollout.remote("tworoom", states, actions))
    every = ray_session.get(worker.rollout.remote("tworoom", states, actions, return_all=True))
    assert np.array_equal(final, expected[:, -1]) and np.array_equal(every, expected)
    assert np.array_equal(ray_session.get(worker.rollout.remote("tworoom", states, actions[:, :0])), states)


def test_episodes_against_the_server_equal_the_local_run(ray_session, actors, tiny_tworoom):
    server, worker = actors
    split = split_episodes(tiny_tworoom.num_episodes, seed=0)
    specs = evaluation_episodes(tiny_tworoom, split, eval_seed=2, n=4)
    oracle = OracleWorldModel.for_dataset(tiny_tworoom)
    out = ray_session.get(worker.run_episodes.remote("tworoom", server, "oracle", specs, CFG, oracle.norm))
    task = make("tworoom", resolution=32)
    local = run_episodes(task, specs, task_normalizer(task, oracle.norm), CFG, LocalPlanner(oracle))
    assert sorted(out) == [(2, i) for i in range(4)]
    assert [out[(2, i)] for i in range(4)] == local
    stats = ray_session.get(server.stats.remote())
    assert stats["batch_size_histogram"].get(4, 0) >= 1  # the worker's four episodes planned as one batch
