"""Synthetic JIGSAWS generator: gesture grammar -> kinematics -> rendered stereo video, on the real layout.

``generate(out, SynthSettings(...))`` writes the tree and returns a ``SynthReport`` naming the usable
trials and those deliberately left unannotated, empty or missing; ``surgeme synth`` is its command line.
The names load lazily, so that ``surgeme --help`` (which reads the settings) does not import OpenCV.
"""

import importlib

_EXPORTS = {
    "SynthReport": "surgeme.synth.build",
    "TrialRecord": "surgeme.synth.build",
    "generate": "surgeme.synth.build",
    "QUIRK_MIN_TRIALS": "surgeme.synth.settings",
    "Knobs": "surgeme.synth.settings",
    "SynthSettings": "surgeme.synth.settings",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)
