"""The swing of a foot between two plants: smooth timing along its own path, and clear of the floor.

A network's stepping foot often lands late and fast (3-4 m/s until the frame it stops) and drags its
toe along the floor through the swing. swing_targets() keeps the path the foot takes between the frame
it leaves one plant and the frame it reaches the next, and re-times it: the foot moves along that path
with a minimum-jerk profile of progress (still at both plants, fastest mid-swing), and its height is at
least the line between its heights at the two plants plus a lift that rises and falls with the swing's
phase (a sine, higher for longer steps, as real steps: 6-11 cm at the toes of a real walk). Only steps
are changed: a swing that lifts the foot high (a kick, a foot raised), lasts long (standing on one leg)
or includes a frame the foot may not be moved at (a keyframe of that leg) keeps its own motion.

clear_floor() then lifts what is left skimming the floor: a foot that is not planted and moves faster
than a stance foot does, with its toe lower than CLEARANCE, is raised to that height (smoothly, never at
a plant or a keyframe); a network's running foot that drags along the floor across a keyframe, which
swing_targets() leaves as it is, steps over it instead.
"""

from __future__ import annotations

import numpy as np

from keytween.solve.smoothing import smooth_envelope

# A swing is a step when its toe stays below this height above the floor (m) ...
STEP_HEIGHT = 0.5
# ... it lasts at most this long (s) ...
STEP_DURATION = 1.2
# ... and the foot moves at least this far along its path (m).
STEP_LENGTH = 0.05
# The lift at mid-swing is this fraction of the step's length, at most MAX_LIFT (m).
LIFT_PER_LENGTH = 0.08
MAX_LIFT = 0.08


def runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) runs of True in a 1-D bool array."""
    padded = np.concatenate([[False], flags, [False]])
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def minimum_jerk(phase: np.ndarray) -> np.ndarray:
    """Progress 0 -> 1 of a minimum-jerk movement at phase (0 -> 1): zero speed and acceleration at both ends."""
    return phase**3 * (10 - 15 * phase + 6 * phase**2)


def swing_targets(
    ankle: np.ndarray, toe: np.ndarray, planted: np.ndarray, free: np.ndarray, fps: float, floor: float
) -> tuple[np.ndarray, np.ndarray]:
    """Ankle and toe targets (frames, 3) of one leg with every step between two plants re-timed and
    lifted. ankle, toe: the targets the plants gave (held places during plants); planted (frames,): the
    leg holds its foot (at the ankle or the toe); free (frames,): frames where the leg may be moved;
    floor: the floor's height (m)."""
    ankle, toe = ankle.copy(), toe.copy()
    gaps = [(start - 1, end) for start, end in runs(~planted) if start > 0 and end < len(planted)]
    for before, after in gaps:  # the last frame of one plant, the first of the next
        frames = np.arange(before, after + 1)
        span = after - before
        path = 0.5 * (ankle[frames] + toe[frames])
        progress = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path[:, [0, 2]], axis=0), axis=-1))])
        length = progress[-1]
        if (
            not free[frames].all()
            or span / fps > STEP_DURATION
            or length < STEP_LENGTH
            or toe[frames, 1].max() > floor + STEP_HEIGHT
        ):
            continue
        phase = np.linspace(0.0, 1.0, span + 1)
        # Where along its own path the foot is at each frame: the own time at which it had covered that
        # much of the path (progress is non-decreasing; flat stretches resolve to their first frame).
        own_time = np.interp(minimum_jerk(phase) * length, progress, np.arange(span + 1.0))
        lift = min(MAX_LIFT, LIFT_PER_LENGTH * length) * np.sin(np.pi * phase)
        for joint in (ankle, toe):
            own = joint[frames].copy()
            warped = np.stack([np.interp(own_time, np.arange(span + 1.0), own[:, axis]) for axis in range(3)], axis=1)
            base = own[0, 1] + (own[-1, 1] - own[0, 1]) * phase
            warped[:, 1] = np.maximum(warped[:, 1], base + lift)
            joint[frames[1:-1]] = warped[1:-1]  # the plants' own frames exactly as they were
    return ankle, toe


# A moving foot that is not planted keeps its toe at least this high (m) above the floor ...
CLEARANCE = 0.06
# ... when it moves faster than this (m/s, horizontally; a stance foot of real capture: < 0.15).
SKIM_SPEED = 1.5


def clear_floor(
    ankle: np.ndarray, toe: np.ndarray, planted: np.ndarray, free: np.ndarray, fps: float, floor: float
) -> tuple[np.ndarray, np.ndarray]:
    """Ankle and toe targets (frames, 3) of one leg raised where the foot skims the floor: on frames that
    are free, not planted and where the toe moves faster than SKIM_SPEED, the toe is lifted to CLEARANCE
    above the floor; the lift (the same at the ankle, so the foot keeps its shape) is widened by a frame
    either side and smoothed (Whittaker), and is 0 at plants and at frames that are not free."""
    frames = len(toe)
    if frames < 4:
        return ankle, toe
    step = np.linalg.norm(np.diff(toe[:, [0, 2]], axis=0), axis=-1) * fps
    speed = np.concatenate([step[:1], np.maximum(step[1:], step[:-1]), step[-1:]])
    moving = free & ~planted & (speed > SKIM_SPEED)
    need = np.where(moving, np.clip(floor + CLEARANCE - toe[:, 1], 0.0, None), 0.0)
    if not need.any():
        return ankle, toe
    fixed = planted | ~free
    lift = smooth_envelope(need, fixed, 1, 4.0)
    lift[fixed] = 0.0
    ankle, toe = ankle.copy(), toe.copy()
    ankle[:, 1] += lift
    toe[:, 1] += lift
    return ankle, toe
