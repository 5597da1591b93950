"""Posing one frame for the studio: a pose moved so that chosen joints reach targets, by the skeleton
solve's reach_pose (damped Gauss-Newton over every joint's rotation), on the pose's own bones.

While a joint is dragged the page asks for previews: each starts from the pose the previous request from
the same starting pose reached (the target has moved a few centimetres since), every target soft, and
takes one Gauss-Newton step; the full solve from the starting pose comes on release, so the key does not
depend on the path the mouse took.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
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
# A preview gives no target importance 1: reach_pose then runs only its trade-off solve (a third of the
# iterations: one Gauss-Newton step here), without the exact pass and the restarts a target out of reach
# sets off. From the last pose reached, one step follows a pointer moving 2.5 cm an update to within 1 mm
# (median) in 7.5 ms, against 20 ms for three steps and 25-40 ms for the full solve (docs/performance.md).
PREVIEW_ITERATIONS = 3
PREVIEW_IMPORTANCE = 0.99  # what the hard targets and the facing weigh in a preview


@dataclass(frozen=True)
class Reached:
    """A pose (22, 3) and the hard targets it could not meet."""

    joints: np.ndarray
    missed: list[str]


def reach(
    pose: np.ndarray | list,
    hard: dict[str, list[float]],
    soft: dict[str, list[float]] | None = None,
    facing_deg: float | None = None,
    preview: bool = False,
) -> Reached:
    """pose (22, 3) moved as little as the solve can so that the `hard` joints (name → [x, y, z], metres)
    meet their targets, the `soft` ones stay near theirs and the body faces facing_deg (0: +Z, 90: +X).
    preview: a quick pose near that one, from the last pose reached from this pose (see the module)."""
    import torch

    from keytween.geometry import heading_vectors
    from keytween.solve import reach_pose

    try:
        pose = np.asarray(pose, np.float64)
    except ValueError:
        raise InputError("a pose is 22 [x, y, z] joint positions") from None
    if pose.shape != (NUM_JOINTS, 3) or not np.isfinite(pose).all():
        raise InputError(f"a pose is 22 finite [x, y, z] joint positions, got shape {pose.shape}")
    soft = soft or {}
    targets = torch.tensor(pose)[None].clone()
    importance = torch.zeros(1, NUM_JOINTS, dtype=torch.float64)
    hard_importance = PREVIEW_IMPORTANCE if preview else 1.0
    for weight, chosen in ((SOFT_IMPORTANCE, soft), (hard_importance, hard)):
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
        facing = heading_vectors(torch.tensor([math.radians(facing_deg)], dtype=torch.float64))
        facing_importance = torch.full((1,), hard_importance, dtype=torch.float64)
    start = pose.tobytes()
    offsets, rotations, root = _rig(start)
    if preview:
        rotations, root = _last_reached.get(start, (rotations, root))
    rotations, root = reach_pose(
        rotations,
        root,
        offsets,
        targets,
        importance,
        PREVIEW_ITERATIONS if preview else ITERATIONS,
        facing,
        facing_importance,
    )
    _last_reached.put(start, (rotations, root))
    joints = forward_kinematics(rotations, root, offsets)[0].numpy()
    missed = [
        name
        for name, value in hard.items()
        if np.linalg.norm(joints[joint_index(name)] - np.asarray(value)) > REACH_TOLERANCE
    ]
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


class _Recent:
    """The last pose reached from each of a few starting poses (a drag's previews start from there)."""

    def __init__(self, size: int = 8) -> None:
        self.size = size
        self._poses: OrderedDict[bytes, tuple] = OrderedDict()
        self._lock = threading.Lock()  # requests are answered on several threads

    def get(self, start: bytes, default: tuple) -> tuple:
        with self._lock:
            return self._poses.get(start, default)

    def put(self, start: bytes, reached: tuple) -> None:
        with self._lock:
            self._poses[start] = reached
            self._poses.move_to_end(start)
            while len(self._poses) > self.size:
                self._poses.popitem(last=False)


_last_reached = _Recent()
