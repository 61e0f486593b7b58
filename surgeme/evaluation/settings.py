"""What ``surgeme evaluate`` measures and how: protocols, targets, baselines, UMAP pictures, the classifier.

The defaults are the command's defaults.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

from surgeme.errors import SurgemeError
from surgeme.numbers import require_finite

PROTOCOLS: tuple[str, ...] = ("random", "louo", "loso")
PROTOCOL_NAMES: dict[str, str] = {
    "random": "random 75/25 splits",
    "louo": "leave one user out",
    "loso": "leave one super trial out",
}
TARGETS: tuple[str, ...] = ("gesture", "skill")
BASELINES: tuple[str, ...] = ("kinematics", "random-encoder")
UMAP_MODES: tuple[str, ...] = ("learned", "all", "none")
KINEMATICS_FEATURES: tuple[str, ...] = ("stats", "raw")


@dataclass(frozen=True)
class EvaluateSettings:
    protocols: tuple[str, ...] = PROTOCOLS
    targets: tuple[str, ...] = TARGETS
    baselines: tuple[str, ...] = BASELINES
    """``kinematics`` needs the store; ``random-encoder`` evaluates the tables of untrained encoders."""
    umap: str = "learned"
    """Which representations get UMAP pictures: the learned in-task ones, all, or none."""
    seed: int = 0
    """Seed of the random splits, XGBoost and UMAP."""
    trees: int = 100
    """Boosting rounds of each XGBoost classifier."""
    n_splits: int = 5
    """Random 75/25 splits (the paper's 5)."""
    kinematics_features: str = "stats"
    """The kinematics baseline's features per window: ``stats`` (mean, std, min, max and net change of
    each of the 76 columns over the window's 25 rows: 380 values) or ``raw`` (all 1,900 values)."""
    jobs: int = field(default_factory=lambda: os.cpu_count() or 1)
    """Processes fitting folds in parallel (each XGBoost fit single-threaded)."""
    allow_mixed_stores: bool = False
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
