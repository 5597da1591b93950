"""Keyframe files: JSON in world space, validated against the JSON Schema shipped in the package (made from
the file's one definition, keytween.settings.keyframes); read into keytween.motion.Keyframes (the other keyframe
modules: see keytween.keyframes' docstring).

    {"format": "keytween-keyframes/1", "fps": 20, "length": 120, "text": "...", "units": "m",
     "keyframes": [{"frame": 0, "joints": {"pelvis": [x, y, z], "left_wrist": [x, y, z]}, "facing_deg": 90}]}

A joint that is left out is free; a joint may be named by an alias (left_hand, LeftToeBase, hips:
keytween.skeleton.canonical_joint_name). Two entries for one frame are merged when they agree and refused
when they pin the same joint (or facing) to different values.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from keytween.errors import InputError
from keytween.files import read_json
from keytween.limits import (
    MAX_COORDINATE,
    MAX_FACING_DEG,
    MAX_FPS,
    MAX_FRAMES,
    MAX_KEYFRAME_ENTRIES,
    MIN_FPS,
    check_float,
    check_text,
)
from keytween.motion import Keyframes, Motion
from keytween.skeleton import (
    JOINT_NAMES,
    NUM_JOINTS,
    PARENTS,
    bone_lengths,
    canonical_joint_name,
    joint_index,
    unknown_joint_message,
)

logger = logging.getLogger(__name__)
FORMAT = "keytween-keyframes/1"
UNITS = {"m": 1.0, "cm": 0.01}
# A full pose whose bones differ from the skeleton's by more than this is still met exactly, with a warning.
BONE_WARNING_METRES = 0.03


@dataclass
class KeyframeFile:
    """What a keyframe file states: the keyframes and, when given, length, fps and a default prompt."""

    keyframes: Keyframes
    length: int | None = None
    fps: float | None = None
    text: str | None = None


def schema() -> dict:
    """The JSON Schema of keyframe files."""
    return json.loads(resources.files("keytween").joinpath("schemas/keyframes.schema.json").read_text())


def _where(path: list) -> str:
    return "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in path).lstrip(".") or "the top level"


def _canonical_joint_names(data: dict, source: str) -> dict:
    """The file with each entry's joint names made SMPL names (aliases such as left_hand accepted:
    skeleton.canonical_joint_name); an unknown name, or two names for one joint, is refused."""
    entries = data.get("keyframes")
    if not isinstance(entries, list):
        return data
    renamed = []
    for i, entry in enumerate(entries):
        joints = entry.get("joints") if isinstance(entry, dict) else None
        if not isinstance(joints, dict):
            renamed.append(entry)
            continue
        canonical: dict = {}
        for name, value in joints.items():
            smpl = canonical_joint_name(name)
            if smpl is None:
                raise InputError(f"{source}: keyframes[{i}]: {unknown_joint_message(name)}")
            if smpl in canonical:
                raise InputError(
                    f"{source}: keyframes[{i}]: two names for {smpl} ('{canonical[smpl][0]}' and '{name}')"
                )
            canonical[smpl] = (name, value)
        renamed.append({**entry, "joints": {smpl: value for smpl, (_, value) in canonical.items()}})
    return {**data, "keyframes": renamed}


def parse_keyframes(data: object, source: str = "<keyframes>") -> KeyframeFile:
    """A KeyframeFile from parsed JSON; every problem is an InputError naming the source and the entry."""
    import jsonschema

    if not isinstance(data, dict):
        raise InputError(f"{source}: a keyframe file is a JSON object with a 'keyframes' list")
    entries = data.get("keyframes")
    if isinstance(entries, list) and len(entries) > MAX_KEYFRAME_ENTRIES:
        raise InputError(f"{source}: {len(entries):,} keyframes; the limit is {MAX_KEYFRAME_ENTRIES:,}")
    data = _canonical_joint_names(data, source)
    for i, entry in enumerate(data.get("keyframes", []) if isinstance(data.get("keyframes"), list) else []):
        if isinstance(entry, dict) and "joints" not in entry and "facing_deg" not in entry:
            raise InputError(f"{source}: keyframes[{i}] pins nothing: give 'joints', 'facing_deg' or both")
    error = jsonschema.exceptions.best_match(jsonschema.Draft202012Validator(schema()).iter_errors(data))
    if error is not None:
        raise InputError(f"{source}: {_where(list(error.absolute_path))}: {error.message}")
    if data.get("fps") is not None:
        check_float(data["fps"], f"{source}: fps", MIN_FPS, MAX_FPS)
    if data.get("text") is not None:
        check_text(data["text"], f"{source}: its text")
    scale = UNITS[data.get("units", "m")]
    merged: dict[int, dict] = {}
    for i, entry in enumerate(data["keyframes"]):
        frame = int(entry["frame"])
        slot = merged.setdefault(frame, {"joints": {}, "facing": None})
        for name, value in entry.get("joints", {}).items():
            position = np.asarray(value, dtype=np.float64) * scale
            if not np.isfinite(position).all():
                raise InputError(f"{source}: keyframes[{i}] (frame {frame}): {name} is NaN or infinite")
            if np.abs(position).max() > MAX_COORDINATE:
                raise InputError(
                    f"{source}: keyframes[{i}] (frame {frame}): {name} lies {np.abs(position).max():.3g} m from the "
                    f"origin, beyond the limit of {MAX_COORDINATE:,.0f} m"
                )
            if name in slot["joints"] and not np.allclose(slot["joints"][name], position, atol=1e-9):
                raise InputError(
                    f"{source}: two keyframes at frame {frame} disagree about {name}: "
                    f"{slot['joints'][name].tolist()} and {position.tolist()}"
                )
            slot["joints"][name] = position
        if "facing_deg" in entry:
            facing = float(entry["facing_deg"])
            if not math.isfinite(facing):
                raise InputError(f"{source}: keyframes[{i}] (frame {frame}): facing_deg is NaN or infinite")
            if abs(facing) > MAX_FACING_DEG:
                raise InputError(
                    f"{source}: keyframes[{i}] (frame {frame}): facing_deg {facing:g} is beyond +-{MAX_FACING_DEG:g}"
                )
            if slot["facing"] is not None and not math.isclose(slot["facing"], facing, abs_tol=1e-9):
                raise InputError(
                    f"{source}: two keyframes at frame {frame} disagree about facing_deg: {slot['facing']} and {facing}"
                )
            slot["facing"] = facing
    frames = sorted(merged)
    positions = np.zeros((len(frames), NUM_JOINTS, 3))
    mask = np.zeros((len(frames), NUM_JOINTS), bool)
    facing = np.zeros(len(frames))
    facing_mask = np.zeros(len(frames), bool)
    for row, frame in enumerate(frames):
        for name, position in merged[frame]["joints"].items():
            positions[row, joint_index(name)] = position
            mask[row, joint_index(name)] = True
        if merged[frame]["facing"] is not None:
            facing[row], facing_mask[row] = math.radians(merged[frame]["facing"]), True
    keyframes = Keyframes(np.array(frames, np.int64), positions, mask, facing, facing_mask)
    length = data.get("length")
    if length is not None:
        try:
            keyframes.check_length(int(length))
        except InputError as problem:
            raise InputError(f"{source}: {problem}") from None
    warn_bone_lengths(keyframes, source)
    return KeyframeFile(keyframes, None if length is None else int(length), data.get("fps"), data.get("text"))


def load_keyframes(path: str | Path) -> KeyframeFile:
    """Read and check a keyframe file."""
    return parse_keyframes(read_json(path), str(path))


def load_keyframes_at(path: str | Path, fps: float) -> KeyframeFile:
    """load_keyframes of a file for a motion at `fps`: a file whose frames count at another rate (its "fps")
    is refused, not read as if at this one (30 fps keys on a 20 fps motion would land 1.5 times too late)."""
    stated = load_keyframes(path)
    if stated.fps is not None and abs(stated.fps - fps) > 1e-6:
        raise InputError(
            f"{path}: its frames count at {stated.fps:g} fps, and the motion is at {fps:g} fps; give the keyframes "
            f"at {fps:g} fps (frame numbers times {fps / stated.fps:g})"
        )
    return stated


def keyframes_to_json(
    keyframes: Keyframes, length: int | None = None, fps: float | None = None, text: str | None = None
) -> dict:
    """The JSON object of a keyframe file (metres)."""
    entries = []
    for row, frame in enumerate(keyframes.frames):
        entry: dict = {"frame": int(frame)}
        joints = {
            JOINT_NAMES[j]: [round(float(v), 6) for v in keyframes.positions[row, j]]
            for j in np.flatnonzero(keyframes.joint_mask[row])
        }
        if joints:
            entry["joints"] = joints
        if keyframes.facing_mask[row]:
            entry["facing_deg"] = round(math.degrees(float(keyframes.facing[row])), 6)
        entries.append(entry)
    data: dict = {"format": FORMAT, "units": "m"}
    if fps is not None:
        data["fps"] = fps
    if length is not None:
        data["length"] = int(length)
    if text:
        data["text"] = text
    data["keyframes"] = entries
    return data


def save_keyframes(
    path: str | Path, keyframes: Keyframes, length: int | None = None, fps: float | None = None, text: str | None = None
) -> Path:
    """Write a keyframe file."""
    path = Path(path)
    path.write_text(json.dumps(keyframes_to_json(keyframes, length, fps, text), indent=2) + "\n")
    return path


def keyframes_from_motion(
    motion: Motion, frames: list[int], joints: list[str] | None = None, with_facing: bool = False
) -> Keyframes:
    """Keyframes taken from frames of an existing motion (all joints, or the named ones)."""
    ids = None if joints is None else [joint_index(name) for name in joints]
    return Keyframes.from_joints(motion.joints, frames, ids, with_facing=with_facing)


def parse_frame_list(text: str) -> list[int]:
    """'0,30,60,119' → [0, 30, 60, 119]; also ranges like '0:40:10' (start:stop:step); at most MAX_FRAMES."""
    frames: list[int] = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        try:
            span = range(*[int(v) for v in part.split(":")]) if ":" in part else range(int(part), int(part) + 1)
        except (ValueError, TypeError):
            raise InputError(
                f"bad frame list '{text[:100]}': '{part[:40]}' is not a frame number or start:stop[:step]"
            ) from None
        # Counted before the list is made ('0:10**9' would fill memory); len() cannot count beyond 2**63.
        if (span.stop - span.start) // span.step > MAX_FRAMES - len(frames):
            raise InputError(f"bad frame list '{text[:100]}': more than {MAX_FRAMES:,} frames")
        if span and not (0 <= span[0] < MAX_FRAMES and 0 <= span[-1] < MAX_FRAMES):
            raise InputError(
                f"bad frame list '{text[:100]}': frames are counted from 0 and below the limit of {MAX_FRAMES:,}"
            )
        frames.extend(span)
    if not frames:
        raise InputError(f"bad frame list '{text[:100]}': no frames")
    return frames


def warn_bone_lengths(keyframes: Keyframes, source: str) -> list[str]:
    """Warn (and return) the bones of fully pinned keyframes that differ from the skeleton's by > 3 cm."""
    reference = bone_lengths().numpy()
    problems = []
    for row in np.flatnonzero(keyframes.joint_mask.all(axis=1)):
        pose = keyframes.positions[row]
        lengths = np.linalg.norm(pose[1:] - pose[[PARENTS[j] for j in range(1, NUM_JOINTS)]], axis=-1)
        bad = np.flatnonzero(np.abs(lengths - reference[1:]) > BONE_WARNING_METRES) + 1
        for j in bad:
            problems.append(
                f"frame {int(keyframes.frames[row])}: {JOINT_NAMES[PARENTS[j]]}-{JOINT_NAMES[j]} is "
                f"{lengths[j - 1]:.3f} m, the skeleton's {reference[j]:.3f} m"
            )
    if problems:
        logger.warning(
            "%s: a full-pose keyframe's bones differ from the skeleton's (still met exactly): %s",
            source,
            "; ".join(problems[:6]) + (" ..." if len(problems) > 6 else ""),
        )
    return problems
