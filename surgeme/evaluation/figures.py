"""Figures for the report: UMAP pictures of a representation, and the learner's loss curve.

UMAP runs with a fixed ``random_state`` (which makes it single-threaded) on at most ``max_points``
windows, drawn at random with the same seed, so that the same table gives the same picture.

Every gesture and every skill has one fixed colour (``LABEL_COLOURS``), in every UMAP picture and every
segmentation timeline, so that G3 is the same green wherever it appears, whichever labels a picture
happens to hold.
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from surgeme.errors import SurgemeError
from surgeme.files import write_atomic
from surgeme.vocabulary import GESTURES, SKILLS, UNLABELLED

MIN_UMAP_POINTS = 10

LABEL_COLOURS: dict[str, str] = {
    "G1": "#1f77b4",
    "G2": "#ff7f0e",
    "G3": "#2ca02c",
    "G4": "#d62728",
    "G5": "#9467bd",
    "G6": "#8c564b",
    "G7": "#e377c2",
    "G8": "#bcbd22",
    "G9": "#17becf",
    "G10": "#393b79",
    "G11": "#e7ba52",
    "G12": "#637939",
    "G13": "#7b4173",
    "G14": "#ff9896",
    "G15": "#c49c94",
    "N": "#e6550d",
    "I": "#3182bd",
    "E": "#31a354",
    UNLABELLED: "#d9d9d9",
}
"""Gesture, skill and unlabelled (``""``) -> colour. Tasks share gestures (Suturing and Needle_Passing use
G1-G11, Knot_Tying G1 and G11-G15), so the gestures of any one task get clearly different hues."""
OTHER_COLOUR = "#7f7f7f"
"""The colour of any label outside the JIGSAWS vocabulary."""


def label_colour(label: str) -> str:
    """The fixed colour of a gesture, a skill or the unlabelled ``""``; grey for anything else."""
    return LABEL_COLOURS.get(str(label), OTHER_COLOUR)


def label_order(values: np.ndarray | list) -> list[str]:
    """Labels in JIGSAWS order (G1..G15, then N, I, E), anything else alphabetically after them."""
    known = {name: i for i, name in enumerate((*GESTURES, *SKILLS))}
    return sorted({str(v) for v in values}, key=lambda v: (known.get(v, len(known)), v))


def save_png(figure: Figure, path: Path) -> Path:
    """PNG through a bare ``Figure`` (Agg canvas): no pyplot state, no global backend switch."""
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
    return write_atomic(path, buffer.getvalue())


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
    figure = Figure(figsize=(6.5 * len(colourings), 4.8))
    axes = figure.subplots(1, len(colourings), squeeze=False)
    for axis, (name, labels) in zip(axes[0], colourings.items(), strict=True):
        labels = np.asarray(labels, dtype=str)[chosen]
        for label in label_order(labels):
            mask = labels == label
            legend = f"{label or 'unlabelled'} ({mask.sum()})"
            axis.scatter(*points[mask].T, s=6, color=label_colour(label), label=legend)
        axis.set_title(f"coloured by {name}")
        axis.set_xticks([])
        axis.set_yticks([])
        axis.legend(fontsize=7, markerscale=2, loc="center left", bbox_to_anchor=(1, 0.5), frameon=False)
    shown = (
        f"{len(chosen)} of {len(features)} windows"
        if len(chosen) < len(features)
        else f"{len(chosen)} windows"
    )
    figure.suptitle(f"{title} ({shown})")
    return save_png(figure, Path(path))
