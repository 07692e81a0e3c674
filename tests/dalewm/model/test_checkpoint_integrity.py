"""Checkpoint integrity: overwritten or edited bytes are refused with one InputError line, intact files
load bit for bit, and checkpoints written before the hash still load behind the archive's own CRCs."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dalewm.data.normalization import NormStats
from dalewm.errors import InputError
from dalewm.model.checkpoint import HASH_KEY, content_hash, load_checkpoint, save_checkpoint
from dalewm.model.config import PRESETS
from dalewm.model.objective import Objective
from dalewm.model.world_model import LeWorldModel

NORM = NormStats(np.array([0.1, -0.2]), np.array([0.5, 0.7]), np.array([1.0, 2.0]), np.array([3.0, 4.0]))
IDENTITY = {"task": "tworoom", "policy": "expert", "seed": 0, "resolution": 32, "num_episodes": 4,
            "num_steps": 100, "fingerprint": "abc", "code_version": "t", "path": "data/x"}
BIAS = "pred_projector.net.3.bias"  # the output projector's last bias: it shifts every predicted latent


def _model() -> LeWorldModel:
    model = LeWorldModel(PRESETS["tiny"], 2, Objective.of("dalewm"), seed=3)
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():  # distinctive values in every float tensor, so their bytes occur once in the file
        for v in model.state_dict().values():
            if v.is_floating_point():
                v.add_(0.05 * torch.randn(v.shape, generator=g))
    return model


def _save(path, model=None):
    return save_checkpoint(path, model or _model(), preset="tiny", norm=NORM, dataset=IDENTITY,
                           task="tworoom", epoch=1, global_step=10, train={"seed": 3},
                           sigreg_state=torch.Generator().manual_seed(1).get_state())


def _overwrite(path, model, key, replacement=b"\xff" * 8):
    """Overwrite 8 bytes inside ``key``'s tensor data in the file, as a disk or copy fault would."""
    data = bytearray(path.read_bytes())
    raw = model.state_dict()[key].numpy().tobytes()
    start = data.find(raw)
    assert start >= 0 and data.find(raw, start + 1) < 0, "the tensor's bytes must occur exactly once"
    data[start + 4:start + 12] = replacement
    path.write_bytes(bytes(data))


def _one_line(err: pytest.ExceptionInfo) -> str:
    line = str(err.value)
    assert "\n" not in line and isinstance(err.value, InputError)
    return line


def test_an_intact_checkpoint_loads_bit_identical_and_records_its_content_hash(tmp_path):
    model = _model()
    path = _save(tmp_path / "epoch_001.ckpt", model)
    payload = torch.load(path, weights_only=True)
    assert payload[HASH_KEY] == content_hash(payload) and len(payload[HASH_KEY]) == 64
    loaded = load_checkpoint(path).model().state_dict()
    original = model.state_dict()
    assert list(loaded) == list(original)
    for k, v in original.items():
        assert v.dtype == loaded[k].dtype and v.shape == loaded[k].shape
        assert v.numpy().tobytes() == loaded[k].numpy().tobytes(), k


def test_overwritten_tensor_bytes_are_refused_with_one_line(tmp_path):
    model = _model()
    path = _save(tmp_path / "epoch_003.ckpt", model)
    _overwrite(path, model, BIAS)
    with pytest.raises(InputError) as err:
        load_checkpoint(path)
    line = _one_line(err)
    assert str(path) in line and "content hash does not match" in line


def test_a_single_flipped_byte_is_refused(tmp_path):
    model = _model()
    path = _save(tmp_path / "epoch_004.ckpt", model)
    data = bytearray(path.read_bytes())
    raw = model.state_dict()["encoder.pos_embed"].numpy().tobytes()
    data[data.find(raw) + len(raw) // 2] ^= 0x01
    path.write_bytes(bytes(data))
    with pytest.raises(InputError, match="content hash does not match"):
        load_checkpoint(path)


def test_a_tensor_changed_and_saved_again_is_refused(tmp_path):
    """Re-saving gives the archive fresh CRCs; the recorded content hash still catches the change."""
    path = _save(tmp_path / "epoch_001.ckpt")
    payload = torch.load(path, weights_only=True)
    payload["state_dict"][BIAS][0] += 0.37
    torch.save(payload, tmp_path / "edited.ckpt")
    with pytest.raises(InputError) as err:
        load_checkpoint(tmp_path / "edited.ckpt")
    assert err.value.field == HASH_KEY and "content hash does not match" in _one_line(err)
    assert "edited.ckpt" in str(err.value)


def test_a_checkpoint_from_before_the_hash_loads_but_its_corruption_is_refused(tmp_path):
    """Files written before the content hash existed load; the archive's CRC-32s still guard them."""
    model = _model()
    payload = torch.load(_save(tmp_path / "new.ckpt", model), weights_only=True)
    del payload[HASH_KEY]
    legacy = tmp_path / "legacy.ckpt"
    torch.save(payload, legacy)
    loaded = load_checkpoint(legacy).model().state_dict()
    assert all(torch.equal(v, loaded[k]) for k, v in model.state_dict().items())
    _overwrite(legacy, model, BIAS)
    with pytest.raises(InputError, match="content hash does not match"):
        load_checkpoint(legacy)
