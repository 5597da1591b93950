"""Changing a motion's frame rate by time: frame k of the result is at k / fps seconds.

Positions are interpolated linearly; a skeletal motion's local rotations on the sphere (slerp), so
every resampled frame is a pose of the same skeleton and its bones keep their lengths.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from keytween.errors import InputError
from keytween.limits import MAX_FPS, MAX_FRAMES, MIN_FPS
from keytween.motion import Motion
from keytween.rotations import rotmat_to_rotvec, rotvec_to_rotmat


def resample_joints(joints: np.ndarray, source_fps: float, target_fps: float) -> np.ndarray:
    """Joints (frames, J, 3) resampled to another frame rate by linear interpolation of positions.

    The result covers the same time span: frame k is at k / target_fps seconds, up to the last source frame.
    """
    joints = np.asarray(joints)
    check_fps(target_fps)
    if target_fps == source_fps or len(joints) < 2:
        return joints.copy()
    lower, upper, weight = resample_positions(len(joints), source_fps, target_fps)
    weight = weight[:, None, None]
    return ((1.0 - weight) * joints[lower] + weight * joints[upper]).astype(joints.dtype)


def check_fps(fps: float, what: str = "the target frame rate") -> float:
    """fps as a float, refused unless MIN_FPS <= fps <= MAX_FPS."""
    if not (isinstance(fps, int | float) and math.isfinite(fps) and MIN_FPS <= fps <= MAX_FPS):
        raise InputError(f"{what} must be a number from {MIN_FPS:g} to {MAX_FPS:g} fps, got {fps!r}")
    return float(fps)


def resample_positions(
    frames: int, source_fps: float, target_fps: float, count: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each frame of a clip of `frames` frames resampled from source_fps to target_fps: the source frames
    before and after it and the weight of the after. The result has `count` frames (default: those up to the
    last source frame); frames past the last source frame hold it."""
    check_fps(target_fps)
    step = source_fps / target_fps
    if count is None:
        count = int(math.floor((frames - 1) / step + 1e-9)) + 1
    if count > MAX_FRAMES:
        raise InputError(
            f"resampling {frames} frames from {source_fps:g} to {target_fps:g} fps makes {count} frames; "
            f"the limit is {MAX_FRAMES:,}"
        )
    # Multiplying whole frame numbers by the step keeps integer ratios (120 -> 20) on exact source frames.
    positions = np.arange(count) * step
    lower = np.minimum(np.floor(positions + 1e-9).astype(np.int64), frames - 1)
    upper = np.minimum(lower + 1, frames - 1)
    return lower, upper, np.clip(positions - lower, 0.0, 1.0)


def resample_pose(motion: Motion, fps: float) -> Motion:
    """A skeletal motion (or the one Motion.skeletal gives) resampled to fps: local rotations interpolated
    on the sphere (slerp), the root path linearly, so every resampled frame is a pose of the same skeleton."""
    check_fps(fps)
    skeletal = motion.skeletal()
    lower, upper, weight = resample_positions(skeletal.num_frames, skeletal.fps, fps)
    rotations = torch.as_tensor(skeletal.rotations)
    start = rotations[lower]
    turn = rotmat_to_rotvec(start.transpose(-1, -2) @ rotations[upper])  # the shortest arc
    between = start @ rotvec_to_rotmat(turn * torch.as_tensor(weight)[:, None, None])
    root = skeletal.joints[:, 0].astype(np.float64)
    path = (1 - weight[:, None]) * root[lower] + weight[:, None] * root[upper]
    return Motion.from_pose(between.numpy(), path, skeletal.skeleton, fps, motion.text)


def resample_motion(motion: Motion, fps: float, exact: float = 1e-3) -> Motion:
    """A motion at another frame rate, covering the same time span; its keyframes are dropped (their
    frames no longer exist). A motion that a skeleton poses within `exact` metres (its bones keep their
    lengths) is resampled as poses of that skeleton (resample_pose), any other by its joints."""
    check_fps(fps)
    resample_positions(motion.num_frames, motion.fps, fps)  # refuses a result over the frame limit first
    if fps == motion.fps:
        return motion
    skeletal = motion.skeletal()
    if np.abs(skeletal.joints - motion.joints).max() <= exact:
        return resample_pose(skeletal, fps)
    return Motion(resample_joints(motion.joints, motion.fps, fps), fps, motion.text)
