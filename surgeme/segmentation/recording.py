"""Predictions as an MCAP file to open in Foxglove beside the trial's store file.

Messages are logged at the store's times (``frame / fps``), so the two files play together: the layout
``surgeme/layouts/surgeme.json`` (written for a store by ``surgeme inspect --layout``) shows
``/gesture/predicted.gesture`` under ``/gesture.gesture`` in its State Transitions panel.
``/gesture/predicted`` carries ``surgeme.Gesture`` messages, the annotations' own
message (gesture, description, and the bounds of the predicted run it belongs to);
``/gesture/predicted/probabilities`` the class probabilities (``surgeme.GestureProbabilities``, one
named value per gesture, plottable as e.g. ``/gesture/predicted/probabilities.G3``).
"""

from __future__ import annotations

from pathlib import Path
from types import TracebackType

import numpy as np

import surgeme
from surgeme.segmentation.metrics import segments
from surgeme.store.format import (
    PREDICTION_METADATA,
    TOPIC_PROBABILITIES,
    Gesture,
    GestureProbabilities,
    frame_time_ns,
    predicted_topic,
)
from surgeme.store.mcap_writer import GroupedMcapWriter, stamp
from surgeme.vocabulary import GESTURES


class PredictionWriter:
    """One predictions file, written atomically; use as a context manager.

    ``gesture`` writes one prediction on ``/gesture/predicted`` (or on ``/gesture/predicted/<variant>``)
    and, when given probabilities, on ``/gesture/predicted/probabilities``.
    """

    def __init__(self, path: Path | str, fps: float, classes: list[str], metadata: dict[str, str]) -> None:
        self.fps = fps
        self.classes = list(classes)
        self._out = GroupedMcapWriter(path)
        self._channels: dict[str, int] = {}
        self._out.add_metadata(PREDICTION_METADATA, {"surgeme_version": surgeme.__version__, **metadata})

    def _channel(self, topic: str, message_class: type, metadata: dict[str, str]) -> int:
        if topic not in self._channels:
            self._channels[topic] = self._out.add_channel(topic, message_class, metadata)
        return self._channels[topic]

    def gesture(
        self,
        frame: int,
        gesture: str,
        segment: tuple[int, int],
        probabilities: np.ndarray | None = None,
        variant: str = "",
        description: str = "",
    ) -> None:
        """The prediction for ``frame``: its gesture, the predicted run's (start, end) frames (inclusive),
        the class probabilities in ``classes`` order; ``description`` names the model in the metadata."""
        time = frame_time_ns(frame, self.fps)
        topic = predicted_topic(variant)
        channel = self._channel(topic, Gesture, {"model": description, "frames": "0-based inclusive"})
        message = Gesture(
            frame=frame,
            gesture=gesture,
            description=GESTURES.get(gesture, ""),
            segment_start=segment[0],
            segment_end=segment[1],
        )
        self._out.write(channel, time, stamp(message, time))
        if probabilities is None:
            return
        channel = self._channel(
            TOPIC_PROBABILITIES,
            GestureProbabilities,
            {
                "model": description,
                "classes": ",".join(self.classes),
                "others": "0 (not a class of the model)",
            },
        )
        values = {name: float(p) for name, p in zip(self.classes, probabilities, strict=True)}
        best = int(np.argmax(probabilities))
        message = GestureProbabilities(
            frame=frame, gesture=self.classes[best], probability=float(probabilities[best]), **values
        )
        self._out.write(channel, time, stamp(message, time))

    def __enter__(self) -> PredictionWriter:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._out.__exit__(kind, value, tb)


def write_trial(
    path: Path,
    fps: float,
    classes: list[str],
    primary: tuple[str, np.ndarray, np.ndarray],
    others: dict[str, tuple[str, np.ndarray]],
    metadata: dict[str, str],
) -> None:
    """A trial's predictions: ``primary`` (description, per-frame labels, (n_frames, C) probabilities) on
    ``/gesture/predicted`` with its probabilities, each of ``others`` (variant -> description, labels) on
    ``/gesture/predicted/<variant>``."""
    with PredictionWriter(path, fps, classes, metadata) as out:
        description, labels, probabilities = primary
        for gesture, start, end in segments(labels, excluded=None):
            for frame in range(start, end):
                out.gesture(frame, gesture, (start, end - 1), probabilities[frame], description=description)
        for variant, (description, labels) in others.items():
            for gesture, start, end in segments(labels, excluded=None):
                for frame in range(start, end):
                    out.gesture(frame, gesture, (start, end - 1), variant=variant, description=description)
