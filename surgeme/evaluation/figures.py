"""Figures for the report: UMAP pictures of a representation, and the learner's loss curve.

UMAP runs with a fixed ``random_state`` (which makes it single-threaded) on at most ``max_points``
windows, drawn at random with the same seed, so that the same table gives the same picture.

Labels are coloured and ordered as in every picture of surgeme (``surgeme.pictures``); a UMAP picture's
titles and legends take the font size that stays readable in a report shown 800 px wide.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from surgeme.errors import SurgemeError
from surgeme.pictures import label_colour, label_order, readable_points, save_png

MIN_UMAP_POINTS = 10
PANEL_WIDTH, PANEL_HEIGHT = 4.8, 4.0
"""Inches of one colouring's picture, its legend included."""


def umap_figure(
    features: np.ndarray,
    colourings: dict[str, np.ndarray],
    title: str,
    path: Path | str,
    max_points: int = 5000,
    n_neighbors: int = 15,
    seed: int = 0,
) -> Path:
    """One UMAP of ``features`` drawn once per colouring (e.g. gesture, skill), side by side, as a PNG."""
    import umap  # numba compiles on import: pay for it only when a picture is asked for

    if len(features) < MIN_UMAP_POINTS:
        raise SurgemeError(f"{title}: {len(features)} windows are too few for a UMAP picture")
    chosen = np.arange(len(features))
    if len(features) > max_points:
        chosen = np.sort(np.random.default_rng(seed).choice(len(features), max_points, replace=False))
    # compatibility_layout: umap-learn 0.5's pipeline, the one the paper's pictures came from; pinned so
    # that an upgrade changing the default does not silently change the figures.
    reducer = umap.UMAP(
        n_neighbors=min(n_neighbors, len(chosen) - 1), random_state=seed, compatibility_layout=True
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "n_jobs overridden by random_state", small data
        points = reducer.fit_transform(features[chosen])
    shown = (
        f"{len(chosen)} of {len(features)} windows"
        if len(chosen) < len(features)
        else f"{len(chosen)} windows"
    )
    chosen_labels = {name: np.asarray(labels)[chosen] for name, labels in colourings.items()}
    return save_png(umap_picture(points, chosen_labels, f"{title} ({shown})"), Path(path))


def umap_picture(points: np.ndarray, colourings: dict[str, np.ndarray], title: str) -> Figure:
    """The 2-D ``points`` once per colouring (labels per point), side by side, each with its legend on
    the right; every text of the picture is readable in a report shown in an 800 px wide window."""
    width = PANEL_WIDTH * len(colourings)
    size = readable_points(width)
    figure = Figure(figsize=(width, PANEL_HEIGHT), layout="constrained")
    axes = figure.subplots(1, len(colourings), squeeze=False)
    for axis, (name, labels) in zip(axes[0], colourings.items(), strict=True):
        labels = np.asarray(labels, dtype=str)
        for label in label_order(labels):
            mask = labels == label
            legend = f"{label or 'unlabelled'} ({mask.sum()})"
            axis.scatter(*points[mask].T, s=6, color=label_colour(label), label=legend)
        axis.set_title(f"coloured by {name}", fontsize=size)
        axis.set_xticks([])
        axis.set_yticks([])
        axis.legend(fontsize=size, markerscale=2, loc="center left", bbox_to_anchor=(1, 0.5), frameon=False)
    figure.suptitle(title, fontsize=size)
    return figure
