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
_ITERATIONS = 24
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
    """The wrist of one arm in the chest's frame as a function of q (shoulder angles, elbow bend), the
    collar and the elbow's other angles held as they are."""

    def __init__(self, body: np.ndarray, side: int) -> None:
        self.mirror = 1.0 if side == 0 else -1.0
        self.collar = _joint_rotation(body, COLLARS[side])
        self.shoulder_at = OFFSETS[COLLARS[side]] + self.collar @ OFFSETS[SHOULDERS[side]]
        self.elbow_xz = body[:, ELBOWS[side], [0, 2]]
        self.upper_bone, self.fore_bone = OFFSETS[ELBOWS[side]], OFFSETS[WRISTS[side]]

    def joints(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Elbow and wrist (..., N, 3) in the chest's frame for q (..., N, 4)."""
        m = self.mirror
        shoulder = _euler(-q[..., 0], m * q[..., 1], m * (q[..., 2] - np.pi / 2))
        elbow = _euler(np.broadcast_to(self.elbow_xz[:, 0], q.shape[:-1]), -m * q[..., 3],
                       np.broadcast_to(m * self.elbow_xz[:, 1], q.shape[:-1]))  # fmt: skip
        upper = self.collar @ shoulder
        at = self.shoulder_at + upper @ self.upper_bone
        return at, at + (upper @ elbow) @ self.fore_bone


def _euler(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Rotation matrices Rx(a) @ Ry(b) @ Rz(c) (..., 3, 3), written out (rotations.euler_xyz, faster)."""
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    out = np.empty(a.shape + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = cb * cc, -cb * sc, sb
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2] = ca * sc + sa * sb * cc, ca * cc - sa * sb * sc, -sa * cb
    out[..., 2, 0], out[..., 2, 1], out[..., 2, 2] = sa * sc - ca * sb * cc, sa * cc + ca * sb * sc, ca * cb
    return out


def reach_to(
    track: Track,
    side: int,
    target: np.ndarray,
    weight: np.ndarray,
    prefer: np.ndarray | None = None,
    elbow: np.ndarray | None = None,
) -> None:
    """Put the wrist of arm `side` on world targets (T, 3) where weight (T,) is 1, blending the solved
    angles with the track's own by weight in between. `prefer` (T, 4) or (4,): the preferred shoulder
    forward raise, twist, side raise and elbow bend (default: the track's own); `elbow` (T, 3): world
    points the elbow leans towards (a softer goal than the wrist's, which decides where the elbow points)."""
    frames = track.frames
    active = np.flatnonzero(weight > 1e-6)
    if not len(active):
        return
    rotation, position = chest_frames(track)
    inverse = np.swapaxes(rotation, -1, -2)[active]
    goal = (inverse @ (target[active] - position[active])[..., None])[..., 0]
    if elbow is not None:
        elbow_goal = (inverse @ (np.broadcast_to(elbow, target.shape)[active] - position[active])[..., None])[..., 0]
    own = np.concatenate([track.body[:, SHOULDERS[side], :], track.body[:, ELBOWS[side], 1:2]], -1)
    prefer = own if prefer is None else np.broadcast_to(np.asarray(prefer, dtype=np.float64), (frames, 4))
    prefer = prefer[active]
    arm = _Arm(track.body[active], side)

    def residual(q: np.ndarray, soft: float) -> np.ndarray:
        """What is left to reach: the wrist's miss, then (scaled by `soft`) the elbow's."""
        at, wrist = arm.joints(q)
        if elbow is None:
            return goal - wrist
        return np.concatenate([goal - wrist, math.sqrt(soft) * _ELBOW_WEIGHT * (elbow_goal - at)], -1)

    q = np.clip(prefer.copy(), _LOW, _HIGH)
    damping = np.full((len(active), 1, 1), 1e-3)
    step = 1e-5
    for iteration in range(_ITERATIONS):
        # The preferred pose and the elbow's goal choose the solution; the last iterations then meet the
        # wrist's target exactly wherever it can be reached.
        soft = 1.0 if iteration < _ITERATIONS - _FINAL else 1e-4
        pull = _PULL * soft
        miss = residual(q, soft)
        current = (miss**2).sum(-1) + pull * ((q - prefer) ** 2).sum(-1)
        jacobian = np.moveaxis((miss - residual(q + step * np.eye(4)[:, None], soft)) / step, 0, -1)
        jt = np.swapaxes(jacobian, -1, -2)
        normal = jt @ jacobian + (pull + damping) * np.eye(4)
        rhs = (jt @ miss[..., None])[..., 0] - pull * (q - prefer)
        delta = np.linalg.solve(normal, rhs[..., None])[..., 0]
        delta *= np.minimum(1.0, 0.4 / np.maximum(np.abs(delta).max(-1, keepdims=True), 1e-12))
        trial = np.clip(q + delta, _LOW, _HIGH)
        trial_cost = (residual(trial, soft) ** 2).sum(-1) + pull * ((trial - prefer) ** 2).sum(-1)
        better = trial_cost < current
        q = np.where(better[:, None], trial, q)
        damping = np.where(better[:, None, None], damping * 0.3, damping * 10.0).clip(1e-7, 1e3)
    w = weight[active, None]
    track.body[active, SHOULDERS[side], :] = (1 - w) * own[active, :3] + w * q[:, :3]
    track.body[active, ELBOWS[side], 1] = (1 - w[:, 0]) * own[active, 3] + w[:, 0] * q[:, 3]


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
