"""The MCAP store's public reading API: trials and segments, windows, the decoded cache, the replay buffer."""

from surgeme.store.buffer import WindowSampler, WindowStorage, dequantise, make_buffer, to_device
from surgeme.store.cache import TrialCache, open_cache
from surgeme.store.store import Store, open_store
from surgeme.store.windows import N_FIELDS, POLICIES, WINDOW_FRAMES, make_windows, window_frames

__all__ = [
    "N_FIELDS",
    "POLICIES",
    "WINDOW_FRAMES",
    "Store",
    "TrialCache",
    "WindowSampler",
    "WindowStorage",
    "dequantise",
    "make_buffer",
    "make_windows",
    "open_cache",
    "open_store",
    "to_device",
    "window_frames",
]
