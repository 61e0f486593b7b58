"""Views the camera might have had: each training window's flow turned, scaled and shifted in the image.

On the real rig the endoscope is set up anew for each surgeon's recordings, so a held-out surgeon's
instruments move elsewhere in the image, turned and at another size, while the kinematics (in the
robot's own frames) do not change. An encoder trained on a few setups learns their views; drawing a view
per window teaches it to read the motion in any of them. The flow is warped like the image (a turn and a
scale about the image's centre, then a shift) and its vectors are turned and scaled with it, since a
displacement seen through a turned camera is turned. Every window draws its own view; the 25 fields of a
window (and its cameras) share it, as one placement films the whole window. Validation and embedding
never see it.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

TURN = math.radians(15.0)
LOG_SCALE = 0.1
SHIFT = 0.05
"""Standard deviations of a view at strength 1: the turn in the image (rad), the log of the scale, and
the shift (a fraction of the image's width and height). About the spread between surgeons' setups of
``surgeme synth --placement 1`` (a guess at the release's, whose views are not calibrated): the endoscope
looks down steeply (about 70 degrees), so its 15-degree turn about the vertical shows as about that turn
in the image, and 10% nearer or farther as 10% of scale; its 1 cm aside is about 9% of the image's width,
of which the shift keeps about half, so that less of the view falls outside."""


def _turn(cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """(B) cosines and sines -> (B, 2, 2) rotation matrices."""
    return torch.stack([torch.stack([cos, -sin], -1), torch.stack([sin, cos], -1)], -2)


def warp(
    x: torch.Tensor, turn: torch.Tensor, scale: torch.Tensor, shift: torch.Tensor, vector_channels: int
) -> torch.Tensor:
    """(B, C, H, W) -> the same seen through the moved views: image positions turned by ``turn`` (B,
    radians, image axes x right and y down) and scaled by ``scale`` (B) about the centre, then shifted by
    ``shift`` (B, 2) times (W, H). The first ``vector_channels`` channels are (u, v) pairs in pixels and
    are turned and scaled too; the rest (grayscale images) only move. Outside the old view is 0."""
    batch, channels, height, width = x.shape
    cos, sin, scale = turn.cos().float(), turn.sin().float(), scale.float()
    forward = _turn(cos, sin) * scale[:, None, None]
    # affine_grid maps output positions to input ones, in coordinates normalised by the half-size: the
    # inverse of q -> forward q + shift in pixels about the centre, conjugated by the half-size.
    inverse = _turn(cos, -sin) / scale[:, None, None]
    half = torch.tensor([width / 2, height / 2], device=x.device)
    linear = inverse * half[None, None, :] / half[None, :, None]
    offset = -(inverse @ (shift.float() * half * 2)[:, :, None])[:, :, 0] / half
    grid = F.affine_grid(torch.cat([linear, offset[:, :, None]], 2), [batch, channels, height, width], False)
    moved = F.grid_sample(x.float(), grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    if vector_channels:
        moved = moved.contiguous()
        vectors = moved[:, :vector_channels].view(batch, vector_channels // 2, 2, height * width)
        moved[:, :vector_channels] = (forward[:, None] @ vectors).view(batch, vector_channels, height, width)
    channels_last = x.is_contiguous(memory_format=torch.channels_last)
    return moved.to(x.dtype, memory_format=torch.channels_last if channels_last else torch.contiguous_format)


def random_views(x: torch.Tensor, strength: float, vector_channels: int) -> torch.Tensor:
    """``x`` through a view drawn per window (torch's global generator, which checkpoints keep, so a
    resumed run draws the same views); strength 0 returns ``x`` itself."""
    if strength <= 0:
        return x
    batch = x.shape[0]
    turn = torch.randn(batch) * (TURN * strength)
    scale = torch.exp(torch.randn(batch) * (LOG_SCALE * strength))
    shift = torch.randn(batch, 2) * (SHIFT * strength)
    return warp(x, turn.to(x.device), scale.to(x.device), shift.to(x.device), vector_channels)
