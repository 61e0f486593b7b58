"""surgeme: self-supervised representations of robotic surgery recordings (JIGSAWS video and kinematics),
and honest measurements of what they know."""

__version__ = "0.3.0"


def __getattr__(name: str):
    """``surgeme.open_dataset``, imported on first use (it loads torch; the command line must not)."""
    if name == "open_dataset":
        from surgeme.learners.dataset import open_dataset

        return open_dataset
    raise AttributeError(f"module 'surgeme' has no attribute {name!r}")
