"""Window streaming, the cache's footprint and learner throughput, on small synthetic stores made here.

    .venv/bin/python bench/stream.py [--quick]

One synthetic tree of 2 Suturing trials at 320x240, ingested twice: a store at 160x120 and one at
320x240 (DIS flow). For each store, in one run on the same windows (25 flow fields of 2xHxW plus 25
kinematics rows each):
- the ceiling: a plain in-memory copy of the same bytes (``np.copyto`` of one contiguous uint16 batch);
- the replay buffer over the cache (``make_buffer``, prefetch on, reused batch slots as the learner has
  them): each field decompressed from its trial's frame pack;
- the decoded memory map (the cache of surgeme 0.3: every field uncompressed in one uint16 memmap,
  gathered with one strided copy per window), built here from the same fields;
- reading the same windows straight from the MCAP files (``Store.flow_at``, dequantised);
- the simple way: one float32 ``.npy`` per window, written just before (read from a warm page cache).
The bytes on disk of the store, the cache and the decoded memory map, and their ratio to the store.
Then a short learner run (``train``) at the store's size on the CPU at the default precision (``auto``:
bf16 where the CPU has native bf16): samples per second and the share of step time spent waiting for
the next batch, from its last epoch.
Prints the tables with the ratios, then each target with PASS/FAIL; writes ``bench/results/stream.json``;
exits 1 when a target is missed.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from common import Target, finish, table

from surgeme.learners.run_folder import SETTINGS_FILE
from surgeme.learners.settings import TrainSettings
from surgeme.learners.train import train
from surgeme.store import dequantise, make_buffer, make_windows, open_cache, open_store, window_frames
from surgeme.store.format import STRIDE, WINDOW_FRAMES
from surgeme.store.quantise import CENTRE_BIT

TASKS = ("Suturing",)
BATCH = 8
SIZES = ((160, 120), (320, 240))
LEARNER_BATCH = {(160, 120): 16, (320, 240): 8}
FOOTPRINT_TARGET = 1.5
WAIT_TARGET = 0.05

_SYNTH = """
import sys
from surgeme.synth import SynthSettings, generate
settings = SynthSettings(tasks=("Suturing",), surgeons=("B", "C"), trials=1, seconds=float(sys.argv[2]),
                         size=(320, 240), seed=0, workers=2)
generate(sys.argv[1], settings, progress=False)
"""
_INGEST = """
import sys
from surgeme.ingest.pipeline import ingest_tree
from surgeme.ingest.settings import IngestSettings
size = tuple(int(n) for n in sys.argv[3].split("x"))
settings = IngestSettings(size=size, flow="dis", workers=2)
report = ingest_tree(sys.argv[1], sys.argv[2], settings, progress=False)
sys.exit(report.exit_status)
"""


def make_stores(work: Path, seconds: float) -> dict[tuple[int, int], Path]:
    """Synthesise once and ingest at each size, in subprocesses (their workers stay out of this one)."""
    subprocess.run([sys.executable, "-c", _SYNTH, str(work / "tree"), str(seconds)], check=True)
    stores = {}
    for width, height in SIZES:
        stores[width, height] = work / f"store-{width}x{height}"
        argv = [
            sys.executable,
            "-c",
            _INGEST,
            str(work / "tree"),
            str(stores[width, height]),
            f"{width}x{height}",
        ]
        subprocess.run(argv, check=True)
    return stores


def rate(count: int, seconds: float) -> float:
    return count / seconds if seconds else float("nan")


def folder_bytes(folder: Path, pattern: str = "*") -> int:
    return sum(p.stat().st_size for p in folder.rglob(pattern) if p.is_file())


def timed(read, n_windows: int) -> dict:
    started = time.perf_counter()
    read()
    seconds = time.perf_counter() - started
    return {"windows": n_windows, "seconds": seconds, "windows_per_s": rate(n_windows, seconds)}


def bench_buffer(cache, windows, passes: int) -> dict:
    buffer = make_buffer(cache, windows, batch_size=BATCH, seed=0, reuse=True)  # as the learner reads it
    steps = buffer.sampler.steps_per_epoch
    for _ in range(steps):  # warm the page cache and the prefetch thread
        buffer.sample()
    return timed(lambda: [buffer.sample() for _ in range(passes * steps)], passes * steps * BATCH)


def decoded_memmap(store, cache, folder: Path) -> tuple[np.memmap, dict[str, int]]:
    """Every field of the cached trials uncompressed in one uint16 memmap, as surgeme 0.3 cached them."""
    trials = cache.trials["trial"].tolist()
    counts = cache.trials["n_frames"].to_numpy() - 1
    starts = dict(zip(trials, np.concatenate([[0], np.cumsum(counts)[:-1]]).tolist(), strict=True))
    width, height = cache.frame_size
    data = np.lib.format.open_memmap(
        folder / "flow.npy", "w+", np.uint16, (int(counts.sum()), 2, height, width)
    )
    for trial in trials:
        for row, field in enumerate(store.iter_flow(trial), start=starts[trial]):
            data[row] = field
    data.flush()
    return np.load(folder / "flow.npy", mmap_mode="r"), starts


def bench_memmap(data: np.memmap, starts: dict[str, int], windows, passes: int) -> dict:
    target = np.empty((BATCH, 25, *data.shape[1:]), np.uint16)
    first = np.array([starts[t] for t in windows["trial"]]) + windows["start_frame"].to_numpy()

    def read() -> None:
        for batch in range(passes * len(windows) // BATCH):
            rows = first[(np.arange(BATCH) + batch * BATCH) % len(first)]
            for i, start in enumerate(rows):
                np.bitwise_xor(data[start : start + WINDOW_FRAMES - 1 : STRIDE], CENTRE_BIT, out=target[i])

    read()  # warm the page cache
    return timed(read, passes * len(windows) // BATCH * BATCH)


def bench_copy(shape: tuple[int, ...], batches: int) -> dict:
    source = np.random.default_rng(0).integers(0, 1 << 16, shape, dtype=np.uint16)
    target = np.empty_like(source)
    np.copyto(target, source)

    def read() -> None:
        for _ in range(batches):
            np.copyto(target, source)

    return timed(read, batches * shape[0])


def bench_mcap(store, windows) -> dict:
    kinematics = {}

    def read() -> None:
        for row in windows.itertuples():
            frames = window_frames(row.start_frame)
            flow = store.flow_at(row.trial, frames)
            if row.trial not in kinematics:
                kinematics[row.trial] = store.kinematics(row.trial)
            _ = dequantise(torch.from_numpy(flow)), kinematics[row.trial][frames]

    return timed(read, len(windows))


def bench_npy(store, windows, folder: Path) -> dict:
    folder.mkdir()
    for index, row in enumerate(windows.itertuples()):
        flow = store.flow_at(row.trial, window_frames(row.start_frame))
        np.save(folder / f"{index}.npy", dequantise(torch.from_numpy(flow)).numpy())
    return timed(lambda: [np.load(folder / f"{i}.npy") for i in range(len(windows))], len(windows))


def bench_learner(store_path: Path, run: Path, size: tuple[int, int], epochs: int) -> dict:
    settings = TrainSettings(
        tasks=TASKS,
        size=size,
        epochs=epochs,
        batch_size=LEARNER_BATCH[size],
        policy="sliding",
        hop=4 if size == (160, 120) else 12,
        val_surgeons=(),
    )
    metrics = train(store_path, run, settings, progress=False)
    last = metrics.iloc[-1]  # the first epoch includes start-up
    recorded = json.loads((run / SETTINGS_FILE).read_text())
    return {
        "input": list(size),
        "batch_size": settings.batch_size,
        "embedding_dim": settings.embedding_dim,
        "epochs": epochs,
        "precision": settings.precision,
        "compute_used": recorded.get("compute_used"),
        "samples_per_s": float(last["samples_per_second"]),
        "data_wait_share": float(last["data_wait_share"]),
        "per_epoch": metrics[["epoch", "seconds", "samples_per_second", "data_wait_share"]].to_dict("list"),
    }


def bench_store(store_path: Path, work: Path, n_windows: int, passes: int, epochs: int) -> dict:
    store = open_store(store_path)
    started = time.perf_counter()
    cache = open_cache(store, TASKS, cameras=("left",), progress=False)
    cache_seconds = time.perf_counter() - started
    windows = make_windows(store, "sliding", TASKS, hop=4)
    windows = windows.sample(min(n_windows, len(windows)), random_state=0).reset_index(drop=True)
    width, height = cache.frame_size
    started = time.perf_counter()
    memmap, starts = decoded_memmap(store, cache, work)
    memmap_seconds = time.perf_counter() - started
    readers = {
        "memory_copy": bench_copy((BATCH, 25, 2, height, width), passes * len(windows) // BATCH),
        "buffer": bench_buffer(cache, windows, passes),
        "memmap": bench_memmap(memmap, starts, windows, passes),
        "mcap": bench_mcap(store, windows),
        "npy_float32": bench_npy(store, windows, work / "npy"),
    }
    return {
        "size": [width, height],
        "windows": len(windows),
        "window_bytes_uint16": 25 * 2 * height * width * 2,
        "bytes": {
            "store": folder_bytes(store_path, "*.mcap"),
            "cache": cache.nbytes,
            "memmap": memmap.nbytes,
        },
        "build_s": {"cache": cache_seconds, "memmap": memmap_seconds},
        "readers": readers,
        "learner": bench_learner(store_path, work / "run", (width, height), epochs),
    }


NAMES = {
    "memory_copy": "memory copy (ceiling)",
    "buffer": "replay buffer (frame packs)",
    "memmap": "decoded memmap (0.3 cache)",
    "mcap": "straight from MCAP",
    "npy_float32": "simple: float32 .npy per window",
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a smaller store and fewer passes")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    seconds, n_windows, passes, epochs = (6, 24, 2, 2) if args.quick else (12, 64, 3, 3)

    with tempfile.TemporaryDirectory(prefix="surgeme-bench-stream-") as tmp:
        work = Path(tmp)
        stores = make_stores(work, seconds)
        results = {}
        for size, path in stores.items():
            folder = work / f"bench-{size[0]}x{size[1]}"
            folder.mkdir()
            results[f"{size[0]}x{size[1]}"] = bench_store(path, folder, n_windows, passes, epochs)

    readers, footprint, learners, targets = [], [], [], []
    for name, result in results.items():
        ceiling = result["readers"]["memory_copy"]["windows_per_s"]
        memmap = result["readers"]["memmap"]["windows_per_s"]
        for key, label in NAMES.items():
            per_s = result["readers"][key]["windows_per_s"]
            read_bytes = result["window_bytes_uint16"] * (2 if key == "npy_float32" else 1)
            readers.append([name, label, per_s, per_s * read_bytes / 2**30, per_s / ceiling, per_s / memmap])
        sizes = result["bytes"]
        for key, label in (
            ("store", "store (.mcap)"),
            ("cache", "cache (frame packs)"),
            ("memmap", "decoded memmap"),
        ):
            footprint.append([name, label, sizes[key] / 2**20, sizes[key] / sizes["store"]])
        learner = result["learner"]
        compute = learner["compute_used"] or {}
        buffer_rate = result["readers"]["buffer"]["windows_per_s"]
        learners.append(
            [
                name,
                learner["batch_size"],
                f"{learner['precision']} -> {compute.get('precision')}",
                learner["samples_per_s"],
                buffer_rate / learner["samples_per_s"],
                f"{learner['data_wait_share']:.1%}",
            ]
        )
        targets += [
            Target(
                f"{name}: cache / store bytes", sizes["cache"] / sizes["store"], FOOTPRINT_TARGET, False, "x"
            ),
            Target(
                f"{name}: learner data wait",
                100 * learner["data_wait_share"],
                100 * WAIT_TARGET,
                at_least=False,
                unit="% of step time",
            ),
        ]
    text = "\n\n".join(
        [
            f"stores: 2 synthetic Suturing trials of about {seconds} s, DIS flow; "
            f"{n_windows} windows a store",
            table(["store", "reader", "windows/s", "GiB/s", "x memory copy", "x decoded memmap"], readers),
            table(["store", "bytes on disk", "MiB", "x store"], footprint),
            table(
                [
                    "store = learner input",
                    "batch",
                    "precision",
                    "samples/s",
                    "buffer windows/s / samples/s",
                    "data wait share",
                ],
                learners,
            ),
        ]
    )
    data = {"quick": args.quick, "torch": torch.__version__, "batch_size": BATCH, "results": results}
    return finish("stream", text, targets, data, started)


if __name__ == "__main__":
    sys.exit(main())
