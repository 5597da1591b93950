"""Hands placed by inverse kinematics: the shoulder and elbow angles (Track.body) that put a wrist on a
world target at every frame, and the body points such targets are authored from.

The arm chain (chest, collar, shoulder, elbow, wrist) is evaluated in numpy in the chest's frame, with the
rig's own conventions (rig.body_euler), so a solved pose puts keytween's FK wrist where it was asked. Each
frame is solved by damped Gauss-Newton over four angles (shoulder forward raise, twist and side raise,
elbow bend), pulled gently towards a preferred pose so that the elbow hangs naturally and successive frames
stay continuous; the angles stay within a human range of motion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from keytween.data.procedural.body import COLLARS, ELBOWS, OFFSETS, SHOULDERS, WRISTS
from keytween.data.procedural.rig import body_euler, rig
from keytween.data.procedural.rotations import euler_xyz, in_world
from keytween.data.procedural.tracks import Track

# Anatomical limits of the solved angles: shoulder forward raise, twist, side raise; elbow bend.
_LOW = np.array([-0.9, -1.2, -0.9, 0.0])
_HIGH = np.array([3.1, 1.2, 3.1, 2.6])
# How strongly the solution keeps to the preferred pose (squared radians against squared metres).
_PULL = 2e-4
# The elbow goal's weight against the wrist's (a factor on its distances).
_ELBOW_WEIGHT = 0.4
_ITERATIONS = 20
_FINAL = 6


def chest_frames(track: Track) -> tuple[np.ndarray, np.ndarray]:
    """World rotation (T, 3, 3) and position (T, 3) of the chest joint (spine3) as the rig poses it."""
    local, root = rig(track)
    rotation, position = local[:, 0], root.copy()
    for joint in (3, 6, 9):
        position = position + (rotation @ OFFSETS[joint])
        rotation = rotation @ local[:, joint]
    return rotation, position


def _joint_rotation(body: np.ndarray, joint: int) -> np.ndarray:
    return euler_xyz(body_euler(body)[..., joint, :])


def _chain(body: np.ndarray, side: int) -> tuple[np.ndarray, np.ndarray]:
    """Elbow and wrist (..., 3) in the chest's frame for anatomical angles body (..., 22, 3)."""
    collar = _joint_rotation(body, COLLARS[side])
    shoulder = _joint_rotation(body, SHOULDERS[side])
    elbow_rot = _joint_rotation(body, ELBOWS[side])
    shoulder_at = OFFSETS[COLLARS[side]] + collar @ OFFSETS[SHOULDERS[side]]
    upper = collar @ shoulder
    elbow = shoulder_at + upper @ OFFSETS[ELBOWS[side]]
    wrist = elbow + (upper @ elbow_rot) @ OFFSETS[WRISTS[side]]
    return elbow, wrist


class _Arm:
    """The wrists of arms in the chest's frame as a function of q (shoulder angles, elbow bend), one row
    per (frame, arm), the collars and the elbows' other angles held as they are."""

    def __init__(self, body: np.ndarray, sides: np.ndarray) -> None:
        self.mirror = np.where(sides == 0, 1.0, -1.0)
        rows = np.arange(len(sides))
        collar_angles = np.stack([body[:, COLLARS[0]], body[:, COLLARS[1]]], 1)[rows, sides]
        both = np.zeros((len(sides), 22, 3))
        both[:, COLLARS[0]] = collar_angles  # the rig's conventions, mirrored where the side is right
        both[:, COLLARS[1]] = collar_angles
        collar = np.stack([_joint_rotation(both, COLLARS[0]), _joint_rotation(both, COLLARS[1])], 1)
        self.collar = collar[rows, sides]
        offsets = np.asarray(OFFSETS)
        self.shoulder_at = (
            offsets[np.array(COLLARS)[sides]] + (self.collar @ offsets[np.array(SHOULDERS)[sides]][..., None])[..., 0]
        )
        elbows = np.stack([body[:, ELBOWS[0]], body[:, ELBOWS[1]]], 1)[rows, sides]
        self.elbow_xz = elbows[:, [0, 2]]
        self.upper_bone = offsets[np.array(ELBOWS)[sides]]
        self.fore_bone = offsets[np.array(WRISTS)[sides]]

    def joints(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Elbow and wrist (N, 3) in the chest's frame for q (N, 4)."""
        return self.solve_terms(q, False)[:2]

    def solve_terms(self, q: np.ndarray, derivatives: bool = True) -> tuple[np.ndarray, ...]:
        """Elbow and wrist (N, 3) for q (N, 4) and, with derivatives, their Jacobians (N, 3, 4) in q.

        Each angle turns what lies beyond its joint about that joint's axis at the time it is applied
        (Euler x, y, z in turn), so a column is axis x (point - pivot) times the sign q maps it with."""
        m = self.mirror
        a, b, c = -q[:, 0], m * q[:, 1], m * (q[:, 2] - np.pi / 2)
        shoulder = _euler(a, b, c)
        elbow_x = self.elbow_xz[:, 0]
        elbow = _euler(elbow_x, -m * q[:, 3], m * self.elbow_xz[:, 1])
        upper = self.collar @ shoulder
        at = self.shoulder_at + (upper @ self.upper_bone[..., None])[..., 0]
        wrist = at + ((upper @ elbow) @ self.fore_bone[..., None])[..., 0]
        if not derivatives:
            return at, wrist
        ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
        zeros = np.zeros_like(a)
        axes = np.stack(
            [
                np.broadcast_to(np.array([1.0, 0.0, 0.0]), (len(a), 3)),
                np.stack([zeros, ca, sa], -1),
                np.stack([sb, -sa * cb, ca * cb], -1),
            ],
            1,
        )  # (N, 3 angles, 3) in the collar's frame
        axes = (self.collar[:, None] @ axes[..., None])[..., 0]
        signs = np.stack([-np.ones_like(m), m, m], -1)
        arm_from = np.stack([at - self.shoulder_at, wrist - self.shoulder_at], 1)  # (N, 2, 3)
        turned = signs[:, None, :, None] * np.cross(axes[:, None], arm_from[:, :, None])  # (N, 2, 3, 3)
        bend_axis = upper @ np.stack([zeros, np.cos(elbow_x), np.sin(elbow_x)], -1)[..., None]
        bend = -m[:, None] * np.cross(bend_axis[..., 0], wrist - at)
        jacobian_at = np.concatenate([np.swapaxes(turned[:, 0], -1, -2), np.zeros((len(a), 3, 1))], -1)
        jacobian_wrist = np.concatenate([np.swapaxes(turned[:, 1], -1, -2), bend[..., None]], -1)
        return at, wrist, jacobian_at, jacobian_wrist


def _euler(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Rotation matrices Rx(a) @ Ry(b) @ Rz(c) (..., 3, 3), written out (rotations.euler_xyz, faster)."""
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    out = np.empty(a.shape + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = cb * cc, -cb * sc, sb
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2] = ca * sc + sa * sb * cc, ca * cc - sa * sb * sc, -sa * cb
    out[..., 2, 0], out[..., 2, 1], out[..., 2, 2] = sa * sc - ca * sb * cc, sa * cc + ca * sb * sc, ca * cb
    return out


@dataclass
class Reach:
    """One arm's goal: its wrist on world targets (T, 3) where weight (T,) is 1, the solved angles blended
    with the track's own by weight in between. `prefer` (T, 4) or (4,): the preferred shoulder forward
    raise, twist, side raise and elbow bend (default: the track's own); `elbow` (T, 3): world points the
    elbow leans towards (a softer goal than the wrist's, which decides where the elbow points)."""

    side: int
    target: np.ndarray
    weight: np.ndarray
    prefer: np.ndarray | None = None
    elbow: np.ndarray | None = None


def reach_to(
    track: Track,
    side: int,
    target: np.ndarray,
    weight: np.ndarray,
    prefer: np.ndarray | None = None,
    elbow: np.ndarray | None = None,
) -> None:
    """Put the wrist of arm `side` on world targets: see Reach."""
    reach_all(track, [Reach(side, target, weight, prefer, elbow)])


def reach_all(track: Track, reaches: list[Reach]) -> None:
    """Solve several arms' goals (see Reach) together, each arm's angles written into the track."""
    rotation, position = chest_frames(track)
    inverse = np.swapaxes(rotation, -1, -2)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("frame", "side", "goal", "elbow", "scale", "prefer")}
    for reach in reaches:
        side = reach.side
        active = np.flatnonzero(reach.weight > 1e-6)
        own = np.concatenate([track.body[:, SHOULDERS[side], :], track.body[:, ELBOWS[side], 1:2]], -1)
        prefer = own if reach.prefer is None else np.broadcast_to(np.asarray(reach.prefer, float), own.shape)
        local = (inverse @ (reach.target - position)[..., None])[..., 0]
        elbow = local if reach.elbow is None else (inverse @ (np.broadcast_to(reach.elbow, reach.target.shape)
                                                             - position)[..., None])[..., 0]  # fmt: skip
        parts["frame"].append(active)
        parts["side"].append(np.full(len(active), side))
        parts["goal"].append(local[active])
        parts["elbow"].append(elbow[active])
        parts["scale"].append(np.full(len(active), 0.0 if reach.elbow is None else _ELBOW_WEIGHT))
        parts["prefer"].append(prefer[active])
    frame, sides, goal, elbow_goal, scale, prefer = (np.concatenate(parts[k]) for k in parts)
    if not len(frame):
        return
    arm = _Arm(track.body[frame], sides.astype(int))

    def terms(q: np.ndarray, soft: float, derivatives: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """What is left to reach (the wrist's miss, then the elbow's scaled by `soft`) and its Jacobian."""
        values = arm.solve_terms(q, derivatives)
        at, wrist = values[:2]
        weight = (math.sqrt(soft) * scale)[:, None]
        miss = np.concatenate([goal - wrist, weight * (elbow_goal - at)], -1)
        if not derivatives:
            return miss, None
        return miss, np.concatenate([values[3], weight[..., None] * values[2]], 1)

    q = np.clip(prefer.copy(), _LOW, _HIGH)
    damping = np.full((len(frame), 1, 1), 1e-3)
    for iteration in range(_ITERATIONS):
        # The preferred pose and the elbow's goal choose the solution; the last iterations then meet the
        # wrist's target exactly wherever it can be reached.
        soft = 1.0 if iteration < _ITERATIONS - _FINAL else 1e-4
        pull = _PULL * soft
        miss, jacobian = terms(q, soft, True)
        current = (miss**2).sum(-1) + pull * ((q - prefer) ** 2).sum(-1)
        jt = np.swapaxes(jacobian, -1, -2)
        normal = jt @ jacobian + (pull + damping) * np.eye(4)
        rhs = (jt @ miss[..., None])[..., 0] - pull * (q - prefer)
        delta = np.linalg.solve(normal, rhs[..., None])[..., 0]
        delta *= np.minimum(1.0, 0.4 / np.maximum(np.abs(delta).max(-1, keepdims=True), 1e-12))
        trial = np.clip(q + delta, _LOW, _HIGH)
        trial_cost = (terms(trial, soft, False)[0] ** 2).sum(-1) + pull * ((trial - prefer) ** 2).sum(-1)
        better = trial_cost < current
        q = np.where(better[:, None], trial, q)
        damping = np.where(better[:, None, None], damping * 0.3, damping * 10.0).clip(1e-7, 1e3)
    start = 0
    for reach, active in zip(reaches, parts["frame"], strict=True):
        solved, start = q[start : start + len(active)], start + len(active)
        w = reach.weight[active, None]
        shoulder, elbow_joint = SHOULDERS[reach.side], ELBOWS[reach.side]
        track.body[active, shoulder, :] = (1 - w) * track.body[active, shoulder, :] + w * solved[:, :3]
        track.body[active, elbow_joint, 1] = (1 - w[:, 0]) * track.body[active, elbow_joint, 1] + w[:, 0] * solved[:, 3]


def body_points(track: Track, lateral: np.ndarray, height: np.ndarray, ahead: np.ndarray) -> np.ndarray:
    """World points (T, 3) given in the pelvis's ground frame: to its left, above the floor, ahead."""
    lateral, height, ahead = (np.broadcast_to(np.asarray(v, dtype=np.float64), (track.frames,)) for v in
                              (lateral, height, ahead))  # fmt: skip
    xz = track.root_xz + in_world(track.heading, lateral, ahead)
    return np.stack([xz[:, 0], height, xz[:, 1]], -1)


def shoulder_positions(track: Track, side: int) -> np.ndarray:
    """World shoulder positions (T, 3) of a track as the rig poses it."""
    rotation, position = chest_frames(track)
    collar = _joint_rotation(track.body, COLLARS[side])
    at = OFFSETS[COLLARS[side]] + collar @ OFFSETS[SHOULDERS[side]]
    return position + (rotation @ at[..., None])[..., 0]


def wrist_positions(track: Track, side: int) -> np.ndarray:
    """World wrist positions (T, 3) of a track, from the numpy arm chain (what FK gives)."""
    rotation, position = chest_frames(track)
    wrist = _chain(track.body, side)[1]
    return position + (rotation @ wrist[..., None])[..., 0]
