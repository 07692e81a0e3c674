"""The decision-metric diagnostics through Ray: model work on the ModelServer, rollouts on SimWorkers.

A thin adapter: ``dalewm.diagnostics.runner.run_suite`` does the science; this module gives it a
ModelAccess that calls the model server (encode / latent_costs / plan, several calls in flight so the
server can merge them) and a RealWorld that splits each batch of rollouts over the simulation workers
(in contiguous row blocks, so results concatenate in order and numbers do not depend on the number of
workers). Real costs (every real cost the task has: ``paper``, and ``pose`` on PushT) and task states
of the returned final states are computed in this process with one local task instance (they are
pure functions of a state).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import ray

from dalewm.data.dataset import Dataset, open_dataset
from dalewm.diagnostics.access import task_states
from dalewm.diagnostics.config import DiagnosticsConfig
from dalewm.diagnostics.runner import Progress, check_which, run_suite, subject_for
from dalewm.envs import make
from dalewm.envs.real_costs import real_cost_names, real_costs_batch, reference_cost_names
from dalewm.observations import Observations
from dalewm.planning.model_spec import check_spec
from dalewm.results import StageResult
from workers.model_server import start_model_server, stop_model_server
from workers.sim_worker import SimWorker

MODEL_KEY = "model"


class RayPending:
    """Object refs in flight; ``result()`` gets them and combines the values."""

    def __init__(self, refs, combine=lambda values: values):
        self._refs, self._combine = refs, combine

    def result(self):
        return self._combine(ray.get(self._refs))


class ServerModel:
    """ModelAccess over a ModelServer actor and one of its model keys."""

    def __init__(self, server, key: str):
        self.server, self.key = server, key

    def encode(self, obs: Observations) -> RayPending:
        return RayPending(self.server.encode.remote(self.key, obs))

    def latent_costs(self, start: Observations, goal: Observations, candidates: np.ndarray) -> RayPending:
        return RayPending(self.server.latent_costs.remote(self.key, start, goal, np.asarray(candidates)))

    def plan(self, requests: Sequence) -> RayPending:
        return RayPending(self.server.plan.remote(self.key, list(requests)))


class SimWorkersWorld:
    """RealWorld over SimWorker actors (rollouts) and a local task instance (costs, task states)."""

    def __init__(self, workers: Sequence, task_name: str, task):
        if not workers:
            raise ValueError("at least one simulation worker is needed")
        self.workers, self.task_name, self.task = list(workers), task_name, task
        self.real_costs = real_cost_names(task)
        self.reference_costs = reference_cost_names(task)

    def final_states(self, states: np.ndarray, raw_actions: np.ndarray) -> RayPending:
        blocks = np.array_split(np.arange(len(states)), min(len(self.workers), len(states)))
        refs = [w.rollout.remote(self.task_name, states[b], raw_actions[b]) for w, b in zip(self.workers, blocks)]
        return RayPending(refs, np.concatenate)

    def real_cost(self, name: str, final_states: np.ndarray, goal_states: np.ndarray) -> np.ndarray:
        return real_costs_batch(self.task, name, final_states, goal_states)

    def task_state(self, states: np.ndarray) -> np.ndarray:
        return task_states(self.task, states)


def start_sim_workers(count: int, resolution: int) -> list:
    workers = [SimWorker.options(max_restarts=3, max_task_retries=3).remote(resolution, seed=i) for i in range(count)]
    ray.get([w.ready.remote() for w in workers])
    return workers


def run_diagnostics(model_spec: dict, dataset: str | Dataset, which: Sequence[str],
                    cfg: DiagnosticsConfig = DiagnosticsConfig(), *, workers: int = 2, server=None,
                    model_key: str = MODEL_KEY, sim_workers: Sequence | None = None,
                    server_options: dict | None = None, progress: Progress | None = None) -> dict[str, StageResult]:
    """Run the ``which`` diagnostics for one model through Ray; {diagnostic name: StageResult}.

    Needs an initialised Ray. ``server`` / ``sim_workers``: existing actors to use (the sweep
    scheduler shares them across jobs; ``server`` must hold ``model_spec`` under ``model_key``);
    otherwise a model server (``server_options``, e.g. num_gpus) and ``workers`` simulation workers are
    started here and stopped at the end.
    """
    which = check_which(which)
    ds = dataset if isinstance(dataset, Dataset) else open_dataset(dataset)
    spec = check_spec(model_spec)
    if workers < 1 and sim_workers is None:
        raise ValueError(f"workers must be at least 1, got {workers}")
    own_server, owned_workers = server is None, []
    try:
        if own_server:
            server = start_model_server({model_key: spec}, **(server_options or {}))
        if sim_workers is None:
            sim_workers = owned_workers = start_sim_workers(workers, ds.resolution)
        info = ray.get(server.info.remote(model_key))
        task = make(ds.task, resolution=ds.resolution)
        try:
            subject = subject_for(ds, info, task, int(spec.get("split_seed", 0)))
            results = run_suite(which, ServerModel(server, model_key), SimWorkersWorld(sim_workers, ds.task, task),
                                subject, cfg, progress)
            path = ray.get(server.ready.remote()).get("numerics")   # the model server's matmul path
            for stage in results.values():
                stage.attrs["numerics"] = path
            return results
        finally:
            task.close()
    finally:
        for actor in owned_workers:
            ray.kill(actor)
        if own_server and server is not None:
            stop_model_server(server)
