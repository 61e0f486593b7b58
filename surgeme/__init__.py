"""surgeme: self-supervised representations of robotic surgery recordings (JIGSAWS video and kinematics),
and honest measurements of what they know."""

__version__ = "0.3.0"
