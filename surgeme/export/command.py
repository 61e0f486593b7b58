"""``surgeme export STORE OUT``: the command line of ``surgeme.export.run.export``."""

from __future__ import annotations

import argparse
from pathlib import Path

from surgeme.export.settings import ExportSettings
from surgeme.options import add_flags, settings_from_args

HELP = "export a store's trials as Parquet tables, one HDF5 file, or a LeRobot dataset"
DESCRIPTION = (
    "Export a store for other tools. parquet: OUT/<task>/<trial>.parquet, one row per frame with the "
    "trial's labels, the frame's time and gesture and the 76 kinematics columns (pandas.read_parquet(OUT) "
    "reads them all). hdf5: OUT is one file, a group per trial with kinematics, gestures and the store's "
    "quantised flow. lerobot: OUT is a LeRobot v3.0 dataset, one episode per trial, with the kinematics as "
    "observation.state, the video as mp4 and the gestures per frame. A folder OUT must be new, empty, or an "
    "earlier export, which is replaced whole once the new one is complete; an HDF5 file is replaced the "
    "same way. See docs/export.md."
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("store", type=Path, help="store to export (written by surgeme ingest)")
    parser.add_argument("out", type=Path, help="folder to write (parquet, lerobot), or the HDF5 file (hdf5)")
    add_flags(parser, ExportSettings)


def run(args: argparse.Namespace) -> int:
    from surgeme.export.run import export  # pyarrow, h5py and PyAV load only when an export starts

    report = export(args.store, args.out, settings_from_args(ExportSettings, args), progress=not args.quiet)
    print(report.summary())
    return 0
