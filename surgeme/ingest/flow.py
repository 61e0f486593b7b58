"""The flow algorithm ingest runs (the store's flow, ``surgeme.store.flow``) and what it records of it,
the flow preview, and the speed histogram behind the preview's scale.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from surgeme.errors import SurgemeError
from surgeme.ingest.video import encode_jpeg
from surgeme.store.flow import FARNEBACK_PARAMS, FlowFunction, dis_flow, flow_function
from surgeme.store.format import FLOW_SCALE


@dataclass
class FlowAlgorithm:
    """A named flow algorithm with its parameters: ``compute(prev_gray, next_gray) -> (H, W, 2) float32``."""

    name: str
    params: dict[str, Any]
    compute: FlowFunction = field(repr=False)


def make_flow(name: str, dis_preset: str) -> FlowAlgorithm:
    """The flow algorithm ``farneback`` (the paper's parameters) or ``dis`` (OpenCV's DIS, a preset)."""
    if name == "farneback":
        params = dict(FARNEBACK_PARAMS)
    elif name == "dis":
        dis = dis_flow(dis_preset)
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
    else:
        raise SurgemeError(f"unknown flow algorithm {name!r} (expected farneback or dis)")
    return FlowAlgorithm(name, params, flow_function(name, params))


def flow_preview(flow: np.ndarray, full_scale_px: float, quality: int = 80) -> bytes:
    """JPEG colour-wheel rendering of a (subsampled) field: hue = direction, brightness = speed, full at
    ``full_scale_px`` (ingest passes the trial's 99th-percentile speed: every recording shows its motion)."""
    magnitude, angle = cv2.cartToPolar(flow[..., 0], flow[..., 1], angleInDegrees=True)
    hsv = np.empty((*flow.shape[:2], 3), np.uint8)
    hsv[..., 0] = angle * 0.5  # OpenCV's 8-bit hue runs 0..180
    hsv[..., 1] = 255
    hsv[..., 2] = np.minimum(magnitude * (255.0 / full_scale_px), 255.0)
    return encode_jpeg(cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR), quality)


class SpeedHistogram:
    """Flow speeds (px per frame) of many fields, binned at the store's 1/64 px, for exact-enough percentiles
    without keeping the fields."""

    BINS = 64 * 64
    """Up to 64 px a frame; faster motion lands in the last bin."""

    def __init__(self) -> None:
        self.counts = np.zeros(self.BINS, np.int64)

    def add(self, flow: np.ndarray) -> None:
        speed = np.hypot(flow[..., 0], flow[..., 1])
        bins = np.minimum((speed * FLOW_SCALE).astype(np.int64), self.BINS - 1)
        self.counts += np.bincount(bins.ravel(), minlength=self.BINS)

    def percentiles(self, ranks: tuple[float, ...]) -> dict[str, float]:
        """``{"p50": px, ...}``: each the upper edge of the bin where the rank falls (0 without data)."""
        total = int(self.counts.sum())
        cumulative = np.cumsum(self.counts)
        out = {}
        for rank in ranks:
            if total == 0:
                out[f"p{rank:g}"] = 0.0
                continue
            index = int(np.searchsorted(cumulative, rank / 100 * total))
            out[f"p{rank:g}"] = (index + 1) / FLOW_SCALE
        return out
