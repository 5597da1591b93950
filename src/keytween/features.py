"""HumanML3D's 263-dim motion features, their absolute-root variant, and the conversions between them.

Layout per frame (HumanML3D, "relative"):
    [0]        root yaw velocity, as a *half* angle (radians; HumanML3D's arcsin of a quaternion's y)
    [1:3]      root x, z velocity, in the root's facing frame of the next frame
    [3]        root height
    [4:67]     "ric": joints 1..21 minus the root's x, z, rotated into the root's facing frame
    [67:193]   6D rotations (first two matrix columns) of joints 1..21, HumanML3D's bone convention
    [193:259]  velocities of all 22 joints, in the root's facing frame
    [259:263]  foot contacts: left ankle, left foot, right ankle, right foot

In the absolute variant channel 0 holds the cumulative half-angle yaw (so heading = -2 * channel 0)
and channels 1:3 the root's world x, z; the rest is unchanged. T joint frames give T-1 feature rows,
as in HumanML3D. Encoding works in float64 with NumPy/SciPy; decoding works in torch (differentiable,
batched) and accepts NumPy arrays too.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, TypeVar

import numpy as np
import torch

from keytween.errors import InputError
from keytween.files import save_tensors
from keytween.filters import gaussian_filter1d
from keytween.geometry import (
    FACING_SMOOTHING_SIGMA,
    across_vectors,
    check_joints,
    facing_headings,
    heading_angles,
    rotate_y,
    yaw_matrices,
)
from keytween.skeleton import KINEMATIC_CHAINS, LEFT_FOOT_JOINTS, NUM_JOINTS, RIGHT_FOOT_JOINTS, rotation_between

FEATURE_DIM = 263
ROOT_YAW = 0
ROOT_XZ = slice(1, 3)
ROOT_Y = 3
RIC = slice(4, 4 + (NUM_JOINTS - 1) * 3)  # 4:67
ROT = slice(RIC.stop, RIC.stop + (NUM_JOINTS - 1) * 6)  # 67:193
VEL = slice(ROT.stop, ROT.stop + NUM_JOINTS * 3)  # 193:259
CONTACT = slice(VEL.stop, VEL.stop + 4)  # 259:263

Layout = Literal["humanml3d", "absolute"]
LAYOUTS: tuple[str, ...] = ("humanml3d", "absolute")

# HumanML3D's foot-contact threshold on the squared per-frame displacement (m^2), at 20 fps.
FOOT_CONTACT_THRESHOLD = 0.002

# HumanML3D's rest bone directions (paramUtil's t2m_raw_offsets): the 6D rotation channels are the
# swing of each bone from this direction, relative to the previous bone of its kinematic chain.
RAW_BONE_DIRECTIONS = np.array(
    [
        [0, 0, 0],
        [1, 0, 0],
        [-1, 0, 0],
        [0, 1, 0],
        [0, -1, 0],
        [0, -1, 0],
        [0, 1, 0],
        [0, -1, 0],
        [0, -1, 0],
        [0, 1, 0],
        [0, 0, 1],
        [0, 0, 1],
        [0, 1, 0],
        [1, 0, 0],
        [-1, 0, 0],
        [0, 0, 1],
        [0, -1, 0],
        [0, -1, 0],
        [0, -1, 0],
        [0, -1, 0],
        [0, -1, 0],
        [0, -1, 0],
    ],
    dtype=np.float64,
)

ArrayT = TypeVar("ArrayT", np.ndarray, torch.Tensor)
# World-joint geometry (the joints check, the heading rule, rotation about Y) is keytween.geometry's; the
# feature code reads it from there.


def ric_slice(joint: int) -> slice:
    """Feature channels holding the x, y, z ric entries of a joint (1..21)."""
    if not 1 <= joint < NUM_JOINTS:
        raise InputError(f"joint {joint} has no ric entries (the root is stored in channels 0:4)")
    start = RIC.start + (joint - 1) * 3
    return slice(start, start + 3)


# --------------------------------------------------------------------------------------- validation
def check_features(features: np.ndarray | torch.Tensor, name: str = "features") -> None:
    """Raise InputError unless features is a finite (..., frames, 263) array with at least one frame."""
    shape = tuple(features.shape)
    if len(shape) < 2 or shape[-1] != FEATURE_DIM:
        raise InputError(f"{name} must have shape (frames, {FEATURE_DIM}), got {shape}")
    if shape[-2] < 1:
        raise InputError(f"{name} has no frames")
    finite = torch.isfinite(features).all() if isinstance(features, torch.Tensor) else np.isfinite(features).all()
    if not bool(finite):
        raise InputError(f"{name} contains NaN or infinite values")


def check_layout(layout: str) -> None:
    """Raise InputError for an unknown feature layout name."""
    if layout not in LAYOUTS:
        raise InputError(f"unknown feature layout '{layout}'; choose one of {', '.join(LAYOUTS)}")


# --------------------------------------------------------------------------------- facing, contacts
def root_headings(joints: np.ndarray) -> np.ndarray:
    """Per-frame heading (unwrapped, radians) of the root frame that HumanML3D's features use.

    This reproduces HumanML3D's released data exactly: its IK unpacks the face joints as
    (l_hip, r_hip, ...) from a list ordered (r_hip, l_hip, ...), so the hip term enters with the
    opposite sign, across = (l_hip - r_hip) + (r_shoulder - l_shoulder); the forward direction is
    smoothed (Gaussian, sigma 20, 'nearest'); and frame 0's root rotation is the identity (heading 0).
    """
    across = across_vectors(np.asarray(joints, dtype=np.float64), "humanml3d-root")
    norm = np.linalg.norm(across, axis=-1, keepdims=True)
    if np.any(norm < 1e-8):
        raise InputError("the facing direction is undefined: hips and shoulders coincide")
    forward = np.cross(np.array([0.0, 1.0, 0.0]), across / norm)
    if len(forward) > 1:
        forward = gaussian_filter1d(forward, FACING_SMOOTHING_SIGMA, axis=0)
    norm = np.linalg.norm(forward, axis=-1, keepdims=True)
    if np.any(norm < 1e-8):
        raise InputError("the facing direction is undefined: hips and shoulders are aligned with the up axis")
    headings = heading_angles(forward / norm)
    headings[0] = 0.0
    return np.unwrap(headings)


def foot_contacts(joints: np.ndarray, threshold: float = FOOT_CONTACT_THRESHOLD) -> np.ndarray:
    """HumanML3D's foot contacts (frames-1, 4): a foot joint is in contact when its squared
    displacement to the next frame is below the threshold. Order: l_ankle, l_foot, r_ankle, r_foot."""
    joints = np.asarray(joints, dtype=np.float64)
    feet = list(LEFT_FOOT_JOINTS) + list(RIGHT_FOOT_JOINTS)
    displacement = ((joints[1:, feet] - joints[:-1, feet]) ** 2).sum(-1)
    return (displacement < threshold).astype(np.float32)


# --------------------------------------------------------------------------------------- rotations
def bone_rotations_6d(joints: np.ndarray, headings: np.ndarray) -> np.ndarray:
    """HumanML3D's rotation channels (frames, 21*6): per bone, the swing from its rest direction,
    relative to the previous bone's swing in its chain (the root's facing at each chain's start)."""
    joints_t = torch.as_tensor(joints, dtype=torch.float64)
    root = torch.as_tensor(yaw_matrices(-headings))  # world -> facing frame
    local = torch.zeros(joints.shape[0], NUM_JOINTS, 3, 3, dtype=torch.float64)
    raw = torch.as_tensor(RAW_BONE_DIRECTIONS)
    for chain in KINEMATIC_CHAINS:
        previous = root
        for parent, child in zip(chain[:-1], chain[1:], strict=True):
            swing = rotation_between(raw[child].expand(len(joints_t), 3), joints_t[:, child] - joints_t[:, parent])
            local[:, child] = previous.transpose(-1, -2) @ swing
            previous = swing
    six_d = torch.cat([local[:, 1:, :, 0], local[:, 1:, :, 1]], dim=-1)
    return six_d.reshape(len(joints_t), -1).numpy()


# --------------------------------------------------------------------------------------- encoding
STANCE_SPEED = 0.2  # m/s: a foot joint moving slower than this counts as planted when finding the floor


def stance_floor(joints: np.ndarray, fps: float) -> float:
    """The floor height of a clip (frames, 22, 3): the median height of the lowest foot joint (ankle or
    toe) over the frames where it is planted (horizontal speed < STANCE_SPEED), so planted feet stand on
    it. A clip whose feet never stand still (a jump, a fall) gets its lowest foot joint's height."""
    check_joints(joints, min_frames=1)
    positions = np.asarray(joints, dtype=np.float64)
    feet = positions[:, list(LEFT_FOOT_JOINTS) + list(RIGHT_FOOT_JOINTS)]
    if len(positions) < 2:
        return float(feet[..., 1].min())
    speed = np.linalg.norm(np.diff(feet[..., [0, 2]], axis=0), axis=-1) * fps  # (frames-1, 4)
    speed = np.concatenate([speed[:1], speed])  # frame t's speed: the step into it (frame 0: the step out)
    heights = feet[..., 1]
    lowest = np.argmin(heights, axis=1)
    rows = np.arange(len(positions))
    planted = speed[rows, lowest] < STANCE_SPEED
    if not planted.any():
        return float(heights.min())
    return float(np.median(heights[rows, lowest][planted]))


def canonicalize(joints: np.ndarray, floor: bool = True, fps: float | None = None) -> np.ndarray:
    """Place a clip (frames, 22, 3) as HumanML3D's process_file does: the lowest joint of the clip on
    y=0 (floor=True), frame 0's root at x=z=0, frame 0's body heading (raw, unsmoothed) along +Z.
    With fps given the floor is stance_floor() instead (planted feet on y=0), as real captures need:
    one toe dipping below the stance level would otherwise lift the whole clip."""
    check_joints(joints, min_frames=1)
    positions = np.array(joints, dtype=np.float64)
    if floor:
        positions[..., 1] -= positions[..., 1].min() if fps is None else stance_floor(positions, fps)
    positions[..., 0] -= positions[0, 0, 0]
    positions[..., 2] -= positions[0, 0, 2]
    heading0 = facing_headings(positions[:1])[0]
    return rotate_y(positions, np.full(positions.shape[:-1], -heading0))


def joints_to_features(
    joints: np.ndarray | torch.Tensor, layout: Layout = "humanml3d", feet_threshold: float = FOOT_CONTACT_THRESHOLD
) -> np.ndarray:
    """Features (frames-1, 263), float32, of a clip of world joints (frames, 22, 3).

    Follows HumanML3D's process_file after its canonicalisation (see canonicalize(), which training
    data should go through first). Decoding the relative layout gives the clip back moved so that
    frame 0's root is at x=z=0; decoding the absolute layout gives it back where it was, exactly.
    Unlike HumanML3D's arcsin of a quaternion, the yaw velocity stays right when the heading crosses
    +-180 degrees.
    """
    check_layout(layout)
    if isinstance(joints, torch.Tensor):
        joints = joints.detach().cpu().numpy()
    check_joints(joints, min_frames=2)
    positions = np.asarray(joints, dtype=np.float64)
    frames = len(positions)
    headings = root_headings(positions)
    root = positions[:, 0]

    yaw_velocity = -(headings[1:] - headings[:-1]) / 2.0
    root_velocity = rotate_y(root[1:] - root[:-1], -headings[1:])[:, [0, 2]]
    root_height = root[:-1, 1:2]

    local = positions.copy()
    local[..., 0] -= root[:, None, 0]
    local[..., 2] -= root[:, None, 2]
    ric = rotate_y(local, -headings[:, None])[:, 1:].reshape(frames, -1)
    rotations = bone_rotations_6d(positions, headings)
    velocities = rotate_y(positions[1:] - positions[:-1], -headings[:-1, None]).reshape(frames - 1, -1)
    contacts = foot_contacts(positions, feet_threshold)

    features = np.concatenate(
        [yaw_velocity[:, None], root_velocity, root_height, ric[:-1], rotations[:-1], velocities, contacts], axis=-1
    )
    if layout == "absolute":
        # World placement is kept (frame 0's root frame is the world's): decoding gives these joints back.
        features[:, ROOT_YAW] = -headings[:-1] / 2.0
        features[:, ROOT_XZ] = root[:-1][:, [0, 2]]
    return features.astype(np.float32)


# --------------------------------------------------------------------------------------- decoding
def _to_tensor(array: np.ndarray | torch.Tensor) -> tuple[torch.Tensor, bool]:
    if isinstance(array, torch.Tensor):
        return array, False
    array = np.asarray(array)
    return torch.from_numpy(array.astype(np.float64 if array.dtype == np.float64 else np.float32)), True


def _like(result: torch.Tensor, was_numpy: bool) -> np.ndarray | torch.Tensor:
    return result.numpy() if was_numpy else result


def root_yaw_and_position(features: torch.Tensor, layout: Layout = "humanml3d") -> tuple[torch.Tensor, torch.Tensor]:
    """Root half-angle yaw (..., T) and world root position (..., T, 3) from features (..., T, 263)."""
    check_layout(layout)
    if layout == "absolute":
        yaw = features[..., ROOT_YAW]
        root = torch.stack([features[..., 1], features[..., ROOT_Y], features[..., 2]], dim=-1)
        return yaw, root
    step = features[..., ROOT_YAW]
    yaw = torch.cat([torch.zeros_like(step[..., :1]), torch.cumsum(step[..., :-1], dim=-1)], dim=-1)
    velocity = torch.zeros(features.shape[:-1] + (3,), dtype=features.dtype, device=features.device)
    velocity[..., 1:, 0] = features[..., :-1, 1]
    velocity[..., 1:, 2] = features[..., :-1, 2]
    # The root turns by 2*yaw; undoing it (rotation by -2*yaw) brings velocities back to the world.
    world_velocity = rotate_y(velocity, -2.0 * yaw)
    root = torch.cumsum(world_velocity, dim=-2)
    root = torch.stack([root[..., 0], features[..., ROOT_Y], root[..., 2]], dim=-1)
    return yaw, root


def features_to_joints(features: ArrayT, layout: Layout = "humanml3d") -> ArrayT:
    """World joints (..., T, 22, 3) from features (..., T, 263), as HumanML3D's recover_from_ric."""
    check_layout(layout)
    check_features(features)
    tensor, was_numpy = _to_tensor(features)
    yaw, root = root_yaw_and_position(tensor, layout)
    ric = tensor[..., RIC].reshape(tensor.shape[:-1] + (NUM_JOINTS - 1, 3))
    world = rotate_y(ric, -2.0 * yaw[..., None])
    world = torch.stack([world[..., 0] + root[..., None, 0], world[..., 1], world[..., 2] + root[..., None, 2]], -1)
    return _like(torch.cat([root[..., None, :], world], dim=-2), was_numpy)


def relative_to_absolute(features: ArrayT) -> ArrayT:
    """The absolute-root variant (..., T, 263) of HumanML3D features: cumulative yaw, world root x, z."""
    check_features(features)
    tensor, was_numpy = _to_tensor(features)
    yaw, root = root_yaw_and_position(tensor, "humanml3d")
    out = tensor.clone()
    out[..., ROOT_YAW] = yaw
    out[..., 1] = root[..., 0]
    out[..., 2] = root[..., 2]
    return _like(out, was_numpy)


def absolute_to_relative(features: ArrayT) -> ArrayT:
    """HumanML3D features (..., T, 263) from the absolute-root variant.

    The last row's yaw velocity is not stored in the absolute variant (decoding never reads it): it is
    taken equal to the previous one, and the last root velocity is rebuilt from the root's joint
    velocity (channels 193:196) with that yaw step.
    """
    check_features(features)
    tensor, was_numpy = _to_tensor(features)
    yaw = tensor[..., ROOT_YAW]
    root_xz = torch.stack([tensor[..., 1], torch.zeros_like(tensor[..., 1]), tensor[..., 2]], dim=-1)
    out = tensor.clone()
    if tensor.shape[-2] > 1:
        step = yaw[..., 1:] - yaw[..., :-1]
        out[..., :-1, ROOT_YAW] = step
        out[..., -1, ROOT_YAW] = step[..., -1]
        velocity = rotate_y(root_xz[..., 1:, :] - root_xz[..., :-1, :], 2.0 * yaw[..., 1:])
        out[..., :-1, 1] = velocity[..., 0]
        out[..., :-1, 2] = velocity[..., 2]
    else:
        out[..., -1, ROOT_YAW] = 0.0
    # Joint velocities are in frame t's facing; the root velocity channels want frame t+1's.
    last = rotate_y(tensor[..., -1, VEL.start : VEL.start + 3], 2.0 * out[..., -1, ROOT_YAW])
    out[..., -1, 1] = last[..., 0]
    out[..., -1, 2] = last[..., 2]
    return _like(out, was_numpy)


def recenter_absolute(features: ArrayT) -> ArrayT:
    """Absolute-layout features (..., T, 263) moved rigidly so that the first row's root is at x=z=0
    with yaw 0; only channels 0:3 change (everything else is in the root's own frame)."""
    check_features(features)
    tensor, was_numpy = _to_tensor(features)
    yaw0 = tensor[..., :1, ROOT_YAW]
    start = torch.stack([tensor[..., :1, 1], torch.zeros_like(yaw0), tensor[..., :1, 2]], dim=-1)
    root = torch.stack([tensor[..., 1], torch.zeros_like(tensor[..., 1]), tensor[..., 2]], dim=-1)
    # The heading is -2 * yaw; turning the world by +2 * yaw0 brings the first heading to 0.
    moved = rotate_y(root - start, 2.0 * yaw0.expand_as(tensor[..., ROOT_YAW]))
    out = tensor.clone()
    out[..., ROOT_YAW] = tensor[..., ROOT_YAW] - yaw0
    out[..., 1] = moved[..., 0]
    out[..., 2] = moved[..., 2]
    return _like(out, was_numpy)


def convert_layout(features: ArrayT, source: Layout, target: Layout) -> ArrayT:
    """Features in the target layout from features in the source layout."""
    check_layout(source)
    check_layout(target)
    if source == target:
        return features
    return relative_to_absolute(features) if target == "absolute" else absolute_to_relative(features)


# --------------------------------------------------------------------------------------- normalizer
@dataclass
class Normalizer:
    """Per-channel mean and standard deviation of features, saved and loaded with a model."""

    mean: np.ndarray
    std: np.ndarray

    def __post_init__(self) -> None:
        self.mean = np.asarray(self.mean, dtype=np.float32).reshape(-1)
        self.std = np.asarray(self.std, dtype=np.float32).reshape(-1)
        if self.mean.shape != (FEATURE_DIM,) or self.std.shape != (FEATURE_DIM,):
            raise InputError(
                f"normalizer mean and std must have {FEATURE_DIM} entries, got {self.mean.shape} and {self.std.shape}"
            )
        if not (np.isfinite(self.mean).all() and np.isfinite(self.std).all()) or (self.std <= 0).any():
            raise InputError("normalizer std must be finite and positive, and mean finite")

    @classmethod
    def fit(cls, features: np.ndarray, min_std: float = 1e-3) -> Normalizer:
        """Mean and std over all frames of features (frames, 263), std clamped below at min_std."""
        check_features(features)
        flat = np.asarray(features, dtype=np.float64).reshape(-1, FEATURE_DIM)
        return cls(flat.mean(0), np.maximum(flat.std(0), min_std))

    @classmethod
    def fit_rows(cls, clips: Iterable[np.ndarray], groups: Sequence[slice] = (), min_std: float = 1e-3) -> Normalizer:
        """Mean and std per channel over every row of many clips, each (rows, 263), streamed in float64 (no
        copy of them all at once); the channels of each of `groups` share one std, the mean of theirs."""
        total, squares, count = np.zeros(FEATURE_DIM), np.zeros(FEATURE_DIM), 0
        for values in clips:
            values = values.astype(np.float64)
            total += values.sum(0)
            squares += (values**2).sum(0)
            count += len(values)
        mean = total / count
        std = np.sqrt(np.maximum(squares / count - mean**2, 0.0))
        for group in groups:
            std[group] = std[group].mean()
        return cls(mean, np.maximum(std, min_std))

    def normalize(self, features: ArrayT) -> ArrayT:
        """(features - mean) / std, for NumPy arrays or tensors (..., 263)."""
        mean, std = self._like(features)
        return (features - mean) / std

    def denormalize(self, features: ArrayT) -> ArrayT:
        """features * std + mean, for NumPy arrays or tensors (..., 263)."""
        mean, std = self._like(features)
        return features * std + mean

    def _like(self, features: np.ndarray | torch.Tensor):
        if isinstance(features, torch.Tensor):
            return (
                torch.as_tensor(self.mean, dtype=features.dtype, device=features.device),
                torch.as_tensor(self.std, dtype=features.dtype, device=features.device),
            )
        return self.mean, self.std

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Tensors for a safetensors file."""
        return {
            "normalizer.mean": torch.from_numpy(self.mean.copy()),
            "normalizer.std": torch.from_numpy(self.std.copy()),
        }

    @classmethod
    def from_state_dict(cls, state: dict[str, torch.Tensor]) -> Normalizer:
        """Inverse of state_dict()."""
        try:
            return cls(state["normalizer.mean"].numpy(), state["normalizer.std"].numpy())
        except KeyError as missing:
            raise InputError(f"normalizer entry {missing} is missing") from None

    def save(self, path: str | Path) -> None:
        """Write mean and std to a safetensors file."""
        save_tensors(self.state_dict(), path)

    @classmethod
    def load(cls, path: str | Path) -> Normalizer:
        """Read a normalizer written by save(), or a HumanML3D folder's Mean.npy/Std.npy pair (give the folder)."""
        path = Path(path)
        if path.is_dir():
            mean_file, std_file = path / "Mean.npy", path / "Std.npy"
            for f in (mean_file, std_file):
                if not f.is_file():
                    raise InputError(f"{f}: file not found")
            return cls(np.load(mean_file, allow_pickle=False), np.load(std_file, allow_pickle=False))
        from safetensors import SafetensorError
        from safetensors.torch import load_file

        try:
            return cls.from_state_dict(load_file(str(path)))
        except (SafetensorError, OSError) as error:
            raise InputError(f"{path}: not a readable normalizer file ({error})") from None
