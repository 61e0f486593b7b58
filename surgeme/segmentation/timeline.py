"""A trial's timeline: the annotated gestures above each model's prediction, in the report's fixed colours
(``surgeme.pictures.LABEL_COLOURS``: a gesture has the colour it has in every UMAP picture)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from surgeme.pictures import label_colour, label_order, save_png
from surgeme.segmentation.metrics import segments


def timeline_figure(
    truth: np.ndarray, predictions: dict[str, np.ndarray], fps: float, title: str, path: Path | str
) -> Path:
    """One bar per row (``annotated``, then each prediction by name), coloured by gesture, time in seconds;
    frames outside every annotated segment are light grey in the annotated row."""
    rows = {"annotated": np.asarray(truth, dtype=object), **predictions}
    figure = Figure(figsize=(11, 0.9 + 0.42 * len(rows)))
    axis = figure.subplots()
    for y, labels in enumerate(reversed(rows.values())):
        runs = segments(labels, excluded=None)
        axis.broken_barh(
            [(start / fps, (end - start) / fps) for _, start, end in runs],
            (y - 0.4, 0.8),
            facecolors=[label_colour(label) for label, _, _ in runs],
            linewidth=0,
        )
    axis.set_yticks(range(len(rows)), list(reversed(rows)))
    axis.set_xlim(0, len(truth) / fps)
    axis.set_xlabel("time (s)")
    axis.set_title(title, fontsize=10)
    shown = label_order(np.concatenate([np.asarray(v, dtype=object) for v in rows.values()]))
    handles = [Patch(color=label_colour(label), label=label or "unlabelled") for label in shown]
    axis.legend(handles=handles, fontsize=7, loc="center left", bbox_to_anchor=(1, 0.5), frameon=False)
    for side in ("top", "right", "left"):
        axis.spines[side].set_visible(False)
    return save_png(figure, Path(path))
