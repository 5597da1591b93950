"""How BVH files name our 22 joints: the presets (CMU, LAFAN1, Mixamo, Bandai-Namco, keytween's own),
JSON mappings, detection from the joint names, and the choice of one for a file."""

from __future__ import annotations

import difflib
import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from keytween.bvh.parse import Bvh
from keytween.errors import InputError
from keytween.files import read_json
from keytween.skeleton import JOINT_INDEX, JOINT_NAMES

logger = logging.getLogger(__name__)


# CMU's ASF length unit: 1/0.45 inch.
CMU_UNIT = 0.0254 / 0.45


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
            raise InputError(
                f"{source}: entry '{ours}': not one of our joint names{hint}; known joints: {', '.join(JOINT_NAMES)}"
            )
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


def choose_mapping(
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
            raise InputError(
                f"{bvh.source}: the joint names match no preset ({', '.join(PRESET_NAMES)}); "
                f"pass a preset or a JSON mapping; the file's joints are: {_joint_list(bvh)}"
            )
        logger.info("%s: joint names match the %s preset", bvh.source, detected)
        chosen = PRESETS[detected]
    joints = (dict(chosen.joints) if chosen else {}) | overrides
    unmapped = [name for name in JOINT_NAMES if name not in joints]
    if unmapped:
        raise InputError(
            f"{mapping_label}: our joints {', '.join(unmapped)} have no BVH joint; a mapping must name all 22"
        )
    label = " with ".join(part for part in (f"{chosen.name} preset" if chosen else "", mapping_label) if part)
    groups, missing = _resolve(bvh, joints)
    if missing:
        raise InputError(
            f"{bvh.source}: the {label} needs BVH joints that the file lacks: {', '.join(missing)}; "
            f"the file's joints are: {_joint_list(bvh)}"
        )
    return label, groups, chosen.unit if chosen else None
