"""BVH files read: the tokenizer, the HIERARCHY and MOTION parsers (bounded by keytween.limits), and
forward kinematics of the file's own skeleton."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from keytween.errors import InputError
from keytween.limits import MAX_BVH_BYTES, MAX_BVH_DEPTH, MAX_BVH_JOINTS, MAX_BVH_VALUES, MAX_FPS, MAX_FRAMES, MIN_FPS
from keytween.rotations import euler_to_rotmat

_CHANNELS = {
    name.lower(): name for name in ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
}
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
    # One piece: a recursive-descent parser whose joint stack, depth and channel count every keyword shares.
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
                        raise tokens.error(
                            channel_line,
                            f"unknown channel '{channel}' in joint '{name}'; "
                            f"expected one of {', '.join(_CHANNELS.values())}",
                        )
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
                raise tokens.error(
                    line,
                    f"found {token} while joint '{name}' (opened at line {keyword_line}) is "
                    "still open: a '}' is missing",
                )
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


def _frame_values(line: str, channels: int) -> np.ndarray | None:
    """The numbers of one frame line, or None when it does not hold `channels` numbers. Its tokens live only
    while the line is read: the whole file's as Python strings at once took 1.7 GB for 100,000 frames."""
    tokens = line.split()
    if len(tokens) != channels:
        return None
    try:
        return np.array(tokens, dtype=np.float64)
    except ValueError:
        return None


def _frame_line_error(source: str, number: int, index: int, line: str, channels: int) -> InputError:
    """What is wrong with a frame line whose values did not parse as `channels` numbers."""
    tokens = line.split()
    if len(tokens) != channels:
        return InputError(
            f"{source}: line {number}: frame {index + 1} has {len(tokens)} values; "
            f"the hierarchy has {channels} channels"
        )
    for token in tokens:  # one of them is no number: the line's count was right
        try:
            float(token)
        except ValueError:
            break
    return InputError(f"{source}: line {number}: '{token}' is not a number")


def _parse_motion(lines: list[str], motion_line: int, channels: int, source: str) -> tuple[np.ndarray, float]:
    """Channel values (frames, channels) and the frame time from the lines after MOTION.

    The values are parsed a line at a time into one preallocated array: memory is the array's, not a Python
    string per value (a 100,000-frame file took 1.7 GB that way)."""
    body = (number for number in range(motion_line, len(lines)) if lines[number] and not lines[number].isspace())

    def header(pattern: re.Pattern[str], what: str) -> tuple[str, int]:
        index = next(body, None)
        if index is None:
            raise InputError(f"{source}: line {len(lines)}: the file ends before '{what}' (truncated?)")
        match = pattern.match(lines[index])
        if not match:
            raise InputError(f"{source}: line {index + 1}: expected '{what}', found '{lines[index].strip()[:40]}'")
        return match.group(1), index + 1

    frames_text, frames_line = header(_FRAMES, "Frames: <count>")
    time_text, time_line = header(_FRAME_TIME, "Frame Time: <seconds>")
    try:
        frames = int(frames_text)
    except ValueError:
        frames = -1
    if frames < 0:
        raise InputError(f"{source}: line {frames_line}: the frame count '{frames_text}' is not a whole number >= 0")
    if frames > MAX_FRAMES:
        raise InputError(f"{source}: line {frames_line}: {frames:,} frames; the limit is {MAX_FRAMES:,}")
    if frames * channels > MAX_BVH_VALUES:
        raise InputError(
            f"{source}: line {frames_line}: {frames:,} frames of {channels} channels; the limit is "
            f"{MAX_BVH_VALUES:,} values"
        )
    try:
        frame_time = float(time_text)
    except ValueError:
        frame_time = math.nan
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise InputError(f"{source}: line {time_line}: Frame Time '{time_text}' is not a positive number of seconds")
    if not 1 / MAX_FPS <= frame_time <= 1 / MIN_FPS:
        raise InputError(
            f"{source}: line {time_line}: Frame Time {frame_time:g} s is outside {1 / MAX_FPS:g} to {1 / MIN_FPS:g} s "
            f"({MIN_FPS:g} to {MAX_FPS:g} fps)"
        )

    values = np.empty((frames, channels), dtype=np.float64)
    count, last = 0, time_line
    for index in body:
        if count == frames:
            raise InputError(f"{source}: line {index + 1}: more frame lines than the {frames} that 'Frames:' states")
        row = _frame_values(lines[index], channels)
        if row is None:
            raise _frame_line_error(source, index + 1, count, lines[index], channels)
        if not np.isfinite(row).all():
            raise InputError(f"{source}: line {index + 1}: frame {count + 1} contains NaN or infinite values")
        values[count] = row
        count, last = count + 1, index + 1
    if count < frames:
        raise InputError(
            f"{source}: line {last + 1}: the motion data ends after {count} of {frames} frames (truncated file?)"
        )
    return values, frame_time


def parse_bvh(text: str, source: str = "<string>") -> Bvh:
    """Parse BVH text; errors are InputErrors naming `source`, the line and the problem."""
    return _parse_lines(text.splitlines(), source)  # any of \n, \r\n, \r


def _parse_lines(lines: list[str], source: str) -> Bvh:
    """parse_bvh of the text's lines (the text itself need not stay alive while its values are parsed)."""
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
        lines = path.read_text(encoding="utf-8-sig").splitlines()  # the text goes once it is split
    except UnicodeDecodeError as error:
        raise InputError(f"{path}: not a text BVH file ({error.reason} at byte {error.start})") from None
    return _parse_lines(lines, str(path))


def bvh_stated_length(path: str | Path) -> tuple[int, float] | None:
    """The frame count and frame time a BVH file states after MOTION, read line by line up to them (none of
    its values); None when they are not there as numbers (read_bvh then says what is wrong)."""
    try:
        with open(path, encoding="utf-8-sig", errors="replace") as handle:
            lines = (line for line in handle if line.strip())
            for line in lines:
                if line.strip().lower() == "motion":
                    frames = _FRAMES.match(next(lines, ""))
                    frame_time = _FRAME_TIME.match(next(lines, ""))
                    if frames and frame_time:
                        return int(frames.group(1)), float(frame_time.group(1))
                    return None
    except (OSError, ValueError):
        return None
    return None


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
    # Upper-case axes are intrinsic rotations: "ZXY" gives Rz @ Rx @ Ry, the BVH reading.
    for axes, (joints, angles) in by_order.items():
        rotations[:, joints] = euler_to_rotmat(axes, torch.stack(angles, 1), degrees=True)
    return torch.stack(translations, dim=1), rotations


# Frames posed at a time: every joint's rotation matrices at once, and their products down the tree, are
# hundreds of bytes a joint a frame (1.7 GB for a 100,000-frame file in one piece).
FK_CHUNK_FRAMES = 4096


def bvh_frames(bvh: Bvh, start: int, stop: int) -> Bvh:
    """The same file with only frames [start, stop) (a view of its values, no copy)."""
    return replace(bvh, motion=bvh.motion[start:stop])


def bvh_world_positions(bvh: Bvh, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """World positions (frames, joints, 3) of every BVH joint, End Sites included, in the file's unit."""
    return _in_frame_chunks(bvh, len(bvh.joints), lambda piece: _world_positions(piece, dtype), dtype)


def bvh_mapped_positions(bvh: Bvh, groups: list[list[int]], dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """World positions (frames, len(groups), 3), in the file's unit, of each group of BVH joints (End Sites
    included) averaged, without every joint's path at once."""

    def mapped(piece: Bvh) -> torch.Tensor:
        world = _world_positions(piece, dtype)
        return torch.stack([world[:, group].mean(dim=1) for group in groups], dim=1)

    return _in_frame_chunks(bvh, len(groups), mapped, dtype)


def _in_frame_chunks(bvh: Bvh, points: int, compute, dtype: torch.dtype) -> torch.Tensor:
    """compute(file) (frames, points, 3) FK_CHUNK_FRAMES frames at a time, into one array of all frames."""
    if bvh.num_frames <= FK_CHUNK_FRAMES:
        return compute(bvh)
    out = torch.empty((bvh.num_frames, points, 3), dtype=dtype)
    for start in range(0, bvh.num_frames, FK_CHUNK_FRAMES):
        out[start : start + FK_CHUNK_FRAMES] = compute(bvh_frames(bvh, start, start + FK_CHUNK_FRAMES))
    return out


def _world_positions(bvh: Bvh, dtype: torch.dtype) -> torch.Tensor:
    """bvh_world_positions of a few frames, in one piece."""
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
