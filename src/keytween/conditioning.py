"""The conditioning pair of docs/design.md, "Keyframes": a matrix K and an explicit mask m over the
263 feature channels (absolute layout), with K = m * features.

feature_mask is the one place that says which channels pin a joint or the facing (pelvis: root x, z,
y in channels 1, 2, 3; facing: channel 0; joint j >= 1: its ric channels): training builds m from
keyframe selections with it (constraint_mask, feature_constraints), the sampler from world-space
keyframes (keytween.refinement.Constraints).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TypeVar

import numpy as np
import torch

from keytween.errors import InputError
from keytween.features import FEATURE_DIM, ROOT_XZ, ROOT_Y, ROOT_YAW, check_features, ric_slice
from keytween.keyframes import PELVIS, KeyframeSelection, check_motion_length
from keytween.skeleton import NUM_JOINTS

ArrayT = TypeVar("ArrayT", np.ndarray, torch.Tensor)


def _joint_channels() -> np.ndarray:
    """(22, 263) bool: the feature channels that pin each joint (pelvis: root x, z, y; others: ric)."""
    channels = np.zeros((NUM_JOINTS, FEATURE_DIM), dtype=bool)
    channels[PELVIS, ROOT_XZ] = True
    channels[PELVIS, ROOT_Y] = True
    for joint in range(1, NUM_JOINTS):
        channels[joint, ric_slice(joint)] = True
    return channels


JOINT_CHANNELS = _joint_channels()


def feature_mask(joint_mask: ArrayT, facing_mask: ArrayT) -> ArrayT:
    """(..., frames, 263) bool: the feature entries that pinned joints (..., frames, 22) and pinned facings
    (..., frames) fix, for NumPy arrays or tensors (on the masks' device)."""
    if isinstance(joint_mask, torch.Tensor):
        channels = torch.as_tensor(JOINT_CHANNELS, device=joint_mask.device, dtype=torch.float32)
        rows = joint_mask.to(torch.float32) @ channels > 0
        rows[..., ROOT_YAW] |= facing_mask.to(torch.bool)
        return rows
    rows = np.asarray(joint_mask, bool).astype(np.int64) @ JOINT_CHANNELS.astype(np.int64) > 0
    rows[..., ROOT_YAW] |= np.asarray(facing_mask, bool)
    return rows


def constraint_mask(length: int, selection: KeyframeSelection) -> np.ndarray:
    """The mask m (length, 263), float32 0/1: the feature entries that the selection pins."""
    length = check_motion_length(length)
    selection.check_length(length)
    mask = np.zeros((length, FEATURE_DIM), dtype=np.float32)
    mask[selection.frames] = feature_mask(selection.joint_mask, selection.facing_mask)
    return mask


def feature_constraints(features: np.ndarray, selection: KeyframeSelection) -> tuple[np.ndarray, np.ndarray]:
    """K and m (frames, 263), float32, of absolute-layout ground-truth features (frames, 263).

    m is 1 at the pinned entries (pelvis: channels 1, 2, 3; facing: channel 0; joint j >= 1: its ric
    channels) and 0 elsewhere; K = m * features, so K is 0 wherever m is.
    """
    check_features(features)
    features = np.asarray(features, dtype=np.float32)
    if features.ndim != 2:
        raise InputError(f"features must have shape (frames, {FEATURE_DIM}), got {features.shape}")
    mask = constraint_mask(len(features), selection)
    return mask * features, mask


def batch_feature_constraints(
    features: np.ndarray, selections: Sequence[KeyframeSelection]
) -> tuple[np.ndarray, np.ndarray]:
    """K and m (batch, frames, 263) for a batch of features (batch, frames, 263), one selection each."""
    check_features(features)
    features = np.asarray(features, dtype=np.float32)
    if features.ndim != 3 or len(features) != len(selections):
        raise InputError(
            f"need features (batch, frames, {FEATURE_DIM}) and one selection per clip, got "
            f"{features.shape} and {len(selections)} selections"
        )
    mask = np.stack([constraint_mask(features.shape[1], s) for s in selections])
    return mask * features, mask
