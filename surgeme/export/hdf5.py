"""``surgeme export STORE OUT.h5 --format hdf5``: one HDF5 file, a group per trial.

::

    /                       attrs: surgeme_version, store, kinematics_columns, gestures, flow_scale,
                                   flow_offset, flow_dequantise, cameras
    /<trial>/               e.g. /Suturing_B001; attrs: task trial surgeon trial_number skill grs_total
                                   grs_scores fold_louo fold_loso fps n_frames
      kinematics            (n_frames, 76) float32; attrs: columns (mtml_x .. psmr_gripper)
      gesture               (n_frames,) UTF-8 strings: each frame's gesture, "" outside every segment
      flow                  (n_frames - 1, 2 * cameras, H, W) uint16: field i is the motion from frame i
                            to i + 1, channels left_u, left_v (then right_u, right_v), quantised as the
                            store holds it; attrs: scale, offset, dequantise, channels, width, height

The flow stays quantised (``flow_px = (stored - offset) / scale``, offset 32768, scale 64: steps of 1/64
px, see docs/store.md), as exact as the store and a quarter of float32's size before compression. Every
dataset is chunked for its reads, one flow field per chunk and runs of frames for the others, and
compressed with gzip (every HDF5 reader has it; ``--compression lzf`` is faster, for h5py readers) after
the byte shuffle filter. h5py reads the gestures as bytes; ``group["gesture"].asstr()[:]`` gives str.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

import surgeme
from surgeme.console import Progress
from surgeme.export.common import interrupts_between_writes, read_trial
from surgeme.export.settings import ExportSettings
from surgeme.files import atomic_path
from surgeme.store import Store
from surgeme.store.format import FLOW_OFFSET, FLOW_SCALE
from surgeme.vocabulary import GESTURES, KINEMATICS_COLUMNS

DEQUANTISE = f"flow_px = (stored - {FLOW_OFFSET}) / {FLOW_SCALE:g}"
ROWS_PER_CHUNK = 4096
"""Frames per chunk of the kinematics and gestures (a 76-column chunk is 1.2 MiB of float32)."""
FLOW_BATCH = 32
"""Flow fields written to the file at once."""


def write(store: Store, trials: list[str], out: Path, settings: ExportSettings, shown: Progress) -> int:
    """Write the trials to the HDF5 file ``out`` (atomically); returns the frames written."""
    import h5py  # loaded only where an HDF5 file is written

    cameras = settings.cameras
    frames = 0
    with (
        interrupts_between_writes() as check,
        atomic_path(out) as temporary,
        h5py.File(temporary, "w") as file,
    ):
        file.attrs.update(
            {
                "surgeme_version": surgeme.__version__,
                "store": str(store.root),
                "kinematics_columns": list(KINEMATICS_COLUMNS),
                "gestures": list(GESTURES),
                "flow_scale": FLOW_SCALE,
                "flow_offset": FLOW_OFFSET,
                "flow_dequantise": DEQUANTISE,
                "cameras": list(cameras),
            }
        )
        for name in trials:
            frames += _write_trial(file, store, name, settings, check)
            shown.update(int(store.trials.loc[name, "n_frames"]))
    return frames


def _filters(settings: ExportSettings) -> dict:
    if settings.compression == "gzip":
        return {"compression": "gzip", "compression_opts": 4, "shuffle": True}
    return {"compression": "lzf", "shuffle": True}


def _write_trial(file, store: Store, name: str, settings: ExportSettings, check: Callable[[], None]) -> int:
    import h5py

    trial = read_trial(store, name)
    n, filters, cameras = trial.n_frames, _filters(settings), settings.cameras
    group = file.create_group(name)
    group.attrs.update({**trial.labels(), "fps": trial.fps, "n_frames": n})
    rows = min(n, ROWS_PER_CHUNK)
    kinematics = group.create_dataset("kinematics", data=trial.kinematics, chunks=(rows, 76), **filters)
    kinematics.attrs["columns"] = list(KINEMATICS_COLUMNS)
    group.create_dataset(
        "gesture",
        data=np.array(trial.gestures.tolist(), dtype=object),
        dtype=h5py.string_dtype("utf-8"),
        chunks=(rows,),
        **filters,
    )
    height, width = int(trial.row["height"]), int(trial.row["width"])
    shape = (n - 1, 2 * len(cameras), height, width)
    flow = group.create_dataset(
        "flow", shape=shape, dtype=np.uint16, **({"chunks": (1, *shape[1:]), **filters} if n > 1 else {})
    )
    flow.attrs.update(
        {
            "scale": FLOW_SCALE,
            "offset": FLOW_OFFSET,
            "dequantise": DEQUANTISE,
            "channels": [f"{camera}_{plane}" for camera in cameras for plane in ("u", "v")],
            "width": width,
            "height": height,
            "frames": "field i is the motion from frame i to frame i + 1",
        }
    )
    batch = np.empty((FLOW_BATCH, *shape[1:]), np.uint16)
    start = filled = 0
    for fields in zip(*(store.iter_flow(name, camera) for camera in cameras), strict=True):
        for c, field in enumerate(fields):
            batch[filled, 2 * c : 2 * c + 2] = field
        filled += 1
        if filled == FLOW_BATCH:
            flow[start : start + filled] = batch
            start, filled = start + filled, 0
            check()  # an interrupt is raised here, never inside h5py
    if filled:
        flow[start : start + filled] = batch[:filled]
    return n
