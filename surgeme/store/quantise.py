"""The store's flow quantisation, in every form its writers and readers need.

Stored (the store's ``/camera/<cam>/flow`` topic): ``u16 = clip(round(FLOW_SCALE * flow) + FLOW_OFFSET,
0, 65535)`` with ``FLOW_SCALE = 64`` and ``FLOW_OFFSET = 32768`` (``surgeme.store.format``). Steps of
1/64 px give a worst rounding error of 1/128 px, well inside the 1/64 px bound a learner can ignore (real
JIGSAWS motion is about a pixel a frame, 99th percentile under 3.5 px). The range is [-512, +511.98] px;
anything beyond is clipped, which at a stored size of 320x240 means motion larger than the image itself,
i.e. a failed flow estimate rather than data worth keeping. uint16 rather than float16 because the
quantised field compresses about 6x with zstd while float16's noisy low bits do not. The u plane lies
above the v plane in one ``16UC1`` image (width W, height 2H) because Foxglove's RawImage has no
two-channel float encoding.

Centred (what the learner's batches and the online recogniser hold): the stored value minus the offset,
``q - 32768`` as int16. The offset is the top bit, so centring is ``q ^ CENTRE_BIT`` read as int16, free
during a copy. Centred flow becomes pixels only on the learner's device: ``dequantise`` (float32) or
``dequantise_into`` (a tensor of any float dtype, such as bf16).

Ingest workers import this module, so it imports neither torch nor cv2: the tensor forms work through
the tensors' own methods.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from surgeme.store.format import FLOW_OFFSET, FLOW_SCALE

if TYPE_CHECKING:
    import torch

CENTRE_BIT = np.uint16(FLOW_OFFSET)
"""``q ^ 0x8000`` read as int16 is ``q - 32768``: the store's offset taken off in a copy, free."""
assert FLOW_OFFSET == 0x8000, "the centring trick needs the offset to be the top bit"


def quantise_flow(flow: np.ndarray) -> np.ndarray:
    """(H, W, 2) float flow -> the stored (2H, W) uint16, u plane above v plane."""
    height, width = flow.shape[:2]
    planes = np.empty((2, height, width), np.float32)
    planes[0] = flow[..., 0]
    planes[1] = flow[..., 1]
    planes *= FLOW_SCALE
    # floor(x + 0.5) on values made non-negative by the offset: round half up, one vectorised pass.
    planes += FLOW_OFFSET + 0.5
    np.clip(planes, 0, 65535, out=planes)
    return planes.astype(np.uint16).reshape(2 * height, width)


def dequantise_flow(quantised: np.ndarray) -> np.ndarray:
    """Stored flow (2, H, W) uint16 -> flow in pixels, (2, H, W) float32."""
    planes = quantised.astype(np.float32)
    planes -= FLOW_OFFSET
    planes /= FLOW_SCALE
    return planes


def centred(flow: np.ndarray) -> np.ndarray:
    """(H, W, 2) float flow -> (2, H, W) int16: quantised as the store does, then centred as the
    learner's batches are."""
    height, width = flow.shape[:2]
    return (quantise_flow(flow) ^ CENTRE_BIT).view(np.int16).reshape(2, height, width)


def dequantise(flow: torch.Tensor) -> torch.Tensor:
    """Centred int16 flow -> float32 pixels. Call it on the device the flow is used on."""
    return flow.float().mul_(1 / FLOW_SCALE)  # 1/64: exact


def dequantise_into(out: torch.Tensor, flow: torch.Tensor) -> torch.Tensor:
    """Centred int16 flow -> pixels in ``out``, a tensor of any float dtype and layout of its shape.

    Each integer is rounded once to ``out``'s dtype, as its float32 value would be, and 1/64 is a power of
    two, so the result is bit for bit the float32 pixels cast to that dtype, in two passes over the data.
    """
    return out.copy_(flow).mul_(1 / FLOW_SCALE)
