"""The model server: one async Ray actor that holds world models and batches plan requests.

Simulation workers and diagnostics send it plan requests; each carries the action decoder it is
executed with (the task's action box with the model's action statistics, checked against the ones
the server holds), and the planner projects every candidate onto that box before the model scores it.
``latent_costs`` and ``predict`` score candidates as given: callers send projected ones
(``dalewm.diagnostics.plan_real``). It merges the requests in flight from all
callers (up to ``max_batch``, waiting at most ``max_wait_ms`` after the first for more) into one
batched CEM per (model, CEM configuration), runs it on its device, and answers each caller. SPEC 12:
a plain asyncio actor batched better than Ray Serve here. A batch can only hold requests that are in
flight together, so callers send all their requests at once (``SimWorker`` steps in lock-step).

All model work runs on one executor thread, so requests never compete for the device and the
event loop keeps accepting (and queueing) requests while a batch computes. The server runs on the
GPU when Ray gives it one (``ray.get_gpu_ids()`` non-empty and CUDA present), else on the CPU with
``threads`` torch threads (default: every core it may use; simulation workers mostly wait on it).
``requests_per_call`` ("auto"): a learned model on a CPU runs one request per model call, which
makes plans bit-identical whatever batch they joined and measured no slower here than one call
for the whole batch; on a GPU (and for the oracle) a batch goes through the model in one call.

Restarts: ``start_model_server`` sets ``max_restarts`` and ``max_task_retries``; a restarted server
rebuilds its models from the same specs in its constructor, and in-flight calls are re-run on it.
That is at-least-once execution, harmless because a plan is a pure function of its request (seeded
CEM; on a CPU bit-identical whatever the batch, see dalewm.planning.model_cost).

A request with ``goal_start`` (the goal-action head's block as the solver's start) is refused at
``plan`` when its model has no goal head (LeWM and the variants without one, the oracle), so it cannot
fail the batch it would have joined; requests with and without carried iCEM elites share a batch
(``plan_requests`` solves them apart).
"""

from __future__ import annotations

import asyncio
import os
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import ray
import torch

from dalewm import numerics
from dalewm.observations import Observations
from dalewm.planning.solver import check_snapshot_rounds
from dalewm.planning.solvers import SolverConfig, needs_gradient
from dalewm.planning.model_cost import (
    context_grouped,
    default_requests_per_call,
    encode_grouped,
    final_latents,
    goal_cost,
    goal_head,
)
from dalewm.planning.model_spec import ModelInfo, load_world_model
from dalewm.planning.planner import plan_requests
from dalewm.planning.requests import PlanRequest, PlanResult

_LATENCY_WINDOW = 20000  # request latencies kept for the statistics


@dataclass
class _Pending:
    key: str
    request: PlanRequest
    future: asyncio.Future
    enqueued: float


@ray.remote
class ModelServer:
    """Serves ``encode``, ``latent_costs``, ``predict`` and batched ``plan`` for the models it holds."""

    def __init__(self, models: dict[str, dict], max_batch: int = 64, max_wait_ms: float = 5.0,
                 requests_per_call: int | None | str = "auto", threads: int | None = None):
        if not models:
            raise ValueError("a model server needs at least one model")
        if int(max_batch) < 1 or float(max_wait_ms) < 0:
            raise ValueError(f"max_batch must be >= 1 and max_wait_ms >= 0, got {max_batch}, {max_wait_ms}")
        self.gpu_ids = list(ray.get_gpu_ids())
        self.device = torch.device("cuda" if self.gpu_ids and torch.cuda.is_available() else "cpu")
        if self.device.type == "cpu":
            torch.set_num_threads(int(threads) if threads else max(1, len(os.sched_getaffinity(0))))
        self.max_batch, self.max_wait = int(max_batch), float(max_wait_ms) / 1000.0
        self._models = {}
        self._info: dict[str, ModelInfo] = {}
        self._per_call: dict[str, int | None] = {}
        for key, spec in models.items():
            self._models[key], self._info[key] = load_world_model(spec, self.device, where=f"model {key!r}")
            self._per_call[key] = (default_requests_per_call(self._models[key]) if requests_per_call == "auto"
                                   else requests_per_call)
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="model")
        self._queue: asyncio.Queue | None = None
        self._batcher: asyncio.Task | None = None
        self.started = time.time()
        self._batch_sizes: Counter = Counter()
        self._latencies: list[float] = []
        self._plans = 0
        self._compute_s = 0.0
        self._first_request: float | None = None  # perf_counter of the first plan request
        self._last_result: float | None = None

    # -- helpers -------------------------------------------------------------------------------------
    def _model(self, key: str):
        if key not in self._models:
            raise KeyError(f"model server holds no model {key!r}; it holds {', '.join(self._models)}")
        return self._models[key]

    async def _compute(self, fn, inference: bool = True):
        """Run ``fn()`` on the model thread, without autograd unless ``inference`` is False (a gradient
        solver's plan, which sets its own autograd mode)."""
        def run():
            with torch.inference_mode(inference):
                return fn()

        return await asyncio.get_running_loop().run_in_executor(self._executor, run)

    # -- direct calls ------------------------------------------------------------------------------
    async def ready(self) -> dict:
        """Returns once the constructor has run (models loaded): the device and the model keys."""
        return {"device": str(self.device), "models": list(self._models), "pid": os.getpid(), "started": self.started,
                "numerics": numerics.path(),
                "threads": torch.get_num_threads(), "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY")}

    async def info(self, key: str) -> ModelInfo:
        self._model(key)
        return self._info[key]

    async def encode(self, key: str, obs: Observations) -> np.ndarray:
        """(B, D) latents of the observations."""
        model = self._model(key)
        z = await self._compute(lambda: model.encode(obs).double().cpu().numpy())
        return z

    async def latent_costs(self, key: str, start: Observations, goal: Observations,
                           candidates: np.ndarray) -> np.ndarray:
        """(R, S) latent goal costs of candidates (R, S, H, block_dim) from R starts to R goals."""
        model = self._model(key)

        def run():
            cands = torch.from_numpy(np.array(candidates, dtype=np.float32))  # a copy: Ray hands read-only arrays
            per_call = self._per_call[key]
            ctx = context_grouped(model, start, per_call)
            cost = goal_cost(model, ctx, encode_grouped(model, goal, per_call), per_call)
            return cost(cands).double().cpu().numpy()

        return await self._compute(run)

    async def predict(self, key: str, start: Observations, candidates: np.ndarray) -> np.ndarray:
        """(R, S, D) predicted final latents of candidates (R, S, H, block_dim) from R starts."""
        model = self._model(key)

        def run():
            cands = torch.from_numpy(np.array(candidates, dtype=np.float32))  # a copy: Ray hands read-only arrays
            per_call = self._per_call[key]
            ctx = context_grouped(model, start, per_call)
            return final_latents(model, ctx, cands, per_call).double().cpu().numpy()

        return await self._compute(run)

    # -- batched planning -----------------------------------------------------------------------------
    def _check_request(self, key: str, req) -> None:
        """Refuse a bad request here, so that it cannot fail the batch it would have joined."""
        if not isinstance(req, PlanRequest):
            raise TypeError(f"plan takes PlanRequest objects, got {type(req).__name__}")
        check_snapshot_rounds(req.snapshot_iters, req.solver.rounds)
        info = self._info[key]
        if needs_gradient(req.solver) and not getattr(self._models[key], "differentiable", True):
            raise ValueError(f"model {key!r} is not differentiable: the {req.solver.kind} solver cannot plan with it")
        if req.solver.goal_start and goal_head(self._models[key]) is None:
            raise ValueError(f"model {key!r} ({info.name}) has no goal-action head: goal_start needs a dalewm or "
                             f"all_heads checkpoint")
        norm, dec = info.norm, req.normalizer
        if (dec.block_dim != info.block_dim or not np.array_equal(np.asarray(dec.mean, dtype=np.float64),
                                                                 np.asarray(norm.action_mean, dtype=np.float64))
                or not np.array_equal(np.asarray(dec.std, dtype=np.float64), np.asarray(norm.action_std, dtype=np.float64))):
            raise ValueError(f"model {key!r}: the request's action decoder does not use the model's action statistics "
                             f"(its candidates would be projected and executed with another normalisation)")
        res = info.resolution
        for obs in (req.start, req.goal):
            if res is not None and obs.pixels.shape[1:3] != (res, res):
                raise ValueError(f"model {key!r} plans from {res}x{res} frames, got {obs.pixels.shape[1:3]}")

    async def plan(self, key: str, requests: list[PlanRequest]) -> list[PlanResult]:
        """Plans for ``requests``, merged with whatever other callers have in flight."""
        self._model(key)
        for req in requests:
            self._check_request(key, req)
        if self._queue is None:
            self._queue = asyncio.Queue()
            self._batcher = asyncio.get_running_loop().create_task(self._batch_loop())
        loop = asyncio.get_running_loop()
        futures = []
        if self._first_request is None:
            self._first_request = time.perf_counter()
        for req in requests:
            fut = loop.create_future()
            self._queue.put_nowait(_Pending(key, req, fut, time.perf_counter()))
            futures.append(fut)
        return list(await asyncio.gather(*futures))

    async def shutdown(self) -> None:
        """Stop the batcher and the model thread, so that killing the actor afterwards prints nothing."""
        if self._batcher is not None:
            self._batcher.cancel()
            try:
                await self._batcher
            except asyncio.CancelledError:
                pass
            self._batcher = None
        self._executor.shutdown(wait=True)

    async def _batch_loop(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            batch = [await self._queue.get()]
            try:
                await self._gather_and_run(loop, batch)
            except Exception as exc:  # noqa: BLE001 - never leave a caller waiting on a dead batcher
                for item in batch:
                    if not item.future.done():
                        item.future.set_exception(exc)

    async def _gather_and_run(self, loop, batch: list[_Pending]) -> None:
        """Add queued requests to ``batch`` (up to max_batch, waiting up to max_wait), then plan them."""
        deadline = loop.time() + self.max_wait
        while len(batch) < self.max_batch:
            if not self._queue.empty():
                batch.append(self._queue.get_nowait())
                continue
            remaining = deadline - loop.time()
            if remaining <= 0:
                break
            try:
                batch.append(await asyncio.wait_for(self._queue.get(), remaining))
            except asyncio.TimeoutError:
                break
        groups: dict[tuple[str, SolverConfig], list[_Pending]] = {}
        for item in batch:
            groups.setdefault((item.key, item.request.solver), []).append(item)
        for (key, _), items in groups.items():
            await self._run_group(key, [it for it in items if not it.future.done()])

    async def _run_group(self, key: str, items: list[_Pending]) -> None:
        if not items:
            return
        model = self._models[key]
        t0 = time.perf_counter()
        try:
            requests = [it.request for it in items]
            per_call = self._per_call[key]
            results = await self._compute(lambda: plan_requests(model, requests, requests_per_call=per_call),
                                          inference=not needs_gradient(requests[0].solver))
        except Exception as exc:  # noqa: BLE001 - handed to every caller of the group
            for it in items:
                if not it.future.done():
                    it.future.set_exception(exc)
            return
        done = self._last_result = time.perf_counter()
        self._compute_s += done - t0
        self._batch_sizes[len(items)] += 1
        self._plans += len(items)
        for it, res in zip(items, results):
            self._latencies.append(done - it.enqueued)
            if not it.future.done():
                it.future.set_result(res)
        del self._latencies[:-_LATENCY_WINDOW]

    async def stats(self) -> dict:
        """Batch sizes (histogram and mean), request latencies, plans served, device (since the last start).

        ``serving_s`` runs from the first plan request to the last result (plans / serving_s is the
        served rate without start-up); ``compute_s`` is the time spent inside batched CEM.
        """
        batches = sum(self._batch_sizes.values())
        lat = np.asarray(self._latencies) if self._latencies else np.zeros(1)
        return {
            "device": str(self.device), "gpu_ids": self.gpu_ids, "pid": os.getpid(), "started": self.started,
            "numerics": numerics.path(),
            "requests_per_call": self._per_call, "max_batch": self.max_batch, "max_wait_ms": self.max_wait * 1000.0,
            "plans_served": self._plans, "batches": batches,
            "batch_size_histogram": dict(sorted(self._batch_sizes.items())),
            "mean_batch_size": (self._plans / batches) if batches else 0.0,
            "latency_mean_s": float(lat.mean()), "latency_p50_s": float(np.percentile(lat, 50)),
            "latency_p95_s": float(np.percentile(lat, 95)), "compute_s": self._compute_s,
            "serving_s": (self._last_result - self._first_request) if self._last_result else 0.0,
        }


def stop_model_server(server, timeout_s: float = 10.0) -> None:
    """Shut ``server`` down cleanly (no asyncio tracebacks from a killed event loop), then kill it."""
    try:
        ray.get(server.shutdown.remote(), timeout=timeout_s)
    except Exception:  # noqa: BLE001 - a dead or stuck server is killed all the same
        pass
    ray.kill(server, no_restart=True)


def start_model_server(models: dict[str, dict], *, num_gpus: float = 0.0, num_cpus: float = 0.0, max_batch: int = 64,
                       max_wait_ms: float = 5.0, max_restarts: int = 3, max_task_retries: int = 3,
                       name: str | None = None, wait: bool = True, omp_wait_policy: str | None = "PASSIVE",
                       resources: dict[str, float] | None = None, **kwargs):
    """A ModelServer actor with restart and retry settings; with ``wait`` it returns once models are loaded.

    ``omp_wait_policy`` goes into the actor's environment before torch loads: with OpenMP's default
    spinning, torch threads that share cores with simulation workers (or anything else) slowed
    down 5-20x in measurements on a 2-core machine; passive waiting costs large ops nothing.
    ``resources``: custom Ray resources it needs (a node label standing for an accelerator, say).
    """
    options = dict(num_gpus=num_gpus, num_cpus=num_cpus, max_restarts=max_restarts,
                   max_task_retries=max_task_retries, max_concurrency=1000)
    if resources:  # custom resources: the server goes to the nodes that offer them
        options["resources"] = dict(resources)
    if omp_wait_policy:
        options["runtime_env"] = {"env_vars": {"OMP_WAIT_POLICY": str(omp_wait_policy)}}
    if name:
        options["name"] = name
    server = ModelServer.options(**options).remote(models, max_batch, max_wait_ms, **kwargs)
    if wait:
        ray.get(server.ready.remote())
    return server
