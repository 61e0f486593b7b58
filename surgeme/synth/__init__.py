"""Synthetic JIGSAWS generator: gesture grammar -> kinematics -> rendered stereo video, on the real layout.

``generate(out, SynthSettings(...))`` writes the tree and returns a ``SynthReport`` naming the usable
trials and those deliberately left unannotated, empty or missing; ``surgeme synth`` is its command line.
The names load lazily, so that ``surgeme --help`` (which reads the settings) does not import OpenCV.
"""

from surgeme.lazy import lazy_exports

_EXPORTS = {
    "SynthReport": "surgeme.synth.build",
    "TrialRecord": "surgeme.synth.build",
    "generate": "surgeme.synth.build",
    "QUIRK_MIN_TRIALS": "surgeme.synth.settings",
    "Knobs": "surgeme.synth.settings",
    "SynthSettings": "surgeme.synth.settings",
}

__all__ = sorted(_EXPORTS)


__getattr__ = lazy_exports(__name__, _EXPORTS)
