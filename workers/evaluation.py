"""Online MPC evaluation of one model on one dataset, fanned out over simulation workers (SPEC 7).

Per evaluation seed the episodes are a fixed list drawn from the held-out split
(``dalewm.planning.mpc.evaluation_episodes``): the same for every model. They are cut into chunks;
each free simulation worker takes a chunk and runs it in lock-step against one shared model server.
Results are keyed by (eval_seed, episode), so re-running a chunk is harmless.

Faults: a simulation worker that dies has its chunk re-run on a replacement worker, and one whose
process dies while it starts (before it is ready) is replaced the same way, so neither costs the job a
retry; a chunk that fails because the model server was unreachable past its retries is re-run too (up
to ``max_failures`` of these together). A worker that cannot start (its ``__init__`` raises, or every
start dies within that budget) fails the job with a ``WorkerStartError`` naming it, not a retry. The
model server itself restarts (``max_restarts``) and in-flight plan calls are re-issued
(``max_task_retries``). The result holds exactly the planned episodes.

``online_success`` is in percent (the paper's unit): the mean over evaluation seeds of each seed's
success rate; n is the number of episodes behind it (seeds x episodes per seed).

``evaluate_reference`` runs a reference (``dalewm.planning.references``) on the same episodes: the
``oracle`` through ``evaluate`` like any model, the model-free ``greedy`` and ``random`` controllers
on simulation workers alone (no model server). Their result has the same layout.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import ray

from dalewm.data.dataset import Dataset, Split, open_dataset, split_episodes
from dalewm.data.episodes import GOAL_OFFSET
from dalewm.errors import InputError
from dalewm.object_storage import is_remote
from dalewm.planning.actions import FRAMESKIP
from dalewm.planning.cem import CEMConfig
from dalewm.planning.solvers import SolverConfig, needs_gradient
from dalewm.planning.model_spec import ModelInfo, check_spec, model_info
from dalewm.planning.mpc import BUDGET, EpisodeResult, EpisodeSpec, evaluation_episodes
from dalewm.planning.references import REFERENCES
from dalewm.results import PerUnit, StageResult
from dalewm.version import code_version
from workers.model_server import start_model_server, stop_model_server
from workers.sim_worker import SimWorker

PAIR_FIELDS = ("episode", "start", "goal")


def evaluation_plan(ds: Dataset, split: Split, eval_seeds: Sequence[int],
                    episodes: int) -> dict[int, list[EpisodeSpec]]:
    """eval_seed -> its fixed episode list (model-independent)."""
    return {int(seed): evaluation_episodes(ds, split, int(seed), episodes) for seed in eval_seeds}


def check_compatible(info: ModelInfo, ds: Dataset, split: Split, where: str = "model") -> None:
    """An InputError if the model cannot be evaluated on ``ds`` (task, frame size, action size, split)."""
    if info.task != ds.task:
        raise InputError(where, "task", f"the model is for {info.task}, the dataset {ds.path} is {ds.task}")
    if info.resolution is not None and info.resolution != ds.resolution:
        raise InputError(where, "resolution", f"the model encodes {info.resolution} px frames, the dataset has "
                                              f"{ds.resolution} px")
    if info.block_dim != FRAMESKIP * ds.raw_action_dim:
        raise InputError(where, "action", f"the model's action blocks have {info.block_dim} values, the dataset's "
                                          f"{FRAMESKIP} x {ds.raw_action_dim}")
    same_data = info.dataset_fingerprint is not None and info.dataset_fingerprint == ds.attrs.get("fingerprint")
    if info.split and same_data and sorted(info.split.get("val", [])) != split.val.tolist():
        raise InputError(where, "split", "the checkpoint was trained with another split of this dataset: the "
                                         "evaluation episodes would not be held out (pass its split seed)")


def _episode_plan(dataset_path, eval_seeds: Sequence[int], episodes: int, workers: int, split_seed: int):
    """(dataset, split, seeds, plan) of an evaluation, or an InputError for bad sizes or too few trajectories."""
    if episodes < 1:
        raise InputError("--episodes", str(episodes), "must be at least 1")
    if workers < 1:
        raise InputError("--workers", str(workers), "must be at least 1")
    seeds = [int(s) for s in eval_seeds]
    if not seeds or len(set(seeds)) != len(seeds):
        raise InputError("--eval-seeds", " ".join(map(str, seeds)), "needs at least one seed and no repeats")
    ds = open_dataset(dataset_path)
    split = split_episodes(ds.num_episodes, seed=split_seed)
    try:
        plan = evaluation_plan(ds, split, seeds, episodes)
    except ValueError as exc:
        raise InputError(str(ds.path), "episodes", str(exc)) from exc
    return ds, split, seeds, plan


def spec_record(spec: dict, info: ModelInfo) -> dict:
    """The JSON-able record of a model spec kept with the result."""
    out = {k: (str(v) if isinstance(v, Path) else v) for k, v in spec.items() if k not in ("model", "norm")}
    return out | {"name": info.name}


def _chunks(specs: list[EpisodeSpec], size: int) -> list[list[EpisodeSpec]]:
    return [specs[i:i + size] for i in range(0, len(specs), size)]


def _is_unreachable_server(exc: Exception) -> bool:
    cause = getattr(exc, "cause", None)
    return isinstance(cause, ray.exceptions.RayActorError)


class WorkerStartError(RuntimeError):
    """A simulation worker that cannot start: its ``__init__`` raised, or its process died at every start
    within the failure budget. Not lost work (``orchestrator.scheduler.is_lost_work``): the same job would
    fail the same way, so it fails once, naming the worker and why."""


def _start_pool(pool: list, workers: int, spawn: Callable, budget: Callable[[str], bool], report: dict) -> None:
    """Fill ``pool`` with ``workers`` simulation workers, each ready: a worker whose process dies while
    starting (before or in ``__init__``) is replaced by a fresh one, as a worker dying mid-chunk is, while
    ``budget(kind)`` allows. ``pool`` holds every live actor throughout, for the caller to stop."""
    pool.extend(spawn(slot) for slot in range(workers))
    pending = {actor.ready.remote(): slot for slot, actor in enumerate(pool)}
    while pending:
        (ref,), _ = ray.wait(list(pending), num_returns=1)
        slot = pending.pop(ref)
        try:
            ray.get(ref)
            continue
        except ray.exceptions.RayActorError as exc:
            died = exc
        ray.kill(pool[slot], no_restart=True)
        if died.actor_init_failed:   # its __init__ raised: the same arguments raise again
            raise WorkerStartError(f"simulation worker {slot} cannot start: {_last_line(died)}")
        if not budget("worker_start_failures"):
            raise WorkerStartError(f"simulation worker {slot} died while starting, "
                                   f"{report['worker_start_failures'] + 1} times: {_last_line(died)}")
        pool[slot] = spawn(slot)
        pending[pool[slot].ready.remote()] = slot


def _last_line(exc: BaseException) -> str:
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    return lines[-1] if lines else exc.__class__.__name__


def run_chunks(chunks: list[list[EpisodeSpec]], resolution: int, submit: Callable, *, workers: int,
               max_failures: int, name: str | None, progress: Callable[[int, int], None] | None,
               report: dict) -> dict[tuple[int, int], EpisodeResult]:
    """Run every chunk on ``workers`` simulation workers; returns one result per planned episode.

    ``submit(worker, chunk)`` starts a chunk on a worker and returns the call's object ref (a dict of
    results keyed by (eval_seed, episode)). Workers that die while starting, workers that die mid-chunk
    and chunks that lost the model server share one budget of ``max_failures``, counted in ``report``.
    """
    expected = {spec.key for chunk in chunks for spec in chunk}
    results: dict[tuple[int, int], EpisodeResult] = {}
    generation = [0] * workers
    failures = 0

    def spawn(slot: int):
        options = {"name": f"{name}/sim{slot}.{generation[slot]}"} if name else {}
        generation[slot] += 1
        return SimWorker.options(**options).remote(resolution=resolution, seed=slot)

    def budget(kind: str) -> bool:
        """Count one failure of ``kind`` if the budget allows another (False: it is spent)."""
        nonlocal failures
        report.setdefault(kind, 0)
        if failures >= max_failures:
            return False
        failures += 1
        report[kind] += 1
        return True

    pool: list = []
    try:
        # Start every worker's first chunk together: requests that arrive together are batched together,
        # and lock-step workers that start in phase tend to stay in phase.
        _start_pool(pool, workers, spawn, budget, report)
        queued = deque(range(len(chunks)))
        free = deque(range(workers))
        in_flight: dict = {}
        while queued or in_flight:
            while queued and free:
                slot, c = free.popleft(), queued.popleft()
                ref = submit(pool[slot], chunks[c])
                in_flight[ref] = (slot, c)
            (ref,), _ = ray.wait(list(in_flight), num_returns=1)
            slot, c = in_flight.pop(ref)
            try:
                out = ray.get(ref)
            except ray.exceptions.RayTaskError as exc:  # raised inside the worker
                if not _is_unreachable_server(exc) or not budget("server_failures"):
                    raise
                queued.appendleft(c)
                free.append(slot)
                continue
            except ray.exceptions.RayActorError:  # the worker itself died (mid-chunk, or its replacement at start)
                if not budget("worker_failures"):
                    raise
                ray.kill(pool[slot], no_restart=True)
                pool[slot] = spawn(slot)
                queued.appendleft(c)
                free.append(slot)
                continue
            for key, res in out.items():
                if key in expected:
                    results.setdefault(key, res)
            free.append(slot)
            if progress is not None:
                progress(len(results), len(expected))
    finally:
        for actor in pool:
            ray.kill(actor, no_restart=True)
    missing = expected - set(results)
    if missing:
        raise RuntimeError(f"evaluation lost {len(missing)} episodes, e.g. {sorted(missing)[:3]}")
    return results


def evaluate(model_spec: dict, dataset_path, eval_seeds: Sequence[int] = (0, 1, 2), episodes: int = 50,
             workers: int = 2, solver: SolverConfig = CEMConfig(), progress: Callable[[int, int], None] | None = None,
             *, warm_start: bool = False, split_seed: int = 0, budget: int = BUDGET, server=None,
             model_key: str = "model", server_gpus: float = 0.0, server_resources: dict[str, float] | None = None,
             max_batch: int = 64, max_wait_ms: float = 50.0, chunk_episodes: int | None = None, max_failures: int = 3, name: str | None = None,
             report: dict | None = None) -> StageResult:
    """Evaluate ``model_spec`` online on ``dataset_path``: ``episodes`` MPC episodes per evaluation seed.

    Needs an initialised Ray. ``server``: an existing ModelServer holding the model under
    ``model_key`` (else one is started for this evaluation and stopped afterwards). ``progress(done,
    total)`` is called as episodes finish. ``max_wait_ms`` (default 50, for a server started here): how
    long a batch waits after its first request for more; long enough to catch the other workers'
    requests of the same lock-step round, short against a plan. ``server_gpus`` and ``server_resources``
    (custom Ray resources) place a server started here. ``warm_start``: every replan starts at the
    previous plan shifted (``dalewm.planning.mpc``). ``name`` names the actors (``name/server``,
    ``name/simK.G``).
    ``report`` (a dict) receives run statistics that are not results: wall time, server statistics
    and fault counts. Returns StageResult(stage='evaluate').
    """
    check_spec(model_spec)
    if needs_gradient(solver) and model_spec.get("kind") == "oracle":
        raise InputError("solver", solver.kind, "needs a differentiable model; the oracle plans on the simulator "
                                                "(use cem, icem or mppi)")
    ds, split, seeds, plan = _episode_plan(dataset_path, eval_seeds, episodes, workers, split_seed)
    if server is None:  # refuse an unusable model before any actor starts
        check_compatible(model_info(model_spec), ds, split)
    report = report if report is not None else {}
    t0 = time.perf_counter()
    own_server = server is None
    if own_server:
        server = start_model_server({model_key: model_spec}, num_gpus=server_gpus, max_batch=max_batch,
                                    max_wait_ms=max_wait_ms, name=f"{name}/server" if name else None,
                                    resources=server_resources)
    try:
        info: ModelInfo = ray.get(server.info.remote(model_key))
        check_compatible(info, ds, split)
        specs = [spec for seed in seeds for spec in plan[seed]]
        size = chunk_episodes or max(1, min(-(-max_batch // workers), -(-len(specs) // workers)))

        def submit(actor, chunk):
            return actor.run_episodes.remote(ds.task, server, model_key, chunk, solver, info.norm, budget, warm_start)

        results = run_chunks(_chunks(specs, size), ds.resolution, submit, workers=workers,
                             max_failures=max_failures, name=name, progress=progress, report=report)
        report["server"] = ray.get(server.stats.remote())
        numerics = report["server"].get("numerics")
    finally:
        if own_server:
            stop_model_server(server)
    report["wall_s"] = time.perf_counter() - t0
    out = _stage_result(spec_record(model_spec, info), ds, split, seeds, episodes, plan, results, solver, budget)
    out.attrs["warm_start"] = bool(warm_start)
    out.attrs["numerics"] = numerics   # the model server's matmul path (dalewm.numerics)
    return out


def evaluate_reference(reference: str, dataset_path, eval_seeds: Sequence[int] = (0, 1, 2), episodes: int = 50,
                       workers: int = 2, solver: SolverConfig = CEMConfig(),
                       progress: Callable[[int, int], None] | None = None, *, warm_start: bool = False,
                       split_seed: int = 0, budget: int = BUDGET, oracle_cost: str | None = None, max_failures: int = 3,
                       name: str | None = None, report: dict | None = None) -> StageResult:
    """Evaluate the reference ``reference`` (``oracle``, ``greedy`` or ``random``) on the episodes that
    ``evaluate`` gives every model of ``dataset_path``; the same StageResult layout, with
    ``attrs['reference']`` naming it. ``solver`` and ``oracle_cost`` concern the oracle only."""
    if reference not in REFERENCES:
        raise InputError("reference", reference, f"unknown reference; known: {', '.join(REFERENCES)}")
    if reference == "oracle":
        ds = open_dataset(dataset_path)
        where = str(dataset_path) if is_remote(dataset_path) else str(Path(ds.path).resolve())  # as every node names it
        spec = {"kind": "oracle", "task": ds.task, "dataset": where, "split_seed": split_seed}
        if oracle_cost is not None:
            spec["cost"] = oracle_cost
        out = evaluate(spec, dataset_path, eval_seeds, episodes, workers, solver, progress, warm_start=warm_start,
                       split_seed=split_seed, budget=budget, max_failures=max_failures, name=name, report=report)
        out.attrs["reference"] = reference
        return out
    ds, split, seeds, plan = _episode_plan(dataset_path, eval_seeds, episodes, workers, split_seed)
    report = report if report is not None else {}
    t0 = time.perf_counter()
    specs = [spec for seed in seeds for spec in plan[seed]]
    size = max(1, -(-len(specs) // workers))

    def submit(actor, chunk):
        return actor.run_controller.remote(ds.task, reference, chunk, budget)

    results = run_chunks(_chunks(specs, size), ds.resolution, submit, workers=workers, max_failures=max_failures,
                         name=name, progress=progress, report=report)
    report["wall_s"] = time.perf_counter() - t0
    out = _stage_result({"kind": "reference", "name": reference}, ds, split, seeds, episodes, plan, results, None,
                        budget)
    out.attrs["reference"] = reference
    return out


def _stage_result(model_record, ds, split, seeds, episodes, plan, results, solver, budget) -> StageResult:
    shape = (len(seeds), episodes)
    success = np.zeros(shape, dtype=bool)
    steps = np.zeros(shape, dtype=np.int64)
    cost = np.zeros(shape, dtype=np.float64)
    pairs = np.zeros((*shape, len(PAIR_FIELDS)), dtype=np.int64)
    for i, seed in enumerate(seeds):
        for j, ep in enumerate(plan[seed]):
            res = results[(seed, j)]
            success[i, j], steps[i, j], cost[i, j] = res.success, res.steps_to_success, res.final_cost
            pairs[i, j] = (ep.dataset_episode, ep.start, ep.goal)
    per_seed = 100.0 * success.mean(axis=1)
    out = StageResult(stage="evaluate")
    dims = ("eval_seed", "episode")
    out.add_array("success", dims, success)
    out.add_array("steps_to_success", dims, steps)
    out.add_array("final_cost", dims, cost)
    out.add_array("pairs", (*dims, "pair_field"), pairs)
    out.add_metric("online_success", float(per_seed.mean()), success.size, PerUnit("success", scale=100.0))
    out.attrs.update({
        "unit": "percent",
        "eval_seeds": seeds,
        "episodes_per_seed": episodes,
        "online_success_per_seed": per_seed.tolist(),
        "online_success_std": float(per_seed.std(ddof=1)) if len(seeds) > 1 else 0.0,
        "pair_fields": list(PAIR_FIELDS),
        "model": model_record,
        "task": ds.task,
        "dataset": ds.identity(),
        "split": {"seed": split.seed, "val_fraction": split.val_fraction, "val": split.val.tolist()},
        "solver": solver.to_dict() if solver is not None else None,   # None: a model-free controller plans nothing
        "budget": budget,
        "goal_offset": GOAL_OFFSET,
        "code_version": code_version(),
    })
    return out
