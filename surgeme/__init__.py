"""surgeme: self-supervised representations of robotic surgery recordings (JIGSAWS video and kinematics),
and honest measurements of what they know."""

import os

__version__ = "0.2.0"

HUGE_PAGES = "THP_MEM_ALLOC_ENABLE"
"""torch's CPU allocator backs its large tensors with transparent huge pages when this is "1" before its
first allocation. The learner's activations are fresh 100+ MB tensors every step; faulting them in 4 KiB
pages took about a third of a 320x240 training step on 2 cores (1.4x faster with huge pages, results
bit-identical). Set here, before any surgeme module imports torch; a value the user set is kept."""
os.environ.setdefault(HUGE_PAGES, "1")
