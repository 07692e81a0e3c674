"""Training as a Ray task around dalewm.train.fit.

The caller sizes the task: ``train_job.options(num_gpus=1).remote(cfg)`` trains on the GPU that Ray
assigns (bf16 mixed precision), ``num_gpus=0`` on the CPU (float32). The task is idempotent, as Ray's
at-least-once retries need: a finished run in ``out`` (train_result.json with the same configuration)
is returned as it is, and an interrupted one is replaced.
"""

from __future__ import annotations

import os

import ray

from dalewm.errors import InputError
from dalewm.train import TrainConfig, fit, read_train_result


def device_for_task() -> str:
    """'cuda' when Ray assigned this task a GPU, else 'cpu'."""
    return "cuda" if ray.get_gpu_ids() else "cpu"


_RUN_ONLY = {"device", "overwrite", "progress", "threads"}  # how a run executes, not what it trains
_PLACES = {"dataset", "out"}  # where its files are: a moved store keeps its runs (the data is compared by content)


def _same_run(done, config: TrainConfig) -> bool:
    """Whether a finished run trained ``config``: the same settings on a dataset of the same content."""
    from dalewm.data.dataset import open_dataset

    try:
        same = TrainConfig.from_dict(done.config).model_dump(exclude=_RUN_ONLY | _PLACES)
    except ValueError:
        return False
    trained_on = (done.resolved.get("dataset") or {}).get("fingerprint")
    return same == config.model_dump(exclude=_RUN_ONLY | _PLACES) and trained_on == open_dataset(
        config.dataset).attrs.get("fingerprint")


def run_training(cfg: TrainConfig, board=None) -> dict:
    """Train (or return the finished run of) ``cfg`` on this task's device; returns TrainResult.to_dict().
    ``board``: a ``ProgressBoard`` that receives the step-level progress (fire and forget)."""
    config = TrainConfig(**(cfg.to_dict() | {"device": device_for_task(), "overwrite": True, "progress": False}))
    done = read_train_result(config.out)
    if done is not None:
        if not _same_run(done, config):
            raise InputError(config.out, "out", "holds a finished training run of another configuration")
        return done.to_dict()
    if config.device == "cpu" and config.threads is None:
        cpus = int(float(ray.get_runtime_context().get_assigned_resources().get("CPU", 1)))
        config = TrainConfig(**(config.to_dict() | {"threads": max(1, cpus)}))
    report = (lambda record: board.put.remote(record)) if board is not None else None
    result = fit(config, on_progress=report).to_dict()
    result["stage"]["attrs"]["node_id"] = ray.get_runtime_context().get_node_id()  # where it trained (provenance)
    return result


@ray.remote(num_cpus=1, num_gpus=0, max_retries=1)
def train_job(cfg: TrainConfig, board=None) -> dict:
    """Ray task: one training job (``device`` is chosen here, from what Ray assigned)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    return run_training(cfg, board)
