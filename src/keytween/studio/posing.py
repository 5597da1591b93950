"""Posing one frame for the studio: a pose moved so that chosen joints reach targets, by the skeleton
solve's reach_pose (damped Gauss-Newton over every joint's rotation), on the pose's own bones."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from keytween.errors import InputError
from keytween.skeleton import NUM_JOINTS, Skeleton, forward_kinematics, inverse_kinematics, joint_index

# How strongly a soft target holds its joint against a hard one: enough to keep a pinned elbow near
# where it was while the hand is dragged, little enough that the arm still bends.
SOFT_IMPORTANCE = 0.3
# A hard target missed by more than this is reported as out of reach (metres).
REACH_TOLERANCE = 1e-3
ITERATIONS = 30


@dataclass(frozen=True)
class Reached:
    """A pose (22, 3) and the hard targets it could not meet."""

    joints: np.ndarray
    missed: list[str]


def reach(pose: np.ndarray | list, hard: dict[str, list[float]], soft: dict[str, list[float]] | None = None,
          facing_deg: float | None = None) -> Reached:  # fmt: skip
    """pose (22, 3) moved as little as the solve can so that the `hard` joints (name → [x, y, z], metres)
    meet their targets, the `soft` ones stay near theirs and the body faces facing_deg (0: +Z, 90: +X)."""
    import torch

    from keytween.solve import reach_pose
    from keytween.solve.reach import facing_directions

    try:
        pose = np.asarray(pose, np.float64)
    except ValueError:
        raise InputError("a pose is 22 [x, y, z] joint positions") from None
    if pose.shape != (NUM_JOINTS, 3) or not np.isfinite(pose).all():
        raise InputError(f"a pose is 22 finite [x, y, z] joint positions, got shape {pose.shape}")
    soft = soft or {}
    targets = torch.tensor(pose)[None].clone()
    importance = torch.zeros(1, NUM_JOINTS, dtype=torch.float64)
    for weight, chosen in ((SOFT_IMPORTANCE, soft), (1.0, hard)):
        for name, value in chosen.items():
            position = np.asarray(value, np.float64)  # pydantic made it a list of floats
            if position.shape != (3,) or not np.isfinite(position).all():
                raise InputError(f"the target of {name} is not a finite [x, y, z]")
            targets[0, joint_index(name)] = torch.tensor(position)
            importance[0, joint_index(name)] = weight
    facing = facing_importance = None
    if facing_deg is not None:
        if not math.isfinite(facing_deg):
            raise InputError("facing_deg is NaN or infinite")
        facing = facing_directions(torch.tensor([math.radians(facing_deg)], dtype=torch.float64))
        facing_importance = torch.ones(1, dtype=torch.float64)
    offsets, rotations, root = _rig(pose.tobytes())
    rotations, root = reach_pose(rotations, root, offsets, targets, importance, ITERATIONS, facing, facing_importance)
    joints = forward_kinematics(rotations, root, offsets)[0].numpy()
    missed = [name for name, value in hard.items()
              if np.linalg.norm(joints[joint_index(name)] - np.asarray(value)) > REACH_TOLERANCE]  # fmt: skip
    return Reached(joints, missed)


@lru_cache(maxsize=8)
def _rig(pose_bytes: bytes) -> tuple:
    """The bones (22, 3), local rotations (1, 22, 3, 3) and root (1, 3) of a pose: a drag asks for many
    targets from the same starting pose, and fitting it is half the cost of a reach."""
    import torch

    pose = np.frombuffer(pose_bytes, np.float64).reshape(NUM_JOINTS, 3)
    offsets = Skeleton.from_joints(pose).tensor(torch.float64)
    rotations, root = inverse_kinematics(torch.tensor(pose)[None], offsets)
    return offsets, rotations, root
