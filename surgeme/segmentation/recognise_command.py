"""``surgeme recognise RUN SOURCE --model OUT``: the command line of ``surgeme.segmentation.recognise``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from surgeme.options import add_flags, settings_from_args
from surgeme.segmentation.settings import RecogniseSettings

HELP = "recognise gestures online in a recording (a store .mcap or a video), causally, with its latency"
DESCRIPTION = (
    "Play a recording as a stream (--realtime: at its own frame rate; otherwise as fast as it decodes), "
    "compute optical flow frame by frame as the store did, embed every complete window with the run's "
    "frozen encoder and step the causal MS-TCN of a surgeme segment output. Prints one JSON line per "
    "prediction (t, frame, gesture, p, the frame whose arrival completed the window, latency_ms) on "
    "stdout and the latency summary on stderr; --out also writes the predictions as an MCAP file to open "
    "in Foxglove beside the trial's store file. Each prediction labels a window's centre frame, 25 frames "
    "before the frame that completes the window."
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "run", type=Path, help="the run folder (surgeme train) whose encoder embedded the table"
    )
    parser.add_argument("source", type=Path, help="a store file (.mcap, its left camera) or a video (.avi)")
    parser.add_argument(
        "--model",
        type=Path,
        required=True,
        metavar="OUT",
        help="a surgeme segment output folder (its models.pt)",
    )
    parser.add_argument(
        "--out", type=Path, default=None, metavar="FILE.mcap", help="also write the predictions"
    )
    add_flags(parser, RecogniseSettings, only=("realtime", "hop", "held_out", "task"))


def run(args: argparse.Namespace) -> int:
    from surgeme.segmentation.recognise import recognise

    settings = settings_from_args(RecogniseSettings, args)
    done = recognise(
        args.run, args.source, args.model, settings, out=args.out, emit=lambda line: print(line, flush=True)
    )
    latency = done["latency_ms"]
    print(
        f"recognise: {done['windows']} windows of {done['frames']} frames in {done['seconds']:.1f} s "
        f"({done['frames_per_s']:.0f} frames/s); latency from a window's last frame to its prediction "
        f"p50 {latency['p50']:.1f} ms, p99 {latency['p99']:.1f} ms; each prediction labels the frame "
        f"{done['lag_frames']} frames ({done['lag_s']:.2f} s) before the one that completed its window",
        file=sys.stderr,
    )
    return 0
