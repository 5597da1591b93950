"""The benchmark protocols (docs/evaluation.md, "Protocols (tables)"): which test clips, which keyframes, which seeds.

For each repeat a run draws `samples` clips of the test split (without replacement), one caption and
one generation seed per clip. Every protocol setting and every method row of that repeat uses these
clips, captions and seeds; each setting draws its keyframes from the clips (the ground truth) with a
generator of its own, seeded by (run seed, repeat, protocol, setting), so the rows of a table differ
only in the method, and adding or dropping a protocol changes no other protocol's keyframes.

- inbetween: the first and last frames and 5 random middle frames, full body.
- partial: on 5 random frames the pelvis and a random non-empty subset of head, wrists and feet.
- sparsity: the first and last frames and K random middle frames, full body, K in {0, 5, 10, 20}
  (K = 0: the two ends only, the paper's longest gap).
- edit, pose: at one middle frame an end effector moved off the source (and the pelvis kept where the
  source has it); edit, trajectory: at one middle frame the pelvis moved sideways. The source motion
  is the test clip itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from keytween.data import MotionItem
from keytween.defaults import DEFAULT_WINDOW
from keytween.errors import InputError
from keytween.features import features_to_joints
from keytween.keyframes import END_EFFECTORS, PELVIS, inbetween_keyframes, partial_keyframes
from keytween.motion import Keyframes
from keytween.skeleton import JOINT_INDEX, NUM_JOINTS

PROTOCOLS: tuple[str, ...] = ("inbetween", "partial", "sparsity", "edit")
SPARSITY_LEVELS: tuple[int, ...] = (0, 5, 10, 20)
EDIT_KINDS: tuple[str, ...] = ("pose", "trajectory")
MIDDLE_KEYFRAMES = 5  # in-betweening's random middle frames and partial control's frames
# HumanML3D's evaluation loaders drop clips under 40 frames and crop at 196 (9.8 s at 20 fps).
MIN_FRAMES = 40
MAX_FRAMES = 196
# How far an edit moves its target (metres, drawn uniformly): an end effector for a pose edit, the
# pelvis (horizontally) for a trajectory edit.
POSE_EDIT_SHIFT_M = (0.15, 0.30)
TRAJECTORY_EDIT_SHIFT_M = (0.30, 0.60)
# Joints a pose edit moves horizontally only (moving them up or down would fight the skeleton or the floor).
HORIZONTAL_EDIT_JOINTS = frozenset({JOINT_INDEX["head"], JOINT_INDEX["left_foot"], JOINT_INDEX["right_foot"]})
PROTOCOL_TITLES: dict[str, str] = {"inbetween": "In-betweening", "partial": "Partial joint control",
                                   "sparsity": "Keyframe sparsity", "edit": "Editing"}  # fmt: skip
PROTOCOL_DESCRIPTIONS: dict[str, str] = {
    "inbetween": "Keyframes: the first and last frames and 5 random middle frames, full body (the paper's main table).",
    "partial": "Keyframes: on 5 random frames the pelvis and a random non-empty subset of head, wrists and feet "
    "(the paper's partial joint control).",
    "sparsity": "Keyframes: the first and last frames and K random middle frames, full body; K = 0 leaves only the "
    "two ends (the paper's sparsity study).",
    "edit": "The source is the test clip itself. Pose edit: at one frame in the middle half, an end effector (head "
    "and feet horizontally, wrists in any direction) moved 15-30 cm, the pelvis kept where the source has it. "
    "Trajectory edit: at one frame in the middle half, the pelvis moved 30-60 cm sideways. The Source row is the "
    "unedited clip: its Keyframe Error is the size of the edit. Source Sim is the evaluator cosine between the "
    "edited motion and the source. The model rows edit locally (only the frames within "
    f"{DEFAULT_WINDOW:g} s of the moved key change: the solved row bends the source with the skeleton solve, "
    "the others re-sample those frames with the network); the inversion row is the paper's editing, the whole "
    "clip inverted and sampled again.",
}


@dataclass(frozen=True)
class Setting:
    """One table of a run: a protocol and, for sparsity and editing, its level or kind."""

    protocol: str
    level: int | None = None  # K of the sparsity protocol
    kind: str | None = None  # pose or trajectory, for editing

    @property
    def name(self) -> str:
        """'K=5', 'pose', 'trajectory' or '' (protocols with one setting)."""
        if self.level is not None:
            return f"K={self.level}"
        return self.kind or ""

    @property
    def title(self) -> str:
        """A heading for the setting's table."""
        return PROTOCOL_TITLES[self.protocol] + (f" ({self.name})" if self.name else "")

    @property
    def is_edit(self) -> bool:
        """True for the editing settings (edit a source motion rather than generate one)."""
        return self.protocol == "edit"


@dataclass(frozen=True)
class Clip:
    """A ground-truth test clip: world joints (frames, 22, 3), the caption used for it, its fps."""

    name: str
    joints: np.ndarray
    text: str
    fps: float

    @property
    def num_frames(self) -> int:
        """Number of frames."""
        return len(self.joints)


@dataclass(frozen=True)
class Task:
    """One sample of a setting: the clip (ground truth or edit source), the keyframes every method gets,
    and the generation seed."""

    clip: Clip
    keyframes: Keyframes
    seed: int


def parse_protocols(text: str) -> tuple[str, ...]:
    """'all', one protocol or a comma-separated list of them, in PROTOCOLS order."""
    names = [name.strip() for name in str(text).split(",") if name.strip()]
    if names == ["all"]:
        return PROTOCOLS
    unknown = [name for name in names if name not in PROTOCOLS]
    if unknown or not names:
        raise InputError(
            f"unknown protocol '{','.join(unknown) or text}'; choose all or one or more of "
            f"{', '.join(PROTOCOLS)} (comma-separated)"
        )
    return tuple(name for name in PROTOCOLS if name in names)


def settings_for(protocols: tuple[str, ...], sparsity_levels: tuple[int, ...] = SPARSITY_LEVELS) -> list[Setting]:
    """The settings (tables) of the given protocols, in PROTOCOLS order."""
    settings: list[Setting] = []
    for protocol in PROTOCOLS:
        if protocol not in protocols:
            continue
        if protocol == "sparsity":
            settings += [Setting(protocol, level=k) for k in sparsity_levels]
        elif protocol == "edit":
            settings += [Setting(protocol, kind=kind) for kind in EDIT_KINDS]
        else:
            settings.append(Setting(protocol))
    return settings


# ---------------------------------------------------------------------------------------------- clips
def eligible_clips(items: list[MotionItem], max_frames: int = MAX_FRAMES) -> list[Clip]:
    """The test clips long enough to evaluate (>= MIN_FRAMES), cropped to max_frames, with their first
    whole-clip caption (the caption of each sample is drawn in draw_clips)."""
    clips = []
    for item in items:
        if item.num_frames < MIN_FRAMES:
            continue
        joints = np.asarray(features_to_joints(item.features[:max_frames], "absolute"), dtype=np.float64)
        clips.append(Clip(item.name, joints, _captions(item)[0], float(item.fps)))
    return clips


def _captions(item: MotionItem) -> list[str]:
    whole = [caption.text for caption in item.captions if caption.whole_clip]
    return whole or [caption.text for caption in item.captions]


def draw_clips(
    items: list[MotionItem], clips: list[Clip], count: int, rng: np.random.Generator
) -> tuple[list[Clip], list[int]]:
    """`count` distinct clips of `clips` (eligible_clips(items), same order), each with a random caption of
    its item, and a generation seed for each."""
    if count > len(clips):
        raise InputError(
            f"--samples {count} needs {count} test clips of at least {MIN_FRAMES} frames; the data has {len(clips)}"
        )
    by_name = {item.name: item for item in items}
    chosen = rng.choice(len(clips), size=count, replace=False)
    drawn = []
    for index in chosen:
        clip = clips[int(index)]
        captions = _captions(by_name[clip.name])
        drawn.append(Clip(clip.name, clip.joints, captions[int(rng.integers(len(captions)))], clip.fps))
    seeds = [int(seed) for seed in rng.integers(0, 2**31 - 1, size=count)]
    return drawn, seeds


def repeat_generator(seed: int, repeat: int) -> np.random.Generator:
    """The generator that draws a repeat's clips, captions and seeds."""
    return np.random.default_rng([seed, repeat])


def setting_generator(seed: int, repeat: int, setting: Setting) -> np.random.Generator:
    """The generator that draws a setting's keyframes in one repeat."""
    code = [
        PROTOCOLS.index(setting.protocol),
        -1 if setting.level is None else setting.level,
        -1 if setting.kind is None else EDIT_KINDS.index(setting.kind),
    ]
    return np.random.default_rng([seed, repeat, *(c + 1 for c in code)])


# ------------------------------------------------------------------------------------------ keyframes
def draw_keyframes(setting: Setting, joints: np.ndarray, rng: np.random.Generator) -> Keyframes:
    """The keyframes of one sample of a setting, taken from (or, for edits, moved off) a clip (frames, 22, 3)."""
    if setting.protocol == "inbetween":
        return inbetween_keyframes(joints, rng, k=MIDDLE_KEYFRAMES)
    if setting.protocol == "partial":
        return partial_keyframes(joints, rng, k=MIDDLE_KEYFRAMES)
    if setting.protocol == "sparsity":
        return inbetween_keyframes(joints, rng, k=int(setting.level))
    return _edit_keyframes(str(setting.kind), joints, rng)


def _edit_keyframes(kind: str, joints: np.ndarray, rng: np.random.Generator) -> Keyframes:
    """A pose edit (an end effector moved, the pelvis kept) or a trajectory edit (the pelvis moved
    sideways) at one frame in the middle half of the clip."""
    length = len(joints)
    frame = int(rng.integers(length // 4, max(length // 4 + 1, (3 * length) // 4)))
    mask = np.zeros((1, NUM_JOINTS), bool)
    positions = joints[frame][None].copy()
    mask[0, PELVIS] = True
    if kind == "trajectory":
        shift = _horizontal(rng) * rng.uniform(*TRAJECTORY_EDIT_SHIFT_M)
        positions[0, PELVIS] += shift
    else:
        joint = int(rng.choice(END_EFFECTORS))
        direction = _horizontal(rng) if joint in HORIZONTAL_EDIT_JOINTS else _direction(rng)
        positions[0, joint] += direction * rng.uniform(*POSE_EDIT_SHIFT_M)
        mask[0, joint] = True
    return Keyframes(np.array([frame]), positions, mask)


def _horizontal(rng: np.random.Generator) -> np.ndarray:
    angle = rng.uniform(0, 2 * math.pi)
    return np.array([math.sin(angle), 0.0, math.cos(angle)])


def _direction(rng: np.random.Generator) -> np.ndarray:
    vector = rng.normal(size=3)
    return vector / max(np.linalg.norm(vector), 1e-12)
