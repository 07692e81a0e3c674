"""The training Ray task: CPU or GPU by what Ray assigns, idempotent under retries."""

from __future__ import annotations

import pytest
import torch

from dalewm.model.objective import VARIANTS
from dalewm.train import TrainResult
from dalewm.training.config import TrainConfig


def _cfg(ds, out, **kw):
    return TrainConfig(**({"dataset": str(ds.path), "out": str(out), "objective": VARIANTS["lewm"], "preset": "tiny", "epochs": 1,
                           "max_steps_per_epoch": 2, "max_val_steps": 1} | kw))


def test_train_job_on_cpu_and_a_finished_run_is_returned_not_retrained(ray_session, tiny_tworoom, tmp_path):
    from workers.trainer import train_job

    cfg = _cfg(tiny_tworoom, tmp_path / "run")
    result = TrainResult.from_dict(ray_session.get(train_job.options(num_gpus=0).remote(cfg)))
    assert result.resolved["device"] == "cpu" and result.resolved["precision"] == "32"
    assert result.total_steps == 2 and result.checkpoints[1].is_file()
    stamp = result.checkpoints[1].stat().st_mtime_ns
    again = TrainResult.from_dict(ray_session.get(train_job.options(num_gpus=0).remote(cfg)))
    assert again.losses == result.losses and result.checkpoints[1].stat().st_mtime_ns == stamp
    with pytest.raises(Exception, match="holds a finished training run of another configuration"):
        ray_session.get(train_job.options(num_gpus=0).remote(cfg.model_copy(update={"seed": 1})))


def test_train_job_uses_the_gpu_ray_assigns(ray_session, tiny_tworoom, tmp_path):
    from workers.trainer import train_job

    ref = train_job.options(num_gpus=1).remote(_cfg(tiny_tworoom, tmp_path / "gpu"))
    if torch.cuda.is_available():
        assert TrainResult.from_dict(ray_session.get(ref)).resolved["device"] == "cuda"
    else:  # the session's logical GPU has no CUDA device behind it: the job asks for cuda and says so
        with pytest.raises(Exception, match="cuda requested but no CUDA device"):
            ray_session.get(ref)


def test_progress_travels_through_ray_and_a_moved_run_is_still_the_same_run(ray_session, tiny_tworoom, tmp_path):
    """The task sends its step-level progress to a board the caller reads (no file in the run's
    directory); a finished run moved to another directory is returned with its checkpoints there."""
    import shutil

    from workers.progress_board import latest_progress, start_progress_board
    from workers.trainer import train_job

    board = start_progress_board()
    cfg = _cfg(tiny_tworoom, tmp_path / "run", epochs=2)
    result = TrainResult.from_dict(ray_session.get(train_job.options(num_gpus=0).remote(cfg, board)))
    live = latest_progress(board)
    rate, share = live.pop("steps_per_second"), live.pop("cpu_share")
    assert live == {"epoch": 2, "epochs": 2, "step": 2, "steps": 2,
                    "loss": pytest.approx(result.losses["loss_total"][-1], rel=1e-6)}
    assert rate > 0 and share > 0   # the epoch's rate and the task's CPU seconds per wall second
    from orchestrator.job_kinds import _train_progress

    assert _train_progress(live | {"steps_per_second": 1.25, "cpu_share": 0.97}).endswith(
        "step 2/2 loss %.4g 1.25 steps/s cpu 0.97" % live["loss"])
    assert not any(p.suffix in (".json",) and "progress" in p.name for p in (tmp_path / "run").iterdir())
    ray_session.kill(board)
    shutil.move(tmp_path / "run", tmp_path / "moved")
    again = TrainResult.from_dict(ray_session.get(train_job.options(num_gpus=0).remote(
        cfg.model_copy(update={"out": str(tmp_path / "moved")}))))
    assert again.losses == result.losses
    assert again.checkpoints == {1: tmp_path / "moved" / "epoch_001.ckpt", 2: tmp_path / "moved" / "epoch_002.ckpt"}


def test_a_data_parallel_training_runs_inside_the_ray_task_and_reports_through_it(ray_session, tiny_tworoom,
                                                                                   tmp_path):
    """devices=2: the task spawns two gloo processes; rank 0's progress reaches the board from the task."""
    from workers.progress_board import latest_progress, start_progress_board
    from workers.trainer import train_job

    board = start_progress_board()
    cfg = _cfg(tiny_tworoom, tmp_path / "ddp", devices=2)
    result = TrainResult.from_dict(ray_session.get(train_job.options(num_cpus=2, num_gpus=0).remote(cfg, board)))
    assert result.resolved["device"] == "cpu" and result.resolved["batch_size_per_process"] == 16
    assert result.total_steps == 2 and result.checkpoints[1].is_file() and result.config["devices"] == 2
    assert latest_progress(board)["step"] == 2
    ray_session.kill(board)
