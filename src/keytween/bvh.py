"""BVH motion capture files: parser, FK, joint-name presets, retargeting onto keytween's skeleton, export.

BVH semantics, as Blender's importer and most tools read them: a joint's local transform is a
translation followed by its rotation channels multiplied in the order the file lists them, so
`CHANNELS 3 Zrotation Xrotation Yrotation` means R = Rz @ Rx @ Ry (intrinsic rotations, degrees).
The translation is the joint's OFFSET, except that position channels, where a joint has them,
replace the matching OFFSET components (this is how a root's Xposition... channels place it).
End Sites are kept as channel-less joints named "<parent>/End Site".

Reading a file into a keytween Motion takes the world positions of the BVH joints that a preset
(or a JSON mapping) names for each of our 22 SMPL joints, then re-poses keytween's own skeleton
with those bone directions (see retarget_joints). Files written by save_bvh load back without a preset.
"""

from __future__ import annotations

import difflib
import hashlib
import logging
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import roma
import torch

from keytween.errors import InputError
from keytween.files import read_json
from keytween.limits import MAX_BVH_BYTES, MAX_BVH_DEPTH, MAX_BVH_JOINTS, MAX_BVH_VALUES, MAX_FRAMES
from keytween.motion import Motion
from keytween.resample import resample_joints, resample_motion
from keytween.skeleton import (
    CHILDREN,
    JOINT_INDEX,
    JOINT_NAMES,
    NUM_JOINTS,
    PARENTS,
    Skeleton,
    bone_lengths,
    forward_kinematics,
    inverse_kinematics,
)

logger = logging.getLogger(__name__)

Units = Literal["m", "cm"]
UNIT_METRES: dict[str, float] = {"m": 1.0, "cm": 0.01}
# CMU's ASF length unit: 1/0.45 inch.
CMU_UNIT = 0.0254 / 0.45

_CHANNELS = {name.lower(): name for name in
             ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")}  # fmt: skip
_TOKEN = re.compile(r"[{}]|[^\s{}]+")
_FRAMES = re.compile(r"^\s*frames\s*:\s*(\S+)\s*$", re.IGNORECASE)
_FRAME_TIME = re.compile(r"^\s*frame\s+time\s*:\s*(\S+)\s*$", re.IGNORECASE)
_END_SITE_SUFFIX = "/End Site"


# ------------------------------------------------------------------------------------------ parsing
@dataclass(frozen=True)
class BvhJoint:
    """One joint of a BVH hierarchy; End Sites are joints without channels."""

    name: str
    parent: int  # index in Bvh.joints, -1 for a root
    offset: tuple[float, float, float]  # in the file's unit
    channels: tuple[str, ...]  # canonical names, e.g. ("Zrotation", "Xrotation", "Yrotation")
    first_channel: int  # column of the first channel in a frame line
    line: int
    end_site: bool = False


@dataclass(frozen=True)
class Bvh:
    """A parsed BVH file: its joints in file order and the raw channel values (frames, channels)."""

    source: str
    joints: tuple[BvhJoint, ...]
    motion: np.ndarray
    frame_time: float

    @property
    def names(self) -> tuple[str, ...]:
        """Joint names in file order, End Sites included."""
        return tuple(joint.name for joint in self.joints)

    @property
    def num_frames(self) -> int:
        """Number of frames."""
        return int(self.motion.shape[0])

    @property
    def fps(self) -> float:
        """Frame rate, snapped to a whole number when Frame Time is a rounded 1/n (0.033333 -> 30)."""
        rate = 1.0 / self.frame_time
        nearest = round(rate)
        return float(nearest) if nearest and abs(rate - nearest) <= 5e-4 * rate else rate


class _Tokens:
    """The hierarchy's tokens with their line numbers, read line by line up to MOTION."""

    def __init__(self, lines: list[str], source: str) -> None:
        self.lines, self.source = lines, source
        self.next_line = 0
        self.pending: list[tuple[str, int]] = []

    def error(self, line: int, problem: str) -> InputError:
        return InputError(f"{self.source}: line {line}: {problem}")

    def peek(self) -> tuple[str, int] | None:
        while not self.pending and self.next_line < len(self.lines):
            self.next_line += 1
            self.pending = [(token, self.next_line) for token in _TOKEN.findall(self.lines[self.next_line - 1])]
        return self.pending[0] if self.pending else None

    def take(self, what: str) -> tuple[str, int]:
        token = self.peek()
        if token is None:
            raise self.error(len(self.lines), f"the file ends where {what} was expected (truncated?)")
        return self.pending.pop(0)

    def expect(self, word: str, context: str) -> int:
        token, line = self.take(f"'{word}' {context}")
        if token.lower() != word.lower():
            raise self.error(line, f"expected '{word}' {context}, found '{token}'")
        return line

    def rest_of_line(self, line: int) -> list[str]:
        """The tokens left on a line, up to a brace (joint names may contain spaces)."""
        words = []
        while self.pending and self.pending[0][1] == line and self.pending[0][0] not in "{}":
            words.append(self.pending.pop(0)[0])
        return words

    def number(self, context: str) -> float:
        token, line = self.take(context)
        try:
            value = float(token)
        except ValueError:
            raise self.error(line, f"expected a number for {context}, found '{token}'") from None
        if not math.isfinite(value):
            raise self.error(line, f"{context} is {token}")
        return value


def _parse_hierarchy(tokens: _Tokens) -> tuple[list[BvhJoint], int]:
    """Joints in file order and the line of the MOTION keyword."""
    first = tokens.peek()
    if first is None:
        raise InputError(f"{tokens.source}: the file is empty")
    tokens.expect("HIERARCHY", "at the start of a BVH file")
    joints: list[BvhJoint] = []
    seen: dict[str, int] = {}
    channel_count = 0

    def parse_offset(owner: str) -> tuple[float, float, float]:
        x, y, z = (tokens.number(f"the OFFSET of {owner}") for _ in range(3))
        return x, y, z

    def parse_joint(parent: int, keyword_line: int, depth: int = 1) -> None:
        nonlocal channel_count
        name = " ".join(tokens.rest_of_line(keyword_line))
        if not name:
            raise tokens.error(keyword_line, "a joint has no name")
        if depth > MAX_BVH_DEPTH:
            raise tokens.error(keyword_line, f"joint '{name}' is nested {depth} deep; the limit is {MAX_BVH_DEPTH}")
        if len(joints) >= MAX_BVH_JOINTS:
            raise tokens.error(keyword_line, f"the hierarchy has more than {MAX_BVH_JOINTS} joints and end sites")
        if name in seen:
            raise tokens.error(keyword_line, f"joint name '{name}' is used twice (first at line {seen[name]})")
        seen[name] = keyword_line
        tokens.expect("{", f"after joint '{name}'")
        offset: tuple[float, float, float] | None = None
        channels: tuple[str, ...] | None = None
        index = len(joints)
        joints.append(BvhJoint(name, parent, (0.0, 0.0, 0.0), (), channel_count, keyword_line))
        has_children = False
        while True:
            token, line = tokens.take(f"'}}' closing joint '{name}' (opened at line {keyword_line})")
            word = token.lower()
            if word == "offset" and offset is None:
                offset = parse_offset(f"joint '{name}'")
            elif word == "channels" and channels is None:
                if has_children:
                    raise tokens.error(line, f"CHANNELS of joint '{name}' must come before its children")
                count = tokens.number(f"the channel count of joint '{name}'")
                if count != int(count) or not 0 <= count <= 6:
                    raise tokens.error(line, f"joint '{name}' has a channel count of {count:g}; expected 0 to 6")
                names = []
                for _ in range(int(count)):
                    channel, channel_line = tokens.take(f"a channel name of joint '{name}'")
                    if channel.lower() not in _CHANNELS:
                        raise tokens.error(channel_line, f"unknown channel '{channel}' in joint '{name}'; "
                                           f"expected one of {', '.join(_CHANNELS.values())}")  # fmt: skip
                    names.append(_CHANNELS[channel.lower()])
                if len(set(names)) != len(names):
                    raise tokens.error(line, f"joint '{name}' lists a channel twice: {' '.join(names)}")
                channels = tuple(names)
                channel_count += len(names)
            elif word == "joint":
                has_children = True
                parse_joint(index, line, depth + 1)
            elif word == "end":
                has_children = True
                tokens.expect("Site", "after 'End'")
                tokens.rest_of_line(line)  # some exporters name their End Sites; the name carries nothing
                tokens.expect("{", f"after 'End Site' of joint '{name}'")
                tokens.expect("OFFSET", f"in the End Site of joint '{name}'")
                site = parse_offset(f"the End Site of joint '{name}'")
                tokens.expect("}", f"closing the End Site of joint '{name}'")
                joints.append(BvhJoint(name + _END_SITE_SUFFIX, index, site, (), channel_count, line, end_site=True))
            elif token == "}":
                break
            elif word in ("offset", "channels"):
                raise tokens.error(line, f"joint '{name}' has a second {token}")
            elif word in ("motion", "root"):
                raise tokens.error(line, f"found {token} while joint '{name}' (opened at line {keyword_line}) is "
                                   "still open: a '}' is missing")  # fmt: skip
            else:
                raise tokens.error(line, f"unknown keyword '{token}' in joint '{name}'")
        if offset is None:
            raise tokens.error(keyword_line, f"joint '{name}' has no OFFSET")
        joints[index] = BvhJoint(name, parent, offset, channels or (), joints[index].first_channel, keyword_line)

    while True:
        token, line = tokens.take("ROOT or MOTION")
        if token.lower() == "root":
            parse_joint(-1, line)
        elif token.lower() == "motion":
            if not joints:
                raise tokens.error(line, "MOTION comes before any ROOT joint")
            return joints, line
        else:
            raise tokens.error(line, f"unknown keyword '{token}' (expected ROOT or MOTION)")


def _parse_motion(lines: list[str], motion_line: int, channels: int, source: str) -> tuple[np.ndarray, float]:
    """Channel values (frames, channels) and the frame time from the lines after MOTION."""
    body = [(number, line) for number, line in enumerate(lines[motion_line:], start=motion_line + 1) if line.strip()]

    def header(index: int, pattern: re.Pattern[str], what: str) -> tuple[str, int]:
        if index >= len(body):
            raise InputError(f"{source}: line {len(lines)}: the file ends before '{what}' (truncated?)")
        number, line = body[index]
        match = pattern.match(line)
        if not match:
            raise InputError(f"{source}: line {number}: expected '{what}', found '{line.strip()[:40]}'")
        return match.group(1), number

    frames_text, frames_line = header(0, _FRAMES, "Frames: <count>")
    time_text, time_line = header(1, _FRAME_TIME, "Frame Time: <seconds>")
    try:
        frames = int(frames_text)
    except ValueError:
        frames = -1
    if frames < 0:
        raise InputError(f"{source}: line {frames_line}: the frame count '{frames_text}' is not a whole number >= 0")
    if frames > MAX_FRAMES:
        raise InputError(f"{source}: line {frames_line}: {frames:,} frames; the limit is {MAX_FRAMES:,}")
    if frames * channels > MAX_BVH_VALUES:
        raise InputError(f"{source}: line {frames_line}: {frames:,} frames of {channels} channels; the limit is "
                         f"{MAX_BVH_VALUES:,} values")  # fmt: skip
    try:
        frame_time = float(time_text)
    except ValueError:
        frame_time = math.nan
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise InputError(f"{source}: line {time_line}: Frame Time '{time_text}' is not a positive number of seconds")

    data = body[2:]
    for index, (number, line) in enumerate(data):
        if index == frames:
            raise InputError(f"{source}: line {number}: more frame lines than the {frames} that 'Frames:' states")
        count = len(line.split())
        if count != channels:
            raise InputError(f"{source}: line {number}: frame {index + 1} has {count} values; "
                             f"the hierarchy has {channels} channels")  # fmt: skip
    if len(data) < frames:
        last = data[-1][0] if data else time_line
        raise InputError(f"{source}: line {last + 1}: the motion data ends after {len(data)} of {frames} frames "
                         "(truncated file?)")  # fmt: skip
    try:
        values = np.array(" ".join(line for _, line in data).split(), dtype=np.float64).reshape(frames, channels)
    except ValueError:
        for number, line in data:
            for token in line.split():
                try:
                    float(token)
                except ValueError:
                    raise InputError(f"{source}: line {number}: '{token}' is not a number") from None
        raise
    bad = np.flatnonzero(~np.isfinite(values).all(axis=1)) if values.size else []
    if len(bad):
        number, line = data[int(bad[0])]
        raise InputError(f"{source}: line {number}: frame {int(bad[0]) + 1} contains NaN or infinite values")
    return values, frame_time


def parse_bvh(text: str, source: str = "<string>") -> Bvh:
    """Parse BVH text; errors are InputErrors naming `source`, the line and the problem."""
    lines = text.splitlines()  # any of \n, \r\n, \r
    tokens = _Tokens(lines, source)
    joints, motion_line = _parse_hierarchy(tokens)
    extra = tokens.rest_of_line(motion_line)
    if extra:
        raise tokens.error(motion_line, f"unexpected '{extra[0]}' after MOTION")
    channels = sum(len(joint.channels) for joint in joints)
    motion, frame_time = _parse_motion(lines, motion_line, channels, source)
    return Bvh(source, tuple(joints), motion, frame_time)


def read_bvh(path: str | Path) -> Bvh:
    """Parse a BVH file; errors name the file and the line."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    if path.stat().st_size > MAX_BVH_BYTES:
        raise InputError(f"{path}: {path.stat().st_size:,} bytes; the limit for a BVH file is {MAX_BVH_BYTES:,}")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as error:
        raise InputError(f"{path}: not a text BVH file ({error.reason} at byte {error.start})") from None
    return parse_bvh(text, str(path))


# ------------------------------------------------------------------------------------------------ FK
def bvh_local_transforms(bvh: Bvh, dtype: torch.dtype = torch.float64) -> tuple[torch.Tensor, torch.Tensor]:
    """Each BVH joint's local translation (frames, joints, 3), in the file's unit, and local rotation
    (frames, joints, 3, 3), End Sites included."""
    values = torch.as_tensor(bvh.motion, dtype=dtype)
    frames = values.shape[0]
    translations = []
    rotations = torch.eye(3, dtype=dtype).repeat(frames, len(bvh.joints), 1, 1)
    by_order: dict[str, tuple[list[int], list[torch.Tensor]]] = {}  # axis order → joints, their angles
    for index, joint in enumerate(bvh.joints):
        translation = torch.tensor(joint.offset, dtype=dtype).repeat(frames, 1)
        axes, angles = "", []
        for k, channel in enumerate(joint.channels):
            column = values[:, joint.first_channel + k]
            if channel.endswith("position"):
                translation[:, "XYZ".index(channel[0])] = column
            else:
                axes += channel[0]
                angles.append(column)
        translations.append(translation)
        if axes:
            by_order.setdefault(axes, ([], []))[0].append(index)
            by_order[axes][1].append(torch.stack(angles, -1))
    # One conversion per axis order (most files have one), not one per joint: this runs for every result.
    # Upper-case axes are intrinsic rotations in roma: "ZXY" gives Rz @ Rx @ Ry, the BVH reading.
    for axes, (joints, angles) in by_order.items():
        rotations[:, joints] = roma.euler_to_rotmat(axes, torch.stack(angles, 1), degrees=True)
    return torch.stack(translations, dim=1), rotations


def bvh_world_positions(bvh: Bvh, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """World positions (frames, joints, 3) of every BVH joint, End Sites included, in the file's unit."""
    translations, local = bvh_local_transforms(bvh, dtype)
    positions: list[torch.Tensor] = []
    rotations: list[torch.Tensor] = []
    for index, joint in enumerate(bvh.joints):
        if joint.parent < 0:
            positions.append(translations[:, index])
            rotations.append(local[:, index])
        else:
            parent_rotation = rotations[joint.parent]
            positions.append(positions[joint.parent] + (parent_rotation @ translations[:, index, :, None])[..., 0])
            rotations.append(parent_rotation @ local[:, index])
    return torch.stack(positions, dim=1)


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


# --------------------------------------------------------------------------------------------- presets
@dataclass(frozen=True)
class Preset:
    """How a family of BVH files names our 22 joints, and its length unit (metres per file unit).

    Each of our joints takes the mean world position of the BVH joints listed for it, so a skeleton
    without, say, a separate collar joint can place one between two joints it has.
    """

    name: str
    joints: Mapping[str, tuple[str, ...]]
    unit: float | None  # None: guessed from the leg length (metres, centimetres or millimetres)


def _with_right_side(left_and_centre: dict[str, str | tuple[str, ...]]) -> dict[str, tuple[str, ...]]:
    """A full mapping from the centre and left joints: right joints swap 'Left' for 'Right'."""
    mapping: dict[str, tuple[str, ...]] = {}
    for ours, theirs in left_and_centre.items():
        names = (theirs,) if isinstance(theirs, str) else theirs
        mapping[ours] = names
        if ours.startswith("left_"):
            mapping["right_" + ours.removeprefix("left_")] = tuple(name.replace("Left", "Right") for name in names)
    return mapping


# Mixamo's and LaFAN1's spines have three joints like SMPL's. CMU's has two below the shoulders
# (Spine, Spine1) and zero-length collar joints, so spine2 and the collars are placed between joints.
PRESETS: dict[str, Preset] = {
    "keytween": Preset("keytween", {name: (name,) for name in JOINT_NAMES}, None),
    "mixamo": Preset("mixamo", _with_right_side({
        "pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2", "neck": "Neck",
        "head": "Head", "left_hip": "LeftUpLeg", "left_knee": "LeftLeg", "left_ankle": "LeftFoot",
        "left_foot": "LeftToeBase", "left_collar": "LeftShoulder", "left_shoulder": "LeftArm",
        "left_elbow": "LeftForeArm", "left_wrist": "LeftHand",
    }), 0.01),
    "lafan1": Preset("lafan1", _with_right_side({
        "pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2", "neck": "Neck",
        "head": "Head", "left_hip": "LeftUpLeg", "left_knee": "LeftLeg", "left_ankle": "LeftFoot",
        "left_foot": "LeftToe", "left_collar": "LeftShoulder", "left_shoulder": "LeftArm",
        "left_elbow": "LeftForeArm", "left_wrist": "LeftHand",
    }), 0.01),
    # Bandai-Namco Research Motion datasets: two spine joints (Spine, Chest) like CMU's, _L/_R suffixes.
    "bandai": Preset("bandai", {
        "pelvis": ("Hips",), "spine1": ("Spine",), "spine2": ("Spine", "Chest"), "spine3": ("Chest",),
        "neck": ("Neck",), "head": ("Head",),
        **{f"{side}_{ours}": (f"{theirs}_{suffix}",) for side, suffix in (("left", "L"), ("right", "R"))
           for ours, theirs in (("collar", "Shoulder"), ("shoulder", "UpperArm"), ("elbow", "LowerArm"),
                                ("wrist", "Hand"), ("hip", "UpperLeg"), ("knee", "LowerLeg"), ("ankle", "Foot"),
                                ("foot", "Toes"))},
    }, 0.01),
    "cmu": Preset("cmu", _with_right_side({
        "pelvis": "Hips", "spine1": "Spine", "spine2": ("Spine", "Spine1"), "spine3": "Spine1",
        "neck": "Neck1", "head": "Head", "left_hip": "LeftUpLeg", "left_knee": "LeftLeg",
        "left_ankle": "LeftFoot", "left_foot": "LeftToeBase", "left_collar": ("Spine1", "LeftArm"),
        "left_shoulder": "LeftArm", "left_elbow": "LeftForeArm", "left_wrist": "LeftHand",
    }), CMU_UNIT),
}  # fmt: skip
PRESET_NAMES: tuple[str, ...] = tuple(PRESETS)


def load_mapping(path: str | Path) -> dict[str, tuple[str, ...]]:
    """A joint mapping from a JSON file {"pelvis": "Hips", "spine2": ["Spine", "Spine1"], ...}."""
    data = read_json(path)
    return _check_mapping(data, str(path))


def _check_mapping(data: object, source: str) -> dict[str, tuple[str, ...]]:
    if not isinstance(data, dict):
        raise InputError(f"{source}: a mapping must be a JSON object from our joint names to BVH joint names")
    mapping: dict[str, tuple[str, ...]] = {}
    for ours, theirs in data.items():
        if ours not in JOINT_INDEX:
            close = difflib.get_close_matches(str(ours), JOINT_NAMES, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise InputError(f"{source}: entry '{ours}': not one of our joint names{hint}; "
                             f"known joints: {', '.join(JOINT_NAMES)}")  # fmt: skip
        names = [theirs] if isinstance(theirs, str) else theirs
        if not isinstance(names, list) or not names or not all(isinstance(n, str) and n for n in names):
            raise InputError(f"{source}: entry '{ours}': expected a BVH joint name or a list of names")
        mapping[ours] = tuple(names)
    return mapping


def _strip_namespace(name: str) -> str:
    """'mixamorig:Hips' -> 'Hips': exporters prefix names with a namespace (mixamorig:, mixamorig1:)."""
    return name.rsplit(":", 1)[-1]


def _resolve(bvh: Bvh, joints: Mapping[str, tuple[str, ...]]) -> tuple[list[list[int]], list[str]]:
    """BVH joint indices for each of our joints, and the BVH names that the file lacks."""
    exact = {name: i for i, name in enumerate(bvh.names)}
    by_bare_name: dict[str, list[int]] = {}
    for i, name in enumerate(bvh.names):
        by_bare_name.setdefault(_strip_namespace(name), []).append(i)
    groups: list[list[int]] = []
    missing: list[str] = []
    for ours in JOINT_NAMES:
        group = []
        for theirs in joints[ours]:
            hits = [exact[theirs]] if theirs in exact else by_bare_name.get(_strip_namespace(theirs), [])
            if len(hits) == 1:
                group.append(hits[0])
            elif theirs not in missing:
                missing.append(theirs)
        groups.append(group)
    return groups, missing


def _joint_list(bvh: Bvh, limit: int = 40) -> str:
    names = [joint.name for joint in bvh.joints if not joint.end_site]
    more = f" and {len(names) - limit} more" if len(names) > limit else ""
    return ", ".join(names[:limit]) + more


def detect_preset(bvh: Bvh) -> str | None:
    """The first preset (keytween, mixamo, lafan1, cmu) whose joint names the file all has, or None."""
    for name, preset in PRESETS.items():
        if not _resolve(bvh, preset.joints)[1]:
            return name
    return None


def _choose_mapping(
    bvh: Bvh, preset: str | None, mapping: str | Path | Mapping[str, str | list[str]] | None
) -> tuple[str, list[list[int]], float | None]:
    """What names our joints in this file: a label for messages, BVH index groups, the preset's unit."""
    overrides: dict[str, tuple[str, ...]] = {}
    mapping_label = ""
    if isinstance(mapping, str | Path):
        overrides, mapping_label = load_mapping(mapping), f"mapping {mapping}"
    elif mapping is not None:
        overrides, mapping_label = _check_mapping(dict(mapping), "mapping"), "mapping"
    chosen: Preset | None = None
    if preset is not None:
        if preset not in PRESETS:
            raise InputError(f"unknown BVH preset '{preset}'; choose one of {', '.join(PRESET_NAMES)}")
        chosen = PRESETS[preset]
    elif not overrides:
        detected = detect_preset(bvh)
        if detected is None:
            raise InputError(f"{bvh.source}: the joint names match no preset ({', '.join(PRESET_NAMES)}); "
                             f"pass a preset or a JSON mapping; the file's joints are: {_joint_list(bvh)}")  # fmt: skip
        logger.info("%s: joint names match the %s preset", bvh.source, detected)
        chosen = PRESETS[detected]
    joints = (dict(chosen.joints) if chosen else {}) | overrides
    unmapped = [name for name in JOINT_NAMES if name not in joints]
    if unmapped:
        raise InputError(f"{mapping_label}: our joints {', '.join(unmapped)} have no BVH joint; "
                         "a mapping must name all 22")  # fmt: skip
    label = " with ".join(part for part in (f"{chosen.name} preset" if chosen else "", mapping_label) if part)
    groups, missing = _resolve(bvh, joints)
    if missing:
        raise InputError(f"{bvh.source}: the {label} needs BVH joints that the file lacks: {', '.join(missing)}; "
                         f"the file's joints are: {_joint_list(bvh)}")  # fmt: skip
    return label, groups, chosen.unit if chosen else None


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
    label, groups, unit = _choose_mapping(bvh, preset, mapping)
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
        local_positions = torch.stack(
            [torch.zeros_like(root)]
            + [(world[PARENTS[j]].transpose(-1, -2) @ (joints[:, j] - joints[:, PARENTS[j]])[..., None])[..., 0]
               for j in range(1, len(JOINT_NAMES))], dim=1).numpy() * per_metre  # fmt: skip
    # Channels "Zrotation Yrotation Xrotation" mean R = Rz @ Ry @ Rx: roma's intrinsic "ZYX".
    euler = roma.rotmat_to_euler("ZYX", rotations, degrees=True).numpy()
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
            lines.extend([f"{pad}\tEnd Site", f"{pad}\t{{",
                          f"{pad}\t\tOFFSET {site[0]:.6f} {site[1]:.6f} {site[2]:.6f}", f"{pad}\t}}"])  # fmt: skip
        lines.append(f"{pad}}}")

    write(0, 0)
    lines += ["MOTION", f"Frames: {motion.num_frames}", f"Frame Time: {1.0 / motion.fps:.8f}"]
    if local_positions is None:
        values = np.concatenate([root.numpy() * per_metre, euler[:, order].reshape(motion.num_frames, -1)], axis=1)
    else:
        local_positions[:, 0] = root.numpy() * per_metre
        values = np.concatenate([local_positions[:, order], euler[:, order]], axis=2).reshape(motion.num_frames, -1)
    # Six decimals: 1e-6 degrees and 1e-6 file units, so the file's joints match the motion's to ~1e-6 m.
    lines += [" ".join(f"{value:.6f}" for value in row) for row in values]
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
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="ascii")
    tmp.replace(path)
    return path
