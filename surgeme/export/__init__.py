"""``surgeme export``: a store's trials in the formats other tools read.

``parquet`` (per-frame tables, ``surgeme.export.parquet``), ``hdf5`` (one file with kinematics, gestures
and flow, ``surgeme.export.hdf5``) and ``lerobot`` (a LeRobot v3.0 dataset with mp4 video,
``surgeme.export.lerobot``); ``export`` runs one (``surgeme.export.run``). docs/export.md describes them
for people. Like every stage after ingest, export reads only the store, never the JIGSAWS tree.
"""

from __future__ import annotations

from surgeme.lazy import lazy_exports

_EXPORTS = {
    "ExportReport": "surgeme.export.run",
    "ExportSettings": "surgeme.export.settings",
    "export": "surgeme.export.run",
}

__all__ = sorted(_EXPORTS)


__getattr__ = lazy_exports(__name__, _EXPORTS)
