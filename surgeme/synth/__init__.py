"""Synthetic JIGSAWS generator: gesture grammar -> kinematics -> rendered stereo video, on the real layout.

``generate(out, ...)`` writes the tree and returns a ``SynthReport`` naming the usable trials and those
deliberately left unannotated, empty or missing; ``surgeme synth`` is its command line.
"""

from surgeme.synth.build import QUIRK_MIN_TRIALS, SynthReport, TrialRecord, generate
from surgeme.synth.motion import Knobs

__all__ = ["QUIRK_MIN_TRIALS", "Knobs", "SynthReport", "TrialRecord", "generate"]
