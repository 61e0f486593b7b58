"""Online recognition: a recording played as a stream, flow computed frame by frame, a gesture every hop.

Per frame: the image is resized to the store's flow size (area interpolation) and made grayscale, and
the flow from the previous frame is computed with the store's own algorithm and parameters, all as
ingest did (``surgeme.store.flow``), then quantised as the store quantises it and centred as the
learner's batches are (``surgeme.store.quantise``). From the trial's own video (what ingest read) the
fields are therefore the stored ones. From a store ``.mcap`` file the frames are the store's re-encoded
video, which is lossy (H.264 or JPEG), so the fields recomputed from them differ slightly from the stored
fields the encoder was trained on. Only fields that some window will read are computed, each once; a
ring buffer keeps the last 49 fields (and grayscale frames, for encoders that read them). When frame
``s + 49`` arrives the window starting at ``s`` (fields s, s+2, ..., s+48) is complete: the frozen
encoder embeds it, and the causal temporal model takes one step (``surgeme.segmentation.model.Streaming``:
bounded state, no pass over the past) and emits the gesture of the window's centre frame ``s + 24``.
Each prediction therefore comes 25 frames (0.83 s at 30 fps) after the frame it labels, plus the
computing time measured as its latency: from the arrival of the window's last frame to the prediction.
"""

from __future__ import annotations

import json
import re
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from surgeme.errors import SurgemeError
from surgeme.store import N_FIELDS, STRIDE, WINDOW_FRAMES
from surgeme.store.flow import FlowFunction, flow_gray, flow_settings
from surgeme.store.format import CENTRE, flow_topic
from surgeme.store.quantise import centred
from surgeme.vocabulary import parse_trial_name

if TYPE_CHECKING:
    from surgeme.learners.precision import Compute

RING = WINDOW_FRAMES - 1
"""Flow fields a window spans (s .. s + 48), kept until the next window no longer needs them; the
grayscale frames' ring holds one more, because the frame s + 49 that completes a window arrives while
the window still needs frame s."""
LAG_FRAMES = int(WINDOW_FRAMES - 1 - CENTRE)
"""Frames between a window's centre (the frame it labels) and the arrival that completes it (s + 49)."""
VIDEO_SUFFIXES = (".avi", ".mp4", ".mov", ".mkv")
Encoder = Callable[[np.ndarray, np.ndarray | None], np.ndarray]
"""A (1, 25, cameras*2, H, W) int16 window (and its (1, 25, 1, H, W) uint8 grayscale frames, or None)
-> its (D,) embedding."""


@dataclass(frozen=True)
class Source:
    """A recording to play: its frames, rate, name and (for a store file) its flow settings."""

    path: Path
    fps: float
    trial: str
    task: str | None
    flow: dict | None
    """``algorithm``, ``params``, ``width``, ``height`` of a store file's flow; None for a video."""
    frames: Callable[[], Iterator[np.ndarray]]


def open_source(path: Path | str) -> Source:
    """A store ``.mcap`` file (its left camera) or a video file (a JIGSAWS ``.avi``)."""
    path = Path(path)
    if not path.is_file():
        raise SurgemeError(f"{path}: no such file")
    if path.suffix == ".mcap":
        from surgeme.store.mcap_reader import iter_images, read_trial_summary

        try:
            info, topics = read_trial_summary(path)
        except Exception as error:  # not an MCAP file, or one without a trial record
            raise SurgemeError(f"{path}: not a store file ({' '.join(str(error).split())})") from None
        if flow_topic("left") not in topics:
            raise SurgemeError(f"{path}: no left camera")
        return Source(
            path,
            float(info.fps),
            info.trial,
            info.task,
            flow_settings(info.flow_algorithm, info.flow_params, info.width, info.height),
            lambda: (image for _, image in iter_images(path, "left")),
        )
    if path.suffix.lower() in VIDEO_SUFFIXES:
        import cv2

        from surgeme.capture import open_capture

        capture = open_capture(path, threads=None)
        fps = float(capture.get(cv2.CAP_PROP_FPS))
        opened = capture.isOpened()
        capture.release()
        if not opened or not fps > 0:
            raise SurgemeError(f"{path}: unreadable video (cannot be opened, or no frame rate)")
        trial = re.sub(r"_capture[12]$", "", path.stem)
        try:
            task = parse_trial_name(trial)[0]
        except ValueError:
            task = None
        return Source(path, fps, trial, task, None, lambda: _video_frames(path))
    raise SurgemeError(f"{path}: not a store file (.mcap) or a video ({', '.join(VIDEO_SUFFIXES)})")


def _video_frames(path: Path) -> Iterator[np.ndarray]:
    from surgeme.capture import open_capture

    capture = open_capture(path)
    try:
        while True:
            ok, image = capture.read()
            if not ok:
                return
            yield image
    finally:
        capture.release()


@dataclass(frozen=True)
class Prediction:
    frame: int
    """The frame labelled: the window's centre."""
    arrived: int
    """The frame whose arrival completed the window."""
    gesture: str
    probability: float
    probabilities: np.ndarray
    latency_s: float

    def json(self, fps: float) -> str:
        return json.dumps(
            {
                "t": round(self.frame / fps, 4),
                "frame": self.frame,
                "gesture": self.gesture,
                "p": round(self.probability, 4),
                "arrived": self.arrived,
                "latency_ms": round(1000 * self.latency_s, 2),
            }
        )


class Recogniser:
    """Feed frames in order with ``push``; every hop a window completes and a ``Prediction`` comes out.

    ``size`` is the flow's (width, height); ``encoder`` embeds a window (given its grayscale frames too
    when ``images``); ``step`` maps a (D,) embedding to class probabilities.
    """

    def __init__(
        self,
        flow: FlowFunction,
        size: tuple[int, int],
        hop: int,
        encoder: Encoder,
        step: Callable[[np.ndarray], np.ndarray],
        classes: list[str],
        images: bool = False,
    ) -> None:
        self.flow, self.size, self.hop = flow, size, hop
        self.encoder, self.step, self.classes = encoder, step, classes
        width, height = size
        self.fields = np.zeros((RING, 2, height, width), np.int16)
        self.grays = np.zeros((RING + 1, height, width), np.uint8) if images else None
        self.previous: np.ndarray | None = None
        self.frame = -1
        self.next_start = 0

    def needed(self, field: int) -> bool:
        """Whether some window reads flow field ``field`` (with an even hop, odd fields are never read)."""
        first = max(0, -(-(field - (WINDOW_FRAMES - 2)) // self.hop))
        return any((field - k * self.hop) % STRIDE == 0 for k in range(first, field // self.hop + 1))

    def push(self, image: np.ndarray, arrival: float | None = None) -> Prediction | None:
        """The next frame (BGR, any size); ``arrival`` is when it arrived (``time.perf_counter()``)."""
        arrival = time.perf_counter() if arrival is None else arrival
        self.frame += 1
        gray = flow_gray(image, self.size)
        if self.grays is not None:
            self.grays[self.frame % (RING + 1)] = gray
        field = self.frame - 1
        if field >= 0 and self.needed(field):
            self.fields[field % RING] = centred(self.flow(self.previous, gray))
        self.previous = gray
        start = self.next_start
        if field != start + WINDOW_FRAMES - 2:
            return None
        self.next_start += self.hop
        frames = start + np.arange(N_FIELDS) * STRIDE
        images = None if self.grays is None else self.grays[frames % (RING + 1)][None, :, None]
        probabilities = self.step(self.encoder(self.fields[frames % RING][None], images))
        best = int(np.argmax(probabilities))
        return Prediction(
            frame=start + int(CENTRE),
            arrived=self.frame,
            gesture=self.classes[best],
            probability=float(probabilities[best]),
            probabilities=probabilities,
            latency_s=time.perf_counter() - arrival,
        )


def play(source: Source, recogniser: Recogniser, realtime: bool) -> Iterator[Prediction]:
    """Feed the source's frames, at its own rate when ``realtime``, and yield the predictions.

    In real time a frame arrives at its scheduled time (start + frame / fps) even if the recogniser is
    still busy, so a recogniser that falls behind shows it in its latencies."""
    started = time.perf_counter()
    for index, image in enumerate(source.frames()):
        if realtime:
            due = started + index / source.fps
            wait = due - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            prediction = recogniser.push(image, arrival=due)
        else:
            prediction = recogniser.push(image)
        if prediction is not None:
            yield prediction


def torch_encoder(model: torch.nn.Module, size: tuple[int, int], compute: Compute) -> Encoder:
    """An ``encoder`` for ``Recogniser`` from a run's frozen model at its input ``size`` (width, height)."""
    from surgeme.learners.inputs import encoder_input

    @torch.inference_mode()
    def encode(fields: np.ndarray, images: np.ndarray | None) -> np.ndarray:
        flow = torch.from_numpy(fields).to(compute.device)
        grey = None if images is None else torch.from_numpy(images).to(compute.device)
        with compute.autocast():
            return model.embed(encoder_input(flow, size, compute, grey)).float().cpu().numpy()[0]

    return encode
