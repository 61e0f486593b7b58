"""What a real endoscope sees besides the instruments: the needle and the suture, tissue that gives way,
and the nuisances of the camera (shake, flickering light, sensor noise).

The instruments alone make the flow a clean function of the kinematics, so an encoder learns to read
the kinematics back far more easily than on real recordings, while an untrained encoder finds little to
separate gestures by. Real flow also moves where the kinematics say nothing: the suture swings and
tightens, the needle comes and goes with the gestures that hold it, the pad dents under the needle, the
light flickers and the sensor adds noise. These are drawn here, from the trial's own gestures and tool
poses, with sizes set by ``Knobs.props`` (needle, suture, tissue) and ``Knobs.nuisance`` (shake,
flicker, noise); docs/jigsaws.md says how they were chosen and how bench/proxy.py checks them.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

NEEDLE_GESTURES = {"G2", "G3", "G4", "G5", "G8"}
"""Gestures in which a hand holds the needle (positioning, pushing, transferring, moving, orienting)."""
PULLING = {"G6": 0, "G9": 1, "G10": 1, "G11": 1, "G13": 0, "G15": 0}
"""Gestures that pull the suture, and the hand (0 left, 1 right) that pulls it."""
PUSHING = {"G3"}
"""Gestures that push the needle through the tissue, denting the pad."""
NEEDLE_RADIUS = 0.006
SUTURE_LENGTH = 0.09
TISSUE_DENT = 0.0015
"""How far (m) the pad moves under the needle at the height of a push."""
SHAKE_PX = 0.25
"""Standard deviation of the camera's shake, pixels at 640x480 (the arm holding the endoscope)."""
FLICKER = 0.015
"""Standard deviation of the light's gain."""
NOISE = 2.0
"""Standard deviation of the sensor's noise, grey levels."""
_NEEDLE, _SUTURE = (200, 205, 210), (140, 60, 110)


def frame_gestures(lead_in: int, segments: tuple[tuple[str, int, int], ...], n_frames: int) -> np.ndarray:
    """The gesture the motion performs at every frame ("" before, between and after segments)."""
    labels = np.full(n_frames, "", dtype=object)
    frame = lead_in
    for gesture, n, gap in segments:
        labels[frame : frame + n] = gesture
        frame += n + gap
    return labels


def _smooth_noise(rng: np.random.Generator, n: int, shape: tuple[int, ...], frames: float) -> np.ndarray:
    """Noise with unit standard deviation that changes over about ``frames`` frames (an AR(1) process)."""
    keep = np.exp(-1 / max(frames, 1e-3))
    out = np.empty((n, *shape))
    out[0] = rng.standard_normal(shape)
    for i in range(1, n):
        out[i] = keep * out[i - 1] + np.sqrt(1 - keep**2) * rng.standard_normal(shape)
    return out


@dataclass
class Scene:
    """Per-frame extras of one trial seen by one camera; ``apply`` draws them onto a frame."""

    needle: list[np.ndarray | None]
    suture: list[np.ndarray | None]
    dent: np.ndarray
    """(frames, 2): how far, in pixels, the pad around the anchor is pushed, x and y."""
    anchor: np.ndarray
    shake: np.ndarray
    gain: np.ndarray
    noise: np.ndarray
    """A few frames of sensor noise (grey levels), used in turn from random starts."""
    noise_start: np.ndarray
    line_px: float
    grid: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def warp_background(self, background: np.ndarray, i: int) -> np.ndarray:
        """The still scene with the pad dented around the anchor (a smooth local displacement)."""
        dx, dy = self.dent[i]
        if abs(dx) + abs(dy) < 0.05:
            return background
        if self.grid is None:
            height, width = background.shape[:2]
            ys, xs = np.mgrid[0:height, 0:width].astype(np.float32)
            sigma = 0.04 * width
            bump = np.exp(-((xs - self.anchor[0]) ** 2 + (ys - self.anchor[1]) ** 2) / (2 * sigma**2))
            self.grid = (xs, ys, bump.astype(np.float32))
        xs, ys, bump = self.grid
        map_x, map_y = xs - np.float32(dx) * bump, ys - np.float32(dy) * bump
        return cv2.remap(background, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)

    def draw_props(self, image: np.ndarray, i: int) -> None:
        thickness = max(1, round(self.line_px))
        for points, colour in ((self.suture[i], _SUTURE), (self.needle[i], _NEEDLE)):
            if points is not None:
                cv2.polylines(image, [np.round(points * 16).astype(np.int32)], False, colour, thickness,
                              cv2.LINE_AA, 4)  # fmt: skip

    def finish(self, image: np.ndarray, i: int) -> np.ndarray:
        """Camera shake (a sub-pixel shift), the light's flicker and the sensor's noise."""
        dx, dy = self.shake[i]
        shifted = cv2.warpAffine(
            image, np.float32([[1, 0, dx], [0, 1, dy]]), image.shape[1::-1], flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REFLECT,
        )  # fmt: skip
        out = shifted.astype(np.float32)
        out *= np.float32(self.gain[i])
        if len(self.noise):
            noise = np.roll(self.noise[i % len(self.noise)], int(self.noise_start[i]))
            out += noise[..., None]
        np.clip(out, 0, 255, out=out)
        return out.astype(np.uint8)


def build(
    gestures: np.ndarray,
    position: np.ndarray,
    rotation: np.ndarray,
    camera,
    task: str,
    props: float,
    nuisance: float,
    rng: np.random.Generator,
) -> Scene:
    """The extras of every frame: ``gestures`` (frames,), tool ``position`` (frames, 2, 3) and
    ``rotation`` (frames, 2, 3, 3) in world metres, seen through ``camera`` (surgeme.synth.render.Camera)."""
    n = len(gestures)
    width = camera.size[0]
    scale = width / 640
    anchor_world = np.array([0.0, 0.0, 0.0])
    anchor = camera.project(anchor_world)
    needle: list[np.ndarray | None] = [None] * n
    suture: list[np.ndarray | None] = [None] * n
    dent = np.zeros((n, 2))
    arc = np.linspace(0, np.pi, 9)
    for i, gesture in enumerate(gestures):
        if props <= 0:
            break
        hand = PULLING.get(gesture, 1)  # the right hand holds needle and suture unless the left one pulls
        tip = position[i, hand]
        if task != "Knot_Tying" and gesture in NEEDLE_GESTURES:
            side, up = rotation[i, hand][:, 1], rotation[i, hand][:, 2]
            points = tip + NEEDLE_RADIUS * props * (np.cos(arc)[:, None] * side + np.sin(arc)[:, None] * up)
            needle[i] = camera.project(points)
        reach = np.linalg.norm(tip - anchor_world)
        slack = max(SUTURE_LENGTH - reach, 0.0) if gesture not in PULLING else 0.0
        middle = (tip + anchor_world) / 2 - np.array([0.0, 0.5 * slack, 0.3 * slack])  # sags to the viewer
        t = np.linspace(0, 1, 16)[:, None]
        curve = (1 - t) ** 2 * tip + 2 * t * (1 - t) * middle + t**2 * anchor_world
        suture[i] = camera.project(curve)
        if gesture in PUSHING and task != "Knot_Tying":
            toward = camera.project(tip) - anchor
            length = max(float(np.hypot(*toward)), 1e-6)
            push = TISSUE_DENT * props * camera.K[0, 0] / np.linalg.norm(camera.t)
            dent[i] = toward / length * push
    if props > 0:  # a dent rises and relaxes smoothly rather than jumping
        kernel = np.hanning(31)
        kernel /= kernel.sum()
        dent = np.stack([np.convolve(dent[:, k], kernel, mode="same") for k in (0, 1)], axis=1)
    shake = SHAKE_PX * scale * nuisance * _smooth_noise(rng, n, (2,), 6.0)
    gain = 1.0 + FLICKER * nuisance * _smooth_noise(rng, n, (), 3.0)
    line = max(1.0, 1.6 * scale * max(props, 0.0))
    height = camera.size[1]
    noise = (
        (NOISE * nuisance * rng.standard_normal((7, height, width), dtype=np.float32))
        if nuisance > 0
        else np.empty(0)
    )
    starts = rng.integers(0, height * width, n)
    return Scene(needle, suture, dent, anchor, shake, gain, noise, starts, line)
