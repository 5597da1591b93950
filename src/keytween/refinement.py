"""Sampling-time refinement on absolute-layout features (unnormalized, (batch, frames, 263)).

- Constraints: world-space keyframes placed in the model's frame, turned into feature targets K and a
  mask m *against the current estimate* (a pinned joint's ric entries depend on the facing and root
  position at its frame, which may themselves be free).
- Trajectory refinement: the root's path is corrected segment by segment between root keyframes,
  distributing each end-point error over the segment's frames in proportion to their root speed
  (velocity ratio), so frames that stand still stay still; or uniformly (ablation).
- Imputation: x̄0 = m ⊙ K + (1 − m) ⊙ x̃0.
- Gradient guidance (OmniControl-style baseline): gradient steps on root velocities, yaw steps and
  ric entries against the world keyframe error; soft, with no imputation.

Which of them a sampling run uses is its keytween.sampling.RefinementMode; keytween.step_hooks wraps each
as a step hook, which the sampling loop (MotionGenerator._sample, keytween.pipeline) calls at every step.
Constraints is the sampler's view of the user's world-space keyframes (keytween.motion.Keyframes), its
mask m built by keytween.conditioning.feature_mask as training's is;
the path correction and the falloff are keytween.corrections', which the skeleton solve uses too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from keytween.conditioning import feature_mask
from keytween.corrections import correct_path, falloff_weights
from keytween.features import FEATURE_DIM, RIC, ROOT_Y, ROOT_YAW, features_to_joints
from keytween.geometry import body_headings, facing_headings, rotate_y
from keytween.motion import Keyframes
from keytween.skeleton import FACE_JOINTS, NUM_JOINTS


@dataclass(frozen=True)
class Placement:
    """A rigid move about +Y: canonical = rotY(-theta) (world - offset), heading_c = heading - theta."""

    theta: float = 0.0
    offset_x: float = 0.0
    offset_z: float = 0.0

    def to_canonical(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 3) in the model's frame."""
        moved = np.asarray(points, np.float64) - np.array([self.offset_x, 0.0, self.offset_z])
        return rotate_y(moved, -self.theta)

    def to_world(self, points: np.ndarray) -> np.ndarray:
        """Model-frame points (..., 3) in the world."""
        return rotate_y(np.asarray(points, np.float64), self.theta) + np.array([self.offset_x, 0.0, self.offset_z])

    @classmethod
    def for_keyframes(cls, keyframes: Keyframes) -> Placement:
        """Where to put the model's origin so the keyframes look like its training data (start near the
        origin, facing +Z): at the first keyframe that pins joints, turned by its facing."""
        if len(keyframes) == 0:
            return cls()
        rows = [r for r in range(len(keyframes)) if keyframes.joint_mask[r].any()]
        if not rows:
            return cls()
        row = rows[0]
        mask = keyframes.joint_mask[row]
        anchor = keyframes.positions[row, 0] if mask[0] else keyframes.positions[row, mask].mean(0)
        theta = 0.0
        if keyframes.facing_mask[row]:
            theta = float(keyframes.facing[row])
        elif mask[list(FACE_JOINTS)].all():
            theta = float(facing_headings(keyframes.positions[row][None])[0])
        else:
            roots = [r for r in range(len(keyframes)) if keyframes.joint_mask[r, 0]]
            if len(roots) >= 2:
                travel = keyframes.positions[roots[-1], 0] - keyframes.positions[roots[0], 0]
                if math.hypot(travel[0], travel[2]) > 0.3:
                    theta = math.atan2(travel[0], travel[2])
        return cls(theta, float(anchor[0]), float(anchor[2]))


class Constraints:
    """Keyframes in the model's frame, dense over `length` frames, ready to build K and m."""

    def __init__(self, keyframes: Keyframes, length: int, placement: Placement, device="cpu"):
        keyframes.check_length(length)
        positions, mask, facing, facing_mask = keyframes.dense(length)
        self.length = length
        self.placement = placement
        self.positions = torch.as_tensor(placement.to_canonical(positions), dtype=torch.float64, device=device)
        self.joint_mask = torch.as_tensor(mask, device=device)
        # A full pose without a stated facing gets the one its hips and shoulders give (as the features
        # define the root frame: HumanML3D's IK rule, see features.root_headings).
        full = mask.all(axis=1) & ~facing_mask
        facing = facing - placement.theta
        if full.any():
            derived = body_headings(self.positions.cpu().numpy(), rule="humanml3d-root")
            facing = np.where(full, derived, facing)
            facing_mask = facing_mask | full
        self.facing = torch.as_tensor(facing, dtype=torch.float64, device=device)
        self.facing_mask = torch.as_tensor(facing_mask, device=device)
        self.root_frames = torch.nonzero(self.joint_mask[:, 0]).flatten().tolist()
        self._masks: dict[tuple, torch.Tensor] = {}
        self._falloffs: dict[tuple, list[tuple[torch.Tensor, torch.Tensor]]] = {}

    @property
    def empty(self) -> bool:
        """True when nothing is pinned."""
        return not bool(self.joint_mask.any() or self.facing_mask.any())

    def mask(self, batch: int, frames: int, dtype=torch.float32) -> torch.Tensor:
        """m (batch, frames, 263): 1 on every pinned entry (frames beyond `length` are free). Built once per
        shape: the sampling loop asks for it at every step. Callers must not modify it."""
        key = (batch, frames, dtype)
        if key not in self._masks:
            self._masks[key] = self._build_mask(frames, dtype).expand(batch, frames, FEATURE_DIM)
        return self._masks[key]

    def falloff(self, frames: int, radius: float) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """For spread_corrections: (channels, falloff_weights) per pattern of keyed frames shared by some
        of the 263 channels. Built once per shape and radius: the sampling loop asks at every step."""
        key = (frames, float(radius))
        if key not in self._falloffs:
            mask = self.mask(1, frames, torch.float64)[0] > 0  # (frames, 263)
            patterns, channel_pattern = torch.unique(mask.T, dim=0, return_inverse=True)
            self._falloffs[key] = [
                (torch.nonzero(channel_pattern == p).flatten(), falloff_weights(keyed, radius))
                for p, keyed in enumerate(patterns)
                if keyed.any()
            ]
        return self._falloffs[key]

    def _build_mask(self, frames: int, dtype) -> torch.Tensor:
        m = torch.zeros(frames, FEATURE_DIM, dtype=dtype, device=self.positions.device)
        m[: self.length] = feature_mask(self.joint_mask, self.facing_mask).to(dtype)
        return m

    def targets(self, estimate: torch.Tensor) -> torch.Tensor:
        """K (batch, frames, 263) against the estimate: pinned facing/root as stated, pinned joints'
        ric entries computed with the facing and root the output will have at their frame."""
        n = self.length
        est = estimate[:, :n].double()
        target = torch.zeros_like(estimate, dtype=torch.float64)
        # Facing: -heading / 2, the representative (mod pi) closest to the estimate's cumulative yaw.
        yaw_target = -self.facing / 2
        yaw_target = yaw_target + math.pi * torch.round((est[..., ROOT_YAW] - yaw_target) / math.pi)
        yaw = torch.where(self.facing_mask, yaw_target, est[..., ROOT_YAW])
        pinned_root = self.joint_mask[:, 0]
        root_x = torch.where(pinned_root, self.positions[:, 0, 0], est[..., 1])
        root_z = torch.where(pinned_root, self.positions[:, 0, 2], est[..., 2])
        root_y = torch.where(pinned_root, self.positions[:, 0, 1], est[..., ROOT_Y])
        target[:, :n, ROOT_YAW], target[:, :n, 1], target[:, :n, 2], target[:, :n, ROOT_Y] = yaw, root_x, root_z, root_y
        local = self.positions[:, 1:].expand(est.shape[0], n, NUM_JOINTS - 1, 3).clone()
        local[..., 0] -= root_x[..., None]
        local[..., 2] -= root_z[..., None]
        target[:, :n, RIC] = rotate_y(local, 2.0 * yaw[..., None]).reshape(est.shape[0], n, -1)
        return target.to(estimate.dtype)

    def impute(self, estimate: torch.Tensor) -> torch.Tensor:
        """x̄0 = m ⊙ K + (1 − m) ⊙ estimate."""
        mask = self.mask(estimate.shape[0], estimate.shape[1], estimate.dtype)
        return mask * self.targets(estimate) + (1 - mask) * estimate

    def world_targets(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Pinned world positions in the model's frame (length, 22, 3) and the mask (length, 22)."""
        return self.positions, self.joint_mask


def spread_corrections(estimate: torch.Tensor, constraints: Constraints, radius: float) -> torch.Tensor:
    """The estimate (batch, frames, 263) moved towards the keyframes around them as well as at them: each
    constrained entry's correction (target − estimate at its frame) is added to the same feature at
    the frames within `radius` frames, with falloff_weights. Imputation afterwards is unchanged
    (keyed entries already equal their targets); the frames around a moved keyframe follow it
    smoothly instead of leaving it as a one-frame jump. Used by editing, where sampling otherwise
    retraces the source everywhere but at the keyframes."""
    if radius <= 0 or constraints.empty:
        return estimate
    mask = constraints.mask(1, estimate.shape[1], torch.float64)[0]  # (frames, 263)
    delta = (constraints.targets(estimate).double() - estimate.double()) * mask
    spread = torch.zeros_like(delta)
    for channels, weights in constraints.falloff(estimate.shape[1], radius):
        spread[..., channels] = torch.einsum("nf,bfc->bnc", weights, delta[..., channels])
    return (estimate.double() + spread).to(estimate.dtype)


def refine_trajectory(
    features: torch.Tensor, constraints: Constraints, mode: str = "velocity-ratio", eps: float = 1e-6
) -> tuple[torch.Tensor, torch.Tensor]:
    """Root path corrected to pass through every root keyframe; returns (features, weights (batch, frames, 3)).
    The path of the features' root channels is corrected by correct_path."""
    keys = constraints.root_frames
    if not keys:
        return features, torch.zeros(*features.shape[:2], 3, dtype=torch.float64, device=features.device)
    root = torch.stack([features[..., 1], features[..., ROOT_Y], features[..., 2]], dim=-1).double()
    out, weights = correct_path(root, keys, constraints.positions[keys, 0], mode, eps)
    refined = features.clone()
    refined[..., 1], refined[..., ROOT_Y], refined[..., 2] = (
        out[..., 0].to(features.dtype),
        out[..., 1].to(features.dtype),
        out[..., 2].to(features.dtype),
    )
    return refined, weights


def gradient_guidance(
    features: torch.Tensor, constraints: Constraints, iterations: int = 10, step_size: float = 0.01
) -> torch.Tensor:
    """OmniControl-style soft guidance: gradient descent on root velocities, yaw steps and ric entries
    against the squared world error of the pinned joints (the root path is a cumulative sum, so a
    single frame's error spreads uniformly over all earlier velocities)."""
    positions, joint_mask = constraints.world_targets()
    if not joint_mask.any():
        return features
    n = constraints.length
    base = features.detach().double()
    start_root = base[:, :1, [1, 2]]
    root_steps = (base[:, 1:, [1, 2]] - base[:, :-1, [1, 2]]).clone().requires_grad_(True)
    yaw0 = base[:, :1, ROOT_YAW]
    yaw_steps = (base[:, 1:, ROOT_YAW] - base[:, :-1, ROOT_YAW]).clone().requires_grad_(True)
    rest = base[..., 3:].clone().requires_grad_(True)
    # Adam bounds each update by the step size, so a far-off estimate cannot blow up.
    optimizer = torch.optim.Adam([root_steps, yaw_steps, rest], lr=step_size)
    target = positions.to(base.dtype)
    weight = joint_mask.to(base.dtype)[None, ..., None]
    for _ in range(iterations):
        root_xz = torch.cat([start_root, start_root + torch.cumsum(root_steps, 1)], 1)
        yaw = torch.cat([yaw0, yaw0 + torch.cumsum(yaw_steps, 1)], 1)
        rebuilt = torch.cat([yaw[..., None], root_xz, rest], -1)
        joints = features_to_joints(rebuilt[:, :n], "absolute")
        loss = (((joints - target) ** 2) * weight).sum() / weight.sum()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        root_xz = torch.cat([start_root, start_root + torch.cumsum(root_steps, 1)], 1)
        yaw = torch.cat([yaw0, yaw0 + torch.cumsum(yaw_steps, 1)], 1)
        return torch.cat([yaw[..., None], root_xz, rest], -1).to(features.dtype)
