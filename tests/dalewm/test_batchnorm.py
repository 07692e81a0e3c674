"""BatchNorm recalibration: checkpoints carry statistics of their own weights, not a lagging average."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from dalewm.data.clips import ClipDataset
from dalewm.data.dataset import split_episodes
from dalewm.model.checkpoint import load_checkpoint
from dalewm.model.config import PRESETS
from dalewm.model.objective import VARIANTS
from dalewm.model.world_model import LeWorldModel
from dalewm.train import TrainConfig, fit
from dalewm.training.batchnorm import recalibrate_batchnorm
from dalewm.training.data import ClipBatches


@pytest.fixture(scope="module")
def batches(tiny_tworoom):
    split = split_episodes(tiny_tworoom.num_episodes, 0)
    clips = ClipBatches(ClipDataset(tiny_tworoom, split.train, tiny_tworoom.norm_stats(split.train)))
    return [clips.__getitems__(list(range(i, i + 16))) for i in (0, 16, 32)]


def _norms(model):
    return [m for m in model.modules() if isinstance(m, nn.BatchNorm1d)]


def test_statistics_are_the_exact_average_over_the_batches(batches):
    model = LeWorldModel(PRESETS["tiny"], 2, VARIANTS["lewm"], seed=0)
    first = _norms(model)[0]
    first.running_mean.fill_(50.0)  # stale statistics, far from the activations
    seen = []
    handle = first.register_forward_hook(lambda mod, inp, out: seen.append(inp[0].detach().clone()))
    rng_before = torch.get_rng_state()
    assert recalibrate_batchnorm(model, batches, "cpu") == 3
    handle.remove()
    assert torch.equal(torch.get_rng_state(), rng_before)  # no dropout masks, no random draws
    expected = torch.stack([h.mean(0) for h in seen]).mean(0)  # equal-size batches: mean of batch means
    torch.testing.assert_close(first.running_mean, expected, rtol=1e-5, atol=1e-6)
    assert int(first.num_batches_tracked) == 3 and first.momentum == 0.1 and model.training


def test_eval_mode_then_matches_training_mode_on_a_calibration_batch(batches):
    model = LeWorldModel(PRESETS["tiny"], 2, VARIANTS["lewm"], seed=0)
    for norm in _norms(model):
        norm.running_mean.fill_(3.0)
        norm.running_var.fill_(9.0)
    pixels = batches[0]["pixels"]
    with torch.no_grad():
        model.train()
        z_train = model.encode_pixels(pixels)
        model.eval()
        z_stale = model.encode_pixels(pixels)
        recalibrate_batchnorm(model, batches[:1], "cpu")
        model.eval()
        z_eval = model.encode_pixels(pixels)
    assert (z_stale - z_train).abs().mean() > 10 * (z_eval - z_train).abs().mean()
    torch.testing.assert_close(z_eval, z_train, rtol=0.05, atol=0.05)  # unbiased vs biased variance only


def test_fit_checkpoints_carry_recalibrated_statistics(tiny_tworoom, tmp_path):
    common = dict(dataset=str(tiny_tworoom.path), preset="tiny", objective=VARIANTS["lewm"], epochs=1, seed=0,
                  max_steps_per_epoch=4, max_val_steps=0, threads=1)
    on = load_checkpoint(fit(TrainConfig(out=str(tmp_path / "on"), bn_recalibration_batches=2, **common))
                         .checkpoints[1]).model()
    off = load_checkpoint(fit(TrainConfig(out=str(tmp_path / "off"), bn_recalibration_batches=0, **common))
                          .checkpoints[1]).model()
    assert [int(n.num_batches_tracked) for n in _norms(on)] == [2, 2]   # recomputed after the last step
    assert [int(n.num_batches_tracked) for n in _norms(off)] == [4, 4]  # the running average of 4 steps
    # the weights are the same: recalibration touches only the statistics
    for (name, a), (_, b) in zip(on.state_dict().items(), off.state_dict().items()):
        if "running" not in name and "num_batches" not in name:
            assert torch.equal(a, b), name
    with pytest.raises(Exception, match="bn_recalibration_batches"):
        TrainConfig(out=str(tmp_path / "x"), bn_recalibration_batches=-1, **common)
