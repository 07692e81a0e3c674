"""What each kind of job does: the bridge from a job's resolved configuration to the workers' functions.

collect   -> workers.collector.collect_dataset into STORE/datasets/<id> (a complete matching dataset is reused)
train     -> workers.trainer.train_job (a Ray task sized with the sweep's CPUs / GPUs) into STORE/checkpoints/<id>
evaluate  -> workers.evaluation.evaluate on the chosen checkpoint (model server + simulation workers), or
             workers.evaluation.evaluate_reference for a reference job (oracle, greedy, random: no checkpoint)
diagnose  -> workers.diagnostics.run_diagnostics on the chosen checkpoint
aggregate -> paired statistics of the sweep and its Markdown report in STORE/reports/<sweep name>

Each returns an ``Outcome``: StageResults for the store and the files it produced.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path

import numpy as np

from dalewm.data.collect import CollectConfig
from dalewm.results import StageResult
from orchestrator.scheduler import Demand, JobContext, Outcome
from orchestrator.sweep import Job, JobGraph, is_reference_job


class Resources:
    """The sweep's resource requests, clamped to what the cluster has (no GPU on a CPU machine)."""

    def __init__(self, graph: JobGraph, capacity: Demand):
        r = graph.sweep.resources
        self.capacity = capacity
        self.sim_workers = max(1, min(r.sim_workers, int(capacity.cpus) or 1))
        self.train_cpus = max(1, min(r.train_cpus, int(capacity.cpus) or 1))
        self.train_gpus = min(float(r.gpus_per_train), capacity.gpus)
        self.server_gpus = min(float(r.model_server_gpus), capacity.gpus)

    def demand(self, job: Job) -> Demand:
        if job.kind == "train":
            return Demand(self.train_cpus, self.train_gpus)
        if job.kind == "collect":
            return Demand(self.sim_workers, 0.0)
        if job.kind == "evaluate" and is_reference_job(job):
            return Demand(self.sim_workers, 0.0)  # the oracle runs on the CPU; the controllers need no model
        if job.kind in ("evaluate", "diagnose"):
            return Demand(self.sim_workers, self.server_gpus)
        return Demand(0.0, 0.0)


def _collect_config(c: dict) -> CollectConfig:
    return CollectConfig(task=c["task"], policy=c["policy"], episodes=int(c["episodes"]),
                         resolution=int(c["resolution"]), seed=int(c["seed"]), max_steps=c["max_steps"])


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


def run_collect(resources: Resources):
    def run(job: Job, ctx: JobContext) -> Outcome:
        from workers.collector import collect_dataset

        cfg = _collect_config(job.config)
        out = ctx.store.dataset_dir(job.id)
        if complete_dataset(out, cfg):
            ctx.progress("reusing the collected dataset")
        else:
            collect_dataset(cfg, out, workers=resources.sim_workers, overwrite=True,
                            progress=lambda n: ctx.progress(f"{n}/{cfg.episodes} episodes"))
        return Outcome([dataset_stage(out)], {"dataset": str(out)})
    return run


def train_config(job: Job, dataset: str, out: Path) -> dict:
    c = job.config
    return {"dataset": dataset, "out": str(out), "variant": c["variant"], "alpha": c["alpha"], "beta": c["beta"],
            "lambda_sig": c["lambda_sig"], "preset": c["preset"], "epochs": c["epochs"], "seed": c["seed"],
            "lr": c["lr"], "batch_size": c["batch_size"], "max_steps_per_epoch": c["max_steps_per_epoch"],
            "max_val_steps": c["max_val_steps"], "schedule_epochs": c["schedule_epochs"],
            "bn_recalibration_batches": c["bn_recalibration_batches"], "split_seed": c["split_seed"]}


def _epochs_done(out: Path) -> int:
    try:
        with open(out / "losses.csv") as f:
            return max(0, sum(1 for _ in csv.reader(f)) - 1)
    except OSError:
        return 0


def _train_progress(out: Path, epochs: int) -> str:
    from dalewm.train import PROGRESS_NAME
    from dalewm.training.progress import read_progress

    live = read_progress(out / PROGRESS_NAME)
    epoch = min(epochs, _epochs_done(out) + 1)
    if live and int(live.get("epoch", 0)) == epoch:
        return f"epoch {epoch}/{epochs} step {live['step']}/{live['steps']} loss {live['loss']:.4g}"
    return f"epoch {epoch}/{epochs}"


def run_train(resources: Resources):
    def run(job: Job, ctx: JobContext) -> Outcome:
        import ray

        from dalewm.train import TrainResult
        from workers.trainer import train_job

        dataset = ctx.outputs_of(job.config["dataset"])["dataset"]
        out = ctx.store.checkpoint_dir(job.id)
        ref = train_job.options(num_cpus=resources.train_cpus, num_gpus=resources.train_gpus).remote(
            train_config(job, dataset, out))
        epochs = job.config["epochs"]
        while not ray.wait([ref], timeout=1.0)[0]:
            ctx.progress(_train_progress(out, epochs))
        result = TrainResult.from_dict(ray.get(ref))
        stage = result.stage
        stage.attrs.setdefault("clips_per_second", result.clips_per_second)
        return Outcome([stage], {"checkpoints": {str(e): str(p) for e, p in sorted(result.checkpoints.items())}},
                       device=result.resolved.get("device"))
    return run


def checkpoint_of(job: Job, ctx: JobContext) -> str:
    outputs = ctx.outputs_of(job.config["train"])
    return outputs["checkpoints"][str(job.config["epoch"])]


def model_spec(job: Job, ctx: JobContext) -> dict:
    return {"kind": "checkpoint", "path": checkpoint_of(job, ctx), "split_seed": int(job.config["split_seed"])}


def run_evaluate(resources: Resources):
    def run(job: Job, ctx: JobContext) -> Outcome:
        from dalewm.planning.cem import CEMConfig
        from workers.evaluation import evaluate

        c = job.config
        dataset = ctx.outputs_of(c["dataset"])["dataset"]
        if is_reference_job(job):
            return Outcome([run_reference(job, dataset, resources, ctx)])
        result = evaluate(model_spec(job, ctx), dataset, list(c["seeds"]), int(c["episodes"]),
                          workers=resources.sim_workers, cem=CEMConfig(**c["cem"]),
                          progress=lambda done, total: ctx.progress(f"{done}/{total} episodes"),
                          split_seed=int(c["split_seed"]), budget=int(c["budget"]),
                          server_gpus=resources.server_gpus)
        return Outcome([result])
    return run


def run_reference(job: Job, dataset: str, resources: Resources, ctx: JobContext) -> StageResult:
    """A reference job: the oracle or a model-free controller on the dataset's evaluation episodes."""
    from dalewm.planning.cem import CEMConfig
    from workers.evaluation import evaluate_reference

    c = job.config
    return evaluate_reference(c["reference"], dataset, list(c["seeds"]), int(c["episodes"]),
                              workers=resources.sim_workers, cem=CEMConfig(**c["cem"]) if "cem" in c else CEMConfig(),
                              progress=lambda done, total: ctx.progress(f"{done}/{total} episodes"),
                              split_seed=int(c["split_seed"]), budget=int(c["budget"]))


def run_diagnose(resources: Resources):
    def run(job: Job, ctx: JobContext) -> Outcome:
        from dalewm.diagnostics.config import DiagnosticsConfig
        from workers.diagnostics import run_diagnostics

        c = job.config
        dataset = ctx.outputs_of(c["dataset"])["dataset"]
        results = run_diagnostics(model_spec(job, ctx), dataset, list(c["run"]), DiagnosticsConfig(**c["diagnostics"]),
                                  workers=resources.sim_workers, server_options={"num_gpus": resources.server_gpus},
                                  progress=lambda stage, done, total: ctx.progress(f"{stage} {done}/{total}"))
        return Outcome(list(results.values()))  # one stage per diagnostic and real cost (plan_real.pose, ...)
    return run


def run_aggregate(job: Job, ctx: JobContext) -> Outcome:
    """The sweep's paired statistics (every arm vs the baseline) and its report with figures."""
    from orchestrator.report import shown_comparisons, write_report

    t = time.perf_counter()
    name, baseline = job.config["sweep"], job.config["baseline"]
    rows = [r for r in shown_comparisons(ctx.store, name, baseline) if r.comparison is not None]
    stage = StageResult("aggregate", attrs={"sweep": name, "baseline": baseline})
    stage.add_array("task", ("comparison",), np.asarray([r.task for r in rows], dtype=str))
    stage.add_array("epoch", ("comparison",), np.asarray([-1 if r.epoch is None else r.epoch for r in rows]))
    stage.add_array("metric", ("comparison",), np.asarray([r.metric for r in rows], dtype=str))
    stage.add_array("real_cost", ("comparison",), np.asarray([r.real_cost or "" for r in rows], dtype=str))
    stage.add_array("variant", ("comparison",), np.asarray([r.comparison.variant for r in rows], dtype=str))
    stage.add_array("test", ("comparison",), np.asarray([r.comparison.test for r in rows], dtype=str))
    for field in ("seeds", "n", "excluded", "mean", "baseline_mean", "diff", "ci_low", "ci_high", "p_t", "p_wilcoxon",
                  "p_t_holm", "p_wilcoxon_holm", "unit_p_t", "unit_p_t_holm", "family"):
        stage.add_array(field, ("comparison",), np.asarray([getattr(r.comparison, field) for r in rows], dtype=float))
    report = write_report(ctx.store, ctx.store.report_dir(name), sweeps=[name])
    stage.attrs["seconds"] = time.perf_counter() - t
    return Outcome([stage], {"report": str(report)})


def runners(resources: Resources) -> dict:
    return {"collect": run_collect(resources), "train": run_train(resources), "evaluate": run_evaluate(resources),
            "diagnose": run_diagnose(resources), "aggregate": run_aggregate}


def reusable(job: Job, record: dict) -> bool:
    """A finished job counts only while the files it produced are still there."""
    outputs = record.get("outputs", {})
    if job.kind == "collect":
        return Path(outputs.get("dataset", "")).is_dir()
    if job.kind == "train":
        return bool(outputs.get("checkpoints")) and all(Path(p).is_file() for p in outputs["checkpoints"].values())
    return True
