"""The world model: variants and their heads, the objective's terms and targets, the predictor, rollout."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from dalewm.model.config import PRESETS
from dalewm.model.objective import Objective, VARIANTS
from dalewm.model.heads import head_inputs, head_loss, head_targets
from dalewm.model.pixels import IMAGENET_MEAN, IMAGENET_STD, to_encoder_input
from dalewm.model.sigreg import SIGReg
from dalewm.model.parameters import parameter_counts, parameter_table
from dalewm.model.world_model import LeWorldModel

TINY = PRESETS["tiny"]
NO_DROPOUT = dataclasses.replace(TINY, predictor_dropout=0.0)


def _batch(b=6, cfg=TINY, seed=0, block_dim=10):
    g = torch.Generator().manual_seed(seed)
    return {
        "pixels": torch.randint(0, 256, (b, 4, cfg.resolution, cfg.resolution, 3), generator=g, dtype=torch.uint8),
        "actions": torch.randn(b, 3, block_dim, generator=g),
        "reward": torch.randn(b, 4, generator=g),
        "value": torch.randn(b, 4, generator=g),
    }


EXPECTED_HEADS = {"lewm": set(), "no_sigreg": set(), "inverse_only": {"inverse"},
                  "all_heads": {"inverse", "goal", "reward", "value"}, "dalewm": {"inverse", "goal"}}


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_each_variant_builds_its_heads_and_trains_a_step(variant):
    model = LeWorldModel(TINY, 2, Objective.of(variant), seed=0)
    assert set(model.heads) == EXPECTED_HEADS[variant]
    sigreg = SIGReg(seed=0)
    out = model.losses(_batch(), sigreg)
    expected = {"loss_total", "loss_pred"} | {f"loss_{h}" for h in EXPECTED_HEADS[variant]}
    if variant != "no_sigreg":
        expected.add("loss_sigreg")
    assert set(out) == expected
    w = model.objective
    total = out["loss_pred"] + w.lambda_sig * out.get("loss_sigreg", 0.0) + sum(
        w.head(h) * out[f"loss_{h}"] for h in model.heads)
    torch.testing.assert_close(out["loss_total"], total)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    out["loss_total"].backward()
    opt.step()
    changed = {k.split(".")[0] for k, v in model.state_dict().items() if not torch.equal(v, before[k])}
    assert {"encoder", "projector", "action_encoder", "predictor", "pred_projector"} <= changed
    assert ("heads" in changed) == bool(EXPECTED_HEADS[variant])


def test_no_sigreg_objective_is_the_prediction_loss_alone():
    model = LeWorldModel(TINY, 2, Objective.of("no_sigreg"), seed=0)
    out = model.losses(_batch(), sigreg=None)
    assert set(out) == {"loss_total", "loss_pred"}
    assert torch.equal(out["loss_total"], out["loss_pred"])


def test_lewm_without_a_regulariser_is_an_error_not_a_silent_no_sigreg():
    model = LeWorldModel(TINY, 2, Objective.of("lewm"))
    with pytest.raises(ValueError, match="SIGReg"):
        model.losses(_batch(), sigreg=None)


def test_a_head_with_weight_zero_is_not_built():
    assert set(LeWorldModel(TINY, 2, Objective.of("dalewm", alpha=0.0)).heads) == {"goal"}


def test_backbone_init_is_matched_across_variants_and_heads_are_shared_streams():
    models = {v: LeWorldModel(TINY, 2, Objective.of(v), seed=7) for v in VARIANTS}
    prints = {v: m.fingerprint() for v, m in models.items()}
    assert len(set(prints.values())) == 1
    assert LeWorldModel(TINY, 2, Objective.of("lewm"), seed=8).fingerprint() != prints["lewm"]
    for name in ("inverse",):
        a, b = models["all_heads"].heads[name], models["inverse_only"].heads[name]
        assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))
    a, b = models["all_heads"].heads["goal"], models["dalewm"].heads["goal"]
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))
    # building a model leaves the global random stream alone (dropout masks stay matched)
    torch.manual_seed(0)
    state = torch.get_rng_state()
    LeWorldModel(TINY, 2, Objective.of("all_heads"), seed=1)
    assert torch.equal(torch.get_rng_state(), state)


class _Recorder(torch.nn.Module):
    """A head stand-in that records its input and returns zeros of the target's width."""

    def __init__(self, width):
        super().__init__()
        self.width, self.inputs = width, None

    def forward(self, x):
        self.inputs = x
        return torch.zeros(*x.shape[:-1], self.width)


def test_head_inputs_and_targets_match_hand_built_indices():
    b, d, a = 3, 5, 10
    z = torch.arange(b * 4 * d, dtype=torch.float32).reshape(b, 4, d)
    batch = {"actions": torch.randn(b, 3, a), "reward": torch.randn(b, 4), "value": torch.randn(b, 4)}
    a_blocks = batch["actions"]
    for k in range(3):
        # goal-action: [z_k, z_3] -> a_k, goal 15 - 5k raw steps ahead (the clip's final frame)
        torch.testing.assert_close(head_inputs("goal", z, a_blocks)[:, k], torch.cat([z[:, k], z[:, 3]], -1))
        torch.testing.assert_close(head_inputs("inverse", z, a_blocks)[:, k], torch.cat([z[:, k], z[:, k + 1]], -1))
        torch.testing.assert_close(head_inputs("reward", z, a_blocks)[:, k], torch.cat([z[:, k], a_blocks[:, k]], -1))
        torch.testing.assert_close(head_targets("goal", batch)[:, k], batch["actions"][:, k])
        torch.testing.assert_close(head_targets("reward", batch)[:, k, 0], batch["reward"][:, k])
    assert head_inputs("goal", z, batch["actions"]).shape == (b, 3, 2 * d)
    torch.testing.assert_close(head_inputs("value", z, batch["actions"]), z)
    torch.testing.assert_close(head_targets("value", batch)[..., 0], batch["value"])
    rec = _Recorder(a)
    loss = head_loss("goal", rec, z, batch)
    torch.testing.assert_close(rec.inputs, torch.stack([torch.cat([z[:, k], z[:, 3]], -1) for k in range(3)], 1))
    torch.testing.assert_close(loss, batch["actions"].square().mean())


def test_prediction_loss_is_teacher_forced_next_latent_mse():
    model = LeWorldModel(NO_DROPOUT, 2, Objective.of("no_sigreg"), seed=0)
    batch = _batch()
    out = model.losses(batch, None)
    z = model.encode_pixels(batch["pixels"])
    pred = model.predict(z[:, :3], batch["actions"])
    torch.testing.assert_close(out["loss_pred"], ((pred - z[:, 1:]) ** 2).mean())


def _randomise_modulation(model):
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for block in model.predictor.blocks:
            lin = block.modulation[-1]
            lin.weight.copy_(0.2 * torch.randn(lin.weight.shape, generator=g))
            lin.bias.copy_(0.2 * torch.randn(lin.bias.shape, generator=g))


def test_adaln_zero_blocks_start_as_identity_and_conditioning_is_causal_per_frame():
    model = LeWorldModel(NO_DROPOUT, 2, Objective.of("lewm"), seed=0).eval()
    g = torch.Generator().manual_seed(1)
    z = torch.randn(4, 3, TINY.latent_dim, generator=g)
    a = torch.randn(4, 3, 10, generator=g)
    c = model.action_encoder(a)
    with torch.no_grad():
        at_init = model.predictor(z, c)
        torch.testing.assert_close(at_init, model.predictor.norm(z + model.predictor.pos_embed))  # zero gates
        torch.testing.assert_close(at_init, model.predictor(z, model.action_encoder(torch.randn(4, 3, 10))))
        _randomise_modulation(model)
        base = model.predict(z, a)
        a2 = a.clone()
        a2[:, 1] += 1.0
        moved = model.predict(z, a2)
        z2 = z.clone()
        z2[:, 2] += 1.0
        later = model.predict(z2, a)
    torch.testing.assert_close(moved[:, 0], base[:, 0])          # output 0 ignores block 1
    assert (moved[:, 1] - base[:, 1]).abs().max() > 1e-3           # output 1 is conditioned on block 1
    assert (moved[:, 2] - base[:, 2]).abs().max() > 1e-3           # and output 2 sees it through attention
    torch.testing.assert_close(later[:, :2], base[:, :2])         # causal: outputs 0, 1 ignore frame 2


def _spy_predict(model):
    calls = []
    original = model.predict

    def predict(z, actions):
        out = original(z, actions)
        calls.append((z.clone(), actions.clone(), out.clone()))
        return out

    model.predict = predict
    return calls


def test_rollout_reference_feeds_at_most_the_last_three_latents():
    model = LeWorldModel(NO_DROPOUT, 2, Objective.of("lewm"), seed=0).eval()
    _randomise_modulation(model)
    g = torch.Generator().manual_seed(2)
    z0 = torch.randn(3, TINY.latent_dim, generator=g)
    actions = torch.randn(3, 5, 10, generator=g)
    calls = _spy_predict(model)
    with torch.no_grad():
        out = model.rollout_reference(z0, actions)
    assert out.shape == (3, 5, TINY.latent_dim)
    assert [c[0].shape[1] for c in calls] == [1, 2, 3, 3, 3]
    preds = [c[2][:, -1] for c in calls]
    torch.testing.assert_close(torch.stack(preds, 1), out)
    latents = [z0] + preds
    for h, (zin, ain, _) in enumerate(calls):
        lo = max(0, h - 2)
        torch.testing.assert_close(zin, torch.stack(latents[lo:h + 1], 1))   # real start + predictions
        torch.testing.assert_close(ain, actions[:, lo:h + 1])                # their action blocks


@pytest.mark.parametrize("history", [1, 2, 3])
def test_rollout_equals_its_reference_definition(history):
    """The cached / last-token rollout computes what the whole-window definition computes."""
    cfg = dataclasses.replace(NO_DROPOUT, history=history)
    model = LeWorldModel(cfg, 2, Objective.of("dalewm"), seed=1).eval()
    _randomise_modulation(model)
    g = torch.Generator().manual_seed(4)
    with torch.no_grad():
        for blk in model.pred_projector.net:
            if isinstance(blk, torch.nn.BatchNorm1d):       # non-trivial running statistics
                blk.running_mean.copy_(torch.randn(blk.running_mean.shape, generator=g))
                blk.running_var.copy_(torch.rand(blk.running_var.shape, generator=g) + 0.5)
        z0 = torch.randn(6, TINY.latent_dim, generator=g)
        for horizon in (1, history, 7):
            actions = torch.randn(6, horizon, 10, generator=g)
            fast, ref = model.rollout(z0, actions), model.rollout_reference(z0, actions)
            assert fast.shape == (6, horizon, TINY.latent_dim)
            torch.testing.assert_close(fast, ref, rtol=1e-5, atol=1e-5)
            assert (ref[:, -1] - ref[:, 0]).abs().max() > 1e-2 or horizon == 1   # the test is not vacuous


def test_batched_rollout_equals_per_row_rollouts():
    model = LeWorldModel(TINY, 2, Objective.of("dalewm"), seed=0).eval()
    _randomise_modulation(model)
    g = torch.Generator().manual_seed(3)
    z0 = torch.randn(16, TINY.latent_dim, generator=g)
    actions = torch.randn(16, 5, 10, generator=g)
    with torch.no_grad():
        batched = model.rollout(z0, actions)
        rows = torch.cat([model.rollout(z0[i:i + 1], actions[i:i + 1]) for i in range(16)])
    torch.testing.assert_close(batched, rows, rtol=1e-5, atol=1e-5)


def test_pixels_are_scaled_and_normalised_channel_first():
    px = np.zeros((2, 4, 4, 3), dtype=np.uint8)
    px[1] = 255
    x = to_encoder_input(px)
    assert x.shape == (2, 3, 4, 4) and x.dtype == torch.float32
    for c in range(3):
        torch.testing.assert_close(x[0, c], torch.full((4, 4), -IMAGENET_MEAN[c] / IMAGENET_STD[c]))
        torch.testing.assert_close(x[1, c], torch.full((4, 4), (1 - IMAGENET_MEAN[c]) / IMAGENET_STD[c]))
    with pytest.raises(ValueError, match="uint8"):
        to_encoder_input(px.astype(np.float32))


def test_encoder_rejects_frames_of_another_resolution():
    model = LeWorldModel(TINY, 2, Objective.of("lewm"))
    with pytest.raises(ValueError, match="32x32"):
        model.encode_pixels(torch.zeros(1, 64, 64, 3, dtype=torch.uint8))


def test_parameter_counts_per_preset():
    paper = parameter_counts(PRESETS["paper"], raw_action_dim=2)
    assert paper["encoder"] == pytest.approx(5.5e6, rel=0.02)   # ViT-Tiny/14 at 224 px
    assert paper["projector"] == paper["pred_projector"] == 192 * 2048 + 2048 + 2 * 2048 + 2048 * 192 + 192
    assert paper["action_encoder"] == 10 * 768 + 768 + 768 * 192 + 192
    assert 15e6 < paper["backbone"] < 19e6
    assert parameter_counts(PRESETS["tiny"])["backbone"] < 100_000
    lewm = parameter_counts(PRESETS["small"], objective=Objective.of("lewm"))
    assert lewm["total"] == lewm["backbone"] and not any(k.startswith("head_") for k in lewm)
    table = parameter_table().splitlines()
    assert table[0].startswith("| part") and f"{paper['backbone']:,}" in table[7]
    assert any(line.startswith("| total, dalewm |") for line in table)
