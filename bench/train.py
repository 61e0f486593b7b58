"""Learner speed on this CPU: fp32 against bf16, channels-last and torch.compile, and equal quality.

    .venv/bin/python bench/train.py [--quick] [--skip-quality]

Measures, in one run:
1. A full training step (forward, backward, fused Adam) and an embedding pass of the paper's
   encoder-decoder, in samples/s, at the paper's 320x240 and the demo's 80x60, for fp32, bf16 autocast,
   channels-last, torch.compile (each alone) and the product's fast path (bf16 + channels-last), with
   the ratio to fp32 and the achieved GFLOP/s against the machine's fp32 and bf16 matrix peaks (FLOPs
   counted layer by layer).
2. Whole ``surgeme train`` epochs (data wait included) and ``surgeme embed`` at 160x120 and 320x240, each
   on a synthetic store of that flow resolution (the learner at the store's size, as ``train``'s
   default has it), fp32 against the default (``--precision auto``).
3. Equal quality: a Suturing encoder trained with train's defaults in fp32 and with the default precision;
   both held-out-surgeon validation losses and the gesture accuracy of both embeddings (XGBoost, random
   splits).
Targets where the CPU has native bf16 (AVX-512 BF16 or AMX): epochs at 160x120 and 320x240 >= 2x fp32;
embedding >= 2.5x; the 320x240 step >= 10% of the bf16 matrix peak; the fast setting within 2% of fp32's
validation loss and 2 points of its accuracy. Where it has none, the default is fp32 (emulated bf16 would
be slower: 0.06x fp32 on an AMD EPYC with AVX2), so the targets are that the default runs as fast as fp32
(epochs and embedding >= 0.8x: both compute the same, and such timings differed by up to 13%) and
that the fp32 320x240 step reaches 25% of the fp32 peak; the equal-quality runs are left out.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import multiprocessing
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import torch
import torch.nn.functional as F
from common import Target, finish, machine, table

from surgeme.evaluation.run import evaluate_subject, subjects_of
from surgeme.ingest.pipeline import ingest_tree
from surgeme.ingest.settings import IngestSettings
from surgeme.learners.embed import embed
from surgeme.learners.heap import retained_heap
from surgeme.learners.inputs import encoder_input
from surgeme.learners.model import FlowToKinematics
from surgeme.learners.precision import Compute, native_bf16
from surgeme.learners.settings import EmbedSettings, TrainSettings
from surgeme.learners.train import make_optimiser, train
from surgeme.store import read_embeddings
from surgeme.synth import SynthSettings, generate

VARIANTS: dict[str, dict] = {
    "fp32": {"dtype": torch.float32, "channels_last": False, "compile": False},
    "bf16": {"dtype": torch.bfloat16, "channels_last": False, "compile": False},
    "channels-last": {"dtype": torch.float32, "channels_last": True, "compile": False},
    "compile": {"dtype": torch.float32, "channels_last": False, "compile": True},
    "bf16 + channels-last, malloc's defaults": {
        "dtype": torch.bfloat16,
        "channels_last": True,
        "compile": False,
        "malloc_defaults": True,
    },
    "bf16 + channels-last": {"dtype": torch.bfloat16, "channels_last": True, "compile": False},
}
"""Every variant runs inside ``retained_heap()``, as ``surgeme train`` and ``embed`` do, except the one
that measures glibc malloc's defaults (a fresh mmap for every large block, page faults every step). That
one runs in a fresh process: in a process where ``torch.compile`` had run, malloc's defaults ran as fast
as the retained heap (40.4 against 39.3 samples/s at 320x240, batch 32), which would hide the difference."""
FAST = "bf16 + channels-last"
NATIVE_BF16 = native_bf16(torch.device("cpu"))
"""Whether ``--precision auto`` means bf16 on this CPU: which targets apply."""
STEP_TARGET = (FAST, "bf16 matrix", 0.10) if NATIVE_BF16 else ("fp32", "fp32", 0.25)
"""The variant of the default's way on this CPU, the peak its 320x240 step is held to, and the share."""
CASES = [((240, 320), 8), ((240, 320), 32), ((60, 80), 32)]
"""(height, width), batch: the paper's 320x240 input at batch 8 and 32, and the demo's 80x60 input."""
EMBEDDING = 512


def count_macs(model: FlowToKinematics, shape: tuple[int, ...]) -> list[tuple[str, int]]:
    """Multiply-accumulates of each convolution and linear layer for one sample."""
    counts: list[tuple[str, int]] = []

    def hook(module, inputs, output):
        if isinstance(module, torch.nn.Conv2d):
            per_output = module.in_channels * module.kernel_size[0] * module.kernel_size[1]
            counts.append(
                (f"conv {module.in_channels}->{module.out_channels}", output[0].numel() * per_output)
            )
        else:
            counts.append(
                (
                    f"linear {module.in_features}->{module.out_features}",
                    module.in_features * module.out_features,
                )
            )

    handles = [
        m.register_forward_hook(hook)
        for m in model.modules()
        if isinstance(m, torch.nn.Conv2d | torch.nn.Linear)
    ]
    with torch.no_grad():
        model(torch.zeros(1, *shape[1:]))
    for handle in handles:
        handle.remove()
    return counts


def step_flops(macs: list[tuple[str, int]]) -> tuple[float, float]:
    """(training step, embedding) FLOPs per sample: forward 2 per MAC; backward 2 per MAC for the weight
    gradients of every layer and 2 per MAC for the input gradients of every layer but the first (the
    flow needs no gradient); embedding is the encoder's forward (all layers but the decoder's two)."""
    forward = 2 * sum(n for _, n in macs)
    backward = 2 * sum(n for _, n in macs) + 2 * sum(n for _, n in macs[1:])
    return forward + backward, 2 * sum(n for _, n in macs[:-2])


def peaks(info: dict) -> dict[str, float]:
    """Machine peaks in GFLOP/s: fp32 (AVX-512: 2 FMA units x 16 lanes x 2), bf16 matrix (AMX: 1024
    FLOP/cycle/core; else AVX-512 BF16's 128)."""
    ghz = (info["mhz"] or 2000) / 1000
    cores = info["cores"] or 1
    fp32 = cores * ghz * (64 if info["avx512f"] else 32)
    bf16 = cores * ghz * (1024 if info["amx_bf16"] else 128 if info["avx512_bf16"] else 64)
    return {"fp32": fp32, "bf16": bf16}


def measure(size: tuple[int, int], batch: int, variant: dict, seconds: float) -> dict[str, float]:
    """Median samples/s of training steps and of embedding batches, after warm-up (and compilation)."""
    torch.manual_seed(0)
    compute = Compute(torch.device("cpu"), variant["dtype"], variant["channels_last"])
    model = FlowToKinematics(1, size, EMBEDDING, 76)
    if compute.channels_last:
        model = model.to(memory_format=torch.channels_last)
    settings = TrainSettings(lr=1e-4)
    optimiser = make_optimiser(model, settings)
    flow = torch.randint(-256, 256, (batch, 25, 2, *size), dtype=torch.int16)  # a batch's centred flow
    target = torch.randn(batch, 25, 76)
    forward = torch.compile(model) if variant["compile"] else model
    encode = torch.compile(model.encoder) if variant["compile"] else model.encoder

    def step() -> None:
        x = encoder_input(flow, (size[1], size[0]), compute)
        with compute.autocast():
            prediction = forward(x)
        loss = F.mse_loss(prediction.float(), target)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()

    def embed_batch() -> None:
        with torch.inference_mode(), compute.autocast():
            encode(encoder_input(flow, (size[1], size[0]), compute)).float()

    out = {}
    heap = contextlib.nullcontext() if variant.get("malloc_defaults") else retained_heap()
    with heap:
        for name, action in (("train", step), ("embed", embed_batch)):
            out |= _rates(name, action, batch, seconds)
    return out


def _rates(name: str, action, batch: int, seconds: float) -> dict[str, float]:
    """Two warm-up calls (timed), then the median samples/s of three runs of ``seconds`` each."""
    started = time.perf_counter()
    action()
    action()
    out = {f"{name}_warmup_s": time.perf_counter() - started}
    rates = []
    for _ in range(3):
        n, started = 0, time.perf_counter()
        while n == 0 or time.perf_counter() - started < seconds:
            action()
            n += 1
        rates.append(n * batch / (time.perf_counter() - started))
    out[name] = statistics.median(rates)
    return out


def steps_table(quick: bool, info: dict) -> tuple[str, list[dict], list[Target]]:
    peak = peaks(info)
    checked, peak_label, bound = STEP_TARGET
    rows, records, targets = [], [], []
    for size, batch in CASES[-1:] if quick else CASES:
        model = FlowToKinematics(1, size, EMBEDDING, 76)
        macs = count_macs(model, (1, 50, *size))
        train_flop, embed_flop = step_flops(macs)
        base = None
        for name, variant in VARIANTS.items():
            if quick and variant["compile"]:
                continue
            seconds = 2 if quick else 6
            if variant.get("malloc_defaults"):
                spawn = multiprocessing.get_context("spawn")
                with ProcessPoolExecutor(1, spawn, torch.set_flush_denormal, (True,)) as fresh:
                    measured = fresh.submit(measure, size, batch, variant, seconds).result()
            else:
                measured = measure(size, batch, variant, seconds)
            base = base or measured
            train_gflops = measured["train"] * train_flop / 1e9
            peak_name = "bf16" if variant["dtype"] == torch.bfloat16 else "fp32"
            share_of_peak = train_gflops / peak[peak_name]
            records.append(
                {
                    "input": f"{size[1]}x{size[0]}",
                    "batch": batch,
                    "variant": name,
                    **measured,
                    "train_gflops": train_gflops,
                    "embed_gflops": measured["embed"] * embed_flop / 1e9,
                    "train_share_of_peak": share_of_peak,
                    "peak": peak_name,
                }
            )
            rows.append(
                [
                    f"{size[1]}x{size[0]}",
                    batch,
                    name,
                    measured["train"],
                    measured["train"] / base["train"],
                    measured["embed"],
                    measured["embed"] / base["embed"],
                    train_gflops,
                    f"{share_of_peak:.1%} of {peak_name}",
                    measured["train_warmup_s"],
                ]
            )
            if size == (240, 320) and name == checked and batch == max(b for s, b in CASES if s == size):
                targets.append(Target(f"320x240 step, share of the {peak_label} peak", share_of_peak, bound))
        print(
            f"{size[1]}x{size[0]}: {sum(n for _, n in macs) / 1e9:.2f} GMAC forward per sample; "
            + ", ".join(f"{name} {n / 1e6:.0f}M" for name, n in macs)
        )
    header = [
        "input",
        "batch",
        "variant",
        "train samples/s",
        "vs fp32",
        "embed windows/s",
        "vs fp32",
        "train GFLOP/s",
        "of peak",
        "warm-up s",
    ]
    text = table(header, rows)
    text += (
        f"\n\nPeaks on this machine: fp32 {peak['fp32']:.0f} GFLOP/s, bf16 matrix {peak['bf16']:.0f} GFLOP/s."
    )
    return text, records, targets


def make_store(
    work: Path,
    size: tuple[int, int],
    surgeons: tuple[str, ...],
    trials: int,
    seconds: float,
    flow: str,
    video: tuple[int, int],
    name: str = "store",
) -> Path:
    root, store = work / "jigsaws", work / name
    settings = SynthSettings(
        tasks=("Suturing",), surgeons=surgeons, trials=trials, seconds=seconds, size=video, seed=0, workers=2
    )
    generate(root, settings, progress=False)
    report = ingest_tree(root, store, IngestSettings(size=size, flow=flow, workers=2), progress=False)
    assert report.exit_status == 0, report.failed
    return store


def _embed_rate(run: Path, store: Path, out: Path) -> float:
    """Windows/s of one ``surgeme embed`` pass over the store's sliding windows (every 5 frames)."""
    started = time.perf_counter()
    rows = embed(run, store, out, EmbedSettings(policy="sliding", hop=5), progress=False)
    return len(rows) / (time.perf_counter() - started)


def epochs_table(work: Path, quick: bool) -> tuple[str, list[dict], list[Target]]:
    """``surgeme train`` epochs and ``surgeme embed`` through the library, fp32 against the defaults.

    Two epochs, the second one timed: the first pays for one-off set-up (oneDNN builds its kernels for
    each new batch shape on first use), which a real run of many epochs pays once. Embedding takes the
    faster of two passes: one pass of a few hundred windows moved by a quarter between runs."""
    rows, records, targets = [], [], []
    for size in ((160, 120), (320, 240)):
        seconds = 8 if quick else 20
        store = make_store(
            work, size, ("B", "C", "D"), 1, seconds, "dis", (320, 240), name=f"store-{size[0]}x{size[1]}"
        )
        rates = {}
        for label, precision in (("fp32", "fp32"), ("default", "auto")):
            settings = TrainSettings(
                size=size,
                epochs=2,
                batch_size=32,
                lr=1e-4,
                policy="sliding",
                hop=5,
                embedding_dim=EMBEDDING,
                val_surgeons=(),
                precision=precision,
            )
            run = work / f"run-{size[0]}-{label}"
            metrics = train(store, run, settings, progress=False)
            embed_rate = max(
                _embed_rate(run, store, work / f"e-{size[0]}-{label}-{n}.parquet") for n in range(2)
            )
            rates[label] = (
                float(metrics.iloc[-1]["samples_per_second"]),
                embed_rate,
                float(metrics.iloc[-1]["data_wait_share"]),
            )
        epoch_ratio = rates["default"][0] / rates["fp32"][0]
        embed_ratio = rates["default"][1] / rates["fp32"][1]
        name = f"{size[0]}x{size[1]}"
        for label, (epoch, embedded, wait) in rates.items():
            rows.append([name, label, epoch, embedded, f"{wait:.1%}"])
            records.append(
                {
                    "input": name,
                    "setting": label,
                    "epoch_samples_per_s": epoch,
                    "embed_windows_per_s": embedded,
                    "data_wait_share": wait,
                }
            )
        rows.append([name, "default / fp32", epoch_ratio, embed_ratio, ""])
        epoch_bound, embed_bound = (2.0, 2.5) if NATIVE_BF16 else (0.8, 0.8)
        targets += [
            Target(f"surgeme train epoch at {name}, default vs fp32", epoch_ratio, epoch_bound, unit="x"),
            Target(f"surgeme embed at {name}, default vs fp32", embed_ratio, embed_bound, unit="x"),
        ]
    header = [
        "input",
        "setting",
        "train epoch samples/s (data wait included)",
        "embed windows/s",
        "data wait",
    ]
    return table(header, rows), records, targets


QUALITY_SET = (3, 25.0)
"""The quality check's Suturing set: the demo's surgeons and sizes, 3 trials each of 25 s (an expert's)."""
QUALITY_WINDOWS = EmbedSettings(policy="sliding", hop=10)
"""The quality check's windows. On the 127 segment windows of the quality set's Suturing, the random-split
accuracies of fp32 and bf16 encoders differed by 7 points in each of two seeds (and two fp32 seeds by 5),
more than a 2-point target can resolve; on sliding windows every 10 frames (1,722) the same encoders
differed by 0.5 and 2.4 points."""


def quality_table(work: Path, quick: bool) -> tuple[str, list[dict], list[Target]]:
    """A Suturing encoder (train's defaults on the quality set's store) in fp32 and with the default
    precision: validation loss and gesture accuracy."""
    from surgeme.arguments import parse_size
    from surgeme.demo import DEFAULTS

    surgeons = ("B", "C", "D", "E") if quick else tuple(DEFAULTS["surgeons"].split(","))
    trials, seconds = (1, 10) if quick else QUALITY_SET
    store = make_store(
        work / "quality",
        parse_size(DEFAULTS["store_size"]),
        surgeons,
        trials,
        seconds,
        "farneback",
        parse_size(DEFAULTS["video_size"]),
    )
    rows, records, results = [], [], {}
    for label, precision in (("fp32", "fp32"), ("default", "auto")):
        epochs = 1 if quick else TrainSettings().epochs
        settings = dataclasses.replace(
            TrainSettings(), tasks=("Suturing",), epochs=epochs, precision=precision
        )
        run = work / f"quality-{label}"
        started = time.perf_counter()
        metrics = train(store, run, settings, progress=False)
        seconds_taken = time.perf_counter() - started
        table_path = work / f"quality-{label}.parquet"
        embed(run, store, table_path, QUALITY_WINDOWS, progress=False)
        frame, features, _ = read_embeddings(table_path)
        (subject,) = subjects_of(str(table_path), frame, features)
        accuracy, louo = (
            evaluate_subject(
                subject, "gesture", protocol, {"n_estimators": DEFAULTS["trees"], "random_state": 0}
            )["metrics"]["accuracy"]["mean"]
            for protocol in ("random", "louo")
        )
        last = metrics.iloc[-1]
        results[label] = (float(last["val_loss"]), float(last["trivial_val_loss"]), accuracy)
        rows.append(
            [
                label,
                float(last["val_loss"]),
                float(last["trivial_val_loss"]),
                accuracy,
                louo,
                len(frame),
                seconds_taken,
            ]
        )
        records.append(
            {
                "setting": label,
                "val_loss": float(last["val_loss"]),
                "trivial_val_loss": float(last["trivial_val_loss"]),
                "gesture_accuracy_random": accuracy,
                "gesture_accuracy_louo": louo,
                "windows": len(frame),
                "train_seconds": seconds_taken,
            }
        )
    (loss32, _, acc32), (loss, _, acc) = results["fp32"], results["default"]
    targets = [
        Target(
            "validation loss, default vs fp32 (relative difference)",
            abs(loss - loss32) / loss32,
            0.02,
            at_least=False,
        ),
        Target("gesture accuracy, default minus fp32 (points)", (acc32 - acc) * 100, 2.0, at_least=False),
    ]
    header = [
        "setting",
        "validation loss",
        "trivial",
        "gesture accuracy (random splits)",
        "gesture accuracy (LOUO)",
        "windows",
        "train s",
    ]
    return table(header, rows), records, targets


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick", action="store_true", help="the demo input only, shorter timings, tiny sets"
    )
    parser.add_argument(
        "--skip-quality", action="store_true", help="leave out the equal-quality training runs"
    )
    args = parser.parse_args()
    started = time.perf_counter()
    torch.set_flush_denormal(True)
    info = machine()
    print(
        f"{info['cpu']}, {info['cores']} cores at {info['mhz']} MHz, AVX-512 BF16 {info['avx512_bf16']}, "
        f"AMX {info['amx_bf16']}; torch {torch.__version__}, {torch.get_num_threads()} threads"
    )
    text, steps, targets = steps_table(args.quick, info)
    data = {"steps": steps, "quick": args.quick}
    with tempfile.TemporaryDirectory(prefix="surgeme-bench-train-") as tmp:
        work = Path(tmp)
        epochs_text, epochs, epoch_targets = epochs_table(work, args.quick)
        text += "\n\n" + epochs_text
        targets += epoch_targets
        data["epochs"] = epochs
        if not NATIVE_BF16:
            text += "\n\nNo native bf16 on this CPU: the default computes in fp32; no equal-quality runs."
        elif not args.skip_quality:
            quality_text, quality, quality_targets = quality_table(work, args.quick)
            text += "\n\n" + quality_text
            targets += quality_targets
            data["quality"] = quality
    return finish("train", text, targets, data, started)


if __name__ == "__main__":
    raise SystemExit(main())
