"""A buffer batch -> the encoder's input on the device: dequantised, resized, stacked, in dtype and layout.

The batch's flow is (B, 25, C, H, W) int16, the store's quantisation centred (``q - 32768``). The
encoder reads the 25 fields stacked as 25*C channels at its own ``size`` (width, height). In fp32 this
is ``(q - 32768) / 64`` in float32. In bf16 the integers are converted straight into a bf16
(channels-last where asked) buffer (``dequantise_into``): bit for bit what autocast would make of the
float32 input, in two passes over the data instead of six.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from surgeme.learners.precision import Compute
from surgeme.store import dequantise, dequantise_into


def _hw(size: tuple[int, int]) -> tuple[int, int]:
    """A (width, height) size as (height, width), the order of the tensors' dimensions."""
    width, height = size
    return height, width


def resize_flow(flow: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """(B, 25, C, H, W) float flow in pixels -> (B, 25, C, h, w) at ``size`` (width, height), vectors
    scaled to the new pixels.

    Area interpolation averages the vectors of each output pixel; then u (even channels) is multiplied
    by w / W and v (odd channels) by h / H, so the flow stays in the new image's pixels.
    """
    height, width = flow.shape[-2:]
    hw = _hw(size)
    if (height, width) == hw:
        return flow
    fields = flow.flatten(0, 1)
    resized = F.interpolate(fields, size=hw, mode="area")
    scale = torch.tensor([hw[1] / width, hw[0] / height], device=flow.device, dtype=flow.dtype)
    resized = resized * scale.repeat(flow.shape[2] // 2).view(1, -1, 1, 1)
    return resized.view(*flow.shape[:3], *hw)


def encoder_input(
    flow: torch.Tensor, size: tuple[int, int], compute: Compute, image: torch.Tensor | None = None
) -> torch.Tensor:
    """Centred (B, 25, C, H, W) int16 flow on the device -> (B, 25*C, h, w) at ``size`` (width, height)
    in the compute dtype; with the (B, 25, cameras, H, W) uint8 grayscale ``image``, its 25*cameras
    channels follow, scaled to 0..1."""
    hw = _hw(size)
    if image is not None:
        grey = image.to(torch.float32).mul_(1 / 255).flatten(1, 2)
        if tuple(grey.shape[-2:]) != hw:
            grey = F.interpolate(grey, size=hw, mode="area")
        memory = torch.channels_last if compute.channels_last else torch.contiguous_format
        stacked = torch.cat([encoder_input(flow, size, compute).float(), grey], dim=1)
        return stacked.to(dtype=compute.dtype, memory_format=memory)
    batch, fields, channels, height, width = flow.shape
    stacked = (batch, fields * channels, *hw)
    memory = torch.channels_last if compute.channels_last else torch.contiguous_format
    if compute.dtype == torch.float32 or (height, width) != hw:
        pixels = resize_flow(dequantise(flow), size).view(stacked)
        if compute.dtype == torch.float32 and not compute.channels_last:
            return pixels
        return pixels.to(dtype=compute.dtype, memory_format=memory)
    out = torch.empty(stacked, dtype=compute.dtype, device=flow.device, memory_format=memory)
    return dequantise_into(out, flow.view(stacked))


def model_input(batch, size: tuple[int, int], compute: Compute) -> tuple[torch.Tensor, torch.Tensor]:
    """A buffer batch -> (the encoder's input at ``size`` (width, height), the raw kinematics float32),
    both on the device."""
    batch = batch.to(compute.device, non_blocking=True)
    image = batch.get("image", None)
    return encoder_input(batch["flow"], size, compute, image), batch["kinematics"]
