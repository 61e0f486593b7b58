"""What ``surgeme synth`` writes: the tree's size and seed, its quirks, how hard gestures are to tell apart.

The defaults are the command's defaults: the release's 3 tasks, 8 surgeons and up to 5 trials each, at
the release's 640x480.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from surgeme.errors import SurgemeError
from surgeme.numbers import require_finite
from surgeme.vocabulary import SURGEONS, TASKS

QUIRK_MIN_TRIALS = 10
"""Quirks switch on by themselves when a task has at least this many trials."""
QUIRKS: dict[str, bool | None] = {"auto": None, "on": True, "off": False}
"""``--quirks``: each word's ``SynthSettings.quirks``."""


@dataclass(frozen=True)
class Knobs:
    """How hard the gestures are to tell apart; every field multiplies a default (1 = calibrated)."""

    style: float = field(default=1.0, metadata={"help": "scale of per-surgeon differences (1: calibrated)"})
    """Per-surgeon differences: workspace rotation and offset, amplitude and speed spread."""
    technique: float = field(
        default=0.0,
        metadata={
            "help": "scale of each surgeon's own way of doing every gesture (1: 12 mm and 0.7 rad; off by "
            "default)"
        },
    )
    """Per-surgeon way of doing each gesture: a fixed deviation of its waypoints (12 mm) and wrist turns
    (0.7 rad), the same in all the surgeon's trials. Off by default until it is calibrated against the
    release through the whole proxy (docs/recipes.md has what it does to the raw kinematics)."""
    jitter: float = field(default=1.0, metadata={"help": "scale of per-gesture noise (1: calibrated)"})
    """Per-gesture-instance waypoint noise (2 mm), wrist-turn noise (0.2 rad), jaw angle and timing
    noise (0.2 rad, 8%) and slow drift (0.6 mm)."""
    tremor: float = 1.0
    """High-frequency tip noise (novice 0.05 mm, intermediate 0.02, expert 0.012) and wrist noise."""
    hesitation: float = 1.0
    """Pause rate of the progress within gestures (novices pause most)."""
    adjust: float = 1.0
    """Size of the small corrective sub-movements off each gesture's path (7 mm working hand, 4.5 mm
    holding hand, about one per second): more blurs the gestures, and also speeds the tips up."""
    props: float = 1.0
    """Size of what the instruments handle: the needle, the suture, the pad's dent under the needle
    (``surgeme.synth.scene``); 0 draws the instruments alone."""
    nuisance: float = 1.0
    """The camera's shake, the light's flicker and the sensor's noise; 0 for a perfectly still camera."""
    placement: float = field(
        default=0.0,
        metadata={
            "help": "scale of where the endoscope was set up for each surgeon (1: 15 degrees, 10%% nearer "
            "or farther, 1 cm; off by default, so every trial is filmed from the nominal camera)"
        },
    )
    """Where the endoscope was set up for each surgeon (``surgeme.synth.placement``): at 1 the rig is
    turned 15 degrees about the vertical, tilted and rolled 5, 10% nearer or farther and 1 cm aside
    (standard deviations), and a fifth of that again per trial. Off by default: at 1 release-sized
    Knot_Tying scores like the release, but the 16-trial Suturing set of bench/recipe.py no longer
    learns to 8% below trivial in 4 epochs (docs/recipes.md)."""


@dataclass(frozen=True)
class SynthSettings:
    tasks: tuple[str, ...] = field(default=TASKS, metadata={"help": "comma-separated tasks"})
    surgeons: tuple[str, ...] = field(default=SURGEONS, metadata={"help": "comma-separated surgeons"})
    trials: int = field(default=5, metadata={"help": "trials per surgeon, numbered 001.."})
    """Trials per surgeon, numbered 001.."""
    seconds: float = field(
        default=60.0,
        metadata={
            "help": "an expert's Suturing trial length in seconds; other tasks and skills scale as on the "
            "release (an expert's Knot_Tying trial is half as long; no trial is shorter than about 10 s)"
        },
    )
    """Target length in seconds of an expert's Suturing trial. Every other trial is as much longer or
    shorter as the release's medians are (docs/jigsaws.md, "By skill"): an expert's Knot_Tying trial half
    as long, a Needle_Passing trial 1.23 times; novices 1.35, 1.62 and 1.05 times an expert of the same
    task (Suturing, Knot_Tying, Needle_Passing), intermediates 0.95, 0.89 and 0.76 times. Each surgeon's
    own pace moves them by about 8%. Gesture loops are added until the target is reached, so a trial
    usually runs a little over it. When even the shortest grammatical trial is too long (a Suturing trial
    below about 15 s, a Knot_Tying trial below about 30 s), its segments shrink, to no less than 50 frames
    each, so no trial lasts less than about 10 s. The release's experts take about 90 s at Suturing."""
    size: tuple[int, int] = field(default=(640, 480), metadata={"help": "video WIDTHxHEIGHT"})
    """Video (width, height); about one trial in ten gets half of it, as in the release."""
    seed: int = field(default=0, metadata={"help": "the seed of everything drawn"})
    quirks: bool | None = field(
        default=None,
        metadata={
            "help": "missing, unannotated, empty, half-size and short-video trials; auto: on when a task "
            f"has at least {QUIRK_MIN_TRIALS} trials",
            "choices": QUIRKS,
        },
    )
    """Missing, unannotated, empty, half-size and short-video trials; None: on when a task has at least
    ``QUIRK_MIN_TRIALS`` trials, so that small test sets are entirely usable."""
    knobs: Knobs = field(default_factory=Knobs)
    workers: int = field(default=1, metadata={"help": "parallel processes"})
    """Parallel processes."""

    def check(self) -> None:
        require_finite(self)
        for task in self.tasks:
            if task not in TASKS:
                raise SurgemeError(f"unknown task {task!r} (expected some of {','.join(TASKS)})")
        for surgeon in self.surgeons:
            if surgeon not in SURGEONS:
                raise SurgemeError(f"unknown surgeon {surgeon!r} (expected some of {','.join(SURGEONS)})")
        if not self.tasks or not self.surgeons:
            raise SurgemeError("need at least one task and one surgeon")
        if not 1 <= self.trials <= 999:
            raise SurgemeError(f"--trials must be 1..999, got {self.trials}")
        if not self.seconds > 0:
            raise SurgemeError(f"--seconds must be positive, got {self.seconds}")
        width, height = self.size
        if width < 32 or height < 24 or width % 4 or height % 4:
            raise SurgemeError(
                f"--size must be at least 32x24 with sides divisible by 4, got {width}x{height}"
            )
        if self.workers < 1:
            raise SurgemeError(f"--workers must be at least 1, got {self.workers}")
        if min(vars(self.knobs).values()) < 0:
            raise SurgemeError("the knobs (--style, --jitter, --technique, ...) must not be negative")
