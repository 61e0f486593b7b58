"""The MCAP store's public reading API: trials and segments, windows, the decoded cache, the replay buffer.

Names are imported on first use (PEP 562), so that light modules of this package, such as the MCAP
schemas that ingest workers load, do not pull in torch and TorchRL with the buffer.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "WindowSampler": "surgeme.store.buffer",
    "WindowStorage": "surgeme.store.buffer",
    "dequantise": "surgeme.store.buffer",
    "make_buffer": "surgeme.store.buffer",
    "to_device": "surgeme.store.buffer",
    "TrialCache": "surgeme.store.cache",
    "open_cache": "surgeme.store.cache",
    "Store": "surgeme.store.store",
    "open_store": "surgeme.store.store",
    "N_FIELDS": "surgeme.store.windows",
    "POLICIES": "surgeme.store.windows",
    "WINDOW_FRAMES": "surgeme.store.windows",
    "make_windows": "surgeme.store.windows",
    "window_frames": "surgeme.store.windows",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)
