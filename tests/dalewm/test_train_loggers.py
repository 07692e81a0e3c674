"""Training logs through Lightning's loggers: losses.csv (always, one row per finished epoch, on disk at
once) and TensorBoard event files under ``out/tensorboard`` when asked for."""

from __future__ import annotations

import csv
import struct
import sys
from collections import defaultdict

import pytest

from dalewm.train import TrainConfig, fit, read_train_result
from dalewm.model.objective import VARIANTS
from dalewm.training.module import WorldModelModule
from tests.dalewm.test_train import write_dot_dataset

COLUMNS = ["epoch", "steps", "clips", "clips_per_second", "cpu_seconds", "loss_total", "loss_pred", "loss_sigreg",
           "loss_inverse", "loss_goal", "val_loss_pred", "val_clips"]


@pytest.fixture(scope="module")
def dots(tmp_path_factory):
    return write_dot_dataset(tmp_path_factory.mktemp("dots") / "data")


def _cfg(ds, out, **kw):
    base = dict(dataset=str(ds.path), out=str(out), preset="tiny", objective=VARIANTS["dalewm"], epochs=2,
                max_steps_per_epoch=2, max_val_steps=1, bn_recalibration_batches=1, threads=1)
    return TrainConfig(**(base | kw))


def _table(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


def _scalars(directory) -> dict[str, dict[int, float]]:
    """tag -> {step: value} of every scalar in the TensorBoard event files under ``directory``."""
    from tensorboardX.proto import event_pb2

    found: dict[str, dict[int, float]] = defaultdict(dict)
    for path in sorted(directory.rglob("events.out.tfevents.*")):
        data = path.read_bytes()
        at = 0
        while at < len(data):  # records: length (u64), its crc (u32), the event, the event's crc (u32)
            (length,) = struct.unpack("<Q", data[at:at + 8])
            event = event_pb2.Event.FromString(data[at + 12:at + 12 + length])
            at += 12 + length + 4
            for value in event.summary.value:
                if value.HasField("simple_value"):
                    found[value.tag][event.step] = value.simple_value
    return dict(found)


def test_losses_csv_has_its_columns_and_a_row_per_epoch_on_disk_at_each_epoch_end(dots, tmp_path):
    out = tmp_path / "run"
    rows_on_disk = []
    result = fit(_cfg(dots, out, epochs=3),
                 on_epoch=lambda row: rows_on_disk.append(len(_table(out / "losses.csv")) - 1))
    assert rows_on_disk == [1, 2, 3]
    table = _table(out / "losses.csv")
    assert table[0] == COLUMNS and len(table) == 1 + 3
    by_name = [dict(zip(table[0], r)) for r in table[1:]]
    assert [int(r["epoch"]) for r in by_name] == [1, 2, 3] and [int(r["steps"]) for r in by_name] == [2, 2, 2]
    for name in ("loss_total", "loss_goal", "val_loss_pred"):
        assert [float(r[name]) for r in by_name] == result.losses[name]
    # Lightning's own files (metrics.csv, hparams.yaml, version folders) do not appear in ``out``
    assert sorted(p.name for p in out.iterdir()) == [
        "epoch_001.ckpt", "epoch_002.ckpt", "epoch_003.ckpt", "losses.csv", "train_config.json",
        "train_result.json"]


def test_without_validation_the_validation_columns_are_absent(dots, tmp_path):
    fit(_cfg(dots, tmp_path / "run", epochs=1, max_val_steps=0))
    table = _table(tmp_path / "run" / "losses.csv")
    assert table[0] == COLUMNS[:-2] and len(table) == 2


def test_a_crash_keeps_the_finished_epochs_rows_and_events(dots, tmp_path, monkeypatch):
    finished = []
    step = WorldModelModule.training_step

    def failing_step(self, batch, batch_idx):
        if finished:
            raise RuntimeError("simulated crash in epoch 2")
        return step(self, batch, batch_idx)

    monkeypatch.setattr(WorldModelModule, "training_step", failing_step)
    with pytest.raises(RuntimeError, match="simulated crash"):
        fit(_cfg(dots, tmp_path / "run", epochs=3, logger="tensorboard"), on_epoch=finished.append)
    table = _table(tmp_path / "run" / "losses.csv")
    assert table[0] == COLUMNS and [r[0] for r in table[1:]] == ["1"]
    assert _scalars(tmp_path / "run" / "tensorboard")["loss_total"].keys() == {1}
    assert read_train_result(tmp_path / "run") is None


def test_tensorboard_writes_each_epochs_row_as_scalars_under_out(dots, tmp_path):
    out = tmp_path / "run"
    result = fit(_cfg(dots, out, logger="tensorboard"))
    assert len(list((out / "tensorboard").glob("events.out.tfevents.*"))) == 1
    scalars = _scalars(out / "tensorboard")
    assert set(COLUMNS) <= set(scalars)
    for name in ("loss_total", "loss_pred", "loss_sigreg", "val_loss_pred"):
        assert sorted(scalars[name]) == [1, 2]  # one value per epoch, the epoch as step
        assert [scalars[name][e] for e in (1, 2)] == pytest.approx(result.losses[name], rel=1e-6)
    assert len(_table(out / "losses.csv")) == 1 + 2  # losses.csv as with the default logger
    # the event files belong to the run: kept unless overwrite, and replaced with it
    with pytest.raises(ValueError, match="finished training run"):
        fit(_cfg(dots, out, logger="tensorboard"))
    fit(_cfg(dots, out, epochs=1, overwrite=True))
    assert not (out / "tensorboard").exists() and len(_table(out / "losses.csv")) == 1 + 1


def test_tensorboard_without_its_package_is_refused_before_training(dots, tmp_path, monkeypatch):
    for name in ("tensorboardX", "tensorboard"):
        monkeypatch.setitem(sys.modules, name, None)  # as if not installed
    with pytest.raises(ValueError, match=r"tensorboard extra") as err:
        fit(_cfg(dots, tmp_path / "run", logger="tensorboard"))
    assert "pip install 'dalewm-lab[tensorboard]'" in str(err.value)
    assert not (tmp_path / "run").exists()
