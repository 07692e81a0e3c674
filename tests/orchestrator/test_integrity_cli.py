"""Damaged input on the command line: ``orchestrator evaluate`` on a corrupted checkpoint or a dataset with
a missing chunk, and ``orchestrator train`` on a garbage chunk, end with one error line and exit code 2."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import zarr

from dalewm.data.dataset import DatasetWriter, EpisodeRecord, open_dataset, split_episodes
from dalewm.model.checkpoint import save_checkpoint
from dalewm.model.config import PRESETS
from dalewm.model.objective import VARIANTS
from dalewm.model.world_model import LeWorldModel
from orchestrator.cli import main

RES = 32
FEW = ["--episodes", "1", "--eval-seeds", "0"]  # what the held-out split of this small dataset supplies


@pytest.fixture
def no_ray(monkeypatch):
    """Fails the test if the command starts Ray: damaged input must be refused before."""
    import workers.runtime

    def refuse(*a, **k):
        raise AssertionError("Ray was started for damaged input")

    monkeypatch.setattr(workers.runtime, "init_ray", refuse)


@pytest.fixture
def dataset(tmp_path):
    """A small TwoRoom-shaped dataset whose pixels span several chunks."""
    rng = np.random.default_rng(0)
    w = DatasetWriter(tmp_path / "ds")
    for _ in range(40):
        action = rng.normal(size=(120, 2))
        action[-1] = np.nan
        w.append(EpisodeRecord(rng.integers(0, 256, (120, RES, RES, 3), dtype=np.uint8), action,
                               rng.normal(size=(120, 2)), rng.normal(size=(120, 2)), success=1))
    w.commit({"task": "tworoom", "policy": "expert", "seed": 0, "resolution": RES, "code_version": "test"})
    return tmp_path / "ds"


def _refused(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


def test_a_checkpoint_with_overwritten_weights_is_one_line_and_exit_2(no_ray, dataset, tmp_path, capsys):
    ds = open_dataset(dataset)
    split = split_episodes(ds.num_episodes, seed=0)
    model = LeWorldModel(PRESETS["tiny"], 2, VARIANTS["dalewm"])
    path = save_checkpoint(tmp_path / "epoch_001.ckpt", model, preset="tiny",
                           norm=ds.norm_stats(split.train), dataset=ds.identity(), task="tworoom", epoch=1,
                           global_step=1, train={"seed": 0}, split=split.to_dict())
    data = bytearray(path.read_bytes())
    weight = model.state_dict()["encoder.patch_embed.weight"].numpy().tobytes()
    start = data.find(weight)
    assert start >= 0
    data[start + 64:start + 72] = b"\x00" * 8
    path.write_bytes(bytes(data))
    err = _refused(capsys, ["evaluate", "--checkpoint", str(path), "--task", "tworoom", "--dataset", str(dataset),
                           *FEW])
    assert "epoch_001.ckpt" in err and "content hash does not match" in err
    assert torch.load(path, weights_only=True)["format"]  # torch alone still reads the damaged file


def test_a_dataset_with_a_missing_pixel_chunk_is_one_line_and_exit_2(no_ray, dataset, capsys):
    pixels = zarr.open_group(str(dataset), mode="r")["pixels"]
    assert pixels.nchunks > 1
    (dataset / "pixels" / pixels.metadata.encode_chunk_key((1, 0, 0, 0))).unlink()
    err = _refused(capsys, ["evaluate", "--model", "oracle", "--task", "tworoom", "--dataset", str(dataset), *FEW])
    assert "pixels" in err and "missing" in err


def test_training_on_a_garbage_pixel_chunk_is_one_line_and_exit_2(dataset, tmp_path, capsys):
    pixels = zarr.open_group(str(dataset), mode="r")["pixels"]
    chunk = dataset / "pixels" / pixels.metadata.encode_chunk_key((2, 0, 0, 0))
    good = chunk.read_bytes()
    chunk.write_bytes(b"\x28\xb5\x2f\xfd" + bytes(64))
    argv = ["train", "--dataset", str(dataset), "--variant", "lewm", "--out", str(tmp_path / "run"), "--preset",
            "tiny", "--threads", "1", "--epochs", "1", "--max-steps-per-epoch", "1", "--max-val-steps", "1"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    line = err.rsplit("\r", 1)[-1].strip()  # the first batch reads the frames, after the progress bar started
    assert len(line.splitlines()) == 1 and line.startswith("orchestrator train: error: ")
    assert "pixels: a chunk is corrupt" in line, line
    # nothing of the failed run is left to block the same command once the data is repaired
    assert not [p.name for p in (tmp_path / "run").glob("*")]
    chunk.write_bytes(good)
    assert main(argv) == 0
