"""The ViT's position-embedding start: LeWM's small random table or a full-strength 2-D sine-cosine one."""

from __future__ import annotations

import math

import pytest
import torch

from dalewm.model.config import PRESETS, ModelConfig
from dalewm.model.vit import ViTEncoder, sincos_2d


def test_sincos_table_encodes_row_and_column():
    table = sincos_2d(4, 8).reshape(4, 4, 8)
    # channels 0-3 depend on the row only, 4-7 on the column only: [sin, sin, cos, cos] at frequencies 1, 1e-2
    assert torch.allclose(table[:, 0, :4], table[:, 3, :4]) and torch.allclose(table[0, :, 4:], table[3, :, 4:])
    assert table[2, 1, 0].item() == pytest.approx(math.sin(2)) and table[2, 1, 6].item() == pytest.approx(math.cos(1))
    assert len({tuple(r.tolist()) for r in sincos_2d(4, 8)}) == 16  # every patch position distinct
    with pytest.raises(ValueError, match="divisible by 4"):
        sincos_2d(4, 6)


def test_position_start_is_a_choice_and_stays_learned():
    torch.manual_seed(0)
    small = ViTEncoder(32, 8, 16, 1, 2, 2, "trunc_normal")
    torch.manual_seed(0)
    table = ViTEncoder(32, 8, 16, 1, 2, 2, "sincos")
    assert small.pos_embed.std().item() < 0.05 < table.pos_embed.std().item()
    assert torch.equal(table.pos_embed[0, 0], torch.zeros(16))  # the CLS position
    assert torch.equal(table.pos_embed[0, 1:], sincos_2d(4, 16)) and table.pos_embed.requires_grad
    with pytest.raises(ValueError, match="position-embedding start"):
        ViTEncoder(32, 8, 16, 1, 2, 2, "fourier")


def test_presets_and_older_configurations():
    assert PRESETS["paper"].pos_init == "trunc_normal"  # LeWM's, as the paper trained it
    assert PRESETS["small"].pos_init == PRESETS["tiny"].pos_init == "sincos"
    older = PRESETS["small"].to_dict()
    del older["pos_init"]  # a checkpoint written before the field existed: its weights carry the table
    assert ModelConfig.from_dict(older).pos_init == "trunc_normal"
