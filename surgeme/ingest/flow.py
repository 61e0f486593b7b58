"""Dense optical flow between consecutive frames, its lossless-enough uint16 quantisation, and a preview.

Quantisation (the store's ``/camera/<cam>/flow`` topic): ``u16 = clip(round(FLOW_SCALE * flow) +
FLOW_OFFSET, 0, 65535)`` with ``FLOW_SCALE = 64`` and ``FLOW_OFFSET = 32768`` (``surgeme.store.schemas``).
Steps of 1/64 px give a worst rounding error of 1/128 px, well inside the 1/64 px bound a learner can
ignore (real JIGSAWS motion is about a pixel a frame, 99th percentile under 3.5 px). The range is
[-512, +511.98] px; anything beyond is clipped, which at a stored size of 320x240 means motion larger
than the image itself, i.e. a failed flow estimate rather than data worth keeping. uint16 rather than
float16 because the quantised field compresses about 6x with zstd while float16's noisy low bits do not.
The u plane lies above the v plane in one ``16UC1`` image (width W, height 2H) because Foxglove's
RawImage has no two-channel float encoding.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from surgeme.errors import SurgemeError
from surgeme.ingest.video import encode_jpeg
from surgeme.store.schemas import FLOW_OFFSET, FLOW_SCALE

FARNEBACK_PARAMS: dict[str, Any] = {
    "pyr_scale": 0.5,
    "levels": 3,
    "winsize": 15,
    "iterations": 3,
    "poly_n": 5,
    "poly_sigma": 1.2,
    "flags": 0,
}
"""The paper's Farneback parameters."""

DIS_PRESETS: dict[str, int] = {
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}
DEFAULT_DIS_PRESET = "fast"

PREVIEW_FULL_SCALE_PX = 3.0
"""Flow magnitude drawn at full brightness in the preview; larger motion saturates. Fixed (not per frame)
so that brightness means the same speed on every frame."""


@dataclass
class FlowAlgorithm:
    """A named flow algorithm with its parameters: ``compute(prev_gray, next_gray) -> (H, W, 2) float32``."""

    name: str
    params: dict[str, Any]
    compute: Callable[[np.ndarray, np.ndarray], np.ndarray] = field(repr=False)


def make_flow(name: str, dis_preset: str = DEFAULT_DIS_PRESET) -> FlowAlgorithm:
    """The flow algorithm ``farneback`` (the paper's parameters) or ``dis`` (OpenCV's DIS, a preset)."""
    if name == "farneback":
        p = FARNEBACK_PARAMS

        def farneback(prev: np.ndarray, nxt: np.ndarray) -> np.ndarray:
            return cv2.calcOpticalFlowFarneback(
                prev,
                nxt,
                None,
                p["pyr_scale"],
                p["levels"],
                p["winsize"],
                p["iterations"],
                p["poly_n"],
                p["poly_sigma"],
                p["flags"],
            )

        return FlowAlgorithm("farneback", dict(p), farneback)
    if name == "dis":
        if dis_preset not in DIS_PRESETS:
            raise SurgemeError(
                f"unknown DIS preset {dis_preset!r} (expected one of {', '.join(DIS_PRESETS)})"
            )
        dis = cv2.DISOpticalFlow_create(DIS_PRESETS[dis_preset])
        params = {
            "preset": dis_preset,
            "finest_scale": dis.getFinestScale(),
            "patch_size": dis.getPatchSize(),
            "patch_stride": dis.getPatchStride(),
            "gradient_descent_iterations": dis.getGradientDescentIterations(),
            "variational_refinement_iterations": dis.getVariationalRefinementIterations(),
            "variational_refinement_alpha": dis.getVariationalRefinementAlpha(),
            "variational_refinement_delta": dis.getVariationalRefinementDelta(),
            "variational_refinement_gamma": dis.getVariationalRefinementGamma(),
            "use_mean_normalization": dis.getUseMeanNormalization(),
            "use_spatial_propagation": dis.getUseSpatialPropagation(),
        }
        return FlowAlgorithm("dis", params, lambda prev, nxt: dis.calc(prev, nxt, None))
    raise SurgemeError(f"unknown flow algorithm {name!r} (expected farneback or dis)")


def quantise_flow(flow: np.ndarray) -> np.ndarray:
    """(H, W, 2) float flow -> (2H, W) uint16, u plane above v plane (see the module docstring)."""
    height, width = flow.shape[:2]
    planes = np.empty((2, height, width), np.float32)
    planes[0] = flow[..., 0]
    planes[1] = flow[..., 1]
    planes *= FLOW_SCALE
    # floor(x + 0.5) on values made non-negative by the offset: round half up, one vectorised pass.
    planes += FLOW_OFFSET + 0.5
    np.clip(planes, 0, 65535, out=planes)
    return planes.astype(np.uint16).reshape(2 * height, width)


def flow_preview(flow: np.ndarray, step: int = 2, quality: int = 80) -> bytes:
    """JPEG colour-wheel rendering: hue = direction, value = magnitude (saturating at PREVIEW_FULL_SCALE_PX).

    ``step`` subsamples the field (2 = half width and height) to keep the preview cheap.
    """
    sub = flow[::step, ::step]
    magnitude, angle = cv2.cartToPolar(sub[..., 0], sub[..., 1], angleInDegrees=True)
    hsv = np.empty((*sub.shape[:2], 3), np.uint8)
    hsv[..., 0] = angle * 0.5  # OpenCV's 8-bit hue runs 0..180
    hsv[..., 1] = 255
    hsv[..., 2] = np.minimum(magnitude * (255.0 / PREVIEW_FULL_SCALE_PX), 255.0)
    return encode_jpeg(cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR), quality)
