"""The field's Interp baseline: full-pose keys joined by spherical interpolation of local rotations.

The floor any in-betweener is measured against (LaFAN1's "Interp" row), and the motion generation falls
back to where the model would be further from a user's keys (keytween.pipeline.floor). Motion core: no
network, no feature format.
"""

from __future__ import annotations

import numpy as np
import roma
import torch

from keytween.errors import InputError
from keytween.motion import Keyframes
from keytween.skeleton import NUM_JOINTS, Skeleton, forward_kinematics, inverse_kinematics


def slerp_interpolation(keyframes: Keyframes, length: int) -> np.ndarray:
    """The field's Interp baseline (LaFAN1's "Interp" row): world joints (length, 22, 3) from full-pose keys.

    Inverse kinematics turns each key pose into local joint rotations and a root position, on the skeleton
    the key poses measure (Skeleton.from_joints: keytween's own for a clip retargeted onto it); between
    two keys every local rotation is spherically interpolated along the shorter arc and the root position
    linearly, and forward kinematics poses the body; before the first key and after the last the nearest
    key pose is held. A key's own rotations give that key back, so every key is met to float precision
    wherever the key poses fit one rigid skeleton. Joint positions carry no bone twist: IK gives each
    bone with one child its smallest swing from its parent's frame. Every keyframe must pin every joint.
    """
    keyframes.check_length(length)
    if length < 1:
        raise InputError(f"the length must be at least 1 frame, got {length}")
    if len(keyframes) == 0 or not keyframes.joint_mask.all():
        raise InputError("the Interp baseline needs keyframes that pin every joint (full poses)")
    frames = keyframes.frames
    offsets = torch.tensor(Skeleton.from_joints(keyframes.positions).offsets)
    local, root = inverse_kinematics(torch.as_tensor(keyframes.positions, dtype=torch.float64), offsets)
    quaternions = roma.rotmat_to_unitquat(local)  # (keys, 22, 4)
    time = np.arange(length)
    before = np.clip(np.searchsorted(frames, time, side="right") - 1, 0, len(frames) - 1)  # the key at or before
    after = np.minimum(before + 1, len(frames) - 1)
    span = np.maximum(frames[after] - frames[before], 1)
    fraction = torch.as_tensor(np.clip((time - frames[before]) / span, 0.0, 1.0))  # 0 at a key and beyond the ends
    rotations = torch.empty(length, NUM_JOINTS, 4, dtype=torch.float64)
    for key in np.unique(before):
        rows = torch.as_tensor(np.flatnonzero(before == key))
        following = min(key + 1, len(frames) - 1)
        rotations[rows] = roma.unitquat_slerp(quaternions[key], quaternions[following], fraction[rows])
    weight = fraction[:, None]
    roots = root[before] * (1 - weight) + root[after] * weight
    return forward_kinematics(roma.unitquat_to_rotmat(rotations), roots, offsets).numpy()
