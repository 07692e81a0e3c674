"""``orchestrator train``: one job in-process with per-epoch summaries; one clear line for bad input."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch
import zarr

from dalewm.data.dataset import split_episodes
from dalewm.model.checkpoint import save_checkpoint
from dalewm.model.config import PRESETS
from dalewm.model.objective import Objective
from dalewm.model.world_model import LeWorldModel
from orchestrator.cli import main


def _argv(ds_path, out, *extra, variant="dalewm"):
    return ["train", "--dataset", str(ds_path), "--variant", variant, "--out", str(out), "--preset", "tiny",
            "--threads", "1", "--max-val-steps", "1", *extra]


def test_train_prints_a_summary_per_epoch_and_writes_checkpoints(tiny_tworoom, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(_argv(tiny_tworoom.path, out, "--epochs", "2", "--max-steps-per-epoch", "2", "--beta", "0.3")) == 0
    stdout = capsys.readouterr().out
    lines = [ln for ln in stdout.splitlines() if ln.startswith("epoch ")]
    assert [ln.split(":")[0] for ln in lines] == ["epoch 1", "epoch 2"]
    for name in ("loss_total=", "loss_pred=", "loss_sigreg=", "loss_inverse=", "loss_goal=", "val_loss_pred=",
                 "clips/s"):
        assert name in lines[0]
    assert "loss_reward" not in stdout
    assert sorted(p.name for p in out.glob("epoch_*.ckpt")) == ["epoch_001.ckpt", "epoch_002.ckpt"]
    assert (out / "train_result.json").is_file() and (out / "losses.csv").is_file()
    from dalewm.model.checkpoint import load_checkpoint

    assert load_checkpoint(out / "epoch_002.ckpt").objective == Objective.of("dalewm", beta=0.3)


def _copy(ds, tmp_path, name):
    dst = tmp_path / name
    shutil.copytree(ds.path, dst)
    return dst


@pytest.fixture()
def mismatched_checkpoint(tiny_tworoom, tmp_path):
    """A valid checkpoint of another model size (small preset) for the same data."""
    split = split_episodes(tiny_tworoom.num_episodes, 0)
    model = LeWorldModel(PRESETS["small"], tiny_tworoom.raw_action_dim, Objective.of("dalewm"))
    return save_checkpoint(tmp_path / "small.ckpt", model, preset="small",
                           norm=tiny_tworoom.norm_stats(split.train), dataset=tiny_tworoom.identity(),
                           task=tiny_tworoom.task, epoch=1, global_step=0, train={"seed": 0}, split=split.to_dict())


def test_bad_input_gives_one_line_and_exit_2(tiny_tworoom, tmp_path, capsys, mismatched_checkpoint):
    missing = _copy(tiny_tworoom, tmp_path, "missing")
    shutil.rmtree(missing / "action")
    junk = tmp_path / "junk.ckpt"
    junk.write_bytes(b"\x00" * 100)
    ds = tiny_tworoom.path
    cases = {
        "unknown variant": (_argv(ds, tmp_path / "o", variant="lewm_plus"), "--variant: lewm_plus: unknown variant"),
        "negative weight": (_argv(ds, tmp_path / "o", "--beta", "-0.1"), "--beta: -0.1: must be a finite number >= 0"),
        "weight without head": (_argv(ds, tmp_path / "o", "--alpha", "0.1", variant="lewm"), "no inverse head"),
        "unknown preset": (_argv(ds, tmp_path / "o", "--preset", "huge"), "--preset: huge: unknown preset"),
        "zero epochs": (_argv(ds, tmp_path / "o", "--epochs", "0"), "--epochs: 0: must be at least 1"),
        "missing array": (_argv(missing, tmp_path / "o"), "action: dataset is missing this array"),
        "wrong resolution": (_argv(ds, tmp_path / "o", "--preset", "small"), "resolution"),
        "no dataset": (_argv(tmp_path / "nowhere", tmp_path / "o"), "no such dataset directory"),
        "mismatched checkpoint": (_argv(ds, tmp_path / "o", "--init-from", str(mismatched_checkpoint)),
                                  "does not match the configured model"),
        "corrupt checkpoint": (_argv(ds, tmp_path / "o", "--init-from", str(junk)), "not a readable checkpoint"),
    }
    for name, (argv, fragment) in cases.items():
        assert main(argv) == 2, name
        err = capsys.readouterr().err.strip()
        assert err.startswith("orchestrator train: error:") and len(err.splitlines()) == 1, (name, err)
        assert fragment in err, (name, err)
    assert not (tmp_path / "o").exists()


def test_a_nan_loss_exits_1_naming_step_and_term(tiny_tworoom, tmp_path, capsys):
    poisoned = _copy(tiny_tworoom, tmp_path, "poisoned")
    split = split_episodes(tiny_tworoom.num_episodes, 0)
    arr = zarr.open_array(str(poisoned / "task_state"), mode="r+")
    values = arr[:]
    for e in split.train:  # every training clip's first frame gets a NaN diagnostic state
        start = tiny_tworoom.episode_offset[e]
        values[start:start + tiny_tworoom.episode_length[e]] = np.nan
    arr[:] = values
    code = main(_argv(poisoned, tmp_path / "run", "--no-progress", variant="all_heads"))
    assert code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == "orchestrator train: error: non-finite loss at step 1 (epoch 1): loss_reward = nan"
    assert not (tmp_path / "run" / "train_result.json").exists()


def test_torch_state_is_left_as_found(tiny_tworoom, tmp_path):
    threads = torch.get_num_threads()
    assert main(_argv(tiny_tworoom.path, tmp_path / "run", "--max-steps-per-epoch", "1", "--no-progress",
                      "--threads", "1", variant="lewm")) == 0
    assert torch.get_num_threads() == threads
