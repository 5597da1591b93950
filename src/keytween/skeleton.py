"""The 22-joint SMPL body skeleton used by HumanML3D: names, tree, rest offsets, FK and IK.

Conventions: metres, Y up, the character faces +Z and its left side is +X in the rest pose.
Rotations are 3x3 matrices. A joint's *local* rotation is relative to its parent's world rotation;
the root's local rotation is its world rotation. A bone's rest offset is the child's position
relative to its parent in the parent's frame (a T-pose).
"""

from __future__ import annotations

import difflib
import re

import numpy as np
import torch

from keytween.errors import InputError
from keytween.limits import MAX_BONE_LENGTH
from keytween.rotations import special_procrustes, unitquat_to_rotmat

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist",
)  # fmt: skip
NUM_JOINTS = len(JOINT_NAMES)
JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(JOINT_NAMES)}

KINEMATIC_CHAINS: tuple[tuple[int, ...], ...] = (
    (0, 2, 5, 8, 11),
    (0, 1, 4, 7, 10),
    (0, 3, 6, 9, 12, 15),
    (9, 14, 17, 19, 21),
    (9, 13, 16, 18, 20),
)


def _parents_from_chains(chains: tuple[tuple[int, ...], ...]) -> tuple[int, ...]:
    parents = [-1] * NUM_JOINTS
    for chain in chains:
        for parent, child in zip(chain[:-1], chain[1:], strict=True):
            parents[child] = parent
    return tuple(parents)


PARENTS: tuple[int, ...] = _parents_from_chains(KINEMATIC_CHAINS)
CHILDREN: tuple[tuple[int, ...], ...] = tuple(
    tuple(c for c in range(NUM_JOINTS) if PARENTS[c] == j) for j in range(NUM_JOINTS)
)

# Joints used by HumanML3D's facing rule: right hip, left hip, right shoulder, left shoulder.
FACE_JOINTS = (2, 1, 17, 16)
# Foot joints for contacts, in HumanML3D's order (left ankle, left foot) and (right ankle, right foot).
LEFT_FOOT_JOINTS = (7, 10)
RIGHT_FOOT_JOINTS = (8, 11)
# The toe joints used by the foot-skating metric.
TOE_JOINTS = (10, 11)

# Rest offsets in metres (T-pose, symmetric), proportions of an average SMPL body.
REST_OFFSETS_LIST: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.0, 0.0),  # pelvis
    (0.065, -0.09, 0.0),  # left_hip
    (-0.065, -0.09, 0.0),  # right_hip
    (0.0, 0.11, -0.02),  # spine1
    (0.0, -0.38, 0.0),  # left_knee
    (0.0, -0.38, 0.0),  # right_knee
    (0.0, 0.13, 0.01),  # spine2
    (0.0, -0.40, -0.02),  # left_ankle
    (0.0, -0.40, -0.02),  # right_ankle
    (0.0, 0.055, 0.0),  # spine3
    (0.0, -0.05, 0.12),  # left_foot
    (0.0, -0.05, 0.12),  # right_foot
    (0.0, 0.21, -0.02),  # neck
    (0.075, 0.12, -0.01),  # left_collar
    (-0.075, 0.12, -0.01),  # right_collar
    (0.0, 0.09, 0.05),  # head
    (0.10, 0.045, 0.0),  # left_shoulder
    (-0.10, 0.045, 0.0),  # right_shoulder
    (0.26, 0.0, 0.0),  # left_elbow
    (-0.26, 0.0, 0.0),  # right_elbow
    (0.25, 0.0, 0.0),  # left_wrist
    (-0.25, 0.0, 0.0),  # right_wrist
)


def rest_offsets(dtype: torch.dtype = torch.float32, device: torch.device | str | None = None) -> torch.Tensor:
    """The skeleton's rest offsets, shape (22, 3), in metres."""
    return torch.tensor(REST_OFFSETS_LIST, dtype=dtype, device=device)


def bone_lengths(offsets: torch.Tensor | None = None) -> torch.Tensor:
    """Length of the bone ending at each joint, shape (22,) (0 for the root)."""
    offsets = rest_offsets(torch.float64) if offsets is None else offsets
    return offsets.norm(dim=-1)


def standing_height() -> float:
    """Height of the pelvis above the ground in the rest pose (the lowest joint touches y=0)."""
    rest = forward_kinematics(
        torch.eye(3, dtype=torch.float64).expand(NUM_JOINTS, 3, 3), torch.zeros(3, dtype=torch.float64)
    )
    return float(-rest[:, 1].min())


# Other names for joints, after a side (left_, right_) where the joint has one: what animators and other
# skeletons (Mixamo, Blender, BVH) call them. HumanML3D's "foot" joint is the toe.
SIDED_ALIASES: dict[str, str] = {
    "hand": "wrist", "wrist": "wrist", "palm": "wrist", "toe": "foot", "toes": "foot", "toe_base": "foot",
    "ball": "foot", "foot": "foot", "heel": "ankle", "ankle": "ankle", "knee": "knee", "shin": "knee",
    "leg": "knee", "lower_leg": "knee", "hip": "hip", "thigh": "hip", "up_leg": "hip", "upper_leg": "hip",
    "shoulder": "shoulder", "arm": "shoulder", "upper_arm": "shoulder", "elbow": "elbow", "forearm": "elbow",
    "fore_arm": "elbow", "lower_arm": "elbow", "collar": "collar", "clavicle": "collar",
}  # fmt: skip
ALIASES: dict[str, str] = {
    "hips": "pelvis", "hip": "pelvis", "root": "pelvis", "waist": "pelvis", "spine": "spine1",
    "spine0": "spine1", "belly": "spine2", "chest": "spine3", "upper_chest": "spine3", "neck": "neck",
    "head": "head", "skull": "head",
}  # fmt: skip
_SIDES = {"l": "left", "left": "left", "r": "right", "right": "right"}


def canonical_joint_name(name: str) -> str | None:
    """The SMPL name of a joint given its own name or an alias (left_hand, LeftHand, hand_l, l_toe, hips,
    chest, ...; see ALIASES and SIDED_ALIASES), or None for no joint."""
    if not isinstance(name, str):
        return None
    text = re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", name.strip().split(":")[-1])  # mixamorig:LeftHand -> Left_Hand
    key = re.sub(r"[\s.\-]+", "_", text.lower()).strip("_")
    key = re.sub(r"_(?=\d$)", "", key)  # spine_1 -> spine1
    if key in JOINT_INDEX:
        return key
    if key in ALIASES:
        return ALIASES[key]
    match = re.fullmatch(r"(left|right|l|r)_?(.+)", key) or None
    side, part = (match.group(1), match.group(2)) if match else (None, key)
    if side is None or part not in SIDED_ALIASES:
        tail = re.fullmatch(r"(.+?)_(left|right|l|r)", key)
        if tail is None:
            return None
        part, side = tail.group(1), tail.group(2)
    part = SIDED_ALIASES.get(part.strip("_"))
    name = f"{_SIDES[side]}_{part}" if part else None
    return name if name in JOINT_INDEX else None


def joint_index(name: str) -> int:
    """Index of a joint given its SMPL name or an alias (canonical_joint_name); the error suggests the closest."""
    canonical = canonical_joint_name(name)
    if canonical is not None:
        return JOINT_INDEX[canonical]
    raise InputError(unknown_joint_message(name) + f"; known joints: {', '.join(JOINT_NAMES)}")


def unknown_joint_message(name: str) -> str:
    """'unknown joint name ... (did you mean ...?)' for a name no joint has."""
    key = str(name).strip().lower()
    names = {**{n: n for n in JOINT_NAMES}, **ALIASES}
    names |= {
        f"{side}_{alias}": f"{side}_{part}" for side in ("left", "right") for alias, part in SIDED_ALIASES.items()
    }
    close = difflib.get_close_matches(key, list(names), n=1)
    hint = f" (did you mean '{names[close[0]]}'?)" if close else ""
    return f"unknown joint name '{name}'{hint}"


# Poses at a time in forward and inverse kinematics of a long motion: the world rotation of every joint at once
# is 22 x 72 bytes a pose (the 100,000-frame limit: 158 MB, and several such temporaries). Each pose's result is
# its own, so a motion in pieces gives the same numbers as in one piece.
KINEMATICS_CHUNK = 4096


def _in_chunks(compute, tensors: tuple[torch.Tensor, ...], dims: tuple[int, ...], offsets) -> tuple[torch.Tensor, ...]:
    """compute(*pieces, offsets) over pieces of KINEMATICS_CHUNK poses of tensors, each with `dims` trailing
    dimensions after the poses' (...) ones, into outputs preallocated at the whole length; in one call where
    there are few poses, offsets vary per pose, or gradients are needed (autograd through the pieces)."""
    lead = tensors[0].shape[: tensors[0].ndim - dims[0]]
    count = lead.numel()
    if (
        count <= KINEMATICS_CHUNK
        or (offsets is not None and offsets.ndim > 2)
        or any(t.requires_grad for t in (*tensors, *(() if offsets is None else (offsets,))))
        or any(t.shape[: t.ndim - d] != lead for t, d in zip(tensors, dims, strict=True))
    ):
        return compute(*tensors, offsets)
    flat = [t.reshape(count, *t.shape[t.ndim - d :]) for t, d in zip(tensors, dims, strict=True)]
    outputs = None
    for start in range(0, count, KINEMATICS_CHUNK):
        pieces = compute(*(t[start : start + KINEMATICS_CHUNK] for t in flat), offsets)
        if outputs is None:
            outputs = tuple(piece.new_empty((count, *piece.shape[1:])) for piece in pieces)
        for output, piece in zip(outputs, pieces, strict=True):
            output[start : start + KINEMATICS_CHUNK] = piece
    return tuple(output.reshape(*lead, *output.shape[1:]) for output in outputs)


def forward_kinematics(
    local_rotations: torch.Tensor, root_positions: torch.Tensor, offsets: torch.Tensor | None = None
) -> torch.Tensor:
    """World joint positions from local rotations (..., 22, 3, 3) and root positions (..., 3) (a long motion
    KINEMATICS_CHUNK poses at a time)."""
    if local_rotations.shape[-3:] != (NUM_JOINTS, 3, 3):
        raise InputError(f"local rotations must have shape (..., 22, 3, 3), got {tuple(local_rotations.shape)}")
    if root_positions.shape[-1] != 3:
        raise InputError(f"root positions must have shape (..., 3), got {tuple(root_positions.shape)}")
    dtype, device = local_rotations.dtype, local_rotations.device
    offsets = rest_offsets(dtype, device) if offsets is None else offsets.to(dtype=dtype, device=device)
    return _in_chunks(lambda r, p, o: (_forward_kinematics(r, p, o),), (local_rotations, root_positions), (3, 1),
                      offsets)[0]  # fmt: skip


def _forward_kinematics(local_rotations: torch.Tensor, root_positions: torch.Tensor, offsets: torch.Tensor):
    world_rot: list[torch.Tensor] = [local_rotations[..., 0, :, :]]
    positions: list[torch.Tensor] = [root_positions.to(local_rotations.dtype)]
    for j in range(1, NUM_JOINTS):
        p = PARENTS[j]
        positions.append(positions[p] + (world_rot[p] @ offsets[..., j, :, None])[..., 0])
        world_rot.append(world_rot[p] @ local_rotations[..., j, :, :])
    return torch.stack(positions, dim=-2)


def world_rotations(local_rotations: torch.Tensor) -> list[torch.Tensor]:
    """Each joint's world rotation (..., 3, 3), in joint order, from local rotations (..., 22, 3, 3)."""
    world = [local_rotations[..., 0, :, :]]
    for j in range(1, NUM_JOINTS):
        world.append(world[PARENTS[j]] @ local_rotations[..., j, :, :])
    return world


def rotation_between(u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """The smallest rotation (..., 3, 3) that turns direction u (..., 3) into direction v (..., 3)."""
    u = u / u.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    v = v / v.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    cross = torch.linalg.cross(u, v, dim=-1)
    dot = (u * v).sum(-1, keepdim=True)
    # Antiparallel: turn half a circle about any axis perpendicular to u.
    helper = torch.where(
        u[..., :1].abs() < 0.9,
        torch.tensor([1.0, 0.0, 0.0], dtype=u.dtype, device=u.device),
        torch.tensor([0.0, 1.0, 0.0], dtype=u.dtype, device=u.device),
    )
    perpendicular = torch.linalg.cross(u, helper, dim=-1)
    perpendicular = perpendicular / perpendicular.norm(dim=-1, keepdim=True)
    antiparallel = (1.0 + dot) < 1e-9
    xyz = torch.where(antiparallel, perpendicular, cross)
    w = torch.where(antiparallel, torch.zeros_like(dot), 1.0 + dot)
    quat_xyzw = torch.cat([xyz, w], dim=-1)
    return unitquat_to_rotmat(quat_xyzw / quat_xyzw.norm(dim=-1, keepdim=True))


def inverse_kinematics(joints: torch.Tensor, offsets: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Local rotations (..., 22, 3, 3) and root positions (..., 3) that FK maps back to joints (..., 22, 3).

    A joint with several children (pelvis, spine3) gets the rotation that best fits all of them in the
    least-squares sense (special orthogonal Procrustes); a joint with one child gets the smallest swing
    from its parent's frame, so its twist follows the parent's; end joints keep their parent's frame.
    """
    if joints.shape[-2:] != (NUM_JOINTS, 3):
        raise InputError(f"joints must have shape (..., 22, 3), got {tuple(joints.shape)}")
    dtype, device = joints.dtype, joints.device
    offsets = rest_offsets(dtype, device) if offsets is None else offsets.to(dtype=dtype, device=device)
    local = _in_chunks(lambda j, o: (_inverse_kinematics(j, o),), (joints,), (2,), offsets)[0]
    return local, joints[..., 0, :]


def _inverse_kinematics(joints: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
    dtype, device = joints.dtype, joints.device
    eye = torch.eye(3, dtype=dtype, device=device).expand(*joints.shape[:-2], 3, 3)
    world_rot: list[torch.Tensor | None] = [None] * NUM_JOINTS
    for j in range(NUM_JOINTS):
        parent_rot = eye if PARENTS[j] < 0 else world_rot[PARENTS[j]]
        children = CHILDREN[j]
        if not children:
            world_rot[j] = parent_rot
        elif len(children) == 1:
            c = children[0]
            rest_dir = (parent_rot @ offsets[..., c, :, None])[..., 0]
            world_rot[j] = rotation_between(rest_dir, joints[..., c, :] - joints[..., j, :]) @ parent_rot
        else:
            targets = torch.stack([joints[..., c, :] - joints[..., j, :] for c in children], dim=-2)
            sources = offsets[..., list(children), :].expand_as(targets)
            world_rot[j] = special_procrustes(targets.transpose(-1, -2) @ sources)
    local = [world_rot[0]]
    for j in range(1, NUM_JOINTS):
        local.append(world_rot[PARENTS[j]].transpose(-1, -2) @ world_rot[j])
    return torch.stack(local, dim=-3)


# Parents with several children: their children's offsets form one rigid piece (the pelvis carries
# both hips and the spine, spine3 the neck and both collars).
BRANCHING_JOINTS: tuple[int, ...] = tuple(j for j in range(NUM_JOINTS) if len(CHILDREN[j]) > 1)


class Skeleton:
    """A character: the rest offsets (22, 3) in metres of keytween's joint tree (a T-pose, Y up, facing +Z).

    Every skeletal motion keytween writes is posed on one Skeleton: its bones keep their lengths on
    every frame, and the BVH files carry these offsets. Skeleton.default() is keytween's own body;
    from_joints() measures a character from one pose or a whole clip.
    """

    def __init__(self, offsets: np.ndarray | torch.Tensor):
        array = np.asarray(offsets.detach().cpu() if isinstance(offsets, torch.Tensor) else offsets, np.float64)
        if array.shape != (NUM_JOINTS, 3) or not np.isfinite(array).all():
            raise InputError(f"skeleton offsets must be a finite (22, 3) array, got shape {array.shape}")
        lengths = np.linalg.norm(array[1:], axis=-1)
        if (lengths < 1e-4).any():
            short = [JOINT_NAMES[j + 1] for j in np.flatnonzero(lengths < 1e-4)]
            raise InputError(f"skeleton bones ending at {', '.join(short)} have zero length")
        array = array.copy()
        array[0] = 0.0
        array.setflags(write=False)
        self.offsets = array

    @classmethod
    def default(cls) -> Skeleton:
        """keytween's own body (REST_OFFSETS_LIST): the proportions the shipped model was trained on."""
        return cls(np.array(REST_OFFSETS_LIST))

    @classmethod
    def from_joints(cls, joints: np.ndarray | torch.Tensor) -> Skeleton:
        """The skeleton of a pose (22, 3) or a clip (frames, 22, 3): each bone's length is its median over
        frames, in the default rest direction; the children of a branching joint (pelvis, spine3) keep
        their measured layout (median over frames after aligning each frame to the default layout by
        the best rotation), so a pose of this skeleton is reproduced exactly by FK."""
        array = np.asarray(joints.detach().cpu() if isinstance(joints, torch.Tensor) else joints, np.float64)
        if array.ndim == 2:
            array = array[None]
        if array.ndim != 3 or array.shape[1:] != (NUM_JOINTS, 3) or len(array) == 0:
            raise InputError(f"joints must have shape (22, 3) or (frames, 22, 3), got {array.shape}")
        if not np.isfinite(array).all():
            raise InputError("joints contain NaN or infinite values")
        default = np.array(REST_OFFSETS_LIST)
        offsets = np.zeros((NUM_JOINTS, 3))
        for child in range(1, NUM_JOINTS):
            with np.errstate(over="ignore"):
                length = np.median(np.linalg.norm(array[:, child] - array[:, PARENTS[child]], axis=-1))
            if not length <= MAX_BONE_LENGTH:  # also inf: coordinates so large their difference overflows
                raise InputError(
                    f"the poses give the bone {JOINT_NAMES[PARENTS[child]]} -> {JOINT_NAMES[child]} a "
                    f"length of {length:.3g} m (at most {MAX_BONE_LENGTH:g}); are the positions in "
                    "metres?"
                )
            offsets[child] = default[child] / np.linalg.norm(default[child]) * length
        for joint in BRANCHING_JOINTS:
            children = list(CHILDREN[joint])
            measured = torch.as_tensor(array[:, children] - array[:, joint : joint + 1])  # (frames, k, 3)
            reference = torch.as_tensor(default[children]).expand_as(measured)
            rotation = special_procrustes(measured.transpose(-1, -2) @ reference)  # reference -> measured
            aligned = (rotation.transpose(-1, -2) @ measured.transpose(-1, -2)).transpose(-1, -2)
            offsets[children] = np.median(aligned.numpy(), axis=0)
        return cls(offsets)

    def bone_lengths(self) -> np.ndarray:
        """Length (m) of the bone ending at each joint, shape (22,) (0 for the root)."""
        return np.linalg.norm(self.offsets, axis=-1)

    def tensor(self, dtype: torch.dtype = torch.float64, device: torch.device | str | None = None) -> torch.Tensor:
        """The offsets as a tensor (22, 3)."""
        return torch.tensor(self.offsets, dtype=dtype, device=device)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Skeleton) and np.array_equal(self.offsets, other.offsets)

    def __repr__(self) -> str:
        return f"Skeleton(leg {self.leg_length():.3f} m, height {self.height():.3f} m)"

    def leg_length(self) -> float:
        """Thigh + shin (m), the mean of both legs."""
        lengths = self.bone_lengths()
        return float((lengths[4] + lengths[7] + lengths[5] + lengths[8]) / 2)

    def pelvis_height(self) -> float:
        """Height of the pelvis over the lowest joint (the toes) in the rest pose (m): standing on straight
        legs with the feet flat on the floor, the highest it stands without rising on its toes."""
        rest = self.rest_pose()
        return float(rest[0, 1] - rest[:, 1].min())

    def height(self) -> float:
        """Height of the rest pose from its lowest to its highest joint (m)."""
        rest = self.rest_pose()
        return float(rest[:, 1].max() - rest[:, 1].min())

    def rest_pose(self) -> np.ndarray:
        """World joints (22, 3) of the rest pose with the root at the origin."""
        eye = torch.eye(3, dtype=torch.float64).expand(NUM_JOINTS, 3, 3)
        return forward_kinematics(eye, torch.zeros(3, dtype=torch.float64), self.tensor()).numpy()
