"""``surgeme ingest ROOT STORE``: the command line of ``surgeme.ingest.pipeline.ingest_tree``."""

from __future__ import annotations

import argparse
from pathlib import Path

from surgeme.disk import add_ignore_flag
from surgeme.ingest.settings import IngestSettings
from surgeme.options import add_flags, settings_from_args

HELP = "ingest a JIGSAWS tree into the MCAP store (video, optical flow, kinematics, gestures)"
DESCRIPTION = (
    "Ingest a JIGSAWS tree into the store: one MCAP file per trial with the video, dense optical flow, "
    "the 76 kinematics columns, /tf, calibration and gestures, plus index.parquet, segments.parquet, "
    "stats.parquet and info.json. Parallel and resumable: run it again to continue or to update, and only "
    "what changed is rewritten. A store file is only ever replaced by a complete new one; --prune is the "
    "only way files are removed. A run of more than a few minutes of video first says what it will take "
    "(store bytes and time, measured on its first frames) and refuses at once when the store's disk lacks "
    "the space. Exit status 0 when every usable trial is in the store, 1 when a trial "
    "failed or was skipped for a bad file, 2 on an error."
)


FLAGS = (
    *("tasks", "cameras", "size", "video_size", "video_format", "h264_crf", "jpeg_quality", "flow"),
    *("dis_preset", "workers"),
)
"""The settings' flags in the order ``--help`` lists them."""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("root", type=Path, help="JIGSAWS root (the folder holding Suturing/, ...)")
    parser.add_argument("store", type=Path, help="store folder to write (created if missing)")
    add_flags(parser, IngestSettings, only=FLAGS)
    parser.add_argument(
        "--prune",
        action="store_true",
        help="remove store files whose trial is no longer usable in ROOT (they are kept otherwise)",
    )
    parser.add_argument(
        "--verify",
        action="store_true",
        help="check every chunk's CRC of the files kept, not only their summary",
    )
    parser.add_argument("--wait", action="store_true", help="wait for another writer of STORE to finish")
    add_ignore_flag(parser)


def run(args: argparse.Namespace) -> int:
    from surgeme.ingest.pipeline import ingest_tree

    report = ingest_tree(
        args.root,
        args.store,
        settings_from_args(IngestSettings, args),
        prune=args.prune,
        verify=args.verify,
        wait=args.wait,
        progress=not args.quiet,
        ignore_free_space=args.ignore_free_space,
    )
    print(report.summary())
    return report.exit_status
