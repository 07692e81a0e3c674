"""Training with Lightning: outputs per epoch, falling losses, matched randomness, failures."""

from __future__ import annotations

import csv
import json
import pickle
import shutil

import numpy as np
import pytest
import torch

from dalewm.data.clips import ClipDataset
from dalewm.data.dataset import DatasetWriter, EpisodeRecord, open_dataset, split_episodes
from dalewm.errors import InputError
from dalewm.model.checkpoint import load_checkpoint
from dalewm.model.seeding import stream_seed
from dalewm.train import NonFiniteLossError, TrainConfig, TrainResult, fit, read_train_result
from dalewm.model.objective import VARIANTS
from dalewm.training.data import ClipBatches, EpochShuffle
from dalewm.training.schedule import warmup_cosine


def _render(p: np.ndarray, res: int) -> np.ndarray:
    img = np.full((res, res, 3), 30, np.uint8)
    cx, cy = np.clip((p * (res - 4) + 2).round().astype(int), 1, res - 2)
    img[cy - 1:cy + 2, cx - 1:cx + 2] = (255, 200, 50)
    return img


def write_dot_dataset(path, episodes=16, steps=40, resolution=32, seed=0, nan_row=None):
    """A dot steered toward a random goal by noisy actions: learnable dynamics, real Zarr layout.

    It isolates training from the simulators; ``nan_row`` (episode, step) poisons one task state.
    """
    rng = np.random.default_rng(seed)
    writer = DatasetWriter(path)
    for e in range(episodes):
        p, goal = rng.uniform(0.1, 0.9, 2), rng.uniform(0.1, 0.9, 2)
        pixels, actions, states = [_render(p, resolution)], [], [p.copy()]
        for _ in range(steps):
            a = np.clip((goal - p) * 8 + rng.normal(0, 0.5, 2), -1, 1)
            p = np.clip(p + 0.03 * a, 0, 1)
            actions.append(a)
            pixels.append(_render(p, resolution))
            states.append(p.copy())
        actions.append(np.full(2, np.nan))
        states = np.stack(states)
        task_state = states.copy()
        if nan_row is not None and nan_row[0] == e:
            task_state[nan_row[1]] = np.nan
        writer.append(EpisodeRecord(np.stack(pixels), np.stack(actions), states, task_state))
    writer.commit({"task": "tworoom", "policy": "expert", "seed": seed, "resolution": resolution, "code_version": "t"})
    return open_dataset(path)


@pytest.fixture(scope="module")
def dots(tmp_path_factory):
    return write_dot_dataset(tmp_path_factory.mktemp("dots") / "data")


def _cfg(ds, out, **kw):
    base = dict(dataset=str(ds.path), out=str(out), preset="tiny", objective=VARIANTS["dalewm"], epochs=1, threads=1)
    return TrainConfig(**(base | kw))


def test_fit_writes_a_checkpoint_per_epoch_losses_and_a_result(dots, tmp_path):
    rows = []
    result = fit(_cfg(dots, tmp_path / "run", epochs=2, max_steps_per_epoch=3), on_epoch=rows.append)
    names = ["loss_total", "loss_pred", "loss_sigreg", "loss_inverse", "loss_goal"]
    assert sorted(result.checkpoints) == [1, 2] and all(p.is_file() for p in result.checkpoints.values())
    assert set(result.losses) == set(names) | {"val_loss_pred"}
    assert all(len(v) == 2 and all(np.isfinite(v)) for v in result.losses.values())
    assert result.total_steps == 6 and result.steps_per_epoch == [3, 3] and result.clips_per_second > 0
    assert [r["epoch"] for r in rows] == [1, 2]
    assert result.resolved["data_order"][0] != result.resolved["data_order"][1]  # a new order every epoch
    with open(tmp_path / "run" / "losses.csv") as f:
        table = list(csv.DictReader(f))
    assert list(table[0]) == ["epoch", "steps", "clips", "clips_per_second", "cpu_seconds", *names, "val_loss_pred",
                              "val_clips"]
    assert [float(r["loss_pred"]) for r in table] == result.losses["loss_pred"]
    stage = result.stage
    assert stage.stage == "train" and stage.arrays["loss_goal"][0] == ("epoch",)
    np.testing.assert_array_equal(stage.arrays["epoch"][1], [1, 2])
    assert stage.metrics["loss_total"].value == result.losses["loss_total"][-1] and stage.metrics["loss_total"].n == 3
    assert stage.attrs["variant"] == "dalewm" and stage.attrs["beta"] == 0.1
    again = read_train_result(tmp_path / "run")
    assert isinstance(again, TrainResult) and again.losses == result.losses and again.checkpoints == result.checkpoints
    assert json.loads((tmp_path / "run" / "train_result.json").read_text())["complete"] is True
    ckpt = load_checkpoint(result.checkpoints[2])
    split = split_episodes(dots.num_episodes, seed=0)
    np.testing.assert_array_equal(ckpt.norm.action_mean, dots.norm_stats(split.train).action_mean)
    assert ckpt.split["val"] == split.val.tolist() and ckpt.epoch == 2 and ckpt.global_step == 6
    assert ckpt.config["train"]["lr"] == 2e-3 and ckpt.config["train"]["batch_size"] == 32
    assert ckpt.dataset["fingerprint"] == dots.identity()["fingerprint"]
    assert ckpt.losses["loss_total"] == result.losses["loss_total"][-1]


def test_losses_fall_over_a_short_run(dots, tmp_path):
    result = fit(_cfg(dots, tmp_path / "run", epochs=4))
    total, inverse = result.losses["loss_total"], result.losses["loss_inverse"]
    assert result.steps_per_epoch == [11] * 4  # 14 training episodes x 26 clips, batches of 32
    assert total[-1] < 0.8 * total[0]
    assert inverse[-1] < inverse[0]
    assert result.losses["loss_sigreg"][-1] < result.losses["loss_sigreg"][0]


def test_randomness_is_matched_across_variants_and_runs_are_deterministic(dots, tmp_path):
    runs = {name: fit(_cfg(dots, tmp_path / name, objective=VARIANTS[variant], seed=seed, max_steps_per_epoch=3))
            for name, variant, seed in (("lewm", "lewm", 0), ("lewm_again", "lewm", 0), ("dalewm", "dalewm", 0),
                                        ("no_sigreg", "no_sigreg", 0), ("lewm_seed1", "lewm", 1))}
    init = {k: r.resolved["init_fingerprint"] for k, r in runs.items()}
    order = {k: r.resolved["data_order"] for k, r in runs.items()}
    assert init["lewm"] == init["dalewm"] == init["no_sigreg"] == init["lewm_again"] != init["lewm_seed1"]
    assert order["lewm"] == order["dalewm"] == order["no_sigreg"] != order["lewm_seed1"]
    sig = {k: load_checkpoint(runs[k].checkpoints[1]).sigreg_state for k in ("lewm", "dalewm", "lewm_seed1")}
    assert torch.equal(sig["lewm"], sig["dalewm"]) and not torch.equal(sig["lewm"], sig["lewm_seed1"])
    assert load_checkpoint(runs["no_sigreg"].checkpoints[1]).sigreg_state is None
    assert runs["lewm"].losses == runs["lewm_again"].losses
    a, b = (load_checkpoint(runs[k].checkpoints[1]).model() for k in ("lewm", "lewm_again"))
    assert a.fingerprint(backbone_only=False) == b.fingerprint(backbone_only=False)
    assert runs["lewm"].losses["loss_sigreg"] == pytest.approx(runs["dalewm"].losses["loss_sigreg"], rel=0.5)


def test_a_non_finite_loss_stops_training_naming_step_and_term(tmp_path):
    ds = write_dot_dataset(tmp_path / "nan", nan_row=(5, 12))
    split = split_episodes(ds.num_episodes, seed=0)
    assert 5 in split.train
    clips = ClipDataset(ds, split.train, ds.norm_stats(split.train))
    # clips of episode 5 with a frame (offsets 0, 5, 10, 15 from their start) on the poisoned step 12
    bad = {i for i, (e, t) in enumerate(clips.starts) if e == 5 and 12 - t in (0, 5, 10, 15)}
    order = EpochShuffle(len(clips), stream_seed(0, "data")).order(0)
    expected_step = next(s for s in range(len(clips) // 32) if bad & set(order[32 * s: 32 * s + 32].tolist())) + 1
    with pytest.raises(NonFiniteLossError) as err:
        fit(_cfg(ds, tmp_path / "run", objective=VARIANTS["all_heads"], epochs=3))
    assert err.value.term == "loss_reward" and err.value.step == expected_step
    assert f"step {expected_step}" in str(err.value) and "loss_reward" in str(err.value)
    assert read_train_result(tmp_path / "run") is None
    copy = pickle.loads(pickle.dumps(err.value))  # Ray ships it from a training task to the caller
    assert (copy.step, copy.term, str(copy)) == (err.value.step, "loss_reward", str(err.value))


def test_bad_configurations_are_input_errors(dots, tmp_path):
    from pydantic import ValidationError

    from dalewm.errors import field_named

    # (an objective the variant cannot train is refused by Objective itself: tests/dalewm/model/test_objective.py)
    for kwargs, field in (({"preset": "huge"}, "preset"), ({"objective": {"variant": "lewm"}}, "objective"),
                          ({"epochs": 0}, "epochs"), ({"lr": -1.0}, "lr"), ({"device": "tpu"}, "device"),
                          ({"batch_size": 0}, "batch_size")):
        with pytest.raises(ValidationError) as err:  # a ValueError that names the field
            _cfg(dots, tmp_path / "x", **kwargs)
        e = err.value.errors()[0]
        named = e["loc"][0] if e["loc"] else field_named(e["msg"].removeprefix("Value error, "),
                                                         TrainConfig.model_fields)[0]
        assert named == field, e
    with pytest.raises(InputError) as err:
        fit(_cfg(dots, tmp_path / "x", preset="small"))
    assert err.value.field == "resolution" and "32px" in err.value.reason
    broken = tmp_path / "broken"
    shutil.copytree(dots.path, broken)
    shutil.rmtree(broken / "pixels")
    with pytest.raises(InputError) as err:
        fit(TrainConfig(dataset=str(broken), out=str(tmp_path / "x"), preset="tiny"))
    assert err.value.field == "pixels" and "missing" in err.value.reason
    with pytest.raises(InputError) as err:
        fit(_cfg(dots, tmp_path / "x", init_from=str(tmp_path / "nothing.ckpt")))
    assert err.value.field == "checkpoint"
    if not torch.cuda.is_available():
        with pytest.raises(InputError) as err:
            fit(_cfg(dots, tmp_path / "x", device="cuda"))
        assert err.value.field == "device"
    assert not (tmp_path / "x").exists()  # nothing was written by a rejected job


def test_an_earlier_run_is_kept_unless_overwrite(dots, tmp_path):
    fit(_cfg(dots, tmp_path / "run", objective=VARIANTS["lewm"], max_steps_per_epoch=1))
    with pytest.raises(InputError, match="finished training run"):
        fit(_cfg(dots, tmp_path / "run", objective=VARIANTS["lewm"], max_steps_per_epoch=1))
    result = fit(_cfg(dots, tmp_path / "run", objective=VARIANTS["lewm"], max_steps_per_epoch=2, overwrite=True))
    assert result.total_steps == 2 and read_train_result(tmp_path / "run").total_steps == 2


def test_init_from_continues_from_a_checkpoint_and_rejects_another_model(dots, tmp_path):
    first = fit(_cfg(dots, tmp_path / "a", objective=VARIANTS["lewm"], max_steps_per_epoch=2))
    ckpt = load_checkpoint(first.checkpoints[1])
    second = fit(_cfg(dots, tmp_path / "b", objective=VARIANTS["dalewm"], max_steps_per_epoch=1, init_from=str(ckpt.path)))
    assert second.resolved["init_fingerprint"] == ckpt.model().fingerprint()
    other = tmp_path / "small.ckpt"
    payload = torch.load(ckpt.path, weights_only=True)
    payload["model_config"]["latent_dim"] = 16
    torch.save(payload, other)
    with pytest.raises(InputError) as err:
        fit(_cfg(dots, tmp_path / "c", init_from=str(other)))
    assert err.value.field == "state_dict"


def test_seeded_order_and_vectorised_batches_match_the_clip_dataset(dots):
    split = split_episodes(dots.num_episodes, seed=0)
    clips = ClipDataset(dots, split.train, dots.norm_stats(split.train))
    sampler = EpochShuffle(len(clips), seed=11)
    first = list(sampler)
    sampler.set_epoch(1)
    assert sorted(first) == list(range(len(clips))) and list(sampler) != first
    sampler.set_epoch(0)
    assert list(sampler) == first
    idx = [3, 0, 17, 17, len(clips) - 1]
    batch = ClipBatches(clips).__getitems__(idx)
    assert batch["index"].tolist() == idx
    for key in ("pixels", "actions", "task_state", "reward", "value"):
        expected = torch.stack([clips[i][key] for i in idx])
        assert batch[key].dtype == expected.dtype and torch.equal(batch[key], expected), key


def test_warmup_then_cosine_schedule():
    assert warmup_cosine(0, 10, 100) == pytest.approx(0.1)
    assert warmup_cosine(9, 10, 100) == pytest.approx(1.0)
    assert warmup_cosine(10, 10, 100) == pytest.approx(1.0)
    assert warmup_cosine(55, 10, 100) == pytest.approx(0.5)
    assert warmup_cosine(100, 10, 100) == pytest.approx(0.0, abs=1e-12)
    values = [warmup_cosine(s, 10, 100) for s in range(10, 100)]
    assert all(a >= b for a, b in zip(values, values[1:]))


def test_training_on_real_tworoom_data_lowers_the_loss(tiny_tworoom, tmp_path):
    result = fit(TrainConfig(dataset=str(tiny_tworoom.path), out=str(tmp_path / "run"), preset="tiny",
                             objective=VARIANTS["dalewm"], epochs=3, max_steps_per_epoch=6, max_val_steps=1, threads=1))
    assert result.losses["loss_total"][-1] < result.losses["loss_total"][0]
    assert load_checkpoint(result.checkpoints[3]).task == "tworoom"
