"""The job-kind registry: per kind, its configuration type, what it consumes, its runner, its resource
demand and when a finished one may be reused, in one place (``KINDS``).

collect   -> workers.collector.collect_dataset into STORE/datasets/<id> (a complete matching dataset is reused)
train     -> workers.trainer.train_job (a Ray task sized with the sweep's CPUs / GPUs) into STORE/checkpoints/<id>
evaluate  -> workers.evaluation.evaluate on the chosen checkpoint (model server + simulation workers), or
             workers.evaluation.evaluate_reference for a reference job (oracle, greedy, random: no checkpoint)
diagnose  -> workers.diagnostics.run_diagnostics on the chosen checkpoint
aggregate -> paired statistics of the sweep and its Markdown report in STORE/reports/<sweep name>

Each runner returns an ``Outcome``: StageResults for the store and the files it produced. Runners read
the job's typed configuration (``orchestrator.job_graph``) and hand dalewm's configs to the workers.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dalewm.config import Config
from dalewm.data.collect import CollectConfig
from dalewm.planning.solver_configs import CEMConfig
from dalewm.results import StageResult
from orchestrator.job_graph import (CONFIG_TYPES, AggregateJob, DiagnoseJob, EvaluateJob, Job, JobGraph, JobKind,
                                    TrainJob)
from orchestrator.scheduler import Demand, JobContext, Outcome


class Resources:
    """The sweep's resource requests, clamped to what the cluster has (no GPU on a CPU machine)."""

    def __init__(self, graph: JobGraph, capacity: Demand):
        r = graph.sweep.resources
        self.capacity = capacity
        self.sim_workers = max(1, min(r.sim_workers, int(capacity.cpus) or 1))
        self.collect_workers = max(1, min(r.collect_workers or r.sim_workers, int(capacity.cpus) or 1))
        self.train_cpus = max(1, min(r.train_cpus, int(capacity.cpus) or 1))
        self.train_gpus = min(float(r.gpus_per_train), capacity.gpus)
        self.server_gpus = min(float(r.model_server_gpus), capacity.gpus)
        self.train_resources = dict(r.train_resources)
        self.server_resources = dict(r.model_server_resources)
        self.retries = r.job_retries

    def demand(self, job: Job) -> Demand:
        return KINDS[job.kind].demand(job, self)

    def train_demand(self, job: Job) -> Demand:
        """A training job's CPUs and GPUs: with ``devices`` N > 1, N processes, each with train_cpus and,
        where the cluster has GPUs, a whole GPU (NCCL puts one process on each), clamped to the cluster."""
        n = job.config.devices
        if n == 1:
            return Demand(self.train_cpus, self.train_gpus)
        gpus = min(float(n), self.capacity.gpus) if self.train_gpus > 0 else 0.0
        return Demand(max(1, min(n * self.train_cpus, int(self.capacity.cpus) or 1)), gpus)


def complete_dataset(path: Path, cfg: CollectConfig) -> bool:
    """Whether ``path`` holds a complete dataset collected with exactly ``cfg``."""
    from dalewm.data.dataset import read_attrs

    a = read_attrs(path)
    return bool(a.get("complete")) and all(a.get(k) == v for k, v in (
        ("task", cfg.task), ("policy", cfg.policy), ("seed", cfg.seed), ("resolution", cfg.resolution),
        ("num_episodes", cfg.episodes), ("max_steps", cfg.resolved_max_steps())))


def dataset_stage(path: Path) -> StageResult:
    from dalewm.data.dataset import open_dataset

    ds = open_dataset(path)
    r = StageResult("dataset", attrs={k: ds.attrs[k] for k in ("task", "policy", "seed", "resolution",
                                                              "num_episodes", "num_steps", "fingerprint")})
    r.add_array("episode_length", ("episode",), ds.episode_length)
    r.add_array("episode_success", ("episode",), ds.episode_success)
    judged = ds.episode_success[ds.episode_success >= 0]
    if judged.size:
        r.add_metric("policy_success", float(judged.mean()), int(judged.size))
    return r


def run_collect(job: Job, ctx: JobContext, resources: Resources) -> Outcome:
    from workers.collector import collect_dataset

    cfg: CollectConfig = job.config
    out = ctx.store.dataset_dir(job.id)
    if complete_dataset(out, cfg):
        ctx.progress("reusing the collected dataset")
    else:
        collect_dataset(cfg, out, workers=resources.collect_workers, overwrite=True,
                        progress=lambda n: ctx.progress(f"{n}/{cfg.episodes} episodes"))
    ctx.store.publish_output(out)   # a remote store's dataset is in the bucket before any job opens it
    return Outcome([dataset_stage(out)], {"dataset": str(out)})


def _train_progress(live: dict | None) -> str:
    """What a running training job shows: the newest record its task sent (``ProgressBoard``)."""
    if not live:
        return "starting"
    line = f"epoch {live['epoch']}/{live['epochs']} step {live['step']}/{live['steps']} loss {live['loss']:.4g}"
    if "steps_per_second" in live:   # the epoch's rate so far, and whether the training had its cores
        line += f" {live['steps_per_second']:.2f} steps/s cpu {live['cpu_share']:.2f}"
    if live.get("resumed_at"):   # an interrupted training that continued from its resumable state
        line += f" (resumed at step {live['resumed_at']})"
    return line


def run_train(job: Job, ctx: JobContext, resources: Resources) -> Outcome:
    import ray

    from dalewm.train import TrainResult
    from workers.progress_board import latest_progress, start_progress_board
    from workers.trainer import train_job

    c: TrainJob = job.config
    dataset = ctx.outputs_of(c.dataset)["dataset"]
    out = ctx.store.checkpoint_dir(job.id)
    demand = resources.train_demand(job)
    board = start_progress_board()
    try:
        ref = train_job.options(num_cpus=demand.cpus, num_gpus=demand.gpus,
                                resources=resources.train_resources).remote(
            c.train_config(str(dataset), str(out)), board)
        while not ray.wait([ref], timeout=1.0)[0]:
            ctx.progress(_train_progress(latest_progress(board)))
        raw = ray.get(ref)
        result = TrainResult.from_dict(raw)
    finally:
        ray.kill(board)
    stage = result.stage
    stage.attrs.setdefault("clips_per_second", result.clips_per_second)
    stage.attrs["checkpoints"] = ctx.store.stored_paths(stage.attrs.get("checkpoints", {}))
    # the checkpoints as the task named them (paths, or URLs for a store in object storage)
    return Outcome([stage], {"checkpoints": {str(e): raw["checkpoints"][str(e)] for e in sorted(result.checkpoints)}},
                   device=result.resolved.get("device"))


def model_spec(job: Job, ctx: JobContext) -> dict:
    """The checkpoint an evaluate or diagnose job measures (a calibration diagnose job: the noisy oracle)."""
    c: EvaluateJob | DiagnoseJob = job.config
    if isinstance(c, DiagnoseJob) and c.is_reference:
        return {"kind": "oracle", "task": c.task, "dataset": str(ctx.outputs_of(c.dataset)["dataset"]),
                "split_seed": c.split_seed, "sigma": c.sigma, "noise_seed": c.diagnostics.seed}
    path = ctx.outputs_of(c.train)["checkpoints"][str(c.epoch)]
    return {"kind": "checkpoint", "path": path, "split_seed": c.split_seed}


def run_evaluate(job: Job, ctx: JobContext, resources: Resources) -> Outcome:
    from workers.evaluation import evaluate, evaluate_reference

    c: EvaluateJob = job.config
    dataset = ctx.outputs_of(c.dataset)["dataset"]
    progress = lambda done, total: ctx.progress(f"{done}/{total} episodes")  # noqa: E731
    if c.is_reference:  # the oracle or a model-free controller on the dataset's evaluation episodes
        result = evaluate_reference(c.reference, dataset, c.seeds, c.episodes, workers=resources.sim_workers,
                                    solver=c.solver or CEMConfig(), progress=progress, warm_start=c.warm_start,
                                    split_seed=c.split_seed, budget=c.budget)
    else:
        result = evaluate(model_spec(job, ctx), dataset, c.seeds, c.episodes, workers=resources.sim_workers,
                          solver=c.solver, progress=progress, warm_start=c.warm_start, split_seed=c.split_seed,
                          budget=c.budget, server_gpus=resources.server_gpus,
                          server_resources=resources.server_resources)
    return Outcome([result])


def run_diagnose(job: Job, ctx: JobContext, resources: Resources) -> Outcome:
    from workers.diagnostics import run_diagnostics

    c: DiagnoseJob = job.config
    dataset = ctx.outputs_of(c.dataset)["dataset"]
    results = run_diagnostics(model_spec(job, ctx), dataset, list(c.run), c.diagnostics,
                              workers=resources.sim_workers,
                              server_options={"num_gpus": resources.server_gpus,
                                              "resources": resources.server_resources},
                              progress=lambda stage, done, total: ctx.progress(f"{stage} {done}/{total}"))
    return Outcome(list(results.values()))  # one stage per diagnostic and real cost (plan_real.pose, ...)


def run_aggregate(job: Job, ctx: JobContext, resources: Resources) -> Outcome:
    """The sweep's paired statistics (every arm vs the baseline) and its report with figures."""
    from orchestrator.report import shown_comparisons, write_report

    t = time.perf_counter()
    c: AggregateJob = job.config
    name, baseline = c.sweep, c.baseline
    rows = [r for r in shown_comparisons(ctx.store, name, baseline) if r.comparison is not None]
    stage = StageResult("aggregate", attrs={"sweep": name, "baseline": baseline})
    stage.add_array("task", ("comparison",), np.asarray([r.task for r in rows], dtype=str))
    stage.add_array("epoch", ("comparison",), np.asarray([-1 if r.epoch is None else r.epoch for r in rows]))
    stage.add_array("metric", ("comparison",), np.asarray([r.metric for r in rows], dtype=str))
    stage.add_array("real_cost", ("comparison",), np.asarray([r.real_cost or "" for r in rows], dtype=str))
    stage.add_array("variant", ("comparison",), np.asarray([r.comparison.variant for r in rows], dtype=str))
    stage.add_array("solver", ("comparison",), np.asarray([r.solver or "" for r in rows], dtype=str))
    stage.add_array("test", ("comparison",), np.asarray([r.comparison.test for r in rows], dtype=str))
    for field in ("seeds", "n", "excluded", "mean", "baseline_mean", "diff", "ci_low", "ci_high", "p_t", "p_wilcoxon",
                  "p_t_holm", "p_wilcoxon_holm", "unit_p_t", "unit_p_t_holm", "boot_ci_low", "boot_ci_high",
                  "seed_diff_std", "family"):
        stage.add_array(field, ("comparison",), np.asarray([getattr(r.comparison, field) for r in rows], dtype=float))
    report = write_report(ctx.store, ctx.store.report_dir(name), sweeps=[name])
    ctx.store.publish_output(ctx.store.report_dir(name), last=())
    stage.attrs["seconds"] = time.perf_counter() - t
    return Outcome([stage], {"report": str(report)})


def _dataset_present(job: Job, record: dict) -> bool:
    from dalewm.object_storage import exists

    return bool(record.get("outputs", {}).get("dataset")) and exists(record["outputs"]["dataset"])


def _checkpoints_present(job: Job, record: dict) -> bool:
    checkpoints = record.get("outputs", {}).get("checkpoints")
    from dalewm.object_storage import exists

    return bool(checkpoints) and all(exists(p) for p in checkpoints.values())


def _always(job: Job, record: dict) -> bool:
    return True


def _evaluate_demand(job: Job, r: Resources) -> Demand:
    # a reference needs no model server: the oracle plans on the CPU, the controllers need no model
    return Demand(r.sim_workers, 0.0 if job.config.is_reference else r.server_gpus)


@dataclass(frozen=True)
class KindSpec:
    """Everything the orchestrator knows about one kind of job."""

    config: type[Config]
    """the typed configuration its jobs carry (orchestrator.job_graph.CONFIG_TYPES)"""
    consumes: tuple[JobKind, ...]
    """the kinds of the jobs it depends on"""
    run: Callable[[Job, JobContext, Resources], Outcome]
    demand: Callable[[Job, Resources], Demand]
    """the CPUs and GPUs it holds while it runs (admission control)"""
    reusable: Callable[[Job, dict], bool] = _always
    """whether a finished record still counts (the files it produced are there)"""
    reads_store: bool = False
    """it reads other jobs' records, so buffered records are flushed before it starts"""


KINDS: dict[JobKind, KindSpec] = {
    JobKind.COLLECT: KindSpec(CONFIG_TYPES[JobKind.COLLECT], (), run_collect,
                              lambda job, r: Demand(r.collect_workers, 0.0), _dataset_present),
    JobKind.TRAIN: KindSpec(CONFIG_TYPES[JobKind.TRAIN], (JobKind.COLLECT,), run_train,
                            lambda job, r: r.train_demand(job), _checkpoints_present),
    JobKind.EVALUATE: KindSpec(CONFIG_TYPES[JobKind.EVALUATE], (JobKind.COLLECT, JobKind.TRAIN), run_evaluate,
                               _evaluate_demand),
    JobKind.DIAGNOSE: KindSpec(CONFIG_TYPES[JobKind.DIAGNOSE], (JobKind.COLLECT, JobKind.TRAIN), run_diagnose,
                               lambda job, r: Demand(r.sim_workers, 0.0 if job.config.is_reference else r.server_gpus)),
    JobKind.AGGREGATE: KindSpec(CONFIG_TYPES[JobKind.AGGREGATE], (JobKind.TRAIN, JobKind.EVALUATE, JobKind.DIAGNOSE),
                                run_aggregate, lambda job, r: Demand(0.0, 0.0), reads_store=True),
}


def runners(resources: Resources) -> dict:
    """kind -> runner(job, ctx), bound to the sweep's resources (what the scheduler calls)."""
    return {kind: functools.partial(spec.run, resources=resources) for kind, spec in KINDS.items()}


def reusable(job: Job, record: dict) -> bool:
    return KINDS[job.kind].reusable(job, record)


def reads_store(job: Job) -> bool:
    return KINDS[job.kind].reads_store
