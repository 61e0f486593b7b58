"""Video rendered from the kinematics through a pinhole camera looking down at the work surface.

The scene is a textured, lit work surface with a practice pad (drawn once per camera and trial: a
world-space texture warped onto the image by the plane's homography), and two instruments drawn per
frame, each shaped like an 8 mm EndoWrist instrument: a dark shaft from its remote centre of motion
(so it enters from the left or right image edge) to the wrist's pitch joint, a metal wrist link bent
between the shaft and the jaws, with the yaw pin showing which way the tool is rolled, a dark clevis at
the tip and two metal jaws opening with the gripper angle. The wrist's orientation (the kinematics'
rotation matrix) therefore shows as the link's bend, the pin and the jaws, as it does through a real
endoscope; the tools' motion in the image is the kinematics' motion, and nothing else moves.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from surgeme import rig
from surgeme.synth.motion import OPEN, RCM, Kinematics
from surgeme.synth.scene import Scene

SHAFT_RADIUS = 0.004
WRIST_LINK = 0.0091
JAW_LENGTH = 0.0102
"""Radius of an 8 mm instrument's shaft, the EndoWrist's pitch-to-yaw link and its jaws (m; the da Vinci
Research Kit's published PSM tool dimensions)."""
MAX_JAW_HALF_ANGLE = 0.35
"""Half-opening of the jaws (rad) at the open gripper angle (motion.OPEN)."""
GRIP_CLOSED = -1.0
"""Gripper angle (rad) at which the drawn jaws are shut; they open linearly from there up to motion.OPEN."""

_SHAFT, _HIGHLIGHT, _BAND, _WRIST, _LINK, _JAW = (
    (58, 56, 54),
    (96, 94, 92),
    (120, 124, 128),
    (34, 34, 36),
    (132, 134, 140),
    (150, 150, 155),
)


@dataclass(frozen=True)
class Camera:
    """Pinhole camera: ``pixel ~ K (R X + t)`` for a world point X."""

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    size: tuple[int, int]

    @property
    def centre(self) -> np.ndarray:
        """The camera's position in the world (m)."""
        return -self.R.T @ self.t

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points) @ self.R.T + self.t

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates (…, 2) of world points (…, 3) in front of the camera."""
        c = self.to_camera(points) @ self.K.T
        return c[..., :2] / c[..., 2:]


def cameras(size: tuple[int, int], task: str) -> dict[str, Camera]:
    """The nominal stereo pair filming ``task`` (``surgeme.rig``), by surgeme camera name ("left" is
    capture1)."""
    K = rig.intrinsics(size)
    pair = {}
    for name in ("left", "right"):
        R, centre = rig.pose(name, task)
        pair[name] = Camera(K, R, -R @ centre, size)
    return pair


_TEXTURE_EXTENT = (-0.12, 0.12, -0.09, 0.14)
"""x min, x max, y min, y max (m) of the surface texture; wider than any view."""


@lru_cache(maxsize=8)
def surface_texture(task: str, resolution: float, seed: int) -> np.ndarray:
    """The work surface seen from straight above, ``resolution`` metres per pixel, BGR uint8.

    Drape and practice pad with multi-scale noise (for optical flow to track) and the task's marks:
    an incision with stitch marks (Suturing), a row of rings (Needle_Passing), a tube (Knot_Tying).
    Depends only on (task, resolution, seed), so every trial of a task shares the bench.
    """
    x0, x1, y0, y1 = _TEXTURE_EXTENT
    width, height = round((x1 - x0) / resolution), round((y1 - y0) / resolution)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(7, len(task), sum(map(ord, task)))))

    def px(x: float, y: float) -> tuple[int, int]:
        return round((x - x0) / resolution), round((y1 - y) / resolution)

    def mm(value: float) -> int:
        return max(1, round(value / 1000 / resolution))

    image = np.empty((height, width, 3), np.float32)
    image[:] = (96, 122, 74)  # drape
    pad = np.zeros((height, width), np.uint8)
    cv2.rectangle(pad, px(-0.045, 0.035), px(0.045, -0.035), 255, -1)
    pad = cv2.GaussianBlur(pad, (0, 0), mm(1.5)).astype(np.float32)[..., None] / 255
    image = image * (1 - pad) + np.float32([150, 162, 205]) * pad
    marks = np.zeros((height, width), np.uint8)
    if task == "Suturing":
        cv2.line(marks, px(0.0, -0.025), px(0.0, 0.025), 255, mm(0.8), cv2.LINE_AA)
        for y in np.arange(-0.02, 0.021, 0.005):
            for x in (-0.006, 0.006):
                cv2.circle(marks, px(x, y), mm(0.7), 255, -1, cv2.LINE_AA)
    elif task == "Needle_Passing":
        for x in (-0.018, -0.006, 0.006, 0.018):
            cv2.ellipse(marks, px(x, 0.0), (mm(3.0), mm(1.5)), 0, 0, 360, 255, mm(0.8), cv2.LINE_AA)
    else:
        cv2.line(marks, px(-0.025, 0.008), px(0.025, 0.008), 255, mm(4.0), cv2.LINE_AA)
    colour = np.float32([50, 50, 120]) if task != "Knot_Tying" else np.float32([70, 170, 200])
    alpha = marks.astype(np.float32)[..., None] / 255
    image = image * (1 - alpha) + colour * alpha
    noise = np.zeros((height, width), np.float32)
    for scale, amount in ((0.3, 9.0), (1.2, 9.0), (5.0, 10.0)):
        layer = cv2.GaussianBlur(
            rng.standard_normal((height, width)).astype(np.float32), (0, 0), scale / 1000 / resolution
        )
        noise += amount * layer / max(float(layer.std()), 1e-6)
    return np.clip(image + noise[..., None], 0, 255).astype(np.uint8)


def background(task: str, camera: Camera, seed: int) -> np.ndarray:
    """The still scene seen by ``camera``: the surface texture warped by the plane's homography, lit by
    the endoscope's light (bright at the centre, falling off towards the corners)."""
    width, height = camera.size
    depth = float(np.linalg.norm(camera.t))
    resolution = depth / camera.K[0, 0]
    texture = surface_texture(task, round(resolution, 7), seed)
    x0, _, _, y1 = _TEXTURE_EXTENT
    to_world = np.array([[resolution, 0.0, x0], [0.0, -resolution, y1], [0.0, 0.0, 1.0]])
    plane = np.stack([camera.R[:, 0], camera.R[:, 1], camera.t], axis=1)
    homography = camera.K @ plane @ to_world
    image = cv2.warpPerspective(
        texture, homography, (width, height), flags=cv2.INTER_AREA, borderMode=cv2.BORDER_REFLECT
    )
    u, v = np.meshgrid((np.arange(width) - width / 2) / width, (np.arange(height) - height / 2) / width)
    light = 1.05 - 0.9 * (u**2 + v**2) + 0.1 * u
    return np.clip(image * light[..., None], 0, 255).astype(np.uint8)


_SHIFT = 4  # fixed-point bits for sub-pixel, anti-aliased drawing
Colour = tuple[int, int, int]


def _quads(a: np.ndarray, b: np.ndarray, ra: np.ndarray, rb: np.ndarray, offset: float = 0.0) -> np.ndarray:
    """Fixed-point corners (frames, 4, 2) of the quadrilaterals around segments a-b (pixels, (frames, 2)),
    half-widths ra at a and rb at b, shifted sideways by ``offset`` half-widths."""
    d = b - a
    n = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)[:, None]
    wa, wb = n * ra[:, None], n * rb[:, None]
    corners = np.stack(
        [a + wa * (offset + 1), b + wb * (offset + 1), b + wb * (offset - 1), a + wa * (offset - 1)], 1
    )
    return np.round(corners * (1 << _SHIFT)).astype(np.int32)


def _tool(
    kinematics: Kinematics, camera: Camera, hand: int
) -> tuple[list[tuple[np.ndarray, Colour]], np.ndarray]:
    """One instrument over all frames: its polygons in drawing order, then its clevis and yaw pin
    (x, y, radius), shape (frames, 2, 3)."""
    tip = kinematics.position[:, hand]
    rotation = kinematics.rotation[:, hand]
    jaws = rotation[:, :, 2]
    # The wrist bends half-way at each of its two joints: its link lies between the shaft and the jaws.
    towards_tip = tip - RCM[hand]
    towards_tip /= np.linalg.norm(towards_tip, axis=1, keepdims=True)
    link = towards_tip + jaws
    norm = np.linalg.norm(link, axis=1, keepdims=True)
    link = np.where(norm > 1e-6, link / np.maximum(norm, 1e-12), towards_tip)
    pitch = tip - WRIST_LINK * link
    axis = RCM[hand] - pitch
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    # Shaft up to where it has surely left the image, but not so close to the camera that it degenerates.
    length = np.full(len(tip), 0.12)
    for _ in range(10):
        length = np.where(camera.to_camera(pitch + length[:, None] * axis)[:, 2] < 0.03, 0.8 * length, length)
    along = np.stack([np.zeros_like(length), np.full_like(length, 0.008), np.full_like(length, 0.013),
                      length], axis=1)  # fmt: skip
    pin = (tip + pitch) / 2 + 0.55 * SHAFT_RADIUS * rotation[:, :, 0]  # on the link's side: the roll
    shaft = pitch[:, None] + along[..., None] * axis[:, None]
    points = np.concatenate([tip[:, None], shaft, pin[:, None]], axis=1)
    pixels = camera.project(points)
    f = camera.K[0, 0]
    radius = f * SHAFT_RADIUS / camera.to_camera(points)[..., 2]
    half = MAX_JAW_HALF_ANGLE * np.clip(
        (kinematics.gripper[:, hand] - GRIP_CLOSED) / (OPEN - GRIP_CLOSED), 0, 1
    )
    jaw = 0.0008 / SHAFT_RADIUS * radius[:, 0]  # jaws 0.8 mm to either side of their axis
    shapes = [
        (_quads(pixels[:, 1], pixels[:, 4], radius[:, 1], radius[:, 4]), _SHAFT),
        (_quads(pixels[:, 2], pixels[:, 3], radius[:, 2], radius[:, 3]), _BAND),
        (
            _quads(pixels[:, 1], pixels[:, 4], 0.18 * radius[:, 1], 0.18 * radius[:, 4], offset=2.5),
            _HIGHLIGHT,
        ),
        (_quads(pixels[:, 1], pixels[:, 0], 0.8 * radius[:, 1], 0.7 * radius[:, 0]), _LINK),
    ]
    for sign in (1.0, -1.0):
        direction = np.cos(half)[:, None] * jaws + sign * np.sin(half)[:, None] * rotation[:, :, 1]
        end = camera.project(tip + JAW_LENGTH * direction)
        shapes.append((_quads(pixels[:, 0], end, jaw, 0.6 * jaw), _JAW))
    circles = np.stack([np.column_stack([pixels[:, k], r * radius[:, k]]) for k, r in ((0, 0.55), (5, 0.2))])
    circles = circles.transpose(1, 0, 2)
    return shapes, np.round(circles * (1 << _SHIFT)).astype(np.int32)


def frames(
    kinematics: Kinematics, camera: Camera, still: np.ndarray, extras: Scene | None = None
) -> Iterator[np.ndarray]:
    """One BGR frame per kinematics frame: the still scene (dented where the needle pushes), the suture and
    needle, both instruments drawn farther one first, then the camera's shake, flicker and noise.

    The geometry of every frame is computed at once; the loop only fills polygons."""
    tools = [_tool(kinematics, camera, hand) for hand in (0, 1)]
    depth = camera.to_camera(kinematics.position)[..., 2]
    for i in range(len(kinematics.position)):
        image = (extras.warp_background(still, i) if extras else still).copy()
        if extras:
            extras.draw_props(image, i)
        for hand in np.argsort(-depth[i]):
            shapes, circles = tools[hand]
            for corners, colour in shapes:
                cv2.fillConvexPoly(image, corners[i], colour, cv2.LINE_AA, _SHIFT)
            for x, y, r in circles[i].tolist():
                cv2.circle(image, (x, y), r, _WRIST, -1, cv2.LINE_AA, _SHIFT)
        yield extras.finish(image, i) if extras else image
