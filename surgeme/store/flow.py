"""The store's optical flow: how a field is computed from two frames.

Ingest computes every stored field this way, and the online recogniser computes its fields the same way
from the frames it is fed: each frame is resized to the flow size by area averaging and made grayscale
(``flow_gray``), and the flow between consecutive frames comes from the algorithm and parameters the
store records (``flow_function``). How a field is stored is ``surgeme.store.quantise``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

from surgeme.errors import SurgemeError

FlowFunction = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""``compute(prev_gray, next_gray) -> (H, W, 2) float32``."""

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


def dis_flow(preset: str) -> cv2.DISOpticalFlow:
    """OpenCV's DIS flow at one of its presets."""
    if preset not in DIS_PRESETS:
        raise SurgemeError(f"unknown DIS preset {preset!r} (expected one of {', '.join(DIS_PRESETS)})")
    return cv2.DISOpticalFlow_create(DIS_PRESETS[preset])


def flow_function(algorithm: str, params: dict[str, Any]) -> FlowFunction:
    """The flow ``algorithm`` (``farneback`` or ``dis``) with the parameters a store records it used."""
    if algorithm == "farneback":
        p = params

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

        return farneback
    if algorithm == "dis":
        dis = dis_flow(params["preset"])
        # Every parameter recorded, set back: the same flow even if a preset's defaults change.
        for name, value in params.items():
            if name != "preset":
                getattr(dis, "set" + "".join(part.capitalize() for part in name.split("_")))(value)
        return lambda prev, nxt: dis.calc(prev, nxt, None)
    raise SurgemeError(f"unknown flow algorithm {algorithm!r} (expected farneback or dis)")


def flow_settings(algorithm: str, params: dict[str, Any], width: int, height: int) -> dict[str, Any]:
    """A store's flow as one record: ``algorithm``, ``params``, ``width``, ``height``."""
    return {"algorithm": algorithm, "params": params, "width": width, "height": height}


def resize(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``image`` at ``size`` (width, height) by area averaging; the image itself when it already is."""
    if (image.shape[1], image.shape[0]) == tuple(size):
        return image
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA)


def flow_gray(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """A BGR frame as flow is computed from it: at ``size`` (width, height), grayscale, uint8."""
    return cv2.cvtColor(resize(image, size), cv2.COLOR_BGR2GRAY)
