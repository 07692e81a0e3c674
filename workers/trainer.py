"""Training as a Ray task around dalewm.train.fit.

The caller sizes the task: ``train_job.options(num_gpus=1).remote(cfg)`` trains on the GPU that Ray
assigns (bf16 mixed precision), ``num_gpus=0`` on the CPU (float32). The task is idempotent, as Ray's
at-least-once retries need: a finished run in ``out`` (train_result.json with the same configuration)
is returned as it is, and an interrupted one is replaced.
"""

from __future__ import annotations

import os
import shutil
import uuid
from pathlib import Path

import ray

from dalewm import object_storage as remote
from dalewm.errors import InputError
from dalewm.object_storage import is_remote
from dalewm.train import RESULT_NAME, TrainConfig, fit, read_train_result


def device_for_task() -> str:
    """'cuda' when Ray assigned this task a GPU, else 'cpu'."""
    return "cuda" if ray.get_gpu_ids() else "cpu"


def _same_run(done, config: TrainConfig) -> bool:
    """Whether a finished run trained ``config``: the same settings on a dataset of the same content."""
    from dalewm.data.dataset import open_dataset

    try:
        same = TrainConfig.from_dict(done.config).training()
    except ValueError:
        return False
    trained_on = (done.resolved.get("dataset") or {}).get("fingerprint")
    return same == config.training() and trained_on == open_dataset(
        config.dataset).attrs.get("fingerprint")


def run_training(cfg: TrainConfig, board=None) -> dict:
    """Train (or return the finished run of) ``cfg`` on this task's device; returns TrainResult.to_dict().
    ``board``: a ``ProgressBoard`` that receives the step-level progress (fire and forget). An ``out`` in
    object storage is trained into a scratch directory of this node and uploaded when finished."""
    if is_remote(cfg.out):
        return _run_remote(cfg, board)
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


def _run_remote(cfg: TrainConfig, board) -> dict:
    """A run whose ``out`` is a URL: a finished run there (its ``train_result.json``, uploaded last) is
    fetched and returned; otherwise the run trains into a scratch directory, is uploaded with its result
    last, and becomes this node's cached copy. The result names its files by URL, for every node."""
    url = remote.normalize(cfg.out)
    trained_on = None   # the node, when the run trains here (as the local branch records it)
    if remote.exists(remote.join(url, RESULT_NAME)):
        local = remote.fetch(url)
    else:
        local = remote.cache_root() / "scratch" / uuid.uuid4().hex
        try:
            trained = run_training(TrainConfig(**(cfg.to_dict() | {"out": str(local)})), board)
            trained_on = trained["stage"]["attrs"].get("node_id")
            remote.publish(local, url, last=[RESULT_NAME])
            cached = remote.local_path(url)
            cached.parent.mkdir(parents=True, exist_ok=True)
            if not cached.exists():
                os.rename(local, cached)
            local = cached
        finally:
            if local.parent.name == "scratch":
                shutil.rmtree(local, ignore_errors=True)
    done = read_train_result(local)
    if done is None or not _same_run(done, TrainConfig(**(cfg.to_dict() | {"out": str(local)}))):
        raise InputError(url, "out", "holds a finished training run of another configuration")
    done.out = url
    done.checkpoints = {e: remote.join(url, Path(p).name) for e, p in done.checkpoints.items()}
    done.stage.attrs["checkpoints"] = {str(e): p for e, p in done.checkpoints.items()}
    result = done.to_dict()
    if trained_on is not None:
        result["stage"]["attrs"]["node_id"] = trained_on
    return result


@ray.remote(num_cpus=1, num_gpus=0, max_retries=1)
def train_job(cfg: TrainConfig, board=None) -> dict:
    """Ray task: one training job (``device`` is chosen here, from what Ray assigned)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    return run_training(cfg, board)
