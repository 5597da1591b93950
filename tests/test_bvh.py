"""BVH: parser semantics, unusual but legal files, presets and retargeting, export round trips, errors, CLI,
resampling. Every fixture is written here; expected world positions come
from an independent NumPy FK with SciPy's Euler angles (intrinsic, upper-case axes)."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from conftest import walking_clip
from keytween import cli
from keytween.bvh import (
    PRESET_NAMES,
    PRESETS,
    bvh_world_positions,
    detect_preset,
    format_bvh,
    load_bvh,
    parse_bvh,
    read_bvh,
    retarget_joints,
    save_bvh,
)
from keytween.errors import InputError
from keytween.io import load_motion, save_motion
from keytween.motion import Motion
from keytween.resample import resample_joints
from keytween.skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS, bone_lengths, forward_kinematics
from keytween.units import BVH_PRESETS

CMU_UNIT = 0.0254 / 0.45


# ------------------------------------------------------------------------------------ fixture writer
@dataclass
class Skeleton:
    """A BVH skeleton: names, parents, offsets (file units) and End Site offsets of some joints."""

    names: list[str]
    parents: list[int]
    offsets: np.ndarray
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)

    def index(self, name: str) -> int:
        return self.names.index(name)


def make_skeleton(spec: list[tuple[str, str | None, tuple[float, float, float]]], unit: float = 1.0) -> Skeleton:
    """From (name, parent name, offset in metres) rows; leaves get an End Site along their own bone."""
    names = [name for name, _, _ in spec]
    parents = [-1 if parent is None else names.index(parent) for _, parent, _ in spec]
    offsets = np.array([offset for _, _, offset in spec], dtype=np.float64) / unit
    leaves = [j for j in range(len(names)) if j not in parents]
    return Skeleton(names, parents, offsets, {j: 0.3 * offsets[j] for j in leaves})


def with_right_side(spec: list) -> list:
    """Add mirrored right joints (x -> -x) after the left ones: Left* -> Right*, L* -> R*."""

    def mirror(name: str | None) -> str | None:
        if name is None:
            return None
        if name.startswith("Left"):
            return "Right" + name[4:]
        return "R" + name[1:] if name in ("LHipJoint", "LThumb") else name

    right = [(mirror(n), mirror(p), (-o[0], o[1], o[2])) for n, p, o in spec if mirror(n) != n]
    return spec + right


def fk(skeleton: Skeleton, rotations: np.ndarray, root: np.ndarray) -> np.ndarray:
    """World positions (frames, joints, 3): x_child = x_parent + R_parent @ offset; the root is at `root`."""
    frames, count = rotations.shape[:2]
    positions = np.zeros((frames, count, 3))
    world = np.zeros((frames, count, 3, 3))
    for j, p in enumerate(skeleton.parents):
        if p < 0:
            positions[:, j], world[:, j] = root, rotations[:, j]
        else:
            positions[:, j] = positions[:, p] + world[:, p] @ skeleton.offsets[j]
            world[:, j] = world[:, p] @ rotations[:, j]
    return positions


def depth_first(skeleton: Skeleton, joint: int) -> list[int]:
    order = [joint]
    for child in (c for c, p in enumerate(skeleton.parents) if p == joint):
        order += depth_first(skeleton, child)
    return order


def write_bvh(
    skeleton: Skeleton,
    rotations: np.ndarray,
    root: np.ndarray,
    frame_time: float,
    orders: str | list[str] = "ZXY",
    six_channels: bool = False,
    newline: str = "\n",
    indent: str = "\t",
    brace_on_name_line: bool = False,
    sep: str = " ",
) -> str:
    """BVH text; rotations (frames, joints, 3, 3) local, root (frames, 3) in file units."""
    count = len(skeleton.names)
    orders = [orders] * count if isinstance(orders, str) else orders
    lines: list[str] = ["HIERARCHY"]
    columns: list[np.ndarray] = []
    frames = len(root)

    def number(*values: float) -> str:
        return sep.join(f"{v:.9f}" for v in values)

    def write(j: int, depth: int) -> None:
        pad = indent * depth
        keyword = "ROOT" if skeleton.parents[j] < 0 else "JOINT"
        open_brace = " {" if brace_on_name_line else ""
        lines.append(f"{pad}{keyword} {skeleton.names[j]}{open_brace}")
        if not brace_on_name_line:
            lines.append(pad + "{")
        lines.append(f"{pad}{indent}OFFSET{sep}{number(*skeleton.offsets[j])}")
        rotation_names = [f"{axis}rotation" for axis in orders[j]]
        if skeleton.parents[j] < 0 or six_channels:
            names = ["Xposition", "Yposition", "Zposition"] + rotation_names
            columns.append(root if skeleton.parents[j] < 0 else np.tile(skeleton.offsets[j], (frames, 1)))
        else:
            names = rotation_names
        angles = Rotation.from_matrix(rotations[:, j]).as_euler(orders[j], degrees=True)
        columns.append(angles)
        lines.append(f"{pad}{indent}CHANNELS{sep}{len(names)}{sep}{sep.join(names)}")
        for child in (c for c, p in enumerate(skeleton.parents) if p == j):
            write(child, depth + 1)
        if j in skeleton.end_sites:
            site = number(*skeleton.end_sites[j])
            lines.extend(
                [
                    f"{pad}{indent}End Site",
                    f"{pad}{indent}{{",
                    f"{pad}{indent}{indent}OFFSET{sep}{site}",
                    f"{pad}{indent}}}",
                ]
            )
        lines.append(pad + "}")

    for j in range(count):
        if skeleton.parents[j] < 0:
            write(j, 0)
    values = np.concatenate(columns, axis=1)
    lines += ["MOTION", f"Frames: {frames}", f"Frame Time: {frame_time:.8f}"]
    lines += [sep.join(f"{v:.9f}" for v in row) for row in values]
    return newline.join(lines) + newline


def random_motion(count: int, frames: int, seed: int, scale: float = 0.35) -> tuple[np.ndarray, np.ndarray]:
    """Sane random local rotations (frames, count, 3, 3), frame 0 the rest pose, and a walking root path."""
    rng = np.random.default_rng(seed)
    rotvec = rng.uniform(-scale, scale, (frames, count, 3))
    rotvec[0] = 0.0
    rotations = Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_matrix().reshape(frames, count, 3, 3)
    bob = 0.9 + 0.02 * np.sin(np.arange(frames))
    root = np.stack([np.linspace(0.0, 0.6, frames), bob, np.linspace(0.0, 1.0, frames)], axis=1)
    return rotations, root


def rebase(skeleton: Skeleton, rotations: np.ndarray, frames: np.ndarray) -> tuple[Skeleton, np.ndarray]:
    """The same motion with each joint's frame turned by a constant rotation C_j (LaFAN1-style rest poses):
    offset'_j = C_parent^T offset_j and local'_j = C_parent^T local_j C_j give the same world positions."""
    offsets = skeleton.offsets.copy()
    local = rotations.copy()
    for j, p in enumerate(skeleton.parents):
        parent_frame = np.eye(3) if p < 0 else frames[p]
        offsets[j] = parent_frame.T @ skeleton.offsets[j]
        local[:, j] = parent_frame.T @ rotations[:, j] @ frames[j]
    end_sites = {j: frames[j].T @ site for j, site in skeleton.end_sites.items()}
    return Skeleton(skeleton.names, skeleton.parents, offsets, end_sites), local


def bone_along_x_frames(skeleton: Skeleton) -> np.ndarray:
    """Per joint, a rotation taking +X to its first child's offset, as in LaFAN1's hierarchy."""
    frames = np.tile(np.eye(3), (len(skeleton.names), 1, 1))
    for j in range(len(skeleton.names)):
        children = [c for c, p in enumerate(skeleton.parents) if p == j]
        if children and np.linalg.norm(skeleton.offsets[children[0]]) > 0:
            direction = skeleton.offsets[children[0]] / np.linalg.norm(skeleton.offsets[children[0]])
            frames[j] = Rotation.align_vectors([direction], [[1.0, 0.0, 0.0]])[0].as_matrix()
    return frames


# ------------------------------------------------------------------------ synthetic real-name skeletons
MIXAMO_SPEC = with_right_side(
    [
        ("Hips", None, (0.0, 1.0, 0.0)),
        ("Spine", "Hips", (0.0, 0.10, 0.01)),
        ("Spine1", "Spine", (0.0, 0.12, 0.0)),
        ("Spine2", "Spine1", (0.0, 0.13, 0.0)),
        ("Neck", "Spine2", (0.0, 0.15, 0.01)),
        ("Head", "Neck", (0.0, 0.10, 0.02)),
        ("HeadTop_End", "Head", (0.0, 0.18, 0.0)),
        ("LeftShoulder", "Spine2", (0.06, 0.10, 0.0)),
        ("LeftArm", "LeftShoulder", (0.12, 0.0, 0.0)),
        ("LeftForeArm", "LeftArm", (0.27, 0.0, 0.0)),
        ("LeftHand", "LeftForeArm", (0.25, 0.0, 0.0)),
        ("LeftHandIndex1", "LeftHand", (0.09, 0.0, 0.02)),
        ("LeftUpLeg", "Hips", (0.09, -0.07, 0.0)),
        ("LeftLeg", "LeftUpLeg", (0.0, -0.42, 0.0)),
        ("LeftFoot", "LeftLeg", (0.0, -0.41, -0.01)),
        ("LeftToeBase", "LeftFoot", (0.0, -0.06, 0.13)),
        ("LeftToe_End", "LeftToeBase", (0.0, 0.0, 0.06)),
    ]
)
LAFAN1_SPEC = with_right_side(
    [
        ("Hips", None, (0.0, 0.95, 0.0)),
        ("LeftUpLeg", "Hips", (0.10, -0.05, 0.0)),
        ("LeftLeg", "LeftUpLeg", (0.0, -0.43, 0.0)),
        ("LeftFoot", "LeftLeg", (0.0, -0.42, 0.0)),
        ("LeftToe", "LeftFoot", (0.0, -0.05, 0.16)),
        ("Spine", "Hips", (0.0, 0.07, -0.01)),
        ("Spine1", "Spine", (0.0, 0.126, 0.0)),
        ("Spine2", "Spine1", (0.0, 0.123, 0.0)),
        ("Neck", "Spine2", (0.0, 0.26, 0.0)),
        ("Head", "Neck", (0.0, 0.118, 0.01)),
        ("LeftShoulder", "Spine2", (0.06, 0.20, -0.015)),
        ("LeftArm", "LeftShoulder", (0.113, 0.0, 0.0)),
        ("LeftForeArm", "LeftArm", (0.33, 0.0, 0.0)),
        ("LeftHand", "LeftForeArm", (0.25, 0.0, 0.0)),
    ]
)
CMU_SPEC = with_right_side(
    [
        ("Hips", None, (0.0, 0.0, 0.0)),
        ("LHipJoint", "Hips", (0.0, 0.0, 0.0)),
        ("LeftUpLeg", "LHipJoint", (0.08, -0.09, 0.03)),
        ("LeftLeg", "LeftUpLeg", (0.02, -0.40, 0.0)),
        ("LeftFoot", "LeftLeg", (0.02, -0.40, 0.0)),
        ("LeftToeBase", "LeftFoot", (0.0, -0.03, 0.13)),
        ("LowerBack", "Hips", (0.0, 0.0, 0.0)),
        ("Spine", "LowerBack", (0.0, 0.115, -0.01)),
        ("Spine1", "Spine", (0.0, 0.115, 0.0)),
        ("Neck", "Spine1", (0.0, 0.0, 0.0)),
        ("Neck1", "Neck", (0.0, 0.10, 0.01)),
        ("Head", "Neck1", (0.0, 0.10, -0.01)),
        ("LeftShoulder", "Spine1", (0.0, 0.0, 0.0)),
        ("LeftArm", "LeftShoulder", (0.19, 0.07, -0.02)),
        ("LeftForeArm", "LeftArm", (0.28, 0.0, 0.0)),
        ("LeftHand", "LeftForeArm", (0.20, 0.0, 0.0)),
        ("LeftFingerBase", "LeftHand", (0.0, 0.0, 0.0)),
        ("LeftHandIndex1", "LeftFingerBase", (0.04, 0.0, 0.0)),
        ("LThumb", "LeftHand", (0.02, 0.0, 0.02)),
    ]
)


@dataclass
class PresetCase:
    name: str
    spec: list
    unit: float
    fps: float
    orders: str
    prefix: str = ""
    bone_along_x: bool = False


PRESET_CASES = [
    PresetCase("cmu", CMU_SPEC, CMU_UNIT, 120.0, "ZYX"),
    PresetCase("lafan1", LAFAN1_SPEC, 0.01, 30.0, "ZYX", bone_along_x=True),
    PresetCase("mixamo", MIXAMO_SPEC, 0.01, 30.0, "ZXY", prefix="mixamorig:"),
    PresetCase("mixamo", MIXAMO_SPEC, 0.01, 30.0, "ZXY"),
]


def write_preset_file(case: PresetCase, path: Path, frames: int = 24, drop: tuple[str, ...] = ()) -> np.ndarray:
    """Write a synthetic file for a preset; returns the world positions (frames, joints, 3) in metres."""
    spec = [(case.prefix + n, p and case.prefix + p, o) for n, p, o in case.spec if n not in drop]
    skeleton = make_skeleton(spec, case.unit)
    rotations, root = random_motion(len(spec), frames, seed=len(spec))
    world = fk(skeleton, rotations, root / case.unit) * case.unit
    if case.bone_along_x:
        skeleton, rotations = rebase(skeleton, rotations, bone_along_x_frames(skeleton))
    path.write_text(write_bvh(skeleton, rotations, root / case.unit, 1.0 / case.fps, case.orders))
    return world


def mapped_joints(case: PresetCase, world: np.ndarray) -> np.ndarray:
    """Our 22 joints as the preset places them: the mean of the listed source joints."""
    names = [n for n, _, _ in case.spec]
    groups = [[names.index(theirs) for theirs in PRESETS[case.name].joints[ours]] for ours in JOINT_NAMES]
    return np.stack([world[:, group].mean(axis=1) for group in groups], axis=1)


@pytest.fixture
def walk_motion() -> Motion:
    return Motion(walking_clip(), 20.0)


# ------------------------------------------------------------------------------------ parser semantics
def test_channel_order_is_applied_as_listed() -> None:
    """Zrotation 90 then Xrotation 90 (R = Rz @ Rx) takes offset (0, 0, 1) to (1, 0, 0); the reverse order
    would give (0, -1, 0). Position channels replace the root's OFFSET; Yrotation 90 turns +X to -Z."""
    text = (
        "HIERARCHY\nROOT a\n{\n OFFSET 5 5 5\n CHANNELS 4 Xposition Yposition Zposition Yrotation\n"
        " JOINT b\n {\n  OFFSET 1 0 0\n  CHANNELS 2 Zrotation Xrotation\n  End Site\n  {\n   OFFSET 0 0 1\n  }\n"
        " }\n}\nMOTION\nFrames: 2\nFrame Time: 0.5\n1 2 3 0 0 0\n1 2 3 90 90 90\n"
    )
    bvh = parse_bvh(text)
    positions = bvh_world_positions(bvh).numpy()
    assert bvh.names == ("a", "b", "b/End Site") and bvh.fps == 2.0
    np.testing.assert_allclose(positions[0], [[1, 2, 3], [2, 2, 3], [2, 2, 4]], atol=1e-12)
    # Frame 1: the root turns +90 about Y (x -> -z); b's own Rz Rx takes (0, 0, 1) to (1, 0, 0), then the root's Ry.
    np.testing.assert_allclose(positions[1], [[1, 2, 3], [1, 2, 2], [1, 2, 1]], atol=1e-12)


@pytest.mark.parametrize("orders", ["ZXY", "XYZ", "YXZ", "ZYX", "mixed"])
def test_world_positions_match_independent_fk(orders: str) -> None:
    skeleton = make_skeleton(MIXAMO_SPEC, 0.01)
    rotations, root = random_motion(len(skeleton.names), 6, seed=3, scale=1.2)
    choice = ["ZXY", "XYZ", "YXZ", "ZYX", "XZY", "YZX"]
    per_joint = [choice[j % 6] for j in range(len(skeleton.names))] if orders == "mixed" else orders
    bvh = parse_bvh(write_bvh(skeleton, rotations, root * 100, 1 / 30, per_joint))
    expected = fk(skeleton, rotations, root * 100)
    positions = bvh_world_positions(bvh).numpy()[:, [bvh.names.index(name) for name in skeleton.names]]
    np.testing.assert_allclose(positions, expected, atol=1e-5)


UNUSUAL = {
    "tabs_crlf": {"indent": "\t", "newline": "\r\n", "sep": "\t"},
    "spaces_cr": {"indent": "    ", "newline": "\r", "sep": "   "},
    "six_channels_everywhere": {"six_channels": True},
    "braces_on_name_lines": {"brace_on_name_line": True},
    "other_orders": {"orders": ["XYZ", "YXZ", "ZXY", "ZYX", "XZY", "YZX"] * 7},
}


@pytest.mark.parametrize("variant", list(UNUSUAL))
def test_legal_unusual_files_give_the_same_positions(variant: str) -> None:
    skeleton = make_skeleton(MIXAMO_SPEC, 0.01)
    rotations, root = random_motion(len(skeleton.names), 5, seed=5)
    plain = bvh_world_positions(parse_bvh(write_bvh(skeleton, rotations, root * 100, 1 / 30)))
    options = dict(UNUSUAL[variant])
    unusual = bvh_world_positions(parse_bvh(write_bvh(skeleton, rotations, root * 100, 1 / 30, **options)))
    np.testing.assert_allclose(unusual.numpy(), plain.numpy(), atol=1e-5)


def test_rest_frames_along_bones_give_the_same_positions() -> None:
    """LaFAN1's hierarchy points every bone along its parent's +X and puts the pose in the rotations."""
    skeleton = make_skeleton(LAFAN1_SPEC, 0.01)
    rotations, root = random_motion(len(skeleton.names), 5, seed=6)
    plain = bvh_world_positions(parse_bvh(write_bvh(skeleton, rotations, root * 100, 1 / 30, "ZYX")))
    rebased, local = rebase(skeleton, rotations, bone_along_x_frames(skeleton))
    assert np.allclose(rebased.offsets[rebased.index("LeftLeg"), 1:], 0.0)
    other = bvh_world_positions(parse_bvh(write_bvh(rebased, local, root * 100, 1 / 30, "ZYX")))
    np.testing.assert_allclose(other.numpy(), plain.numpy(), atol=1e-5)


def test_lower_case_keywords_blank_lines_and_names_with_spaces() -> None:
    text = (
        "hierarchy\n\nroot My Hips\n{\n\toffset 0 0 0\n\tchannels 3 xposition yposition zposition\n"
        "\tend site\n\t{\n\t\toffset 0 1 0\n\t}\n}\n\nmotion\nframes: 1\nframe time: 0.0083333\n"
        "\n1 2 3\n\n"
    )
    bvh = parse_bvh(text)
    assert bvh.names == ("My Hips", "My Hips/End Site") and bvh.fps == 120.0
    np.testing.assert_allclose(bvh_world_positions(bvh)[0].numpy(), [[1, 2, 3], [1, 3, 3]])


# ------------------------------------------------------------------------------------------- errors
def good_text() -> str:
    skeleton = make_skeleton(MIXAMO_SPEC, 0.01)
    rotations, root = random_motion(len(skeleton.names), 4, seed=1)
    return write_bvh(skeleton, rotations, root * 100, 1 / 30)


def line_of(lines: list[str], needle: str) -> int:
    return next(i for i, line in enumerate(lines) if needle in line) + 1


def broken(kind: str) -> tuple[str, str]:
    """A broken file and the message (a regex) its error must match, line number included."""
    lines = good_text().splitlines()
    if kind == "truncated":
        return "\n".join(lines[:-2]) + "\n", rf"line {len(lines) - 1}: the motion data ends after 2 of 4 frames"
    if kind == "cut_line":
        lines[-1] = " ".join(lines[-1].split()[:10])
        return "\n".join(lines), rf"line {len(lines)}: frame 4 has 10 values; the hierarchy has 84 channels"
    if kind == "nan":
        values = lines[-2].split()
        values[7] = "nan"
        lines[-2] = " ".join(values)
        return "\n".join(lines), rf"line {len(lines) - 1}: frame 3 contains NaN"
    if kind == "not_a_number":
        values = lines[-3].split()
        values[2] = "1.2.3"
        lines[-3] = " ".join(values)
        return "\n".join(lines), rf"line {len(lines) - 2}: '1.2.3' is not a number"
    if kind == "unknown_keyword":
        number = line_of(lines, "JOINT Neck") + 2
        lines[number - 1] = lines[number - 1].replace("OFFSET", "OFSET")
        return "\n".join(lines), rf"line {number}: unknown keyword 'OFSET' in joint 'Neck'"
    if kind == "missing_open_brace":
        number = line_of(lines, "JOINT Spine1")
        del lines[number]
        return "\n".join(lines), rf"line {number + 1}: expected '{{' after joint 'Spine1', found 'OFFSET'"
    if kind == "missing_close_brace":
        number = line_of(lines, "MOTION")
        del lines[number - 2]
        return "\n".join(lines), rf"line {number - 1}: found MOTION while joint 'Hips' .* a '}}' is missing"
    if kind == "bad_channel":
        number = line_of(lines, "CHANNELS 3")
        lines[number - 1] = lines[number - 1].replace("Xrotation", "Wrotation")
        return "\n".join(lines), rf"line {number}: unknown channel 'Wrotation'"
    if kind == "too_many_frames":
        return "\n".join(lines + [lines[-1]]), rf"line {len(lines) + 1}: more frame lines than the 4"
    if kind == "bad_frame_time":
        number = line_of(lines, "Frame Time")
        lines[number - 1] = "Frame Time: 0"
        return "\n".join(lines), rf"line {number}: Frame Time '0' is not a positive number"
    raise AssertionError(kind)


BROKEN = ["truncated", "cut_line", "nan", "not_a_number", "unknown_keyword", "missing_open_brace",
          "missing_close_brace", "bad_channel", "too_many_frames", "bad_frame_time"]  # fmt: skip


@pytest.mark.parametrize("kind", BROKEN)
def test_broken_files_name_the_file_and_line(tmp_path: Path, kind: str) -> None:
    text, message = broken(kind)
    path = tmp_path / "broken.bvh"
    path.write_text(text)
    with pytest.raises(InputError, match=re.escape(str(path)) + ": " + message):
        read_bvh(path)


def test_empty_and_missing_files(tmp_path: Path) -> None:
    (tmp_path / "empty.bvh").write_text("")
    with pytest.raises(InputError, match="empty.bvh: the file is empty"):
        read_bvh(tmp_path / "empty.bvh")
    with pytest.raises(InputError, match="nothere.bvh: file not found"):
        load_bvh(tmp_path / "nothere.bvh")
    (tmp_path / "binary.bvh").write_bytes(b"\xff\xfe\x00HIERARCHY")
    with pytest.raises(InputError, match="binary.bvh: not a text BVH file"):
        read_bvh(tmp_path / "binary.bvh")


# -------------------------------------------------------------------------------- presets, retargeting
@pytest.mark.parametrize("case", PRESET_CASES, ids=lambda c: c.name + ("_prefixed" if c.prefix else ""))
def test_presets_resolve_and_retarget(tmp_path: Path, case: PresetCase) -> None:
    path = tmp_path / f"{case.name}.bvh"
    world = write_preset_file(case, path)
    assert detect_preset(read_bvh(path)) == case.name
    motion = load_bvh(path, preset=case.name, retarget=True)
    np.testing.assert_allclose(load_bvh(path, retarget=True).joints, motion.joints, atol=1e-6)
    assert motion.fps == case.fps and motion.num_frames == len(world)
    joints = motion.joints.astype(np.float64)
    source = mapped_joints(case, world)

    # The preset's unit turns file lengths into metres.
    raw = load_bvh(path, preset=case.name, retarget=False).joints
    np.testing.assert_allclose(raw, source, atol=1e-5)

    # Our bone lengths, the source's bone directions (exact where a parent has one child).
    for j in range(1, NUM_JOINTS):
        bone = joints[:, j] - joints[:, PARENTS[j]]
        np.testing.assert_allclose(np.linalg.norm(bone, axis=-1), float(bone_lengths()[j]), atol=1e-5)
        if PARENTS[j] not in (0, 9):
            source_bone = source[:, j] - source[:, PARENTS[j]]
            cosine = (bone * source_bone).sum(-1) / np.linalg.norm(bone, axis=-1) / np.linalg.norm(source_bone, axis=-1)
            assert cosine.min() > 0.9999, JOINT_NAMES[j]

    # The root path scaled by the ratio of leg lengths (thigh + shin), as HumanML3D's uniform_skeleton.
    leg = np.linalg.norm(source[:, 4] - source[:, 1], axis=-1) + np.linalg.norm(source[:, 7] - source[:, 4], axis=-1)
    ours = float(bone_lengths()[4] + bone_lengths()[7])
    np.testing.assert_allclose(joints[:, 0], source[:, 0] * ours / np.median(leg), atol=1e-5)

    # Frame 0 is the source's T-pose: close to our rest pose, left on +X, toes forward, head on top.
    identity = torch.eye(3, dtype=torch.float64).expand(NUM_JOINTS, 3, 3)
    rest = forward_kinematics(identity, torch.zeros(3, dtype=torch.float64))
    np.testing.assert_allclose(joints[0] - joints[0, 0], rest.numpy(), atol=0.08)


def test_resampling_cmu_120_to_20_fps_keeps_every_sixth_frame(tmp_path: Path) -> None:
    path = tmp_path / "cmu.bvh"
    write_preset_file(PRESET_CASES[0], path, frames=25)
    full = load_bvh(path, preset="cmu")
    low = load_bvh(path, preset="cmu", fps=20)
    assert low.fps == 20.0 and low.num_frames == 5
    np.testing.assert_allclose(low.joints, full.joints[::6], atol=1e-5)


def test_missing_joints_are_listed(tmp_path: Path) -> None:
    path = tmp_path / "partial.bvh"
    case = PresetCase("mixamo", MIXAMO_SPEC, 0.01, 30.0, "ZXY", prefix="mixamorig:")
    write_preset_file(case, path, frames=3, drop=("LeftToeBase", "LeftToe_End", "HeadTop_End"))
    text = path.read_text().replace("mixamorig:Neck", "mixamorig:Neck_Upper")
    path.write_text(text)
    with pytest.raises(
        InputError,
        match=rf"{re.escape(str(path))}: the mixamo preset needs BVH joints that the "
        r"file lacks: LeftToeBase, Neck; the file's joints are: mixamorig:Hips",
    ):
        load_bvh(path, preset="mixamo")
    with pytest.raises(InputError, match="match no preset"):
        load_bvh(path)


def test_custom_json_mapping(tmp_path: Path, walk_motion: Motion) -> None:
    text = format_bvh(walk_motion)
    for name in JOINT_NAMES:
        text = re.sub(rf"(ROOT|JOINT) {name}\n", rf"\1 bone_{name}\n", text)
    path = tmp_path / "renamed.bvh"
    path.write_text(text)
    mapping = tmp_path / "map.json"
    mapping.write_text(json.dumps({name: f"bone_{name}" for name in JOINT_NAMES}))
    np.testing.assert_allclose(load_bvh(path, mapping=mapping).joints, walk_motion.joints, atol=1e-3)
    mapping.write_text(json.dumps({"pelvis": "bone_pelvis", "left_hips": "bone_left_hip"}))
    with pytest.raises(InputError, match=r"map.json: entry 'left_hips': not one of our joint names \(did you mean"):
        load_bvh(path, mapping=mapping)
    mapping.write_text(json.dumps({"pelvis": "bone_pelvis"}))
    with pytest.raises(InputError, match=r"map.json: our joints left_hip, right_hip, .* have no BVH joint"):
        load_bvh(path, mapping=mapping)
    mapping.write_text('{\n  "pelvis": }')
    with pytest.raises(InputError, match=r"map.json: line 2: not valid JSON"):
        load_bvh(path, mapping=mapping)


def test_z_up_files(tmp_path: Path) -> None:
    """A Z-up copy of a file, (x, y, z) -> (x, -z, y), loads with up="z" as the Y-up original does."""
    skeleton = make_skeleton(MIXAMO_SPEC, 0.01)
    rotations, root = random_motion(len(skeleton.names), 4, seed=2)
    to_z_up = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    turned = rotations.copy()
    turned[:, 0] = to_z_up @ rotations[:, 0]
    (tmp_path / "y.bvh").write_text(write_bvh(skeleton, rotations, root * 100, 1 / 30, "ZYX"))
    (tmp_path / "z.bvh").write_text(write_bvh(skeleton, turned, root @ to_z_up.T * 100, 1 / 30, "ZYX"))
    np.testing.assert_allclose(
        load_bvh(tmp_path / "z.bvh", up="z").joints, load_bvh(tmp_path / "y.bvh").joints, atol=1e-5
    )


def test_retarget_keeps_our_own_skeleton(walk: np.ndarray) -> None:
    np.testing.assert_allclose(retarget_joints(walk), walk, atol=1e-5)
    with pytest.raises(InputError, match="zero length"):
        retarget_joints(np.zeros((2, NUM_JOINTS, 3)))


@pytest.mark.parametrize("degrees", [12.0, 17.0, -8.0])
def test_retarget_stands_a_pitched_capture_foot_flat(degrees: float) -> None:
    """A capture whose foot joint points further down than keytween's (Bandai-Namco's by 17 degrees) is
    retargeted with the feet turned back at the ankle: its planted feet get keytween's rest pitch, and the
    planted toes stay on the floor, so the body stands as low as on our own skeleton."""
    from keytween.bvh.retarget import _foot_pitch, _planted_frames, _turn_feet, foot_pitch_correction
    from keytween.data.corpus import generate_clip

    walk = generate_clip(np.random.default_rng(3), ["walk"]).joints  # planted feet, keytween's skeleton
    ours = torch.as_tensor(walk, dtype=torch.float64)
    # The capture: the same body with its foot joints turned down at the ankle, standing on them (raised so
    # its planted toes are on the floor again), as a capture whose foot marker sits lower stands.
    pitched = _turn_feet(ours, -np.radians(degrees))
    planted = _planted_frames(ours, 20.0)
    pitched[..., 1] += (ours[:, [10, 11], 1] - pitched[:, [10, 11], 1])[planted].median()
    pitched = pitched.numpy()
    assert foot_pitch_correction(pitched, 20.0) == pytest.approx(np.radians(degrees), abs=np.radians(0.5))
    assert foot_pitch_correction(walk, 20.0) == pytest.approx(0.0, abs=np.radians(0.5))
    plain = retarget_joints(pitched)  # without a frame rate: the old behaviour, feet as the capture has them
    aligned = retarget_joints(pitched, 20.0)
    np.testing.assert_allclose(aligned, walk, atol=2e-3)
    rest_pitch = _foot_pitch(torch.as_tensor(walk), 7, 10)
    assert not np.allclose(_foot_pitch(torch.as_tensor(plain), 7, 10), rest_pitch, atol=np.radians(5))
    # One stated turn for a whole folder gives the same as the clip's own measure.
    np.testing.assert_allclose(retarget_joints(pitched, 20.0, np.radians(degrees)), aligned, atol=2e-3)


# ----------------------------------------------------------------------------------------- export
@pytest.mark.parametrize("units", ["m", "cm"])
def test_export_import_round_trip(tmp_path: Path, walk_motion: Motion, units: str) -> None:
    path = save_bvh(walk_motion, tmp_path / "walk.bvh", units=units)
    text = path.read_text()
    assert "ROOT pelvis" in text and "JOINT right_wrist" in text and text.count("End Site") == 5
    assert "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation" in text
    assert text.count("CHANNELS 3 Zrotation Yrotation Xrotation") == NUM_JOINTS - 1
    assert "Frame Time: 0.05000000" in text
    leg = 0.38 if units == "m" else 38.0
    assert f"OFFSET 0.000000 {-leg:.6f} 0.000000" in text
    bvh = read_bvh(path)
    assert detect_preset(bvh) == "keytween" and bvh.num_frames == walk_motion.num_frames
    back = load_bvh(path)
    assert back.fps == 20.0
    assert np.abs(back.joints - walk_motion.joints).max() < 1e-3
    # The world positions straight from the BVH FK (no retargeting) are the motion too.
    scale = 1.0 if units == "m" else 0.01
    direct = bvh_world_positions(bvh).numpy()[:, [bvh.names.index(n) for n in JOINT_NAMES]] * scale
    assert np.abs(direct - walk_motion.joints).max() < 1e-3


def test_export_of_a_non_rigid_motion_keeps_directions(tmp_path: Path) -> None:
    """Joints that break our bone lengths (decoded features) export with our lengths and their directions."""
    stretched = walking_clip(frames=10) * 1.1
    back = load_bvh(save_bvh(Motion(stretched, 20.0), tmp_path / "s.bvh"), retarget=False).joints
    for j in (4, 7, 18):
        a, b = back[:, j] - back[:, PARENTS[j]], stretched[:, j] - stretched[:, PARENTS[j]]
        cosine = (a * b).sum(-1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
        assert cosine.min() > 0.9999


def test_io_dispatches_bvh(tmp_path: Path, walk_motion: Motion) -> None:
    path = save_motion(walk_motion, tmp_path / "walk.bvh", units="cm")
    assert "OFFSET 0.000000 -38.000000 0.000000" in path.read_text()
    np.testing.assert_allclose(load_motion(path, preset="keytween").joints, walk_motion.joints, atol=1e-3)
    walk_motion.save(tmp_path / "walk.npz")
    with pytest.raises(InputError, match="only applies to .bvh files"):
        load_motion(tmp_path / "walk.npz", preset="cmu")
    with pytest.raises(InputError, match="unknown BVH preset 'cmuu'"):
        load_motion(path, preset="cmuu")


# --------------------------------------------------------------------------------------- resampling
def test_resampling_40_to_20_fps_halves_the_frames(tmp_path: Path) -> None:
    motion = Motion(walking_clip(frames=80, fps=40.0), 40.0)
    path = save_bvh(motion, tmp_path / "fast.bvh")
    low = load_bvh(path, fps=20)
    assert low.fps == 20.0 and low.num_frames == 40
    assert np.abs(low.joints - motion.joints[::2]).max() < 1e-3


def test_resample_interpolates_positions_for_30_to_20_fps() -> None:
    track = np.arange(31, dtype=np.float64)[:, None, None] * np.ones((1, 2, 3))  # position = frame number
    low = resample_joints(track, 30.0, 20.0)
    assert low.shape == (21, 2, 3)
    np.testing.assert_allclose(low[:, 0, 0], np.arange(21) * 1.5)
    with pytest.raises(InputError, match="from 0.5 to 1000 fps"):
        resample_joints(track, 30.0, 0.0)


# ---------------------------------------------------------------------------------------------- CLI
@pytest.mark.slow
def test_cli_convert_bvh_to_npz_and_back(tmp_path: Path, walk_motion: Motion, capsys: pytest.CaptureFixture) -> None:
    source = save_bvh(walk_motion, tmp_path / "a.bvh")
    assert cli.main(["convert", str(source), str(tmp_path / "b.npz")]) == 0
    assert cli.main(["convert", str(tmp_path / "b.npz"), str(tmp_path / "c.bvh"), "--units", "cm"]) == 0
    assert "lengths in cm" in capsys.readouterr().out
    back = load_bvh(tmp_path / "c.bvh")
    assert np.abs(back.joints - walk_motion.joints).max() < 1e-3
    assert cli.main(["convert", str(source), str(tmp_path / "d.npz"), "--fps", "10", "--preset", "keytween"]) == 0
    assert Motion.load(tmp_path / "d.npz").num_frames == 40


def test_cli_convert_retargets_a_capture_unless_told_to_keep_its_skeleton(tmp_path: Path) -> None:
    """As its help says: a capture's bones become keytween's (thigh, shin and every other bone), and
    --keep-skeleton keeps the actor's."""
    source = tmp_path / "m.bvh"
    write_preset_file(PRESET_CASES[2], source, frames=4)
    assert cli.main(["convert", str(source), str(tmp_path / "ours.npz")]) == 0
    assert cli.main(["convert", str(source), str(tmp_path / "theirs.npz"), "--keep-skeleton"]) == 0
    ours, theirs = Motion.load(tmp_path / "ours.npz").joints, Motion.load(tmp_path / "theirs.npz").joints
    lengths = np.linalg.norm(ours[:, 1:] - ours[:, list(PARENTS[1:])], axis=-1)
    np.testing.assert_allclose(lengths, np.broadcast_to(bone_lengths().numpy()[1:], lengths.shape), atol=1e-5)
    actor = np.linalg.norm(theirs[:, 1:] - theirs[:, list(PARENTS[1:])], axis=-1)
    assert np.abs(actor - bone_lengths().numpy()[1:]).max() > 0.01


def test_cli_convert_with_a_mapping(tmp_path: Path) -> None:
    case = PRESET_CASES[2]
    source = tmp_path / "m.bvh"
    write_preset_file(case, source, frames=4)
    mapping = tmp_path / "map.json"
    mapping.write_text(json.dumps({"left_foot": "mixamorig:LeftToe_End", "right_foot": "mixamorig:RightToe_End"}))
    argv = ["convert", str(source), str(tmp_path / "m.npz"), "--preset", "mixamo", "--mapping", str(mapping)]
    assert cli.main(argv) == 0
    assert cli.main(["convert", str(source), str(tmp_path / "n.npz"), "--preset", "mixamo"]) == 0
    moved = Motion.load(tmp_path / "m.npz").joints
    assert not np.allclose(moved[:, 10], Motion.load(tmp_path / "n.npz").joints[:, 10], atol=1e-3)


@pytest.mark.parametrize("problem", ["truncated", "units_for_npz", "preset_for_npz"])
def test_cli_bad_input_exits_2_with_one_line(tmp_path: Path, problem: str, capsys: pytest.CaptureFixture) -> None:
    source = tmp_path / "in.bvh"
    source.write_text(broken("truncated")[0])
    argv = ["convert", str(source), str(tmp_path / "out.npz")]
    if problem != "truncated":
        Motion(walking_clip(frames=5), 20.0).save(tmp_path / "in.npz")
        argv = ["convert", str(tmp_path / "in.npz"), str(tmp_path / "out.npz")]
        argv += ["--units", "cm"] if problem == "units_for_npz" else ["--preset", "cmu"]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("keytween convert: error: ") and err.count("\n") == 1
    if problem == "truncated":
        assert "in.bvh: line" in err


@pytest.mark.slow
def test_cli_convert_a_folder(tmp_path: Path, walk_motion: Motion, capsys: pytest.CaptureFixture) -> None:
    source = tmp_path / "in"
    (source / "sub").mkdir(parents=True)
    save_bvh(walk_motion, source / "a.bvh")
    save_bvh(walk_motion, source / "sub" / "b.bvh")
    walk_motion.save(source / "c.npz")
    out = tmp_path / "out"
    assert cli.main(["convert", str(source), str(out), "--format", "npz", "--workers", "2"]) == 0
    assert "converted 3 of 3 files" in capsys.readouterr().out
    for name in ("a.npz", "sub/b.npz", "c.npz"):
        assert np.abs(Motion.load(out / name).joints - walk_motion.joints).max() < 1e-5
    assert cli.main(["convert", str(source), str(out)]) == 2  # nothing overwritten without --force
    assert "already exists" in capsys.readouterr().err
    (source / "broken.bvh").write_text("HIERARCHY\nROOT")
    assert cli.main(["convert", str(source), str(tmp_path / "out2"), "--format", "bvh"]) == 2
    captured = capsys.readouterr()
    assert "broken.bvh" in captured.err and "converted 3 of 4 files" in captured.out
    assert cli.main(["convert", str(source), str(source / "inside")]) == 2
    assert "outside the input folder" in capsys.readouterr().err


def test_cli_preset_choices_match_the_library() -> None:
    assert set(BVH_PRESETS) == set(PRESET_NAMES)


def test_a_rigid_skeleton_is_resampled_as_poses_of_it(tmp_path: Path, walk: np.ndarray) -> None:
    # 30 fps to 20: every other output frame lies between two source frames; slerped poses keep the bones.
    from keytween.metrics import bone_length_deviation

    path = save_bvh(Motion(walk, 30.0), tmp_path / "walk30.bvh")
    low = load_bvh(path, fps=20)
    assert low.is_skeletal and low.fps == 20.0
    assert bone_length_deviation(low.joints) < 1e-5
    full = load_bvh(path)
    np.testing.assert_allclose(low.joints[::2], full.joints[::3], atol=1e-5)  # on the shared instants
