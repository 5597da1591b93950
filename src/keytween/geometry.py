"""World-joint geometry every layer shares: the joints check, the body's heading (one rule, NumPy or
torch), headings as directions and turns, and rotation about the vertical.

The heading rule: across = (r_hip - l_hip) + (r_shoulder - l_shoulder), forward = up x across, heading
= atan2(forward_x, forward_z) (0 faces +Z, pi/2 faces +X). HumanML3D's features build their root frame
on the same rule with the hip term's sign flipped (its IK unpacks the hips swapped); that variant is the
rule "humanml3d-root" here, so the feature code and the sampler's keyframe targets use it by name
rather than by a copy of the arithmetic. The rule "hips" leaves the shoulders out: the physical checks
of actions (a turn of the pelvis, not of the chest) read it.
"""

from __future__ import annotations

import math
from typing import Literal, TypeVar

import numpy as np
import torch

from keytween.errors import InputError
from keytween.filters import gaussian_filter1d
from keytween.skeleton import FACE_JOINTS, NUM_JOINTS

ArrayT = TypeVar("ArrayT", np.ndarray, torch.Tensor)
HeadingRule = Literal["body", "humanml3d-root", "hips"]
# The facing of a clip smoothed over time, as HumanML3D smooths it: a Gaussian of this sigma (frames).
FACING_SMOOTHING_SIGMA = 20.0
# Per joint of FACE_JOINTS (r_hip, l_hip, r_shoulder, l_shoulder), its sign in the across vector.
_ACROSS_SIGNS: dict[str, tuple[float, float, float, float]] = {
    "body": (1.0, -1.0, 1.0, -1.0),
    "humanml3d-root": (-1.0, 1.0, 1.0, -1.0),
    "hips": (1.0, -1.0, 0.0, 0.0),
}


def check_joints(joints: np.ndarray | torch.Tensor, min_frames: int = 1, name: str = "joints") -> None:
    """Raise InputError unless joints is a finite (frames, 22, 3) array with enough frames."""
    shape = tuple(joints.shape)
    if len(shape) != 3 or shape[1:] != (NUM_JOINTS, 3):
        raise InputError(f"{name} must have shape (frames, 22, 3), got {shape}")
    if shape[0] < min_frames:
        raise InputError(f"{name} has {shape[0]} frame(s); at least {min_frames} are needed")
    real = not joints.is_complex() if isinstance(joints, torch.Tensor) else np.asarray(joints).dtype.kind in "biuf"
    if not real:
        raise InputError(f"{name} must hold real numbers, not {joints.dtype} values")
    finite = torch.isfinite(joints).all() if isinstance(joints, torch.Tensor) else np.isfinite(joints).all()
    if not bool(finite):
        raise InputError(f"{name} contains NaN or infinite values")


# ------------------------------------------------------------------------------------------ heading
def across_weights(rule: HeadingRule = "body") -> np.ndarray:
    """(22,) each joint's weight in the across vector of the rule (the across vector is their weighted sum:
    the solve differentiates the facing through it)."""
    if rule not in _ACROSS_SIGNS:
        raise InputError(f"unknown heading rule '{rule}'; choose one of {', '.join(_ACROSS_SIGNS)}")
    weights = np.zeros(NUM_JOINTS)
    weights[list(FACE_JOINTS)] = _ACROSS_SIGNS[rule]
    return weights


def across_vectors(joints: ArrayT, rule: HeadingRule = "body") -> ArrayT:
    """The hips-and-shoulders across vectors (..., 3) of poses (..., 22, 3), NumPy arrays or tensors."""
    weights = across_weights(rule)
    if isinstance(joints, torch.Tensor):
        return (torch.as_tensor(weights).to(joints)[:, None] * joints).sum(-2)
    return (weights[:, None] * joints).sum(-2)


def body_headings(joints: ArrayT, rule: HeadingRule = "body") -> ArrayT:
    """Headings (...,) in radians of poses (..., 22, 3) by the heading rule, NumPy arrays or tensors
    (differentiable); 0 where the rule is undefined (hips and shoulders aligned with the up axis)."""
    across = across_vectors(joints, rule)
    # forward = up x across = (across_z, 0, -across_x)
    if isinstance(across, torch.Tensor):
        return torch.atan2(across[..., 2], -across[..., 0])
    return np.arctan2(across[..., 2], -across[..., 0])


def facing_directions(joints: np.ndarray, rule: HeadingRule = "body") -> np.ndarray:
    """Unit forward directions (..., 3) in the ground plane of poses (..., 22, 3); InputError where the
    heading is undefined."""
    across = across_vectors(np.asarray(joints, dtype=np.float64), rule)
    forward = np.stack([across[..., 2], np.zeros_like(across[..., 0]), -across[..., 0]], axis=-1)
    norm = np.linalg.norm(forward, axis=-1, keepdims=True)
    if np.any(norm < 1e-8):
        raise InputError("the facing direction is undefined: hips and shoulders are aligned with the up axis")
    return forward / norm


def heading_angles(forward: ArrayT) -> ArrayT:
    """Heading (radians) of ground-plane directions (..., 3): 0 faces +Z, +pi/2 faces +X."""
    if isinstance(forward, torch.Tensor):
        return torch.atan2(forward[..., 0], forward[..., 2])
    return np.arctan2(forward[..., 0], forward[..., 2])


def facing_headings(joints: np.ndarray, smooth: bool = False) -> np.ndarray:
    """Per-frame body heading of a clip (frames, 22, 3) (InputError where undefined), optionally smoothed
    over time as HumanML3D smooths it (Gaussian, sigma 20 frames)."""
    forward = facing_directions(joints)
    if smooth and len(forward) > 1:
        forward = gaussian_filter1d(forward, FACING_SMOOTHING_SIGMA, axis=0)
        forward = forward / np.linalg.norm(forward, axis=-1, keepdims=True)
    return heading_angles(forward)


def heading_vectors(headings: torch.Tensor) -> torch.Tensor:
    """Unit forward directions (..., 3) of headings (...,) in radians (0 faces +Z, pi/2 faces +X)."""
    return torch.stack([torch.sin(headings), torch.zeros_like(headings), torch.cos(headings)], dim=-1)


def heading_change(target: ArrayT, current: ArrayT) -> ArrayT:
    """The turn (radians, in [-pi, pi)) from headings current to headings target."""
    if isinstance(target, torch.Tensor):
        return torch.remainder(target - current + math.pi, 2 * math.pi) - math.pi
    return np.remainder(np.asarray(target) - current + math.pi, 2 * math.pi) - math.pi


# ----------------------------------------------------------------------------------- about vertical
def rotate_y(vectors: ArrayT, angle: ArrayT | float) -> ArrayT:
    """Rotate vectors (..., 3) about +Y by angle (...) radians (0 leaves them, pi/2 turns +Z to +X): NumPy
    arrays or tensors."""
    if isinstance(vectors, torch.Tensor):
        c, s = torch.cos(angle), torch.sin(angle)
        x, y, z = vectors[..., 0], vectors[..., 1], vectors[..., 2]
        return torch.stack([c * x + s * z, y, -s * x + c * z], dim=-1)
    c, s = np.cos(angle), np.sin(angle)
    x, y, z = vectors[..., 0], vectors[..., 1], vectors[..., 2]
    return np.stack([c * x + s * z, y, -s * x + c * z], axis=-1)


def yaw_matrices(angle: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) about +Y."""
    c, s = np.cos(angle), np.sin(angle)
    zero, one = np.zeros_like(angle), np.ones_like(angle)
    return np.stack([np.stack([c, zero, s], -1), np.stack([zero, one, zero], -1), np.stack([-s, zero, c], -1)], -2)
