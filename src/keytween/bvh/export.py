"""BVH files written: keytween's hierarchy with rotation channels (or joint positions), in metres or
centimetres, from the same numbers as the motion's NPZ."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from keytween.errors import InputError
from keytween.files import atomic_write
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


# Frames converted and formatted at a time: the whole motion's values as Python floats at once were 220 MB and
# its text's rows as strings 65 MB more at the 100,000-frame limit.
ROWS_AT_A_TIME = 4096


def format_bvh(motion: Motion, units: Units = "m", joint_positions: bool = False) -> str:
    """The BVH text of a Motion; see save_bvh."""
    return "".join(bvh_text_parts(motion, units, joint_positions))


def bvh_text_parts(motion: Motion, units: Units = "m", joint_positions: bool = False) -> Iterator[str]:
    """The BVH text of a Motion in pieces (the hierarchy, then ROWS_AT_A_TIME frame lines at a time), whose
    concatenation is format_bvh's text: memory of a piece, not of the whole file."""
    if units not in UNIT_METRES:
        raise InputError(f"unknown BVH units '{units}'; choose m or cm")
    per_metre = 1.0 / UNIT_METRES[units]
    skeletal = motion.skeletal()
    frames = motion.num_frames
    rotations = torch.as_tensor(skeletal.rotations, dtype=torch.float64)
    root = skeletal.joints[:, 0].astype(np.float64)
    # Channels "Zrotation Yrotation Xrotation" mean R = Rz @ Ry @ Rx: intrinsic "ZYX" (keytween.rotations).
    euler = np.empty((frames, len(JOINT_NAMES), 3))
    for start in range(0, frames, ROWS_AT_A_TIME):
        piece = rotations[start : start + ROWS_AT_A_TIME]
        euler[start : start + ROWS_AT_A_TIME] = rotmat_to_euler("ZYX", piece, degrees=True).numpy()
    # Whole turns are free: unwrapping keeps each curve continuous for tools that interpolate them (a joint at a
    # time: each curve is unwrapped on its own).
    for joint in range(len(JOINT_NAMES)):
        euler[:, joint] = np.unwrap(euler[:, joint], period=360.0, axis=0)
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
    lines += ["MOTION", f"Frames: {frames}", f"Frame Time: {1.0 / motion.fps:.8f}"]
    yield "\n".join(lines) + "\n"
    # Six decimals: 1e-6 degrees and 1e-6 file units, so the file's joints match the motion's to ~1e-6 m.
    # One %-format a row (the same text as f"{value:.6f}" a value, a third faster: 100,000 frames took 6 s).
    row_format = None
    for start in range(0, frames, ROWS_AT_A_TIME):
        stop = min(frames, start + ROWS_AT_A_TIME)
        if not joint_positions:
            values = np.concatenate(
                [root[start:stop] * per_metre, euler[start:stop, order].reshape(stop - start, -1)], 1
            )
        else:
            # Each joint's position in its parent's frame, per frame: position channels replace the OFFSET,
            # so the file reproduces the motion's joints exactly even where its bones change length.
            local_positions = _local_positions(rotations[start:stop], motion.joints[start:stop]) * per_metre
            local_positions[:, 0] = root[start:stop] * per_metre
            values = np.concatenate([local_positions[:, order], euler[start:stop, order]], axis=2).reshape(
                stop - start, -1
            )
        row_format = row_format or " ".join(["%.6f"] * values.shape[1])
        yield "\n".join([row_format % tuple(row) for row in values.tolist()]) + "\n"


def _local_positions(rotations: torch.Tensor, joints: np.ndarray) -> np.ndarray:
    """Each joint's position (frames, 22, 3) in its parent's frame (the root's: 0) of local rotations
    (frames, 22, 3, 3) and world joints (frames, 22, 3)."""
    joints = torch.as_tensor(joints, dtype=torch.float64)
    world = [rotations[:, 0]]
    for j in range(1, len(JOINT_NAMES)):
        world.append(world[PARENTS[j]] @ rotations[:, j])
    return torch.stack(
        [torch.zeros_like(joints[:, 0])]
        + [
            (world[PARENTS[j]].transpose(-1, -2) @ (joints[:, j] - joints[:, PARENTS[j]])[..., None])[..., 0]
            for j in range(1, len(JOINT_NAMES))
        ],
        dim=1,
    ).numpy()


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
    parts = bvh_text_parts(motion, units, joint_positions)
    first = next(parts)  # a bad unit is refused before any file is made

    def write(temp: Path) -> None:
        with open(temp, "w", encoding="ascii") as handle:
            handle.write(first)
            for part in parts:
                handle.write(part)

    return atomic_write(path, write)
