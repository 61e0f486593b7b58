"""What ``surgeme evaluate`` measures and how: protocols, targets, baselines, UMAP pictures, the classifier.

The defaults are the command's defaults.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

from surgeme.errors import SurgemeError
from surgeme.numbers import require_finite
from surgeme.vocabulary import PROTOCOLS

TARGETS: tuple[str, ...] = ("gesture", "skill")
BASELINES: tuple[str, ...] = ("kinematics", "random-encoder")
UMAP_MODES: tuple[str, ...] = ("learned", "all", "none")
KINEMATICS_FEATURES: tuple[str, ...] = ("stats", "raw")


@dataclass(frozen=True)
class EvaluateSettings:
    protocols: tuple[str, ...] = field(default=PROTOCOLS, metadata={"help": f"of {','.join(PROTOCOLS)}"})
    targets: tuple[str, ...] = field(default=TARGETS, metadata={"help": f"of {','.join(TARGETS)}"})
    baselines: tuple[str, ...] = field(
        default=BASELINES,
        metadata={
            "help": f"of {','.join(BASELINES)}, or '' for none: random-encoder evaluates the input tables "
            "whose checkpoint is 'untrained'; kinematics needs --store"
        },
    )
    """``kinematics`` needs the store; ``random-encoder`` evaluates the tables of untrained encoders."""
    umap: str = field(
        default="learned",
        metadata={"help": "which representations get UMAP pictures", "choices": UMAP_MODES},
    )
    """Which representations get UMAP pictures: the learned in-task ones, all, or none."""
    seed: int = field(default=0, metadata={"help": "seed of the splits, XGBoost and UMAP"})
    """Seed of the random splits, XGBoost and UMAP."""
    trees: int = field(default=100, metadata={"help": "boosting rounds of each classifier"})
    """Boosting rounds of each XGBoost classifier."""
    n_splits: int = field(default=5, metadata={"help": "random 75/25 splits", "flag": "--splits"})
    """Random 75/25 splits (the paper's 5)."""
    kinematics_features: str = field(
        default="stats",
        metadata={
            "help": "kinematics baseline per window: 380 summary statistics, or the 1,900 raw values",
            "choices": KINEMATICS_FEATURES,
        },
    )
    """The kinematics baseline's features per window: ``stats`` (mean, std, min, max and net change of
    each of the 76 columns over the window's 25 rows: 380 values) or ``raw`` (all 1,900 values)."""
    jobs: int = field(
        default_factory=lambda: os.cpu_count() or 1, metadata={"help": "processes fitting folds in parallel"}
    )
    """Processes fitting folds in parallel (each XGBoost fit single-threaded)."""
    allow_mixed_stores: bool = field(
        default=False,
        metadata={"help": "evaluate tables of different stores together (every row names its store)"},
    )
    """Evaluate tables from different stores together (each row then names its store)."""

    def check(self) -> None:
        require_finite(self)
        for values, allowed, what in (
            (self.protocols, PROTOCOLS, "protocol(s)"),
            (self.targets, TARGETS, "target(s)"),
            (self.baselines, BASELINES, "baseline(s)"),
            ((self.umap,), UMAP_MODES, "UMAP mode"),
        ):
            unknown = [v for v in values if v not in allowed]
            if unknown or (not values and what != "baseline(s)"):
                raise SurgemeError(
                    f"unknown {what} {', '.join(unknown) or '(none)'} (expected {', '.join(allowed)})"
                )
        if self.kinematics_features not in KINEMATICS_FEATURES:
            raise SurgemeError(f"--kinematics-features must be one of {', '.join(KINEMATICS_FEATURES)}")
        if self.jobs < 1:
            raise SurgemeError("--jobs must be at least 1")
        if self.trees < 1:
            raise SurgemeError("--trees must be at least 1")
        if self.n_splits < 1:
            raise SurgemeError("--splits must be at least 1")
