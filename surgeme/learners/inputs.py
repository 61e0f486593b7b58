"""Turn a batch's dequantised flow into the encoder's input size, on the device."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def resize_flow(flow: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """(B, 25, C, H, W) float flow in pixels -> (B, 25, C, h, w), vectors scaled to the new pixels.

    Area interpolation averages the vectors of each output pixel; then u (even channels) is multiplied
    by w / W and v (odd channels) by h / H, so the flow stays in the new image's pixels.
    """
    height, width = flow.shape[-2:]
    if (height, width) == tuple(size):
        return flow
    fields = flow.flatten(0, 1)
    resized = F.interpolate(fields, size=size, mode="area")
    scale = torch.tensor([size[1] / width, size[0] / height], device=flow.device, dtype=flow.dtype)
    resized = resized * scale.repeat(flow.shape[2] // 2).view(1, -1, 1, 1)
    return resized.view(*flow.shape[:3], *size)
