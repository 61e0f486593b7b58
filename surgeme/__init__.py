"""surgeme: self-supervised representations of surgical gestures from JIGSAWS video and kinematics."""

__version__ = "0.1.0"
