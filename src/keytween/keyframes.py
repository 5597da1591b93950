"""Keyframes drawn from clips: which frames and joints are keyed, and the samplers that choose them for
training and the benchmark.

A KeyframeSelection says, for some frames, which of the 22 joints are pinned and whether the facing
is: a pattern, without positions. It belongs to the diffusion layer: training draws it where it holds a
crop's features and keytween.conditioning turns it into the feature-space pair K, m of ground-truth
features. What leaves the layer are world-space Keyframes: keyframes_from_selection puts a selection on a
clip's joints, and inbetween_keyframes and partial_keyframes draw the benchmark protocols' keys on a clip
(docs/evaluation.md, "Protocols (tables)"). Each sampler takes a NumPy Generator, so a seed fixes its result.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from keytween.errors import InputError
from keytween.geometry import check_joints, facing_headings
from keytween.motion import Keyframes
from keytween.skeleton import NUM_JOINTS, joint_index

PELVIS = 0
# End effectors of the partial-control protocol (besides the pelvis, which it always pins).
END_EFFECTORS: tuple[int, ...] = tuple(
    joint_index(name) for name in ("head", "left_wrist", "right_wrist", "left_foot", "right_foot")
)
# sample_training's mix of conditioning modes: (mode, probability). In-betweening and partial control
# are the benchmark protocols, sparse covers every density from none to 20 frames, and dense ranges
# (with a few extra keyframes) teach the locked segments that editing uses.
TRAINING_MODES: tuple[tuple[str, float], ...] = (("inbetween", 0.25), ("partial", 0.25), ("sparse", 0.35),
                                                 ("dense", 0.15))  # fmt: skip


@dataclass(frozen=True, eq=False)
class KeyframeSelection:
    """Constrained frames (F,) (sorted, unique), the joints pinned at each (F, 22) and whether the facing
    is (F,). A frame that pins all 22 joints always pins the facing too (it follows from the pose)."""

    frames: np.ndarray
    joint_mask: np.ndarray
    facing_mask: np.ndarray

    def __post_init__(self) -> None:
        frames = np.asarray(self.frames).reshape(-1)
        if frames.size and not np.issubdtype(frames.dtype, np.integer):
            raise InputError(f"keyframe frames must be integers, got dtype {frames.dtype}")
        frames = frames.astype(np.int64)
        count = len(frames)
        try:
            joint_mask = np.asarray(self.joint_mask, dtype=bool).reshape(count, NUM_JOINTS)
            facing_mask = np.asarray(self.facing_mask, dtype=bool).reshape(count)
        except ValueError:
            raise InputError(
                f"a selection of {count} frames needs a ({count}, {NUM_JOINTS}) joint mask and a ({count},) facing mask"
            ) from None
        if (frames < 0).any():
            raise InputError(f"keyframe frame {int(frames.min())} is negative")
        if len(np.unique(frames)) != count:
            raise InputError("keyframe frames appear more than once")
        order = np.argsort(frames, kind="stable")
        object.__setattr__(self, "frames", frames[order])
        object.__setattr__(self, "joint_mask", joint_mask[order])
        object.__setattr__(self, "facing_mask", (facing_mask | joint_mask.all(axis=1))[order])

    @classmethod
    def empty(cls) -> KeyframeSelection:
        """No keyframes."""
        return cls(np.zeros(0, np.int64), np.zeros((0, NUM_JOINTS), bool), np.zeros(0, bool))

    @classmethod
    def full_body(cls, frames: Sequence[int] | np.ndarray) -> KeyframeSelection:
        """All joints and the facing pinned at the given frames."""
        frames = np.unique(np.asarray(frames, dtype=np.int64))
        return cls(frames, np.ones((len(frames), NUM_JOINTS), bool), np.ones(len(frames), bool))

    def __len__(self) -> int:
        return len(self.frames)

    def check_length(self, length: int) -> None:
        """Raise InputError if a frame lies outside [0, length)."""
        bad = [int(f) for f in self.frames if f >= length]
        if bad:
            raise InputError(f"keyframe frames {bad} are outside the motion's {length} frames [0, {length})")

    def union(self, other: KeyframeSelection) -> KeyframeSelection:
        """Both selections: at a frame in both, a joint (or the facing) pinned by either is pinned."""
        frames = np.union1d(self.frames, other.frames)
        joint_mask = np.zeros((len(frames), NUM_JOINTS), bool)
        facing_mask = np.zeros(len(frames), bool)
        for part in (self, other):
            rows = np.searchsorted(frames, part.frames)
            joint_mask[rows] |= part.joint_mask
            facing_mask[rows] |= part.facing_mask
        return KeyframeSelection(frames, joint_mask, facing_mask)


# ------------------------------------------------------------------------------------------ samplers
def check_motion_length(length: int) -> int:
    """length, checked to be a positive whole number of frames."""
    if isinstance(length, bool) or not isinstance(length, int | np.integer) or length < 1:
        raise InputError(f"a motion length must be a positive whole number of frames, got {length!r}")
    return int(length)


def _check_count(k: int, name: str = "k") -> int:
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 0:
        raise InputError(f"{name} must be a whole number >= 0, got {k!r}")
    return int(k)


def _choose_frames(candidates: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """k distinct frames of candidates (fewer when there are fewer), sorted."""
    return np.sort(rng.choice(candidates, size=min(k, len(candidates)), replace=False)).astype(np.int64)


def _random_end_effectors(count: int, rng: np.random.Generator) -> np.ndarray:
    """(count, 22) masks: the pelvis and a non-empty random subset of END_EFFECTORS per row."""
    mask = np.zeros((count, NUM_JOINTS), bool)
    mask[:, PELVIS] = True
    # Each of the 31 non-empty subsets is equally likely: a random number in 1..31 read as bits.
    codes = rng.integers(1, 2 ** len(END_EFFECTORS), size=count)
    for bit, joint in enumerate(END_EFFECTORS):
        mask[:, joint] = (codes >> bit) & 1 == 1
    return mask


def sample_inbetween(length: int, rng: np.random.Generator, k: int = 5) -> KeyframeSelection:
    """In-betweening: the first and last frames and k random distinct middle frames, full body."""
    length, k = check_motion_length(length), _check_count(k)
    ends = np.array([0, length - 1]) if length > 1 else np.array([0])
    middle = _choose_frames(np.arange(1, length - 1), k, rng)
    return KeyframeSelection.full_body(np.concatenate([ends, middle]))


def sample_partial(length: int, rng: np.random.Generator, k: int = 5) -> KeyframeSelection:
    """Partial control: on k random frames the pelvis and a random non-empty subset (per frame) of
    head, wrists and feet; the facing is left free."""
    length, k = check_motion_length(length), _check_count(k)
    frames = _choose_frames(np.arange(length), k, rng)
    return KeyframeSelection(frames, _random_end_effectors(len(frames), rng), np.zeros(len(frames), bool))


def sample_sparse(length: int, rng: np.random.Generator, max_k: int = 20, k: int | None = None) -> KeyframeSelection:
    """Sparse keyframes: k frames (uniform in [0, max_k] unless k is given), each with a random kind of
    joint subset: full body, pelvis + end effectors, or any non-empty subset (each a third of the time).
    Frames that do not pin the full body pin the facing half of the time."""
    length, max_k = check_motion_length(length), _check_count(max_k, "max_k")
    count = int(rng.integers(0, max_k + 1)) if k is None else _check_count(k)
    frames = _choose_frames(np.arange(length), count, rng)
    count = len(frames)
    kinds = rng.integers(0, 3, size=count)
    joint_mask = np.ones((count, NUM_JOINTS), bool)
    joint_mask[kinds == 1] = _random_end_effectors(int((kinds == 1).sum()), rng)
    # Any subset: each joint kept with a per-frame probability, so sizes range from one joint to all.
    keep = rng.random((count, 1))
    subset = rng.random((count, NUM_JOINTS)) < keep
    subset[np.arange(count), rng.integers(0, NUM_JOINTS, size=count)] = True  # never empty
    joint_mask[kinds == 2] = subset[kinds == 2]
    facing_mask = rng.random(count) < 0.5
    return KeyframeSelection(frames, joint_mask, facing_mask)


def dense_range(length: int, start: int, end: int) -> KeyframeSelection:
    """Every frame of [start, end), full body: a segment locked while editing."""
    length = check_motion_length(length)
    if not 0 <= start <= end <= length:
        raise InputError(f"the frame range [{start}, {end}) does not lie within the motion's {length} frames")
    return KeyframeSelection.full_body(np.arange(start, end))


def sample_training(length: int, rng: np.random.Generator) -> KeyframeSelection:
    """Training conditioning: a mode drawn by TRAINING_MODES, with its own amount of keyframes.

    inbetween: k uniform in [0, 10]; partial: k uniform in [1, 10]; sparse: k uniform in [0, 20];
    dense: a range of 1 to max(1, length // 2) frames at a random place, plus sparse keyframes (k <= 5).
    """
    length = check_motion_length(length)
    modes = [mode for mode, _ in TRAINING_MODES]
    mode = modes[int(rng.choice(len(modes), p=[p for _, p in TRAINING_MODES]))]
    if mode == "inbetween":
        return sample_inbetween(length, rng, k=int(rng.integers(0, 11)))
    if mode == "partial":
        return sample_partial(length, rng, k=int(rng.integers(1, 11)))
    if mode == "sparse":
        return sample_sparse(length, rng, max_k=20)
    size = int(rng.integers(1, max(1, length // 2) + 1))
    start = int(rng.integers(0, length - size + 1))
    return dense_range(length, start, start + size).union(sample_sparse(length, rng, max_k=5))


# ------------------------------------------------------------------------------ world-space keyframes
def selection_from_keyframes(keyframes: Keyframes) -> KeyframeSelection:
    """The frames, joints and facing that world-space keyframes pin."""
    return KeyframeSelection(keyframes.frames, keyframes.joint_mask, keyframes.facing_mask)


def keyframes_from_selection(joints: np.ndarray, selection: KeyframeSelection) -> Keyframes:
    """World-space keyframes that pin a clip's joints (frames, 22, 3) as the selection says.

    A pinned facing is the pose's body heading by the hips-and-shoulders rule (unsmoothed), as
    Keyframes.from_joints gives it; it is not the smoothed root yaw stored in feature channel 0.
    """
    check_joints(joints)
    selection.check_length(len(joints))
    joints = np.asarray(joints, dtype=np.float64)
    facing = np.zeros(len(selection))
    if selection.facing_mask.any():
        facing[selection.facing_mask] = facing_headings(joints[selection.frames[selection.facing_mask]])
    return Keyframes(selection.frames, joints[selection.frames], selection.joint_mask, facing, selection.facing_mask)


def inbetween_keyframes(joints: np.ndarray, rng: np.random.Generator, k: int = 5) -> Keyframes:
    """The in-betweening protocol's keys on a clip (frames, 22, 3): sample_inbetween's frames, full body."""
    return keyframes_from_selection(joints, sample_inbetween(len(joints), rng, k))


def partial_keyframes(joints: np.ndarray, rng: np.random.Generator, k: int = 5) -> Keyframes:
    """The partial-control protocol's keys on a clip (frames, 22, 3): sample_partial's frames and joints."""
    return keyframes_from_selection(joints, sample_partial(len(joints), rng, k))
