"""The rig: channels to local rotations (analytic two-bone IK per leg, so a toe lands exactly on its
target; Euler angles for the rest) and to world joints by keytween's forward kinematics."""

from __future__ import annotations

import math
from dataclasses import fields, replace

import numpy as np
import torch
from scipy.ndimage import gaussian_filter1d, maximum_filter1d

from keytween.data.procedural.body import (
    ANKLES,
    ELBOWS,
    HIP_OFFSETS,
    HIPS,
    KNEES,
    OFFSETS,
    PLANTED_HEIGHT,
    REACH,
    RIGHT_UPPER,
    SHIN,
    SHOULDERS,
    SIDE,
    THIGH,
    TOE_OFFSET,
    UPPER_BODY,
)
from keytween.data.procedural.rotations import euler_xyz, rot_x
from keytween.data.procedural.tracks import Track
from keytween.geometry import yaw_matrices
from keytween.skeleton import forward_kinematics


# ------------------------------------------------------------------------------------- the rig
def unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _reach_drop(hip: np.ndarray, ankle: np.ndarray, planted: np.ndarray) -> np.ndarray:
    """How far (T,) the pelvis must come down for every planted foot (T, 2) to be within reach of its hip.

    A foot in the air does not lower the pelvis: if it is out of reach the leg points straight at it.
    """
    delta = hip - ankle
    horizontal = delta[..., 0] ** 2 + delta[..., 2] ** 2
    limit = np.sqrt(np.maximum((REACH * (THIGH + SHIN)) ** 2 - horizontal, 0.0))
    drop = np.where(planted, np.clip(delta[..., 1] - limit, 0.0, None), 0.0).max(-1)
    # Lowering smoothly (a bit early and late) keeps the pelvis free of kinks; the max keeps reach exact.
    smooth = gaussian_filter1d(maximum_filter1d(drop, size=7, mode="nearest"), 2.0, mode="nearest")
    return np.maximum(smooth, drop)


def _two_bone(hip: np.ndarray, ankle: np.ndarray, pole: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World rotations of thigh and shin (..., 3, 3) that put the ankle on its target, the knee bending
    towards the pole direction (...,3)."""
    offset = ankle - hip
    length = np.linalg.norm(offset, axis=-1, keepdims=True)
    along = offset / np.maximum(length, 1e-12)
    d = np.clip(length, abs(THIGH - SHIN) + 1e-6, (THIGH + SHIN) * (1 - 1e-6))
    x = (THIGH**2 - SHIN**2 + d**2) / (2 * d)
    h = np.sqrt(np.maximum(THIGH**2 - x**2, 0.0))
    bend = pole - (pole * along).sum(-1, keepdims=True) * along
    bend = unit(bend)
    knee = hip + x * along + h * bend
    thigh_dir = (knee - hip) / THIGH
    front = unit(bend - (bend * thigh_dir).sum(-1, keepdims=True) * thigh_dir)
    target = np.stack([thigh_dir, front, np.cross(thigh_dir, front)], -1)
    rest = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # columns: thigh, front, their cross
    thigh_rot = target @ rest.T
    # The knee is a hinge about the thigh frame's x axis: turn the rest shin onto the wanted one.
    shin_rest = OFFSETS[7] / SHIN
    shin_local = (np.swapaxes(thigh_rot, -1, -2) @ ((ankle - knee) / SHIN)[..., None])[..., 0]
    angle = np.arctan2(
        shin_rest[1] * shin_local[..., 2] - shin_rest[2] * shin_local[..., 1],
        shin_rest[1] * shin_local[..., 1] + shin_rest[2] * shin_local[..., 2],
    )
    return thigh_rot, thigh_rot @ rot_x(angle)


def body_euler(body: np.ndarray) -> np.ndarray:
    """Euler XYZ angles (..., 22, 3) of the local rotations from anatomical angles (see Track.body)."""
    euler = body.copy()
    euler[..., SHOULDERS, 0] = -body[..., SHOULDERS, 0]
    euler[..., SHOULDERS, 2] = body[..., SHOULDERS, 2] - math.pi / 2
    euler[..., ELBOWS, 1] = -body[..., ELBOWS, 1]
    euler[..., RIGHT_UPPER, 1:] *= -1.0  # the right side mirrors the left across the body's plane
    return euler


def rig(track: Track) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations (T, 22, 3, 3) and root positions (T, 3) for a track; FK of them puts each toe on
    its target (the pelvis comes down where a leg could not reach otherwise)."""
    frames = track.frames
    pelvis_rot = yaw_matrices(track.heading) @ euler_xyz(track.pelvis)
    root = np.stack([track.root_xz[:, 0], track.root_y, track.root_xz[:, 1]], -1)
    foot_rot = yaw_matrices(track.foot_yaw) @ rot_x(track.foot_pitch)
    ankle = track.toe - (foot_rot @ TOE_OFFSET)
    hip = root[:, None] + (pelvis_rot[:, None] @ HIP_OFFSETS[..., None])[..., 0]
    drop = _reach_drop(hip, ankle, track.toe[..., 1] < PLANTED_HEIGHT)
    root[:, 1] -= drop
    hip[..., 1] -= drop[:, None]
    knee_yaw = track.foot_yaw + SIDE * track.knee_out
    pole = np.stack([np.sin(knee_yaw), np.full_like(knee_yaw, 0.5), np.cos(knee_yaw)], -1)
    thigh_rot, shin_rot = _two_bone(hip, ankle, pole)

    local = np.broadcast_to(np.eye(3), (frames, 22, 3, 3)).copy()
    local[:, 0] = pelvis_rot
    upper = list(UPPER_BODY)
    local[:, upper] = euler_xyz(body_euler(track.body)[:, upper])
    local[:, list(HIPS)] = np.swapaxes(pelvis_rot, -1, -2)[:, None] @ thigh_rot
    local[:, list(KNEES)] = np.swapaxes(thigh_rot, -1, -2) @ shin_rot
    local[:, list(ANKLES)] = np.swapaxes(shin_rot, -1, -2) @ foot_rot
    return local, root


def track_frame(track: Track, index: int) -> Track:
    """A one-frame track."""
    return replace(track, **{f.name: getattr(track, f.name)[index : index + 1] for f in fields(track)})


def track_joints(track: Track) -> np.ndarray:
    """World joints (T, 22, 3) of a track, posed by keytween's forward kinematics."""
    local, root = rig(track)
    return forward_kinematics(torch.from_numpy(local), torch.from_numpy(root)).numpy()
