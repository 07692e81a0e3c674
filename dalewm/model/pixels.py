"""The one place where frames become encoder input, shared by training and by ``encode``.

A frame is uint8 (H, W, 3) as the tasks render it and the dataset stores it. The encoder sees float32
(3, H, W): scaled to [0, 1] and normalised per channel with the ImageNet mean and std (LeWM's
preprocessing). Conversion happens on the model's device, so only uint8 bytes cross the bus.
"""

from __future__ import annotations

import numpy as np
import torch

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def to_encoder_input(pixels: torch.Tensor | np.ndarray, device: torch.device | str | None = None) -> torch.Tensor:
    """uint8 (..., H, W, 3) frames -> float32 (..., 3, H, W), scaled to [0, 1] and ImageNet-normalised."""
    x = torch.as_tensor(pixels)
    if x.dtype != torch.uint8 or x.ndim < 3 or x.shape[-1] != 3:
        raise ValueError(f"frames must be uint8 (..., H, W, 3), got {x.dtype} {tuple(x.shape)}")
    if device is not None:
        x = x.to(device, non_blocking=True)
    mean = torch.tensor(IMAGENET_MEAN, device=x.device, dtype=torch.float32).view(3, 1, 1)
    std = torch.tensor(IMAGENET_STD, device=x.device, dtype=torch.float32).view(3, 1, 1)
    x = x.movedim(-1, -3).to(torch.float32).div_(255.0)
    return (x - mean) / std
