"""The MCAP store's public reading API, for every stage downstream of ingest.

Trials and segments (``open_store``), windows (``make_windows``), the decoded cache (``open_cache``), the
replay buffer (``make_buffer``) and its flow's dequantisation, the embeddings table, and the store's
format constants. Names are imported on first use (PEP 562), so that importing one of them (a constant
for a command's flags, the MCAP schemas an ingest worker needs) does not pull in torch and TorchRL with
the buffer.
"""

from __future__ import annotations

from surgeme.lazy import lazy_exports

_EXPORTS = {
    "WindowSampler": "surgeme.store.buffer",
    "WindowStorage": "surgeme.store.buffer",
    "make_buffer": "surgeme.store.buffer",
    "to_device": "surgeme.store.buffer",
    "TrialCache": "surgeme.store.cache",
    "open_cache": "surgeme.store.cache",
    "EMBEDDING_COLUMNS": "surgeme.store.embeddings",
    "KINEMATICS": "surgeme.store.embeddings",
    "TableInfo": "surgeme.store.embeddings",
    "UNTRAINED": "surgeme.store.embeddings",
    "read_embeddings": "surgeme.store.embeddings",
    "write_embeddings": "surgeme.store.embeddings",
    "DEFAULT_HOP": "surgeme.store.format",
    "FLOW_SCALE": "surgeme.store.format",
    "FOLD_COLUMNS": "surgeme.store.format",
    "LABEL_COLUMNS": "surgeme.store.format",
    "N_FIELDS": "surgeme.store.format",
    "OFFSETS": "surgeme.store.format",
    "POLICIES": "surgeme.store.format",
    "STRIDE": "surgeme.store.format",
    "StoreInfo": "surgeme.store.format",
    "WINDOW_FRAMES": "surgeme.store.format",
    "dequantise": "surgeme.store.quantise",
    "dequantise_into": "surgeme.store.quantise",
    "read_stats": "surgeme.store.stats",
    "trials_stats": "surgeme.store.stats",
    "Store": "surgeme.store.store",
    "open_store": "surgeme.store.store",
    "read_info": "surgeme.store.store",
    "frame_labels": "surgeme.store.windows",
    "make_windows": "surgeme.store.windows",
    "window_frames": "surgeme.store.windows",
    "with_future": "surgeme.store.windows",
}

__all__ = sorted(_EXPORTS)


__getattr__ = lazy_exports(__name__, _EXPORTS)
