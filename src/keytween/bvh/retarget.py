"""A BVH file as a keytween Motion: the mapped joints' world positions in metres and Y up (or keytween's
own pose, exactly, for a file on its hierarchy), resampled, optionally re-posed on keytween's skeleton."""

from __future__ import annotations

import hashlib
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from keytween.bvh.parse import FK_CHUNK_FRAMES, Bvh, bvh_frames, bvh_local_transforms, bvh_mapped_positions, read_bvh
from keytween.bvh.presets import choose_mapping
from keytween.errors import InputError
from keytween.motion import Motion
from keytween.resample import resample_joints, resample_motion
from keytween.skeleton import (
    LEFT_FOOT_JOINTS,
    NUM_JOINTS,
    PARENTS,
    RIGHT_FOOT_JOINTS,
    TOE_JOINTS,
    Skeleton,
    bone_lengths,
    forward_kinematics,
    inverse_kinematics,
)

logger = logging.getLogger(__name__)


def _keytween_pose(bvh: Bvh, groups: list[list[int]], scale: float) -> tuple[np.ndarray, np.ndarray, Skeleton] | None:
    """Local rotations (frames, 22, 3, 3), root path (frames, 3, metres) and skeleton of a file whose
    hierarchy is keytween's own (our 22 joints, our tree, rotation channels only below the root, no other
    joint that moves): the file's pose exactly. None for any other file."""
    if any(len(group) != 1 for group in groups):
        return None
    index = [group[0] for group in groups]
    ours = {bvh_index: j for j, bvh_index in enumerate(index)}
    for j, bvh_index in enumerate(index):
        joint = bvh.joints[bvh_index]
        parent = ours.get(joint.parent, -1) if joint.parent >= 0 else -1
        if parent != PARENTS[j] or (j > 0 and any(c.endswith("position") for c in joint.channels)):
            return None
    if any(joint.channels for i, joint in enumerate(bvh.joints) if i not in ours):
        return None
    # In chunks of frames, into arrays of our joints only: the local transforms of every joint, End Sites
    # included, at once are several times what is kept.
    local = torch.empty((bvh.num_frames, len(index), 3, 3), dtype=torch.float64)
    root = torch.empty((bvh.num_frames, 3), dtype=torch.float64)
    for start in range(0, bvh.num_frames, FK_CHUNK_FRAMES):
        translations, rotations = bvh_local_transforms(bvh_frames(bvh, start, start + FK_CHUNK_FRAMES))
        local[start : start + FK_CHUNK_FRAMES] = rotations[:, index]
        root[start : start + FK_CHUNK_FRAMES] = translations[:, index[0]]
    offsets = torch.tensor([bvh.joints[i].offset for i in index], dtype=torch.float64) * scale
    try:
        skeleton = Skeleton(offsets)
    except InputError:
        return None
    return local.numpy(), (root * scale).numpy(), skeleton


# ------------------------------------------------------------------------------------ retargeting
def _leg_length(joints: torch.Tensor) -> torch.Tensor:
    """Median over frames of thigh + shin, averaged over both legs, of joints (frames, 22, 3)."""
    left = (joints[:, 4] - joints[:, 1]).norm(dim=-1) + (joints[:, 7] - joints[:, 4]).norm(dim=-1)
    right = (joints[:, 5] - joints[:, 2]).norm(dim=-1) + (joints[:, 8] - joints[:, 5]).norm(dim=-1)
    return ((left + right) / 2).median()


def _skeleton_leg_length() -> float:
    """Thigh + shin of keytween's skeleton, in metres."""
    lengths = bone_lengths()
    return float((lengths[4] + lengths[7] + lengths[5] + lengths[8]) / 2)


# A foot is planted flat where its ankle and toe both move slower than this (m/s) near the clip's floor.
_PLANTED_SPEED = 0.2
_PLANTED_HEIGHT = 0.03  # metres over the clip's lowest toe
_MIN_PLANTED_FRAMES = 5
# The largest correction of a capture's foot pitch (radians): beyond it the estimate is not a flat foot;
# below the smallest, the capture's foot is keytween's (its own files, measured to within a degree).
_MAX_FOOT_CORRECTION = math.radians(35.0)
_MIN_FOOT_CORRECTION = math.radians(1.0)


def _foot_pitch(joints: torch.Tensor, ankle: int, toe: int) -> torch.Tensor:
    """How far (radians) the foot (ankle to toe) of joints (..., 22, 3) points down from the horizontal."""
    foot = joints[..., toe, :] - joints[..., ankle, :]
    return torch.atan2(-foot[..., 1], foot[..., [0, 2]].norm(dim=-1))


def _planted_frames(joints: torch.Tensor, fps: float) -> torch.Tensor:
    """(frames, 2) bool: where each foot (left, right) stands flat and still on the clip's floor."""
    floor = joints[:, list(TOE_JOINTS), 1].min()
    planted = []
    for ankle, toe in (LEFT_FOOT_JOINTS[0], TOE_JOINTS[0]), (RIGHT_FOOT_JOINTS[0], TOE_JOINTS[1]):
        # Each frame's speed: the faster of the ankle and toe, over the steps into and out of the frame.
        step = (joints[1:, [ankle, toe]] - joints[:-1, [ankle, toe]]).norm(dim=-1).amax(-1) * fps
        padded = torch.cat([step[:1], step, step[-1:]]) if len(step) else torch.zeros(2, dtype=joints.dtype)
        speed = torch.maximum(padded[1:], padded[:-1])
        planted.append((speed < _PLANTED_SPEED) & (joints[:, toe, 1] < floor + _PLANTED_HEIGHT))
    return torch.stack(planted, dim=1)


def foot_pitch_correction(joints: np.ndarray | torch.Tensor, fps: float) -> float | None:
    """How much (radians) a capture's foot points further down than keytween's rest foot where it stands flat
    and still on the floor (the median over both feet of those frames); None when the clip has too few such
    frames to tell."""
    source = torch.as_tensor(np.asarray(joints), dtype=torch.float64)
    planted = _planted_frames(source, fps)
    angles = [
        _foot_pitch(source[planted[:, side]], ankle, toe)
        for side, (ankle, toe) in enumerate(
            ((LEFT_FOOT_JOINTS[0], TOE_JOINTS[0]), (RIGHT_FOOT_JOINTS[0], TOE_JOINTS[1]))
        )
    ]
    angles = torch.cat(angles)
    if len(angles) < _MIN_PLANTED_FRAMES:
        return None
    rest = torch.as_tensor(Skeleton.default().rest_pose(), dtype=torch.float64)
    correction = float(angles.median() - _foot_pitch(rest, LEFT_FOOT_JOINTS[0], TOE_JOINTS[0]))
    if abs(correction) < _MIN_FOOT_CORRECTION:
        return 0.0
    return correction if abs(correction) <= _MAX_FOOT_CORRECTION else None


def _turn_feet(joints: torch.Tensor, angle: float) -> torch.Tensor:
    """joints (frames, 22, 3) with each toe turned about its ankle by `angle` (radians) towards its shin, in
    the plane of shin and foot (the ankle's hinge), keeping the foot's length."""
    turned = joints.clone()
    for ankle, toe in (LEFT_FOOT_JOINTS[0], TOE_JOINTS[0]), (RIGHT_FOOT_JOINTS[0], TOE_JOINTS[1]):
        foot = joints[:, toe] - joints[:, ankle]
        length = foot.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        along = foot / length
        shin = joints[:, PARENTS[ankle]] - joints[:, ankle]
        across = shin - (shin * along).sum(-1, keepdim=True) * along
        across = across / across.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        turned[:, toe] = joints[:, ankle] + length * (math.cos(angle) * along + math.sin(angle) * across)
    return turned


def retarget_joints(
    joints: np.ndarray | torch.Tensor, fps: float | None = None, foot_correction: float | None = None
) -> np.ndarray:
    """Re-pose keytween's skeleton to follow another body's joints (frames, 22, 3), in metres.

    Bone directions come from keytween's IK and bone lengths from its rest offsets; the root path is
    scaled by the ratio of leg lengths (thigh + shin), as HumanML3D's uniform_skeleton does, so a tall
    actor's strides shrink to our body's. With `fps`, the feet are aligned too: a capture's foot joint
    rarely sits where keytween's toe does (Bandai-Namco's flat foot is pitched 17 degrees further down
    than keytween's rest foot, which put every retargeted stance on its toes), so each foot is turned at
    the ankle, towards the shin, by how much further down the capture's flat feet point
    (foot_pitch_correction), and the body lowered so those planted toes stay at the height they had.
    foot_correction (radians) states that turn instead of measuring it on this clip (a folder of one
    capture uses one value: a run has no flat foot to measure).
    """
    source = torch.as_tensor(np.asarray(joints), dtype=torch.float64)
    if source.ndim != 3 or source.shape[1:] != (NUM_JOINTS, 3) or len(source) < 1:
        raise InputError(f"joints must have shape (frames, 22, 3), got {tuple(source.shape)}")
    source_leg = float(_leg_length(source))
    if not source_leg > 1e-6:
        raise InputError("the source legs have zero length; check which BVH joints the hips, knees and ankles map to")
    ratio = _skeleton_leg_length() / source_leg
    rotations, root = inverse_kinematics(source)
    posed = forward_kinematics(rotations, root * ratio)
    correction = foot_correction
    if correction is None and fps is not None:
        correction = foot_pitch_correction(source, fps)
    if not correction:
        return posed.numpy()
    rotations, _ = inverse_kinematics(_turn_feet(source, correction))
    aligned = forward_kinematics(rotations, root * ratio)
    # The toes are lower where the foot turned up at the ankle: lower the body by as much, measured where
    # the feet are planted (or on every frame of a clip without a planted foot).
    toes = list(TOE_JOINTS)
    lowered = aligned[:, toes, 1] - posed[:, toes, 1]
    planted = _planted_frames(source, fps) if fps is not None else torch.zeros_like(lowered, dtype=torch.bool)
    aligned[..., 1] -= (lowered[planted] if planted.any() else lowered.flatten()).median()
    return aligned.numpy()


def _guess_unit(leg_length: float) -> float:
    """Metres, centimetres or millimetres per file unit, whichever makes the leg nearest 0.8 m."""
    return min((1.0, 0.01, 0.001), key=lambda unit: abs(math.log(max(leg_length * unit, 1e-12) / 0.8)))


# Z-up files (x, y, z) become Y-up (x, z, -y): a proper rotation about +X, so left stays left.
_Z_UP_TO_Y_UP = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]], dtype=torch.float64)


@dataclass(frozen=True)
class BvhOptions:
    """How a BVH file's joints map onto keytween's (see load_bvh): a preset name (None: detected from
    the joint names), a JSON mapping file or dict, metres per file unit (None: the preset's, else
    guessed) and the up axis. Every command that reads BVH files takes them as --bvh-preset,
    --bvh-mapping, --bvh-scale."""

    preset: str | None = None
    mapping: str | Path | Mapping[str, str | list[str]] | None = None
    scale: float | None = None
    up: Literal["y", "z"] = "y"

    def identity(self) -> dict:
        """What of these options changes a parse, as plain JSON (a mapping file by its contents)."""
        mapping = self.mapping
        if isinstance(mapping, str | Path):
            file = Path(mapping)
            mapping = hashlib.sha256(file.read_bytes()).hexdigest() if file.is_file() else str(mapping)
        elif mapping is not None:
            mapping = {key: list(value) if not isinstance(value, str) else value for key, value in mapping.items()}
        return {"preset": self.preset, "mapping": mapping, "scale": self.scale, "up": self.up}

    def kwargs(self) -> dict:
        """These options as load_bvh's keyword arguments."""
        return {"preset": self.preset, "mapping": self.mapping, "scale": self.scale, "up": self.up}


def load_bvh(
    path: str | Path,
    preset: str | None = None,
    mapping: str | Path | Mapping[str, str | list[str]] | None = None,
    scale: float | None = None,
    fps: float | None = None,
    up: Literal["y", "z"] = "y",
    retarget: bool = False,
    foot_correction: float | None = None,
) -> Motion:
    """A Motion of our 22 joints from a BVH file.

    preset: "cmu", "lafan1", "mixamo", "bandai" or "keytween"; None detects one from the joint names.
    mapping: a JSON file or dict {our joint: BVH joint or [joints to average]}, alone or overriding a
    preset. scale: metres per file unit (default: the preset's, else guessed). fps: resample to this rate
    (as poses of the actor's skeleton where one poses the joints exactly, else linearly).
    A file on keytween's own hierarchy (as save_bvh writes) gives a skeletal Motion: its rotations and
    offsets exactly. Other files give the world joints the mapping names, with the actor's own bone
    lengths; retarget=True re-poses keytween's default skeleton instead (bone directions from IK, the
    root path scaled by the ratio of leg lengths, as HumanML3D's uniform_skeleton, and the feet turned at the
    ankle so the capture's flat foot stands flat: retarget_joints, which takes foot_correction), and the unit
    cancels out.
    """
    return bvh_to_motion(read_bvh(path), preset, mapping, scale, fps, up, retarget, foot_correction)


def bvh_to_motion(
    bvh: Bvh,
    preset: str | None = None,
    mapping: str | Path | Mapping[str, str | list[str]] | None = None,
    scale: float | None = None,
    fps: float | None = None,
    up: Literal["y", "z"] = "y",
    retarget: bool = False,
    foot_correction: float | None = None,
) -> Motion:
    """A Motion from a parsed BVH file; see load_bvh."""
    if bvh.num_frames == 0:
        raise InputError(f"{bvh.source}: the file has a hierarchy but no frames")
    if up not in ("y", "z"):
        raise InputError(f"unknown up axis '{up}'; choose y or z")
    if scale is not None and not (math.isfinite(scale) and scale > 0):
        raise InputError(f"scale must be a positive number of metres per file unit, got {scale!r}")
    label, groups, unit = choose_mapping(bvh, preset, mapping)
    mapped = None  # the mapped joints' paths, in pieces (every joint's path, End Sites included, is never kept)
    if scale is None:
        scale = unit
        if scale is None:
            mapped = bvh_mapped_positions(bvh, groups)
            scale = _guess_unit(float(_leg_length(mapped)))
    if not retarget and up == "y" and (fps is None or fps == bvh.fps):
        pose = _keytween_pose(bvh, groups, scale)
        if pose is not None:
            logger.info("%s: %d frames at %g fps, keytween's hierarchy", bvh.source, bvh.num_frames, bvh.fps)
            return Motion.from_pose(*pose, fps=bvh.fps)
    mapped = (bvh_mapped_positions(bvh, groups) if mapped is None else mapped) * scale
    if up == "z":
        mapped = mapped @ _Z_UP_TO_Y_UP.T
    leg = float(_leg_length(mapped))
    if not retarget and not 0.3 < leg < 2.0:
        logger.warning("%s: with %g m per unit the legs are %.2f m long; is the scale right?", bvh.source, scale, leg)
    joints = mapped.numpy()
    rate = bvh.fps
    if fps is not None and fps != rate and not retarget:
        # resample_motion keeps the bone lengths where a skeleton poses these joints within 1 mm (a mapping
        # that averages joints has none, and is resampled linearly).
        logger.info("%s: resampled from %g to %g fps via the %s", bvh.source, rate, fps, label)
        try:
            return resample_motion(Motion(joints, rate), fps)
        except InputError as error:
            raise InputError(f"{bvh.source}: {error}") from None
    if fps is not None and fps != rate:
        joints, rate = resample_joints(joints, rate, fps), fps
    if retarget:
        joints = retarget_joints(joints, rate, foot_correction)
    logger.info("%s: %d frames at %g fps via the %s", bvh.source, len(joints), rate, label)
    try:
        return Motion(joints, rate)
    except InputError as error:
        raise InputError(f"{bvh.source}: {error}") from None
