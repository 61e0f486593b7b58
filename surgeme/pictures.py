"""What every picture shares: one fixed colour per gesture and skill, the JIGSAWS order of labels, PNGs
written without pyplot's global state at one resolution, and the font size that stays readable when a
report shows a picture in an 800 px wide window.

Every gesture and every skill has one fixed colour (``LABEL_COLOURS``), in every UMAP picture and every
segmentation timeline, so that G3 is the same green wherever it appears, whichever labels a picture
happens to hold.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from surgeme.files import write_atomic
from surgeme.vocabulary import GESTURES, SKILLS, UNLABELLED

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


DPI = 110
"""Pixels per inch of every PNG."""
PAD = 0.1
"""Inches of margin around what a PNG shows."""
NARROW_PX = 768
"""The width a report shows a picture at in an 800 px wide browser window (the page less its margins)."""
SMALLEST_TEXT_PX = 11
"""The smallest font size, in screen pixels, that a picture's text may have there."""


def readable_points(width: float) -> float:
    """The font size in points of text at least ``SMALLEST_TEXT_PX`` high in the PNG of a figure ``width``
    inches wide, shown at its own size or, where it is wider than ``NARROW_PX``, shrunk to that width."""
    pixels_per_inch = min(DPI, NARROW_PX / (width + 2 * PAD))
    return SMALLEST_TEXT_PX * 72 / pixels_per_inch


def save_png(figure: Figure, path: Path) -> Path:
    """PNG through a bare ``Figure`` (Agg canvas): no pyplot state, no global backend switch."""
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=DPI, bbox_inches="tight", pad_inches=PAD)
    return write_atomic(path, buffer.getvalue())
