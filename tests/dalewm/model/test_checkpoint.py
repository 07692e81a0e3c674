"""Checkpoints: a round trip gives bit-identical planning outputs; bad files are InputErrors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from dalewm.data.normalization import NormStats
from dalewm.errors import InputError
from dalewm.model.checkpoint import initialise_from, load_checkpoint, save_checkpoint
from dalewm.model.config import PRESETS
from dalewm.model.objective import Objective
from dalewm.model.world_model import LeWorldModel
from dalewm.observations import Observations
from dalewm.planning.protocol import WorldModel, latent_goal_cost

TINY = PRESETS["tiny"]
NORM = NormStats(np.array([0.1, -0.2]), np.array([0.5, 0.7]), np.array([1.0, 2.0]), np.array([3.0, 4.0]))
IDENTITY = {"task": "tworoom", "policy": "expert", "seed": 0, "resolution": 32, "num_episodes": 4,
            "num_steps": 100, "fingerprint": "abc", "code_version": "t", "path": "/data/x"}


def _trained_model(variant="all_heads", cfg=TINY):
    model = LeWorldModel(cfg, 2, Objective.of(variant), seed=3)
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():  # move every weight and BatchNorm statistic away from its initial value
        for v in model.state_dict().values():
            if v.is_floating_point():
                v.add_(0.05 * torch.randn(v.shape, generator=g))
    return model


def _save(path, model, variant="all_heads", epoch=2):
    return save_checkpoint(path, model, preset="tiny", norm=NORM, dataset=IDENTITY, task="tworoom",
                           epoch=epoch, global_step=40, train={"seed": 3, "lr": 2e-3, "batch_size": 32},
                           split={"train": [0, 1, 2], "val": [3], "seed": 0, "val_fraction": 0.1},
                           sigreg_state=torch.Generator().manual_seed(1).get_state(), losses={"loss_total": 1.5})


def _obs(n=5, seed=0):
    px = np.random.default_rng(seed).integers(0, 256, (n, 32, 32, 3), dtype=np.uint8)
    return Observations(px, np.zeros((n, 2)))


def test_round_trip_gives_bit_identical_outputs_and_metadata(tmp_path):
    model = _trained_model()
    path = _save(tmp_path / "epoch_002.ckpt", model)
    assert [p.name for p in tmp_path.iterdir()] == ["epoch_002.ckpt"]  # no temp file left behind
    ckpt = load_checkpoint(path)
    assert (ckpt.task, ckpt.resolution, ckpt.variant, ckpt.preset) == ("tworoom", 32, "all_heads", "tiny")
    assert ckpt.epoch == 2 and ckpt.global_step == 40
    assert ckpt.objective == Objective.of("all_heads")
    assert ckpt.dataset == IDENTITY and ckpt.config["train"]["lr"] == 2e-3 and ckpt.config["model"] == TINY.to_dict()
    assert ckpt.code_version and ckpt.split["val"] == [3] and ckpt.losses == {"loss_total": 1.5}
    for k in ("action_mean", "action_std", "task_state_mean", "task_state_std"):
        np.testing.assert_array_equal(getattr(ckpt.norm, k), getattr(NORM, k))
    assert ckpt.block_dim == 10
    reference = LeWorldModel(TINY, 2, Objective.of("all_heads"), seed=3)
    reference.load_state_dict(model.state_dict())
    from dalewm.model.latent_world_model import LatentWorldModel

    ref = LatentWorldModel(reference)
    wm = ckpt.world_model("cpu")
    assert isinstance(wm, WorldModel) and not wm.model.training
    assert (wm.latent_dim, wm.block_dim, wm.device) == (32, 10, torch.device("cpu"))
    obs = _obs()
    actions = torch.randn(5, 7, 5, 10, generator=torch.Generator().manual_seed(4))
    assert torch.equal(wm.encode(obs), ref.encode(obs))
    assert torch.equal(wm.rollout(wm.context(obs), actions), ref.rollout(ref.context(obs), actions))
    full = ckpt.model()
    assert set(full.heads) == {"inverse", "goal", "reward", "value"}
    assert all(torch.equal(a, b) for a, b in zip(full.state_dict().values(), model.state_dict().values()))


def test_latent_world_model_shapes_batching_and_cost(tmp_path):
    ckpt = load_checkpoint(_save(tmp_path / "c.ckpt", _trained_model()))
    wm = ckpt.world_model()
    obs = _obs(3)
    ctx = wm.context(obs)
    assert ctx.shape == (3, 32) and ctx.dtype == torch.float32 and not ctx.requires_grad
    actions = torch.randn(3, 11, 5, 10, generator=torch.Generator().manual_seed(0))
    pred = wm.rollout(ctx, actions)
    assert pred.shape == (3, 11, 5, 32)
    per_request = torch.cat([wm.rollout(ctx[i:i + 1], actions[i:i + 1]) for i in range(3)])
    torch.testing.assert_close(pred, per_request, rtol=1e-5, atol=1e-5)
    chunked = type(wm)(ckpt.model(), "cpu", max_rows=4)
    torch.testing.assert_close(chunked.rollout(ctx, actions), pred, rtol=1e-5, atol=1e-5)
    one_by_one = torch.cat([wm.encode(obs.take(slice(i, i + 1))) for i in range(3)])
    torch.testing.assert_close(one_by_one, ctx, rtol=1e-5, atol=1e-5)  # eval mode: no batch statistics
    assert latent_goal_cost(pred, wm.encode(obs)).shape == (3, 11)
    with pytest.raises(ValueError, match=r"\(R, S, H, 10\)"):
        wm.rollout(ctx, torch.zeros(3, 11, 5, 4))
    with pytest.raises(ValueError, match="context"):
        wm.rollout(ctx[:2], actions)


def test_saving_again_replaces_the_file_atomically(tmp_path):
    path = tmp_path / "c.ckpt"
    _save(path, _trained_model(), epoch=1)
    _save(path, _trained_model(), epoch=5)
    assert load_checkpoint(path).epoch == 5
    assert [p.name for p in tmp_path.iterdir()] == ["c.ckpt"]


def test_missing_truncated_and_foreign_files_are_input_errors(tmp_path):
    with pytest.raises(InputError) as err:
        load_checkpoint(tmp_path / "nope.ckpt")
    assert err.value.field == "checkpoint" and "no such file" in str(err.value)
    good = _save(tmp_path / "good.ckpt", _trained_model())
    truncated = tmp_path / "truncated.ckpt"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(InputError) as err:
        load_checkpoint(truncated)
    assert err.value.field == "checkpoint" and str(truncated) in str(err.value)
    (tmp_path / "text.ckpt").write_text("hello")
    with pytest.raises(InputError):
        load_checkpoint(tmp_path / "text.ckpt")
    torch.save({"weights": torch.zeros(2)}, tmp_path / "foreign.ckpt")
    with pytest.raises(InputError) as err:
        load_checkpoint(tmp_path / "foreign.ckpt")
    assert err.value.field == "format"


def _tamper(path, out, fn):
    payload = torch.load(path, weights_only=True)
    fn(payload)
    torch.save(payload, out)
    return out


def test_weights_that_do_not_match_the_configured_model_are_input_errors(tmp_path):
    good = _save(tmp_path / "good.ckpt", _trained_model())
    cases = {
        "shape": lambda p: p["state_dict"].__setitem__("encoder.pos_embed", torch.zeros(1, 5, 32)),
        "missing": lambda p: p["state_dict"].pop("predictor.norm.weight"),
        "variant": lambda p: p.__setitem__("weights", Objective.of("lewm").weights),  # heads unexpected
        "sizes": lambda p: p.__setitem__("model_config", TINY.to_dict() | {"vit_depth": 3}),
    }
    for name, fn in cases.items():
        with pytest.raises(InputError) as err:
            load_checkpoint(_tamper(good, tmp_path / f"{name}.ckpt", fn))
        assert err.value.field == "state_dict", name
        assert "do not match" in err.value.reason
    with pytest.raises(InputError) as err:
        load_checkpoint(_tamper(good, tmp_path / "nocfg.ckpt", lambda p: p.pop("norm")))
    assert err.value.field == "norm"


def test_initialise_from_copies_backbone_and_shared_heads_and_rejects_other_sizes(tmp_path):
    source = _trained_model("inverse_only")
    ckpt = load_checkpoint(_save(tmp_path / "inv.ckpt", source, variant="inverse_only"))
    target = LeWorldModel(TINY, 2, Objective.of("dalewm"), seed=9)
    goal_before = {k: v.clone() for k, v in target.heads["goal"].state_dict().items()}
    assert initialise_from(target, ckpt) == ["inverse"]
    assert target.fingerprint() == source.fingerprint()
    assert all(torch.equal(a, b) for a, b in zip(target.heads["inverse"].state_dict().values(),
                                                 source.heads["inverse"].state_dict().values()))
    assert all(torch.equal(v, goal_before[k]) for k, v in target.heads["goal"].state_dict().items())
    other = LeWorldModel(dataclasses.replace(TINY, latent_dim=16), 2, Objective.of("dalewm"))
    with pytest.raises(InputError) as err:
        initialise_from(other, ckpt)
    assert err.value.field == "model_config" and "latent_dim" in err.value.reason
    with pytest.raises(InputError) as err:
        initialise_from(LeWorldModel(TINY, 5, Objective.of("dalewm")), ckpt)
    assert err.value.field == "raw_action_dim"
