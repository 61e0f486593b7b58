"""Ingest throughput and store size against the simple way, on a synthetic JIGSAWS set made here.

    .venv/bin/python bench/ingest.py [--quick]

The set is synthetic Suturing at the release's 640x480 (2.3 minutes of video; 53 s with --quick), flow at
320x240. Measured in one run on the same frames:
- bare Farneback: pre-decoded, pre-resized grayscale frames, one process, only the flow timed;
- the simple way: decode, resize, Farneback, every field saved as a float32 ``.npy``, one process;
- ``ingest_tree`` end to end at the default settings (H.264 video at the source size) with farneback and
  dis over 1 and 2 workers;
- the store as it was before the video change, in the same run ("before"): JPEG video at the flow size
  (320x240), farneback, 2 workers; and JPEG at the source size, farneback, 2 workers, for the size
  comparison;
- from every store's MCAP summaries: KiB per stored flow field and per stored video frame (each channel's
  compressed chunks over its messages), whole-file KiB per frame and MiB per trial;
- each stored-video encoding alone (H.264 at 640x480, JPEG at 320x240 and 640x480), ms per frame, to
  explain the default-against-before speed;
- the default-against-before speed again in ``ROUNDS`` rounds, the two runs of each round back to back and
  their order alternating (default first, then before first, ...): a shared machine's speed drifts by
  tens of percent within minutes, so the target takes the median of the rounds' ratios.
Prints the measurements and the ratios in tables, then each target with PASS/FAIL; writes
``bench/results/ingest.json``; exits 1 when a target is missed.

The ingest workers' fork server is started before any timing (its one-off start, mostly importing the
package, is reported separately as ``worker_startup_s``); everything else a run does is inside its timing.
Every rate is wall-clock on a machine others may share: the load average goes into the JSON, and the
table's CPU/wall says what share of a core each one-process run got (below 100%: others took the rest).
"""

from __future__ import annotations

import argparse
import itertools
import multiprocessing
import multiprocessing.forkserver
import os
import shutil
import sys
import tempfile
import time
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from common import Target, finish, table
from mcap.reader import make_reader

from surgeme.ingest.flow import make_flow
from surgeme.ingest.jigsaws import Trial, discover
from surgeme.ingest.pipeline import ingest_tree
from surgeme.ingest.settings import IngestSettings
from surgeme.ingest.video import make_encoder
from surgeme.store.flow import flow_gray, resize
from surgeme.store.format import INDEX_FILE, flow_topic, image_topic
from surgeme.store.store import store_files
from surgeme.synth import SynthSettings, generate
from surgeme.synth.grammar import FPS

SOURCE_SIZE = (640, 480)
FLOW_SIZE = IngestSettings().size
CAMERA = "left"
ROUNDS = 3
"""Rounds of the default-against-before comparison (the first is the ``cases()`` runs themselves)."""
KIB = 1024
MIB = 1024 * 1024


@dataclass(frozen=True)
class Case:
    """One ``ingest_tree`` run of the bench."""

    key: str
    label: str
    settings: IngestSettings


def cases() -> list[Case]:
    """Default settings (H.264 at the source size) x {farneback, dis} x {1, 2} workers, then the JPEG stores.

    The farneback 2-worker runs come one after another, so that drift in the machine's load touches the
    default-versus-before comparison least.
    """
    size = FLOW_SIZE
    return [
        Case("farneback_1", "default ingest", IngestSettings(size=size, flow="farneback", workers=1)),
        Case("farneback_2", "default ingest", IngestSettings(size=size, flow="farneback", workers=2)),
        Case(
            "before",
            "before: JPEG at flow size",
            IngestSettings(size=size, flow="farneback", workers=2, video_size=size, video_format="jpeg"),
        ),
        Case(
            "jpeg_source",
            "JPEG at source size",
            IngestSettings(size=size, flow="farneback", workers=2, video_format="jpeg"),
        ),
        Case("dis_1", "default ingest", IngestSettings(size=size, flow="dis", workers=1)),
        Case("dis_2", "default ingest", IngestSettings(size=size, flow="dis", workers=2)),
    ]


def gray_frames(trial: Trial) -> list[np.ndarray]:
    """A trial's frames decoded, resized and grayscale, as ingest computes flow on them."""
    capture = cv2.VideoCapture(str(trial.videos[CAMERA]), cv2.CAP_FFMPEG, [cv2.CAP_PROP_N_THREADS, 1])
    grays = []
    while len(grays) < trial.n_kinematics_rows:
        ok, frame = capture.read()
        if not ok:
            break
        grays.append(flow_gray(frame, FLOW_SIZE))
    capture.release()
    return grays


def bare_farneback(trials: list[Trial]) -> dict:
    """Only the flow timed, trial by trial (one trial's frames in memory at a time)."""
    flow = make_flow("farneback", IngestSettings().dis_preset).compute
    fields, seconds, cpu = 0, 0.0, 0.0
    for trial in trials:
        grays = gray_frames(trial)
        started, cpu_started = time.perf_counter(), time.process_time()
        for a, b in itertools.pairwise(grays):
            flow(a, b)
        seconds += time.perf_counter() - started
        cpu += time.process_time() - cpu_started
        fields += max(len(grays) - 1, 0)
    return {
        "flow_fields": fields,
        "seconds": seconds,
        "cpu_share": cpu / seconds,
        "flow_fields_per_s": fields / seconds,
    }


def simple_way(trials: list[Trial], out: Path) -> dict:
    """Decode, resize, Farneback, one float32 .npy per field, one process (decoder single-threaded too)."""
    flow = make_flow("farneback", IngestSettings().dis_preset).compute
    fields = frames = 0
    started, cpu_started = time.perf_counter(), time.process_time()
    for trial in trials:
        folder = out / trial.name
        folder.mkdir(parents=True)
        capture = cv2.VideoCapture(str(trial.videos[CAMERA]), cv2.CAP_FFMPEG, [cv2.CAP_PROP_N_THREADS, 1])
        previous = None
        for index in range(trial.n_kinematics_rows):
            ok, frame = capture.read()
            if not ok:
                break
            gray = cv2.cvtColor(
                cv2.resize(frame, FLOW_SIZE, interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2GRAY
            )
            frames += 1
            if previous is not None:
                np.save(folder / f"{index - 1:06d}.npy", flow(previous, gray))
                fields += 1
            previous = gray
        capture.release()
    seconds, cpu = time.perf_counter() - started, time.process_time() - cpu_started
    size = sum(p.stat().st_size for p in out.rglob("*.npy"))
    return {
        "flow_fields": fields,
        "frames": frames,
        "seconds": seconds,
        "cpu_share": cpu / seconds,
        "flow_fields_per_s": fields / seconds,
        "frames_per_s": frames / seconds,
        "kib_per_flow_field": size / fields / KIB,
        "mib_per_trial": size / len(trials) / MIB,
    }


def encoding_alone(trial: Trial, frames: int) -> dict:
    """Milliseconds per frame of each stored-video encoding alone (resize included), one process, on the
    first ``frames`` frames of ``trial``: what the video costs ingest besides decoding and flow."""
    capture = cv2.VideoCapture(str(trial.videos[CAMERA]), cv2.CAP_FFMPEG, [cv2.CAP_PROP_N_THREADS, 1])
    images = []
    while len(images) < frames:
        ok, image = capture.read()
        if not ok:
            break
        images.append(image)
    capture.release()
    defaults = IngestSettings()
    out = {}
    for video_format, size in (("h264", SOURCE_SIZE), ("jpeg", FLOW_SIZE), ("jpeg", SOURCE_SIZE)):
        encoder = make_encoder(
            video_format,
            size,
            30.0,
            crf=defaults.h264_crf,
            quality=defaults.jpeg_quality,
            keyframe_every=defaults.keyframe_every,
        )
        started = time.perf_counter()
        for image in images:
            encoder.encode(resize(image, size))
        out[f"{video_format} {size[0]}x{size[1]}"] = 1000 * (time.perf_counter() - started) / len(images)
    return out


def store_sizes(store: Path) -> dict:
    """Bytes per channel (its chunks' compressed sizes; every chunk holds one channel) and messages per
    channel, from each file's MCAP summary; whole-file bytes; the stored video's format and size."""
    index = pd.read_parquet(store / INDEX_FILE)
    files = store_files(store)
    channel_bytes: Counter = Counter()
    messages: Counter = Counter()
    file_bytes = 0
    for path in files:
        file_bytes += path.stat().st_size
        with open(path, "rb") as stream:
            summary = make_reader(stream).get_summary()
        topics = {c.id: c.topic for c in summary.channels.values()}
        for chunk in summary.chunk_indexes:
            ids = list(chunk.message_index_offsets)
            channel_bytes[topics[ids[0]] if len(ids) == 1 else "(shared chunks)"] += chunk.compressed_size
        for channel, count in summary.statistics.channel_message_counts.items():
            messages[topics[channel]] += count
    flow, image = flow_topic(CAMERA), image_topic(CAMERA)
    frames = int(index["n_frames"].sum())
    videos = sorted(set(zip(index["video_format"], index["video_width"], index["video_height"], strict=True)))
    return {
        "trials": len(files),
        "frames": frames,
        "flow_fields": messages[flow],
        "video_frames": messages[image],
        "video": [f"{fmt} {w}x{h}" for fmt, w, h in videos],
        "kib_per_flow_field": channel_bytes[flow] / messages[flow] / KIB,
        "kib_per_video_frame": channel_bytes[image] / messages[image] / KIB,
        "kib_per_frame_file": file_bytes / frames / KIB,
        "mib_per_trial": file_bytes / len(files) / MIB,
        "channel_bytes": dict(channel_bytes),
        "channel_messages": dict(messages),
    }


def run_ingest(root: Path, store: Path, case: Case) -> dict:
    started, cpu_started = time.perf_counter(), time.process_time()
    report = ingest_tree(root, store, case.settings, progress=False)
    seconds, cpu = time.perf_counter() - started, time.process_time() - cpu_started
    if report.exit_status != 0 or not report.ingested:
        raise SystemExit(f"ingest {case.key} failed: {report.summary()} {report.failed}")
    sizes = store_sizes(store)
    return {
        "label": case.label,
        "settings": asdict(case.settings),
        "seconds": seconds,
        "cpu_share": cpu / seconds if case.settings.workers == 1 else None,
        "flow_fields_per_s": sizes["flow_fields"] / seconds,
        "frames_per_s": sizes["frames"] / seconds,
        **sizes,
    }


def start_fork_server() -> float:
    """Start the ingest workers' fork server now (what the first multi-worker run would otherwise pay)."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return 0.0
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(["surgeme.ingest.pipeline"])  # as ingest's run_parallel asks for
    started = time.perf_counter()
    multiprocessing.forkserver.ensure_running()
    with context.Pool(1) as pool:
        pool.apply(os.getpid)
    return time.perf_counter() - started


def speed_ratio(a: dict, b: dict) -> float:
    """How much faster run ``a`` went than run ``b`` (flow fields per second)."""
    return a["flow_fields_per_s"] / b["flow_fields_per_s"]


def report(results: dict, synth: dict) -> tuple[str, list[Target], dict]:
    bare = results["bare_farneback"]
    simple = results["simple_npy"]
    runs = results["ingest"]
    fb1, fb2, before = runs["farneback_1"], runs["farneback_2"], runs["before"]
    dis1, dis2, jpeg = runs["dis_1"], runs["dis_2"], runs["jpeg_source"]
    h264_source = f"H.264 {SOURCE_SIZE[0]}x{SOURCE_SIZE[1]}"
    jpeg_source = f"JPEG {SOURCE_SIZE[0]}x{SOURCE_SIZE[1]}"
    jpeg_flow = f"JPEG {FLOW_SIZE[0]}x{FLOW_SIZE[1]}"

    def row(name: str, workers: int, video: str, run: dict) -> list:
        cpu = run.get("cpu_share")
        return [
            name,
            workers,
            video,
            run["flow_fields_per_s"],
            run["flow_fields_per_s"] / bare["flow_fields_per_s"],
            None if cpu is None else f"{cpu:.0%}",
            run.get("kib_per_flow_field"),
            run.get("kib_per_video_frame"),
            run.get("kib_per_frame_file"),
            run.get("mib_per_trial"),
        ]

    header = ["method", "workers", "video", "flow fields/s", "x bare", "CPU/wall", "KiB/flow field"]
    header += ["KiB/video frame", "KiB/frame (file)", "MiB/trial"]
    rows = [
        row("bare Farneback (pre-decoded)", 1, "", bare),
        row("simple: float32 .npy per field", 1, "", simple),
    ]
    for run in runs.values():
        name = f"{run['label']} ({run['settings']['flow']})"
        rows.append(row(name, run["settings"]["workers"], ", ".join(run["video"]), run))

    rounds = results["rounds"]
    default_vs_before = float(np.median(rounds))

    def video(a: dict, b: dict) -> float:
        return a["kib_per_video_frame"] / b["kib_per_video_frame"]

    ratios = {
        "farneback 1 worker / bare Farneback (speed)": speed_ratio(fb1, bare),
        "farneback 1 worker / simple .npy (speed)": speed_ratio(fb1, simple),
        "farneback 2 workers / 1 worker (speed)": speed_ratio(fb2, fb1),
        "dis 2 workers / 1 worker (speed)": speed_ratio(dis2, dis1),
        "dis / farneback, 2 workers (speed)": speed_ratio(dis2, fb2),
        f"default ({h264_source}) / before ({jpeg_flow}), farneback 2 workers (speed), median of "
        f"{len(rounds)} rounds ({', '.join(f'{r:.3f}' for r in rounds)})": default_vs_before,
        f"{jpeg_source} / before ({jpeg_flow}), farneback 2 workers (speed)": speed_ratio(jpeg, before),
        f"{h264_source} / {jpeg_source} (KiB per video frame)": video(fb2, jpeg),
        f"{h264_source} / before ({jpeg_flow}) (KiB per video frame)": video(fb2, before),
        f"default ({h264_source}) / before ({jpeg_flow}) (whole file)": fb2["mib_per_trial"]
        / before["mib_per_trial"],
        "simple float32 .npy / stored flow field (KiB)": simple["kib_per_flow_field"]
        / fb1["kib_per_flow_field"],
    }
    text = "\n\n".join(
        [
            f"{synth['trials']} synthetic Suturing trials at {SOURCE_SIZE[0]}x{SOURCE_SIZE[1]}, "
            f"{synth['frames']} frames ({synth['video_seconds']:.0f} s of video), flow at "
            f"{FLOW_SIZE[0]}x{FLOW_SIZE[1]}; worker fork server start {synth['worker_startup_s']:.1f} s, "
            f"excluded; load average {synth['load_before'][0]:.2f} before on {os.cpu_count()} cores "
            "(CPU/wall: the share of a core a one-process run got)",
            table(header, rows),
            table(["comparison", "ratio"], [[name, value] for name, value in ratios.items()]),
            table(
                ["stored video encoding alone (1 process)", "ms/frame", "x flow (bare Farneback)"],
                [
                    [name, ms, ms / (1000 / bare["flow_fields_per_s"])]
                    for name, ms in results["encoding_ms_per_frame"].items()
                ],
            ),
        ]
    )
    targets = [
        Target("farneback 1 worker / bare Farneback", speed_ratio(fb1, bare), 0.85, unit="x"),
        Target("farneback 2 workers / 1 worker", speed_ratio(fb2, fb1), 1.7, unit="x"),
        Target("dis 2 workers", dis2["flow_fields_per_s"], 300.0, unit="flow fields/s"),
        Target("stored flow field (farneback)", fb1["kib_per_flow_field"], 60.0, at_least=False, unit="KiB"),
        Target(
            f"whole file per frame (default, {h264_source})",
            fb1["kib_per_frame_file"],
            100.0,
            at_least=False,
            unit="KiB",
        ),
        Target(
            f"default ({h264_source}) / before ({jpeg_flow}), farneback 2 workers, speed (median of rounds)",
            default_vs_before,
            0.9,
            unit="x",
        ),
        Target(
            f"video frame, {h264_source} (target: at most {jpeg_source}'s)",
            fb2["kib_per_video_frame"],
            jpeg["kib_per_video_frame"],
            at_least=False,
            unit="KiB",
        ),
    ]
    return text, targets, {"ratios": ratios}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="4 trials of 8 s instead of 6 of 20 s")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    cv2.setNumThreads(1)
    surgeons, trials, seconds = (("B", "C"), 2, 8.0) if args.quick else (("B", "C", "D"), 2, 20.0)
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="surgeme-bench-ingest-") as tmp:
        work = Path(tmp)
        root = work / "jigsaws"
        print(f"generating {len(surgeons) * trials} synthetic Suturing trials of about {seconds:.0f} s ...")
        made = generate(
            root,
            SynthSettings(
                tasks=("Suturing",),
                surgeons=surgeons,
                trials=trials,
                seconds=seconds,
                size=SOURCE_SIZE,
                seed=0,
                quirks=False,
                workers=2,
            ),
            progress=False,
        )
        tree = discover(root)
        frames = sum(t.n_kinematics_rows for t in tree.trials)
        synth = {
            "task": "Suturing",
            "surgeons": list(surgeons),
            "trials_per_surgeon": trials,
            "seconds": seconds,
            "trials": len(tree.trials),
            "usable": list(made.usable),
            "frames": frames,
            "video_seconds": frames / FPS,
            "source_size": list(SOURCE_SIZE),
            "flow_size": list(FLOW_SIZE),
            "load_before": load_before,
            "worker_startup_s": start_fork_server(),
        }
        print("bare Farneback, the simple way, then ingest_tree:", ", ".join(c.key for c in cases()), "...")
        results: dict = {"bare_farneback": bare_farneback(tree.trials)}
        results["encoding_ms_per_frame"] = encoding_alone(tree.trials[0], 300)
        results["simple_npy"] = simple_way(tree.trials, work / "npy")
        shutil.rmtree(work / "npy")
        results["ingest"] = {}
        for case in cases():
            store = work / f"store_{case.key}"
            results["ingest"][case.key] = run_ingest(root, store, case)
            shutil.rmtree(store)
        results["rounds"] = [speed_ratio(results["ingest"]["farneback_2"], results["ingest"]["before"])]
        pair = {c.key: c for c in cases() if c.key in ("farneback_2", "before")}
        for n in range(1, ROUNDS):
            order = ("before", "farneback_2") if n % 2 else ("farneback_2", "before")
            runs = {}
            for key in order:
                runs[key] = run_ingest(root, work / f"store_{key}", pair[key])
                shutil.rmtree(work / f"store_{key}")
            results["rounds"].append(speed_ratio(runs["farneback_2"], runs["before"]))
    text, targets, extra = report(results, synth)
    return finish(
        "ingest", text, targets, {"quick": args.quick, "set": synth, "results": results, **extra}, started
    )


if __name__ == "__main__":
    sys.exit(main())
