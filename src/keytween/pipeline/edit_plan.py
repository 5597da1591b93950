"""What an edit changes and what it keeps (EditPlan, plan_edit): the keys it meets, and per frame how far
the edited motion may depart from the source.

The source's own keyframes are kept unless the user drops them; new keyframes are merged in, joint by
joint (a new key at a frame the source keys replaces the joints it names and keeps the others). A new
key changes the motion only where it differs from the source (a restated key changes nothing). Each
change reaches over a window of `window` seconds either side of its frame: the edit's weight there is a
raised cosine, 1 at the key and 0 from the window's edge on, cut short at a locked frame; a new text
applies over a frame range (the whole clip by default), fading in over the window inside the range's
edges. Frames of weight 0 (outside every window, and every locked frame) are the source exactly.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from keytween.defaults import DEFAULT_WINDOW
from keytween.errors import InputError
from keytween.motion import Keyframes, Motion

# A new key within this distance (m) of the source's own joint changes nothing; a facing within this
# angle (radians) of the source's heading neither.
CHANGE_TOLERANCE = 1e-6
FACING_CHANGE_TOLERANCE = 1e-4


@dataclass(frozen=True)
class EditPlan:
    """An edit's keys and reach. keyframes: what the edited motion meets (the source's kept keys and the
    new ones, merged); kept: frames of the source's keys kept; dropped: frames of the source's keys
    removed; changed: frames of keys that change the motion; weight (frames,): how far each frame takes
    the edited motion (0: the source exactly, 1: the edit); locked: the [start, end) ranges kept;
    text_range: [start, end) where a new text applies (None: the text is unchanged)."""

    keyframes: Keyframes
    kept: tuple[int, ...]
    dropped: tuple[int, ...]
    changed: tuple[int, ...]
    weight: np.ndarray
    locked: tuple[tuple[int, int], ...]
    text_range: tuple[int, int] | None

    @property
    def windows(self) -> list[tuple[int, int]]:
        """The [start, end) frame ranges that may change (runs of weight > 0)."""
        return runs(self.weight > 0)

    @property
    def unchanged(self) -> bool:
        """True when the edit changes no frame."""
        return not (self.weight > 0).any()

    def summary(self) -> dict:
        """The plan in plain numbers (report.json, the studio)."""
        return {
            "kept_keys": list(self.kept),
            "dropped_keys": list(self.dropped),
            "changed_keys": list(self.changed),
            "windows": [list(window) for window in self.windows],
            "locked": [list(lock) for lock in self.locked],
            "text_range": None if self.text_range is None else list(self.text_range),
        }

    def describe(self) -> str:
        """One line: which keys the edit keeps and which frames it may change."""
        kept = f"keeps the source's keys at frames {_frames(self.kept)}" if self.kept else "keeps no source keys"
        dropped = f", drops those at {_frames(self.dropped)}" if self.dropped else ""
        if self.unchanged:
            return f"{kept}{dropped}; changes nothing (the source as it was)"
        windows = ", ".join(f"{a}-{b - 1}" for a, b in self.windows)
        return f"{kept}{dropped}; may change frames {windows}, the others stay as they were"


def runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) ranges of consecutive True entries of a (frames,) bool array."""
    padded = np.concatenate([[False], np.asarray(flags, bool), [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _frames(frames: Iterable[int]) -> str:
    return ", ".join(str(f) for f in frames)


def plan_edit(
    motion: Motion,
    keyframes: Keyframes | None = None,
    locked: Iterable[tuple[int, int]] = (),
    text_changed: bool = False,
    text_range: tuple[int, int] | None = None,
    window: float = DEFAULT_WINDOW,
    drop_keys: Iterable[int] | str | None = None,
) -> EditPlan:
    """What editing `motion` with new keyframes, locked ranges [a, b), a new text (over text_range, the
    whole clip by default) and the source keys at `drop_keys` removed ("all": every one) changes; window:
    seconds either side of a changed key (the module's docstring)."""
    length = motion.num_frames
    if not (isinstance(window, int | float) and math.isfinite(window) and window >= 0):
        raise InputError(f"the edit window must be a number of seconds >= 0, got {window!r}")
    locked = tuple((int(a), int(b)) for a, b in locked)
    lock_mask = np.zeros(length, bool)
    for start, end in locked:
        if not (0 <= start < end <= length):
            raise InputError(f"locked range {start}:{end} is outside the motion's {length} frames")
        lock_mask[start:end] = True
    if text_range is not None:
        start, end = (int(v) for v in text_range)
        if not (0 <= start < end <= length):
            raise InputError(f"text range {start}:{end} is outside the motion's {length} frames")
        text_range = (start, end)
    source = motion.keyframes if motion.keyframes is not None else Keyframes.empty()
    source_frames = [int(f) for f in source.frames]
    if drop_keys == "all":
        dropped = tuple(source_frames)
    else:
        dropped = tuple(sorted({int(f) for f in (drop_keys or ())}))
        unknown = [f for f in dropped if f not in source_frames]
        if unknown:
            keyed = _frames(source_frames) if source_frames else "none"
            raise InputError(f"no source keyframe at frame(s) {_frames(unknown)} to drop (the source keys: {keyed})")
    entries = {
        int(f): (source.positions[r], source.joint_mask[r], float(source.facing[r]), bool(source.facing_mask[r]))
        for r, f in enumerate(source.frames)
        if int(f) not in dropped
    }
    kept = tuple(sorted(entries))
    changed: list[int] = []
    if keyframes is not None:
        keyframes.check_length(length)
        headings = None
        for row, frame in enumerate(int(f) for f in keyframes.frames):
            mask = keyframes.joint_mask[row]
            moved = np.linalg.norm(keyframes.positions[row][mask] - motion.joints[frame][mask], axis=-1)
            turned = False
            if keyframes.facing_mask[row]:
                if headings is None:
                    from keytween.geometry import facing_headings

                    headings = facing_headings(np.asarray(motion.joints, np.float64))
                gap = (keyframes.facing[row] - headings[frame] + math.pi) % (2 * math.pi) - math.pi
                turned = abs(gap) > FACING_CHANGE_TOLERANCE
            if (moved > CHANGE_TOLERANCE).any() or turned:
                if lock_mask[frame]:
                    raise InputError(f"frame {frame} is both locked and given a new keyframe; unlock it or drop one")
                changed.append(frame)
            positions, joint_mask, facing, facing_mask = entries.get(
                frame, (np.zeros_like(keyframes.positions[row]), np.zeros_like(mask), 0.0, False)
            )
            positions = np.where(mask[:, None], keyframes.positions[row], positions)
            if keyframes.facing_mask[row]:
                facing, facing_mask = float(keyframes.facing[row]), True
            entries[frame] = (positions, joint_mask | mask, facing, facing_mask)
    weight = change_weights(length, changed, lock_mask, window * motion.fps)
    if text_changed:
        span = (0, length) if text_range is None else text_range
        weight = np.maximum(weight, range_weights(length, span, lock_mask, window * motion.fps))
        text_range = span
    else:
        text_range = None
    weight[lock_mask] = 0.0
    return EditPlan(_keyframes_of(entries), kept, dropped, tuple(sorted(changed)), weight, locked, text_range)


def _keyframes_of(entries: dict) -> Keyframes:
    if not entries:
        return Keyframes.empty()
    order = sorted(entries)
    return Keyframes(
        np.array(order),
        np.stack([entries[f][0] for f in order]),
        np.stack([entries[f][1] for f in order]),
        np.array([entries[f][2] for f in order]),
        np.array([entries[f][3] for f in order]),
    )


def change_weights(length: int, changed: Iterable[int], blocked: np.ndarray, radius: float) -> np.ndarray:
    """(length,) weights of changes at the frames `changed`: the largest over them of a raised cosine
    0.5 (1 + cos(pi d / h)) at d frames from the change, where h = radius + 1 on each side, shortened to
    the distance to the nearest blocked (locked) frame on that side; 0 beyond."""
    index = np.arange(length, dtype=np.float64)
    blocked_frames = np.flatnonzero(blocked)
    weight = np.zeros(length)
    for frame in changed:
        before = blocked_frames[blocked_frames < frame]
        after = blocked_frames[blocked_frames > frame]
        left = min(radius + 1, frame - before.max()) if len(before) else radius + 1
        right = min(radius + 1, after.min() - frame) if len(after) else radius + 1
        offset = index - frame
        half = np.where(offset < 0, left, right)
        ratio = np.abs(offset) / half
        weight = np.maximum(weight, np.where(ratio < 1, 0.5 * (1 + np.cos(np.pi * np.minimum(ratio, 1))), 0.0))
    return weight


def range_weights(length: int, span: tuple[int, int], blocked: np.ndarray, radius: float) -> np.ndarray:
    """(length,) weights of a change over the frames [start, end): 1 inside, fading in over radius + 1
    frames from the range's edges and from blocked frames inside it (a raised cosine); the clip's own
    ends do not fade."""
    start, end = span
    outside = np.ones(length, bool)
    outside[start:end] = False
    outside |= blocked
    index = np.arange(length)
    edges = np.flatnonzero(outside)
    if not len(edges):
        return np.ones(length)
    distance = np.abs(index[:, None] - edges[None, :]).min(axis=1).astype(np.float64)
    ramp = radius + 1
    weight = 0.5 * (1 - np.cos(np.pi * np.minimum(distance / ramp, 1.0)))
    return np.where(outside, 0.0, weight)
