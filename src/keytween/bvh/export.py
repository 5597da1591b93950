"""BVH files written: keytween's hierarchy with rotation channels (or joint positions), in metres or
centimetres, from the same numbers as the motion's NPZ."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
import torch

from keytween.errors import InputError
from keytween.files import atomic_write_text
from keytween.motion import Motion
from keytween.rotations import rotmat_to_euler
from keytween.skeleton import CHILDREN, JOINT_NAMES, PARENTS

Units = Literal["m", "cm"]
UNIT_METRES: dict[str, float] = {"m": 1.0, "cm": 0.01}


# ------------------------------------------------------------------------------------------ export
# End Site offsets (metres) for our leaf joints: toe tips, top of the head, hands. Only their look in
# other tools depends on them; they carry no motion.
_END_SITES: dict[int, tuple[float, float, float]] = {
    10: (0.0, 0.0, 0.05), 11: (0.0, 0.0, 0.05), 15: (0.0, 0.12, 0.0), 20: (0.08, 0.0, 0.0), 21: (-0.08, 0.0, 0.0),
}  # fmt: skip


def _depth_first(joint: int = 0) -> list[int]:
    order = [joint]
    for child in CHILDREN[joint]:
        order += _depth_first(child)
    return order


def format_bvh(motion: Motion, units: Units = "m", joint_positions: bool = False) -> str:
    """The BVH text of a Motion; see save_bvh."""
    if units not in UNIT_METRES:
        raise InputError(f"unknown BVH units '{units}'; choose m or cm")
    per_metre = 1.0 / UNIT_METRES[units]
    skeletal = motion.skeletal()
    rotations = torch.as_tensor(skeletal.rotations, dtype=torch.float64)
    root = torch.as_tensor(skeletal.joints[:, 0], dtype=torch.float64)
    local_positions = None
    if joint_positions:
        # Each joint's position in its parent's frame, per frame: position channels replace the OFFSET,
        # so the file reproduces the motion's joints exactly even where its bones change length.
        joints = torch.as_tensor(motion.joints, dtype=torch.float64)
        world = [rotations[:, 0]]
        for j in range(1, len(JOINT_NAMES)):
            world.append(world[PARENTS[j]] @ rotations[:, j])
        local_positions = (
            torch.stack(
                [torch.zeros_like(root)]
                + [
                    (world[PARENTS[j]].transpose(-1, -2) @ (joints[:, j] - joints[:, PARENTS[j]])[..., None])[..., 0]
                    for j in range(1, len(JOINT_NAMES))
                ],
                dim=1,
            ).numpy()
            * per_metre
        )
    # Channels "Zrotation Yrotation Xrotation" mean R = Rz @ Ry @ Rx: intrinsic "ZYX" (keytween.rotations).
    euler = rotmat_to_euler("ZYX", rotations, degrees=True).numpy()
    # Whole turns are free: unwrapping keeps each curve continuous for tools that interpolate them.
    euler = np.unwrap(euler, period=360.0, axis=0)
    offsets = skeletal.skeleton.offsets * per_metre
    order = _depth_first()
    lines = ["HIERARCHY"]

    def write(joint: int, depth: int) -> None:
        pad = "\t" * depth
        keyword = "ROOT" if joint == 0 else "JOINT"
        lines.append(f"{pad}{keyword} {JOINT_NAMES[joint]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}\tOFFSET {offsets[joint, 0]:.6f} {offsets[joint, 1]:.6f} {offsets[joint, 2]:.6f}")
        moves = joint == 0 or joint_positions
        position = "Xposition Yposition Zposition " if moves else ""
        lines.append(f"{pad}\tCHANNELS {6 if moves else 3} {position}Zrotation Yrotation Xrotation")
        for child in CHILDREN[joint]:
            write(child, depth + 1)
        if not CHILDREN[joint]:
            site = np.array(_END_SITES[joint]) * per_metre
            lines.extend(
                [
                    f"{pad}\tEnd Site",
                    f"{pad}\t{{",
                    f"{pad}\t\tOFFSET {site[0]:.6f} {site[1]:.6f} {site[2]:.6f}",
                    f"{pad}\t}}",
                ]
            )
        lines.append(f"{pad}}}")

    write(0, 0)
    lines += ["MOTION", f"Frames: {motion.num_frames}", f"Frame Time: {1.0 / motion.fps:.8f}"]
    if local_positions is None:
        values = np.concatenate([root.numpy() * per_metre, euler[:, order].reshape(motion.num_frames, -1)], axis=1)
    else:
        local_positions[:, 0] = root.numpy() * per_metre
        values = np.concatenate([local_positions[:, order], euler[:, order]], axis=2).reshape(motion.num_frames, -1)
    # Six decimals: 1e-6 degrees and 1e-6 file units, so the file's joints match the motion's to ~1e-6 m.
    # One %-format a row (the same text as f"{value:.6f}" a value, a third faster: 100,000 frames took 6 s).
    row_format = " ".join(["%.6f"] * values.shape[1])
    lines += [row_format % tuple(row) for row in values.tolist()]
    return "\n".join(lines) + "\n"


def save_bvh(motion: Motion, path: str | Path, units: Units = "m", joint_positions: bool = False) -> Path:
    """Write a Motion as BVH on keytween's 22-joint hierarchy and return the path.

    The hierarchy is our SMPL joints with the motion's skeleton as rest offsets (a T-pose), Y up,
    facing +Z, lengths in metres (units="m") or centimetres ("cm"); the root has Xposition Yposition
    Zposition Zrotation Yrotation Xrotation channels, other joints Zrotation Yrotation Xrotation, and Frame
    Time is 1/fps. A skeletal motion is written from its own rotations and offsets, so the file's joints
    are the motion's; any other motion is first posed on Skeleton.from_joints (Motion.skeletal), so its
    bone lengths are its own medians and where they vary its joints move by that much.
    joint_positions=True also gives every joint position channels, so the file reproduces such a
    motion's joints exactly. Text and keyframes are not stored.
    """
    path = Path(path)
    text = format_bvh(motion, units, joint_positions)
    return atomic_write_text(path, text, encoding="ascii")
