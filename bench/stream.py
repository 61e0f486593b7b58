"""Window streaming and learner throughput, on a small synthetic 320x240 store made here.

    .venv/bin/python bench/stream.py [--quick]

Measures, in one run on the same windows (25 flow fields of 2x240x320, plus 25 kinematics rows each):
- the replay buffer over the decoded memmap cache (``make_buffer``, background prefetch on), quantised
  uint16 as the learner receives it;
- the ceiling: a plain in-memory copy of the same bytes (``np.copyto`` of one contiguous uint16 batch into
  another, allocated once);
- reading the same windows straight from the MCAP files (25 seeks into the flow topic per window;
  kinematics read once per trial);
- one float32 ``.npy`` per window (flow dequantised, as a simple pipeline would store it), written just
  before, so from a warm page cache like the memmap.
Then the learner at a CPU-feasible input, 80x60 (WxH; flow resized from 320x240 on the device, here the
CPU): samples per second and the share of step time spent waiting for the next batch.
Prints a table and each target with PASS/FAIL, and writes ``bench/results/stream.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from surgeme.learners.settings import TrainSettings  # noqa: E402
from surgeme.learners.train import train  # noqa: E402
from surgeme.store import dequantise, make_buffer, make_windows, open_cache, open_store, window_frames  # noqa: E402

BATCH = 8
LEARNER_SIZE = "80x60"
BUFFER_TARGET = 0.40
WAIT_TARGET = 0.05

_BUILD = """
import argparse, sys
from surgeme.synth import generate
from surgeme.ingest import command
tree, store, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
generate(tree, tasks=["Suturing"], surgeons=["B", "C"], trials=1, seconds=seconds, size=(320, 240), seed=0,
         progress=False)
parser = argparse.ArgumentParser()
command.configure(parser)
sys.exit(command.run(parser.parse_args([tree, store, "--size", "320x240", "--flow", "dis"])))
"""


def make_store(work: Path, seconds: float) -> Path:
    """Synthesise and ingest in a subprocess (ingest forks workers; they must not inherit torch threads)."""
    store = work / "store"
    subprocess.run([sys.executable, "-c", _BUILD, str(work / "tree"), str(store), str(seconds)], check=True)
    return store


def rate(count: int, seconds: float) -> float:
    return count / seconds if seconds else float("nan")


def bench_buffer(cache, windows, passes: int) -> dict:
    buffer = make_buffer(cache, windows, batch_size=BATCH, seed=0, reuse=True)  # as the learner reads it
    steps = buffer.sampler.steps_per_epoch
    for _ in range(steps):  # warm the page cache and the prefetch thread
        buffer.sample()
    started = time.perf_counter()
    delivered = 0
    for _ in range(passes * steps):
        delivered += len(buffer.sample())
    seconds = time.perf_counter() - started
    return {"windows": delivered, "seconds": seconds, "windows_per_s": rate(delivered, seconds)}


def bench_copy(shape: tuple[int, ...], batches: int) -> dict:
    source = np.random.default_rng(0).integers(0, 1 << 16, shape, dtype=np.uint16)
    target = np.empty_like(source)
    np.copyto(target, source)
    started = time.perf_counter()
    for _ in range(batches):
        np.copyto(target, source)
    seconds = time.perf_counter() - started
    return {
        "windows": batches * shape[0],
        "seconds": seconds,
        "windows_per_s": rate(batches * shape[0], seconds),
    }


def bench_mcap(store, windows) -> dict:
    started = time.perf_counter()
    kinematics = {}
    for row in windows.itertuples():
        frames = window_frames(row.start_frame)
        flow = store.flow_at(row.trial, frames)
        if row.trial not in kinematics:
            kinematics[row.trial] = store.kinematics(row.trial)
        _ = dequantise(torch.from_numpy(flow)), kinematics[row.trial][frames]
    seconds = time.perf_counter() - started
    return {"windows": len(windows), "seconds": seconds, "windows_per_s": rate(len(windows), seconds)}


def bench_npy(store, windows, folder: Path) -> dict:
    folder.mkdir()
    for index, row in enumerate(windows.itertuples()):
        flow = store.flow_at(row.trial, window_frames(row.start_frame))
        np.save(folder / f"{index}.npy", dequantise(torch.from_numpy(flow)).numpy())
    started = time.perf_counter()
    for index in range(len(windows)):
        torch.from_numpy(np.load(folder / f"{index}.npy"))
    seconds = time.perf_counter() - started
    return {"windows": len(windows), "seconds": seconds, "windows_per_s": rate(len(windows), seconds)}


def bench_learner(store_path: Path, run: Path, epochs: int) -> dict:
    settings = TrainSettings(
        tasks=("Suturing",),
        size=LEARNER_SIZE,
        epochs=epochs,
        batch_size=16,
        policy="sliding",
        hop=4,
        val_surgeons=(),
    )
    metrics = train(store_path, run, settings, progress=False)
    last = metrics.iloc[-1]  # the first epoch includes start-up
    return {
        "input": LEARNER_SIZE,
        "batch_size": 16,
        "embedding_dim": settings.embedding_dim,
        "epochs": epochs,
        "samples_per_s": float(last["samples_per_second"]),
        "data_wait_share": float(last["data_wait_share"]),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a smaller store and fewer passes")
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "stream.json")
    args = parser.parse_args(argv)
    seconds, n_windows, passes, epochs = (6, 24, 2, 2) if args.quick else (12, 64, 3, 3)

    with tempfile.TemporaryDirectory(prefix="surgeme-stream-") as tmp:
        work = Path(tmp)
        store_path = make_store(work, seconds)
        store = open_store(store_path)
        started = time.perf_counter()
        cache = open_cache(store, progress=False)
        cache_seconds = time.perf_counter() - started
        windows = make_windows(store, "sliding", hop=4)
        windows = windows.sample(min(n_windows, len(windows)), random_state=0).reset_index(drop=True)
        height, width = cache.frame_size
        window_bytes = 25 * 2 * height * width * 2
        results = {
            "buffer": bench_buffer(cache, windows, passes),
            "memory_copy": bench_copy((BATCH, 25, 2, height, width), passes * len(windows) // BATCH),
            "mcap": bench_mcap(store, windows),
            "npy_float32": bench_npy(store, windows, work / "npy"),
        }
        results["learner"] = bench_learner(store_path, work / "run", epochs)

    buffer_share = results["buffer"]["windows_per_s"] / results["memory_copy"]["windows_per_s"]
    wait = results["learner"]["data_wait_share"]
    print(
        f"store: 2 trials x {seconds} s at {width}x{height}; "
        f"{len(windows)} windows of {window_bytes / 2**20:.1f} MiB (uint16)"
    )
    print(f"cache build: {cache_seconds:.1f} s")
    print(f"{'reader':<14}{'windows/s':>12}{'MiB/s':>10}{'vs copy':>9}")
    for name in ("memory_copy", "buffer", "mcap", "npy_float32"):
        per_s = results[name]["windows_per_s"]
        mib = per_s * window_bytes * (2 if name == "npy_float32" else 1) / 2**20
        print(f"{name:<14}{per_s:>12.1f}{mib:>10.0f}{per_s / results['memory_copy']['windows_per_s']:>9.0%}")
    learner = results["learner"]
    print(
        f"learner at {learner['input']} (batch {learner['batch_size']}, "
        f"embedding {learner['embedding_dim']}): "
        f"{learner['samples_per_s']:.1f} samples/s, waiting for data {wait:.1%} of step time"
    )
    targets = {
        "buffer >= 40% of memory copy": (buffer_share, buffer_share >= BUFFER_TARGET),
        "learner data wait <= 5% of step time": (wait, wait <= WAIT_TARGET),
    }
    for name, (value, passed) in targets.items():
        print(f"{'PASS' if passed else 'FAIL'}  {name}: {value:.1%}")

    args.out.parent.mkdir(parents=True, exist_ok=True)
    report = {
        "quick": args.quick,
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "torch": torch.__version__},
        "store": {"size": f"{width}x{height}", "trials": 2, "seconds_per_trial": seconds},
        "window_bytes_uint16": window_bytes,
        "batch_size": BATCH,
        "cache_build_s": cache_seconds,
        "results": results,
        "targets": {name: {"value": value, "pass": passed} for name, (value, passed) in targets.items()},
    }
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
