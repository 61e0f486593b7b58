"""Where the endoscope was set up: each surgeon's trials are filmed from a place of their own.

On the real rig the endoscope is placed anew for each surgeon's recordings, so the same motion of the
instruments falls elsewhere in the image, at another angle and size, for another surgeon. A model that
reads gestures or kinematics from the flow meets a view it has never seen in a new surgeon. Without it,
the synthetic flow tells a new surgeon's gestures and kinematics far more easily than the release's
does (docs/recipes.md, "What the synthetic set says").

A placement moves the whole stereo rig rigidly about the practice pad's centre (the world origin):
turned about the vertical, tilted, rolled about its line of sight, nearer or farther, and shifted along
the work surface. The kinematics are not moved (the robot reports them in its own frames, whatever
the camera's pose), and the store still publishes the nominal camera of ``surgeme.rig``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from surgeme.synth.motion import rotvec_to_matrix
from surgeme.synth.render import Camera

SETUP_TURN = np.radians([15.0, 5.0, 5.0])
SETUP_DISTANCE = 0.1
SETUP_SHIFT = 0.01
"""Spread (standard deviations) between surgeons' setups at ``Knobs.placement`` 1: turn about the vertical,
tilt and roll (rad); the log of the distance factor; the shift along the surface (m). Chosen, not
measured: the release's views are not calibrated. What they do to the proxy's numbers is in
docs/recipes.md."""
TRIAL_FRACTION = 0.2
"""Each trial moves again by this fraction of the setup's spread (the camera nudged between trials)."""


@dataclass(frozen=True)
class Placement:
    """A rigid move of the stereo rig about the pad's centre; the default leaves it nominal."""

    yaw: float = 0.0
    """Turn about the vertical (rad)."""
    tilt: float = 0.0
    """Turn about the world's x axis (rad): the camera looks down more steeply or less."""
    roll: float = 0.0
    """Turn about the rig's line of sight (rad)."""
    distance: float = 1.0
    """Distance from the pad's centre, times the nominal."""
    shift: tuple[float, float] = (0.0, 0.0)
    """Move along the work surface (m)."""

    @classmethod
    def draw(cls, setup: np.random.Generator, trial: np.random.Generator, scale: float) -> Placement:
        """The surgeon's setup, nudged for the trial; ``scale`` multiplies every spread."""
        spread = np.concatenate([SETUP_TURN, [SETUP_DISTANCE], [SETUP_SHIFT] * 2]) * scale
        drawn = setup.normal(0.0, spread) + trial.normal(0.0, TRIAL_FRACTION * spread)
        yaw, tilt, roll, log_distance, x, y = drawn.tolist()
        return cls(yaw, tilt, roll, float(np.exp(log_distance)), (x, y))

    def move(self, cameras: dict[str, Camera]) -> dict[str, Camera]:
        """The stereo rig moved rigidly, so its baseline stays: turned about the pad's centre (the roll
        about the rig's line of sight, which passes through it), then moved along that line and aside."""
        middle = np.mean([camera.centre for camera in cameras.values()], axis=0)
        sight = -middle / np.linalg.norm(middle)
        yaw, tilt, roll = rotvec_to_matrix(
            np.array([[0.0, 0.0, self.yaw], [self.tilt, 0.0, 0.0], self.roll * sight])
        )
        turn = yaw @ tilt @ roll
        offset = (self.distance - 1) * turn @ middle + np.array([*self.shift, 0.0])
        moved = {}
        for name, camera in cameras.items():
            R = camera.R @ turn.T
            moved[name] = Camera(camera.K, R, -R @ (turn @ camera.centre + offset), camera.size)
        return moved
