"""Resumable training: a training interrupted at a chosen step and rerun continues from its last
resumable state, and on CPU ends with the same checkpoints, bit for bit, as an uninterrupted run."""

from __future__ import annotations

import csv
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch

from dalewm.errors import InputError
from dalewm.train import fit, read_train_result
from dalewm.training.module import WorldModelModule
from dalewm.training.resume import RESUME_NAME
from tests.dalewm.test_train import _cfg, write_dot_dataset

LOSS_COLUMNS = ("epoch", "steps", "clips", "loss_total", "loss_pred", "loss_sigreg", "loss_inverse", "loss_goal",
                "val_loss_pred", "val_clips")


@pytest.fixture(scope="module")
def dots(tmp_path_factory):
    return write_dot_dataset(tmp_path_factory.mktemp("dots") / "data")   # 11 steps per epoch at batch 32


@pytest.fixture(scope="module")
def uninterrupted(dots, tmp_path_factory):
    out = tmp_path_factory.mktemp("whole") / "run"
    return fit(_cfg(dots, out, epochs=3, resume_every_steps=4))


class Stop(RuntimeError):
    pass


def _interrupt_at(monkeypatch, step: int) -> None:
    """The training dies after optimiser step ``step`` (after that step's resumable state, if any)."""
    def end(self, outputs, batch, batch_idx):
        if self.global_step == step:
            raise Stop(f"stopped at step {step}")
    monkeypatch.setattr(WorldModelModule, "on_train_batch_end", end, raising=False)


def _assert_same_tensors(a, b, where=""):
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b), where
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            _assert_same_tensors(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same_tensors(x, y, f"{where}[{i}]")
    elif where.endswith((".out", ".dataset", ".content_sha256", ".resume_every_steps", ".code_version")) \
            or "clips_per_second" in where or "cpu_seconds" in where:
        pass   # where a run's files are (which the content hash covers), how often it saved, the code that
        # wrote the checkpoint (a resumed run's own), how fast it ran
    else:
        assert a == b, where


def _losses(path):
    with open(path / "losses.csv") as f:
        return [{c: r[c] for c in LOSS_COLUMNS} for r in csv.DictReader(f)]


def _assert_same_run(run, whole):
    assert run.losses == whole.losses and run.steps_per_epoch == whole.steps_per_epoch
    assert run.resolved["data_order"] == whole.resolved["data_order"]
    for epoch, path in whole.checkpoints.items():
        _assert_same_tensors(torch.load(run.checkpoints[epoch], weights_only=False),
                             torch.load(path, weights_only=False), f"epoch {epoch}")
    assert _losses(run.out) == _losses(whole.out)
    assert not (run.out / RESUME_NAME).exists()


@pytest.mark.parametrize("step, every", [(6, 4), (17, 4), (15, 0), (11, 4)],
                         ids=["mid-epoch-1", "mid-epoch-2", "epoch-ends-only", "at-an-epoch-end"])
def test_an_interrupted_training_resumes_to_the_same_checkpoints(dots, uninterrupted, tmp_path, monkeypatch,
                                                                 step, every):
    out = tmp_path / "run"
    with monkeypatch.context() as m:
        _interrupt_at(m, step)
        with pytest.raises(Stop):
            fit(_cfg(dots, out, epochs=3, resume_every_steps=every))
    assert (out / RESUME_NAME).is_file() and read_train_result(out) is None
    progress = []
    run = fit(_cfg(dots, out, epochs=3, resume_every_steps=every), on_progress=progress.append)
    _assert_same_run(run, uninterrupted)
    saved_at = (step // every) * every if every else (step // 11) * 11
    assert progress and all(p["resumed_at"] == saved_at for p in progress)


def test_a_killed_training_process_resumes_to_the_same_checkpoints(dots, uninterrupted, tmp_path):
    """A real kill: the training process ends with os._exit in the middle of epoch 2, nothing cleaned up."""
    out = tmp_path / "run"
    script = textwrap.dedent(f"""
        import os
        from dalewm.training.module import WorldModelModule
        from tests.dalewm.test_train import _cfg
        from dalewm.data.dataset import open_dataset
        from dalewm.train import fit

        def end(self, outputs, batch, batch_idx):
            if self.global_step == 14:
                os._exit(9)
        WorldModelModule.on_train_batch_end = end
        fit(_cfg(open_dataset({str(dots.path)!r}), {str(out)!r}, epochs=3, resume_every_steps=4))
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600,
                          cwd=Path(__file__).resolve().parents[2])
    assert done.returncode == 9, done.stderr[-2000:]
    assert (out / RESUME_NAME).is_file() and not (out / "train_result.json").exists()
    _assert_same_run(fit(_cfg(dots, out, epochs=3, resume_every_steps=4)), uninterrupted)


def test_an_interrupted_run_of_another_configuration_is_not_resumed(dots, tmp_path, monkeypatch):
    out = tmp_path / "run"
    with monkeypatch.context() as m:
        _interrupt_at(m, 5)
        with pytest.raises(Stop):
            fit(_cfg(dots, out, epochs=2, resume_every_steps=4))
    with pytest.raises(InputError, match="interrupted training run"):
        fit(_cfg(dots, out, epochs=2, resume_every_steps=4, lr=1e-3))   # another training: not resumed
    with pytest.raises(InputError, match="interrupted training run"):
        fit(_cfg(dots, out, epochs=2, resume_every_steps=4, resume=False))   # asked to start over, no overwrite
    progress = []
    run = fit(_cfg(dots, out, epochs=2, resume_every_steps=4, resume=False, overwrite=True),
              on_progress=progress.append)
    assert run.total_steps == 22 and all("resumed_at" not in p for p in progress)
