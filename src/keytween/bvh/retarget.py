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

from keytween.bvh.parse import Bvh, bvh_local_transforms, bvh_world_positions, read_bvh
from keytween.bvh.presets import choose_mapping
from keytween.errors import InputError
from keytween.motion import Motion
from keytween.resample import resample_joints, resample_motion
from keytween.skeleton import NUM_JOINTS, PARENTS, Skeleton, bone_lengths, forward_kinematics, inverse_kinematics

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
    translations, local = bvh_local_transforms(bvh)
    offsets = torch.tensor([bvh.joints[i].offset for i in index], dtype=torch.float64) * scale
    try:
        skeleton = Skeleton(offsets)
    except InputError:
        return None
    return local[:, index].numpy(), (translations[:, index[0]] * scale).numpy(), skeleton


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


def retarget_joints(joints: np.ndarray | torch.Tensor) -> np.ndarray:
    """Re-pose keytween's skeleton to follow another body's joints (frames, 22, 3), in metres.

    Bone directions come from keytween's IK and bone lengths from its rest offsets; the root path is
    scaled by the ratio of leg lengths (thigh + shin), as HumanML3D's uniform_skeleton does, so a tall
    actor's strides shrink to our body's.
    """
    source = torch.as_tensor(np.asarray(joints), dtype=torch.float64)
    if source.ndim != 3 or source.shape[1:] != (NUM_JOINTS, 3) or len(source) < 1:
        raise InputError(f"joints must have shape (frames, 22, 3), got {tuple(source.shape)}")
    source_leg = float(_leg_length(source))
    if not source_leg > 1e-6:
        raise InputError("the source legs have zero length; check which BVH joints the hips, knees and ankles map to")
    rotations, root = inverse_kinematics(source)
    return forward_kinematics(rotations, root * (_skeleton_leg_length() / source_leg)).numpy()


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
) -> Motion:
    """A Motion of our 22 joints from a BVH file.

    preset: "cmu", "lafan1", "mixamo", "bandai" or "keytween"; None detects one from the joint names.
    mapping: a JSON file or dict {our joint: BVH joint or [joints to average]}, alone or overriding a
    preset. scale: metres per file unit (default: the preset's, else guessed). fps: resample to this rate
    (as poses of the actor's skeleton where one poses the joints exactly, else linearly).
    A file on keytween's own hierarchy (as save_bvh writes) gives a skeletal Motion: its rotations and
    offsets exactly. Other files give the world joints the mapping names, with the actor's own bone
    lengths; retarget=True re-poses keytween's default skeleton instead (bone directions from IK, the
    root path scaled by the ratio of leg lengths, as HumanML3D's uniform_skeleton), and the unit cancels out.
    """
    return bvh_to_motion(read_bvh(path), preset, mapping, scale, fps, up, retarget)


def bvh_to_motion(
    bvh: Bvh,
    preset: str | None = None,
    mapping: str | Path | Mapping[str, str | list[str]] | None = None,
    scale: float | None = None,
    fps: float | None = None,
    up: Literal["y", "z"] = "y",
    retarget: bool = False,
) -> Motion:
    """A Motion from a parsed BVH file; see load_bvh."""
    if bvh.num_frames == 0:
        raise InputError(f"{bvh.source}: the file has a hierarchy but no frames")
    if up not in ("y", "z"):
        raise InputError(f"unknown up axis '{up}'; choose y or z")
    if scale is not None and not (math.isfinite(scale) and scale > 0):
        raise InputError(f"scale must be a positive number of metres per file unit, got {scale!r}")
    label, groups, unit = choose_mapping(bvh, preset, mapping)
    world = bvh_world_positions(bvh)
    mapped = torch.stack([world[:, group].mean(dim=1) for group in groups], dim=1)
    if scale is None:
        scale = unit if unit is not None else _guess_unit(float(_leg_length(mapped)))
    if not retarget and up == "y" and (fps is None or fps == bvh.fps):
        pose = _keytween_pose(bvh, groups, scale)
        if pose is not None:
            logger.info("%s: %d frames at %g fps, keytween's hierarchy", bvh.source, bvh.num_frames, bvh.fps)
            return Motion.from_pose(*pose, fps=bvh.fps)
    mapped = mapped * scale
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
        joints = retarget_joints(joints)
    logger.info("%s: %d frames at %g fps via the %s", bvh.source, len(joints), rate, label)
    try:
        return Motion(joints, rate)
    except InputError as error:
        raise InputError(f"{bvh.source}: {error}") from None
