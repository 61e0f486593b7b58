"""Kinematics of the four manipulators from a trial's gesture plan.

World frame (metres): the practice pad's centre at the origin on the work surface z = 0, x to the
image's right, y away from the camera, z up. Patient-side tool tips (PSM) are written in this frame.

Each gesture is a distinct motion of the two tips: per hand, waypoints reached by minimum-jerk moves,
wrist turns (rotation vectors in the tool frame) and a gripper open/close pattern, all over the
gesture's progress 0..1 (see ``GESTURE_MOVES``). Variability, so that gestures are learnable and not
trivial: per-surgeon style (workspace rotation and offset, amplitude, speed), optionally a
per-surgeon technique (``Knobs.technique``: the surgeon's own way of doing each gesture), per-instance
waypoint jitter, slow drift, and skill: novices hesitate (the progress stalls), overshoot and correct (longer
paths) and tremble (small high-frequency motion); experts move in one smooth stroke.

Masters (MTML/MTMR) follow the patient side with motion scaling: master displacement is
``MASTER_SCALE`` times the patient-side displacement about a master-side origin, with the same
rotations; their gripper angle is a linear map of the patient-side one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from surgeme.synth.grammar import FPS, Plan
from surgeme.synth.settings import Knobs
from surgeme.vocabulary import MANIPULATORS

Vec = tuple[float, float, float]

OPEN, HOLD, REST = 0.45, -0.9, -0.3
"""Gripper angles (rad): jaws open, jaws closed on the needle or suture, relaxed."""
GRIP_RANGE: tuple[tuple[float, float], tuple[float, float]] = ((-1.1, 0.54), (-1.3, 0.53))
"""Patient-side gripper angle range, left and right hand (docs/jigsaws.md, "Kinematics and flow")."""

RCM: np.ndarray = np.array([[-0.13, -0.03, 0.10], [0.13, -0.03, 0.10]])
"""Remote centres of motion of the left and right instruments: the shafts run from the tips to these."""
REST_POSE: np.ndarray = np.array([[-0.026, -0.014, 0.016], [0.026, -0.014, 0.016]])
"""Tip positions at the start of a trial; also the patient-side reference of master motion scaling."""
MASTER_ORIGIN: np.ndarray = np.array([[-0.09, 0.03, -0.04], [0.09, 0.03, -0.04]])
MASTER_SCALE = 3.0
MASTER_GRIP = (1.3, -0.2)
"""Master gripper angle = a * patient-side angle + b."""


@dataclass(frozen=True)
class Move:
    """One hand's part of a gesture: where it goes, how the wrist turns, what the jaws do.

    Each entry is (progress 0..1 at which the value is reached, value); an empty tuple means "hold".
    """

    path: tuple[tuple[float, Vec], ...] = ()
    turn: tuple[tuple[float, Vec], ...] = ()
    grip: tuple[tuple[float, float], ...] = ()


_HOME_L, _HOME_R = (-0.03, -0.026, 0.02), (0.03, -0.026, 0.02)
_G11 = (
    Move(((1.0, _HOME_L),), ((1.0, (0.0, 0.0, 0.0)),), ((0.25, OPEN),)),
    Move(((1.0, _HOME_R),), ((1.0, (0.0, 0.0, 0.0)),), ((0.25, OPEN),)),
)
_NEEDLE_GESTURES: dict[str, tuple[Move, Move]] = {
    # (left hand, right hand); positions relative to the loop's work point, see LOOP_SHIFT.
    "G1": (
        Move(grip=((1.0, REST),)),
        Move(((0.5, (0.03, -0.012, 0.015)), (1.0, (0.026, -0.02, 0.004))), ((1.0, (0.0, 0.0, 0.4)),),
             ((0.3, OPEN), (0.8, OPEN), (1.0, HOLD))),
    ),
    "G5": (
        Move(((1.0, (-0.016, 0.002, 0.012)),), grip=((1.0, OPEN),)),
        Move(((1.0, (0.008, -0.006, 0.014)),), ((1.0, (0.3, 0.0, 0.0)),), ((1.0, HOLD),)),
    ),
    "G8": (
        Move(((0.4, (-0.005, -0.004, 0.012)), (1.0, (-0.01, 0.0, 0.012))), ((1.0, (0.0, -0.4, 0.0)),),
             ((0.3, OPEN), (0.5, HOLD))),
        Move(((0.6, (0.01, -0.008, 0.016)), (1.0, (0.006, -0.004, 0.012))),
             ((0.5, (0.0, 0.8, 0.0)), (1.0, (0.0, 0.3, 0.3))), ((0.55, HOLD), (0.7, OPEN), (0.95, HOLD))),
    ),
    "G2": (
        Move(((1.0, (-0.012, 0.002, 0.006)),), grip=((0.5, OPEN), (1.0, REST))),
        Move(((0.6, (0.007, 0.0, 0.011)), (1.0, (0.004, 0.0, 0.005))), ((1.0, (-0.4, 0.0, 0.6)),),
             ((1.0, HOLD),)),
    ),
    "G3": (
        Move(grip=((1.0, REST),)),
        Move(((0.5, (0.0, 0.001, 0.001)), (1.0, (-0.005, 0.0, 0.004))), ((1.0, (-0.4, 0.0, 2.0)),),
             ((1.0, HOLD),)),
    ),
    "G6": (
        Move(((0.3, (-0.005, 0.0, 0.004)), (1.0, (-0.034, 0.012, 0.024))), ((1.0, (0.3, 0.0, -0.3)),),
             ((0.15, OPEN), (0.32, HOLD))),
        Move(((1.0, (0.02, -0.004, 0.014)),), ((1.0, (0.0, 0.0, 0.4)),), ((0.2, OPEN), (1.0, REST))),
    ),
    "G4": (
        Move(((1.0, (-0.008, -0.004, 0.012)),), ((1.0, (0.0, 0.0, 0.0)),), ((0.75, HOLD), (0.95, OPEN))),
        Move(((0.7, (0.004, -0.004, 0.013)), (1.0, (0.01, -0.005, 0.014))), ((1.0, (0.0, 0.0, 0.3)),),
             ((0.5, OPEN), (0.75, HOLD))),
    ),
    "G9": (
        Move(((1.0, (-0.026, 0.01, 0.018)),), grip=((1.0, HOLD),)),
        Move(((1.0, (0.034, 0.018, 0.024)),), ((1.0, (0.0, -0.5, 0.0)),), ((0.2, OPEN), (0.4, HOLD))),
    ),
    "G10": (
        Move(((0.5, (-0.02, 0.0, 0.012)), (1.0, (-0.028, 0.004, 0.018))), grip=((1.0, HOLD),)),
        Move(grip=((1.0, REST),)),
    ),
    "G11": _G11,
}  # fmt: skip
_KNOT_GESTURES: dict[str, tuple[Move, Move]] = {
    "G1": (
        Move(grip=((1.0, REST),)),
        Move(((1.0, (0.02, -0.015, 0.003)),), ((1.0, (0.0, 0.0, 0.4)),), ((0.3, OPEN), (0.9, HOLD))),
    ),
    "G12": (
        Move(((0.6, (-0.012, -0.012, 0.012)), (1.0, (-0.012, -0.01, 0.003))), ((1.0, (0.0, 0.0, -0.4)),),
             ((0.3, OPEN), (0.9, HOLD))),
        Move(((1.0, (0.01, -0.006, 0.012)),), grip=((1.0, OPEN),)),
    ),
    "G13": (
        Move(((0.25, (0.01, 0.004, 0.02)), (0.5, (0.02, -0.006, 0.012)), (0.75, (0.01, -0.016, 0.004)),
              (1.0, (0.0, -0.006, 0.012))), ((0.5, (0.0, 0.0, 1.2)), (1.0, (0.0, 0.0, 0.4))), ((1.0, HOLD),)),
        Move(turn=((1.0, (0.0, 0.3, 0.0)),), grip=((1.0, OPEN),)),
    ),
    "G14": (
        Move(grip=((1.0, HOLD),)),
        Move(((0.5, (0.0, -0.004, 0.01)), (1.0, (-0.008, -0.004, 0.003))), ((1.0, (0.0, -0.3, 0.0)),),
             ((0.1, OPEN), (0.9, HOLD))),
    ),
    "G15": (
        Move(((1.0, (-0.034, 0.005, 0.016)),), ((1.0, (0.2, 0.0, 0.0)),), ((1.0, HOLD),)),
        Move(((1.0, (0.034, 0.005, 0.016)),), ((1.0, (0.2, 0.0, 0.0)),), ((1.0, HOLD),)),
    ),
    "G11": _G11,
}  # fmt: skip
GESTURE_MOVES: dict[str, dict[str, tuple[Move, Move]]] = {
    "Suturing": _NEEDLE_GESTURES,
    "Needle_Passing": _NEEDLE_GESTURES,
    "Knot_Tying": _KNOT_GESTURES,
}
LOOP_START: dict[str, str] = {"Suturing": "G2", "Needle_Passing": "G2", "Knot_Tying": "G12"}
LOOP_SHIFT: dict[str, Vec] = {
    "Suturing": (0.0, 0.005, 0.0),  # stitches advance along the incision
    "Needle_Passing": (0.012, 0.0, 0.0),  # from ring to ring
    "Knot_Tying": (0.003, 0.002, 0.0),
}
"""Work point of loop k: LOOP_SHIFT * (k mod 4 - 1.5); it moves the loop gestures' waypoints."""


@dataclass(frozen=True)
class Style:
    """A surgeon's habits, shared by all their trials of every task."""

    rotation: float
    offset: np.ndarray
    amplitude: float
    speed: float
    grip_offset: float
    """The surgeon's habitual jaw angle offset (rad): how wide "open" and how tight "hold" are."""
    technique: int = 0
    """Seed of the surgeon's own way of doing each gesture (see ``technique``)."""

    @classmethod
    def draw(cls, rng: np.random.Generator, knobs: Knobs) -> Style:
        k = knobs.style
        return cls(
            rotation=float(rng.normal(0.0, np.radians(6.0) * k)),
            offset=np.array([*rng.normal(0.0, 0.004 * k, 2), 0.0]),
            amplitude=float(np.exp(rng.normal(0.0, 0.1 * k))),
            speed=float(np.exp(rng.normal(0.0, 0.08 * k))),
            grip_offset=float(rng.normal(0.0, 0.12 * k)),
            technique=int(rng.integers(2**62)),
        )


TECHNIQUE_PATH = 0.012
TECHNIQUE_TURN = 0.7
"""Spread (m, rad) of a surgeon's fixed deviation from each gesture's waypoints and wrist turns at
``Knobs.technique`` 1."""


def technique(
    style: Style, task: str, gesture: str, hand: int, key: int, turn: bool, scale: float
) -> np.ndarray:
    """The surgeon's fixed deviation (3,) of one waypoint (or wrist turn) of one gesture: the same in
    every trial of the surgeon, drawn independently for every surgeon. A surgeon's style moves the whole
    workspace, which a classifier learns away; a different way of doing a gesture is what a new surgeon
    costs it on the release (docs/recipes.md)."""
    if scale == 0:
        return np.zeros(3)
    entropy = [style.technique, sum(map(ord, task)), int(gesture[1:]), hand, key, int(turn)]
    spread = (TECHNIQUE_TURN if turn else TECHNIQUE_PATH) * scale
    return np.random.default_rng(entropy).normal(0.0, spread, 3)


_SKILL: dict[str, tuple[float, float, float, float]] = {
    # tremor amplitude (m), pauses per second, overshoot probability, overshoot fraction
    "N": (5e-5, 0.08, 0.7, 0.4),
    "I": (2e-5, 0.04, 0.25, 0.2),
    "E": (1.2e-5, 0.015, 0.1, 0.12),
}


@dataclass(frozen=True)
class Kinematics:
    """The motion of a trial, frame by frame: patient-side tip poses and gripper angles."""

    position: np.ndarray  # (frames, 2, 3) patient-side tips, left and right
    rotation: np.ndarray  # (frames, 2, 3, 3)
    gripper: np.ndarray  # (frames, 2)

    def head(self, n: int) -> Kinematics:
        return Kinematics(self.position[:n], self.rotation[:n], self.gripper[:n])

    def table(self) -> np.ndarray:
        """The 76 columns (KINEMATICS_COLUMNS): MTML, MTMR, PSML, PSMR, each position, R row-major, v, ω,
        gripper. Velocities are central differences of these frames, one-sided at both ends."""
        pos, rotation, grip = self.position, self.rotation, self.gripper
        a, b = MASTER_GRIP
        master = MASTER_ORIGIN + MASTER_SCALE * (pos - REST_POSE)
        manipulators = {
            "mtml": (master[:, 0], rotation[:, 0], a * grip[:, 0] + b),
            "mtmr": (master[:, 1], rotation[:, 1], a * grip[:, 1] + b),
            "psml": (pos[:, 0], rotation[:, 0], grip[:, 0]),
            "psmr": (pos[:, 1], rotation[:, 1], grip[:, 1]),
        }
        columns = []
        for name in MANIPULATORS:
            p, r, g = manipulators[name]
            velocity = np.gradient(p, 1.0 / FPS, axis=0)
            columns += [p, r.reshape(len(p), 9), velocity, angular_velocity(r), g[:, None]]
        return np.concatenate(columns, axis=1)


def minimum_jerk(u: np.ndarray) -> np.ndarray:
    return u**3 * (10.0 - 15.0 * u + 6.0 * u**2)


def _through(start: np.ndarray, keys: list[tuple[float, np.ndarray]], s: np.ndarray) -> np.ndarray:
    """Values along progress ``s``: minimum-jerk from ``start`` through the keyframes, holding after."""
    out = np.repeat(np.asarray(start, float)[None], len(s), axis=0)
    s0, v0 = 0.0, np.asarray(start, float)
    for s1, v1 in keys:
        inside = s > s0
        u = np.clip((s[inside] - s0) / max(s1 - s0, 1e-9), 0.0, 1.0)
        out[inside] = v0 + np.multiply.outer(minimum_jerk(u), v1 - v0)
        s0, v0 = s1, v1
    return out


def _adjustments(
    start: np.ndarray,
    keys: list[tuple[float, np.ndarray]],
    n: int,
    radius: float,
    knobs: Knobs,
    rng: np.random.Generator,
) -> list[tuple[float, np.ndarray]]:
    """Insert small corrective sub-movements (about one per second) off the gesture's path.

    Real tips are rarely still: the hand holding tissue adjusts, the working hand corrects. This brings
    the tip speed to the release's median and keeps a hand's motion from being a single smooth stroke.
    """
    count = int(n // ADJUSTMENT_FRAMES)
    if count == 0 or radius * knobs.adjust <= 0:
        return keys
    taken = [at for at, _ in keys]
    extra = [(j + 0.5) / count for j in range(count)]
    extra = [at for at in extra if all(abs(at - t) > 0.08 for t in taken)]
    base = _through(start, keys, np.array(extra)) if extra else []
    moved = [
        (at, p + rng.normal(0, radius * knobs.adjust / np.sqrt(3), 3))
        for at, p in zip(extra, base, strict=True)
    ]
    return sorted(keys + moved, key=lambda key: key[0])


ADJUSTMENT_FRAMES = 30


def _progress(n: int, pauses_per_s: float, rng: np.random.Generator) -> np.ndarray:
    """Progress 0..1 over ``n`` frames; hesitations are smooth dips of the rate to zero."""
    rate = np.ones(n)
    t = np.arange(n)
    for _ in range(rng.poisson(pauses_per_s * n / FPS)):
        width = rng.uniform(0.4, 1.5) * FPS
        centre = rng.uniform(0.1, 0.9) * n
        rate -= 1.6 * np.exp(-0.5 * ((t - centre) / (0.35 * width)) ** 2)
    rate = np.clip(rate, 0.0, 1.0) + 1e-3
    return np.cumsum(rate) / rate.sum()


def rotvec_to_matrix(v: np.ndarray) -> np.ndarray:
    """Rotation matrices (…, 3, 3) from rotation vectors via unit quaternions (orthonormal by design)."""
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    axis = np.divide(v, angle, out=np.zeros_like(v), where=angle > 1e-12)
    w = np.cos(angle[..., 0] / 2)
    x, y, z = np.moveaxis(axis * np.sin(angle / 2), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def _neutral(hand: int) -> np.ndarray:
    """Tool orientation with the jaws (tool z) along the shaft towards the pad, opening sideways (tool y)."""
    z = -RCM[hand] / np.linalg.norm(RCM[hand])
    y = np.cross([0.0, 0.0, 1.0], z)
    y /= np.linalg.norm(y)
    return np.stack([np.cross(y, z), y, z], axis=1)


def angular_velocity(rotation: np.ndarray, dt: float = 1.0 / FPS) -> np.ndarray:
    """Spatial angular velocity vee(dR/dt Rᵀ) of a rotation sequence (frames, …, 3, 3)."""
    w = np.gradient(rotation, dt, axis=0) @ np.swapaxes(rotation, -1, -2)
    w = 0.5 * (w - np.swapaxes(w, -1, -2))
    return np.stack([w[..., 2, 1], w[..., 0, 2], w[..., 1, 0]], axis=-1)


def _smooth_noise(
    n: int, amplitude: float, band: tuple[float, float], rng: np.random.Generator
) -> np.ndarray:
    """(n, 2, 3) sums of a few sinusoids in a frequency band (Hz): drift or tremor, smooth and seeded."""
    t = np.arange(n)[:, None, None, None] / FPS
    freq = rng.uniform(*band, (1, 2, 3, 4))
    phase = rng.uniform(0, 2 * np.pi, (1, 2, 3, 4))
    return amplitude / 2 * np.sin(2 * np.pi * freq * t + phase).sum(axis=-1)


def _grip_keys(
    grip: tuple[tuple[float, float], ...], style: Style, knobs: Knobs, rng: np.random.Generator
) -> list[tuple[float, np.ndarray]]:
    """A gesture's jaw keyframes as this surgeon performs them this time: the angle shifted by the
    surgeon's habit and by per-instance noise (0.2 rad), and the moment shifted (8% of the gesture),
    so that the jaws alone do not give the gesture away."""
    keys = [
        (
            float(np.clip(at + rng.normal(0, 0.08 * knobs.jitter), 0.05, 1.0)),
            np.array(angle + style.grip_offset + rng.normal(0, 0.2 * knobs.jitter)),
        )
        for at, angle in grip
    ]
    return sorted(keys, key=lambda key: key[0])


def simulate(
    task: str, plan: Plan, skill: str, style: Style, n_frames: int, rng: np.random.Generator, knobs: Knobs
) -> Kinematics:
    """Motion for ``n_frames`` frames (at least the plan's): idle before, between and after segments."""
    tremor, pause_rate, overshoot_p, overshoot = _SKILL[skill]
    moves = GESTURE_MOVES[task]
    pos = np.zeros((n_frames, 2, 3))
    turn = np.zeros((n_frames, 2, 3))
    grip = np.zeros((n_frames, 2))
    state = [REST_POSE.copy(), np.zeros((2, 3)), np.array([REST, REST])]
    frame, loop = 0, -1

    def hold(until: int) -> None:
        pos[frame:until], turn[frame:until], grip[frame:until] = state

    hold(plan.lead_in)
    frame = plan.lead_in
    for gesture, n, gap in plan.segments:
        loop += gesture == LOOP_START[task]
        shift = np.array(LOOP_SHIFT[task]) * (loop % 4 - 1.5) if loop >= 0 else np.zeros(3)
        s = _progress(n, pause_rate * knobs.hesitation, rng)
        for hand, move in enumerate(moves[gesture]):
            keys, previous = [], state[0][hand]
            for key, (at, target) in enumerate(move.path):
                point = style.amplitude * (np.array(target) + shift) + rng.normal(0, 0.002 * knobs.jitter, 3)
                point += technique(style, task, gesture, hand, key, False, knobs.technique)
                if rng.random() < overshoot_p:  # novice-like: overshoot, then correct
                    over = point + overshoot * (point - previous) + rng.normal(0, 0.001, 3)
                    keys.append((at - 0.3 * (at - (keys[-1][0] if keys else 0.0)), over))
                keys.append((at, point))
                previous = point
            keys = _adjustments(state[0][hand], keys, n, 0.007 if move.path else 0.0045, knobs, rng)
            pos[frame : frame + n, hand] = _through(state[0][hand], keys, s)
            turns = [
                (at, np.array(v) + rng.normal(0, 0.2 * knobs.jitter, 3)
                 + technique(style, task, gesture, hand, key, True, knobs.technique))
                for key, (at, v) in enumerate(move.turn)
            ]  # fmt: skip
            turn[frame : frame + n, hand] = _through(state[1][hand], turns, s)
            grips = _grip_keys(move.grip, style, knobs, rng)
            grip[frame : frame + n, hand] = _through(np.array(state[2][hand]), grips, s)
        frame += n
        state = [pos[frame - 1].copy(), turn[frame - 1].copy(), grip[frame - 1].copy()]
        hold(frame + gap)
        frame += gap
    hold(n_frames)

    pos += _smooth_noise(n_frames, 0.0006 * knobs.jitter, (0.03, 0.3), rng)
    pos += _smooth_noise(n_frames, tremor * knobs.tremor, (6.0, 10.0), rng)
    turn += _smooth_noise(n_frames, 200 * tremor * knobs.tremor, (4.0, 8.0), rng)
    grip += _smooth_noise(n_frames, 0.03, (0.1, 0.5), rng)[:, :, 0]
    for hand, (low, high) in enumerate(GRIP_RANGE):
        grip[:, hand] = np.clip(grip[:, hand], low, high)

    cos, sin = np.cos(style.rotation), np.sin(style.rotation)
    workspace = np.array([[cos, -sin, 0.0], [sin, cos, 0.0], [0.0, 0.0, 1.0]])
    pos = pos @ workspace.T + style.offset
    rotation = workspace @ np.stack([_neutral(0), _neutral(1)]) @ rotvec_to_matrix(turn)
    return Kinematics(pos, rotation, grip)
