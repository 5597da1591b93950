"""The swing of a foot between two plants: smooth timing along its own path, and clear of the floor.

A network's stepping foot often lands late and fast (3-4 m/s until the frame it stops) and drags its
toe along the floor through the swing. swing_targets() keeps the path the foot takes between the frame
it leaves one plant and the frame it reaches the next, and re-times it: the foot moves along that path
with a minimum-jerk profile of progress (still at both plants, fastest mid-swing), and its height is at
least the line between its heights at the two plants plus a lift that rises and falls with the swing's
phase (a sine) about as high as real steps of that length lift the toe (step_lift: 5-11 cm in a walk,
15-48 cm in a run's longer strides, fitted to Bandai-Namco capture), never so high that the knee folds
further than a real runner's (fold_ceiling). A swing with a plant at one end only (the
swing before a foot's first plant or after its last, at an end of the clip; or one that leaves or
reaches a plant at a keyframe of the leg) comes to rest at its plant and keeps its own speed at the
other end (edge_progress), without the lift. Only steps are changed: a swing that lifts the foot high
(a kick, a foot raised), lasts long (standing on one leg) or has a keyframe of that leg inside it keeps
its own motion; the frames at a swing's ends are never moved.

clear_floor() then lifts what is left skimming the floor: a foot that is not planted and moves faster
than a stance foot does, with its toe lower than SwingConfig.clearance, is raised to that height (smoothly, never at
a plant or a keyframe); a network's running foot that drags along the floor across a keyframe, which
swing_targets() leaves as it is, steps over it instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from keytween.solve.smoothing import smooth_envelope

# A minimum-jerk movement over a length L in T seconds peaks at this many times L / T^2 in acceleration.
MINIMUM_JERK_ACCELERATION = 10.0 / np.sqrt(3.0)


@dataclass(frozen=True)
class SwingConfig:
    """Settings of the swings between plants (part of the plant stage: PlantConfig.stepping)."""

    step_height: float = 0.5  # m: a swing is a step when its toe stays below this height above the floor ...
    step_duration: float = 1.2  # ... it lasts at most this long (s) ...
    step_length: float = 0.05  # ... and the foot moves at least this far along its path (m)
    # The toe's lift at mid-swing (step_lift): this fraction of the step's length, plus run_lift times the
    # square of the length beyond run_length (m; a running stride kicks the foot up), at most max_lift (m).
    lift_per_length: float = 0.08
    run_length: float = 1.5
    run_lift: float = 0.1
    max_lift: float = 0.6
    # Any step lifts the toe at least this high (m): a short step of a stance split into steps (a network's
    # gliding stance foot) lifted 8 % of its 20 cm stayed within 2 cm of the floor, a slide of the whole stance.
    min_lift: float = 0.04
    # A lifted ankle stays at least this share of the leg's length (thigh + shank) below the hip: a real
    # runner's heel kick brings it to 0.34-0.39 of the leg from the hip at the nearest (swing_heights.py),
    # never under it; the ceiling is vertical, so it holds wherever the foot is.
    min_fold: float = 0.45
    # A step's foot accelerates no harder than this (m/s^2) at its peak: a step of L takes at least
    # sqrt(MINIMUM_JERK_ACCELERATION * L / swing_acceleration) s: 0.27 s for 1 m, 0.42 s for a 2.5 m running
    # stride (real swings: 0.35-0.5 s). A network that glides its stance foot on and then lands it far ahead
    # leaves a gap of 3-4 frames for a 1 m step (11 m/s, 150 m/s^2).
    swing_acceleration: float = 80.0
    shortest_plant: int = 2  # frames: a plant gives a swing frames no shorter than this (it still holds the foot)
    # A moving foot that is not planted keeps its toe at least this high (m) above the floor ...
    clearance: float = 0.06
    # ... when it moves faster than this (m/s, horizontally; a stance foot of real capture: < 0.15).
    skim_speed: float = 1.5
    clearance_smoothing: float = 4.0  # Whittaker weight that spreads a skimming foot's lift over the frames around
    # A body that does not run or jump keeps a foot on the floor at every frame (support): where neither foot
    # is in contact at a walk (ContactConfig.walking_pace) the foot that left the floor last or lands next
    # stays on it, and a step never takes frames from a plant while the other foot swings. Real walks have no
    # frame with both toes over 5 cm (Bandai-Namco dataset 2's walks); the network's gliding stance feet, split
    # into steps, and feet it slides together left 1-17 such frames in walks of benchmarks/hard_keys.py.
    support: bool = True
    # Where both toes still hover over support_above (m) at a walk, the pelvis is lowered until the lower one
    # is at support_height (plant._lower_hovering): above the 2 cm band in which keytween.metrics.foot_slides
    # counts a moving toe as sliding. A foot at a plant stays there, its correction fading over support_fade
    # frames off it.
    support_above: float = 0.045
    support_height: float = 0.04
    support_fade: int = 2


def runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) runs of True in a 1-D bool array."""
    padded = np.concatenate([[False], flags, [False]])
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def minimum_jerk(phase: np.ndarray) -> np.ndarray:
    """Progress 0 -> 1 of a minimum-jerk movement at phase (0 -> 1): zero speed and acceleration at both ends."""
    return phase**3 * (10 - 15 * phase + 6 * phase**2)


def step_lift(length: float, config: SwingConfig = SwingConfig()) -> float:
    """How high (m) above the line between its plants a step of this length (m, the foot's horizontal
    path) lifts the toe at mid-swing. Fitted to real steps (benchmarks/swing_heights.py on 160 Bandai-Namco
    walks and runs, docs/assets/swing-heights.json): median toe peaks 0.06 m for steps under 0.8 m,
    0.09 at 0.8-1.6, 0.17 at 1.6-2.0, 0.28 at 2.0-2.5, 0.46-0.57 at 2.5-4; this gives 0.05, 0.09-0.11,
    0.15, 0.23 and 0.35-0.48 (a little under the longest running strides, whose peak comes behind the
    body where the sine's does not)."""
    c = config
    return min(
        c.max_lift, max(c.min_lift, c.lift_per_length * length + c.run_lift * max(0.0, length - c.run_length) ** 2)
    )


def fold_ceiling(hip_height: np.ndarray, leg_length: float, config: SwingConfig = SwingConfig()) -> np.ndarray:
    """The highest (m, per frame) a swing's lift may take the ankle under a hip at hip_height (frames,)."""
    return hip_height - config.min_fold * leg_length


def edge_progress(phase: np.ndarray, speed: float, into_plant: bool) -> np.ndarray:
    """Progress 0 -> 1 at phase (0 -> 1) of a swing at rest at one end only: zero speed and acceleration at
    the plant; at the other end (the clip's first or last frame, or a keyframe) `speed` (in lengths per
    unit of phase, clamped to [0, 2.5], within which the progress never goes back) and no acceleration,
    so the foot leaves that frame as it came to it. speed 0 is minimum_jerk. into_plant: the plant is at
    phase 1 (the swing leads into it); else at phase 0 (the swing leaves it)."""
    speed = float(np.clip(speed, 0.0, 2.5))
    rest = 1.0 - phase if into_plant else phase  # 0 at the plant
    # rest**3 * (a + b rest + c rest**2): 1 at the far end, with slope `speed` and no curvature there.
    away = rest**3 * ((10.0 - 4.0 * speed) + (7.0 * speed - 15.0) * rest + (6.0 - 3.0 * speed) * rest**2)
    return 1.0 - away if into_plant else away


def support(
    contacts: np.ndarray,
    walking: np.ndarray,
    keyed: np.ndarray,
    heights: np.ndarray,
    pelvis: np.ndarray,
    max_travel: float,
) -> np.ndarray:
    """Contacts (frames, 4; FOOT_JOINTS order: left ankle, left toe, right ankle, right toe) with the frames
    where `walking` (frames,) is True held by at least one foot: each frame of a gap with neither foot in
    contact joins the contact of the foot nearest to it in time (the one that left the floor last or lands
    next; the lower foot, heights (frames, 2), where both are as near), taking that contact's joints (its
    ankle, toe or both) from the contact frame it extends. A foot keyed at a frame (keyed (frames, 2)) is not
    given it (its leg is left as it is there); nor is a gap whose filling would join two contacts of a foot
    into one over which the pelvis (frames, 3) travels more than max_travel (m, horizontally): that foot's
    stance would be out of its leg's reach. A clip with no contact at all is left as it is."""
    feet = contacts.reshape(len(contacts), 2, 2).copy()
    down = feet.any(-1)
    if not down.any():
        return contacts.copy()
    travel = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pelvis[:, [0, 2]], axis=0), axis=-1))])
    for start, end in runs(walking & ~down.any(-1)):
        near = {}
        for side in range(2):
            before = np.flatnonzero(down[:start, side])
            after = np.flatnonzero(down[end:, side]) + end
            # Both sides: the gap would join them into one stance, too long for the leg where the body
            # travels farther than a stance does.
            too_far = bool(before.size and after.size) and (
                _joined_travel(down[:, side], int(before[-1]), int(after[0]), travel) > max_travel
            )
            near[side] = None if too_far else (before[-1:], after[:1])
        for t in range(start, end):
            choices = []
            for side in range(2):
                if near[side] is None or keyed[t, side]:
                    continue
                before, after = near[side]
                options = [(t - int(f), int(f)) for f in before] + [(int(f) - t, int(f)) for f in after]
                if options:
                    gap, source = min(options)
                    choices.append((gap, float(heights[t, side]), side, source))
            if choices:
                _, _, side, source = min(choices)
                feet[t, side] = feet[source, side]
    return feet.reshape(contacts.shape)


def _joined_travel(down: np.ndarray, last: int, first: int, travel: np.ndarray) -> float:
    """How far (m) the pelvis travels (travel (frames,): its cumulative horizontal path) over one contact made
    of the contact of `down` (frames,) that ends at `last`, the one that starts at `first` and the frames
    between."""
    start = last
    while start > 0 and down[start - 1]:
        start -= 1
    end = first
    while end < len(down) - 1 and down[end + 1]:
        end += 1
    return float(travel[end] - travel[start])


def _can_give(planted: np.ndarray, fixed: np.ndarray, frame: int, side: int, shortest: int) -> bool:
    """Whether the plant whose frame next to a swing is `frame` may give it to the swing: the frame is not
    fixed and `shortest` planted frames are left beyond it (on `side`: -1 before the swing, 1 after)."""
    kept = [frame + side * k for k in range(1, shortest + 1)]
    return not fixed[frame] and all(0 <= t < len(planted) and planted[t] for t in kept)


def widen_swings(
    planted: np.ndarray,
    ankle: np.ndarray,
    toe: np.ndarray,
    fixed: np.ndarray,
    fps: float,
    config: SwingConfig = SwingConfig(),
) -> np.ndarray:
    """Frames (frames,) to take from a leg's plants (planted (frames,)) so that each step between two
    plants has the time its length needs (config.swing_acceleration): the longer of the ankle's and the toe's
    paths (frames, 3; the targets the plants gave) is measured horizontally over the swing, and the frames are
    taken from the end of the plant before it and the start of the plant after it, in turn, while each
    keeps config.shortest_plant frames and none of them is fixed (a keyframe of the leg)."""
    given, planted = planted, planted.copy()
    last = len(planted) - 1
    for start, end in runs(~planted):
        if start == 0 or end > last:
            continue  # a swing at an end of the clip is at rest at one end only: no step to time
        step = max(
            np.linalg.norm(np.diff(joint[start - 1 : end + 1, [0, 2]], axis=0), axis=-1).sum() for joint in (ankle, toe)
        )
        need = int(np.ceil(np.sqrt(MINIMUM_JERK_ACCELERATION * step / config.swing_acceleration) * fps))
        edges = {-1: start - 1, 1: end}  # each side's plant frame next to the swing
        side = -1
        while edges[1] - edges[-1] < need:
            if not _can_give(planted, fixed, edges[side], side, config.shortest_plant):
                side = -side
                if not _can_give(planted, fixed, edges[side], side, config.shortest_plant):
                    break
            planted[edges[side]] = False
            edges[side] += side
            side = -side
    return given & ~planted


def swing_targets(
    ankle: np.ndarray,
    toe: np.ndarray,
    planted: np.ndarray,
    free: np.ndarray,
    fps: float,
    floor: float,
    ceiling: np.ndarray | None = None,
    config: SwingConfig = SwingConfig(),
) -> tuple[np.ndarray, np.ndarray]:
    """Ankle and toe targets (frames, 3) of one leg with every step between two plants re-timed and
    lifted. ankle, toe: the targets the plants gave (held places during plants); planted (frames,): the
    leg holds its foot (at the ankle or the toe); free (frames,): frames where the leg may be moved;
    floor: the floor's height (m); ceiling (frames,): the highest the lift may take the ankle (m; see
    fold_ceiling), None: no limit."""
    ankle, toe = ankle.copy(), toe.copy()
    if planted.all() or not planted.any():
        return ankle, toe
    last = len(planted) - 1
    for start, end in runs(~planted):
        # The swing's frames: from the last frame of one plant (or the clip's first) to the first of the
        # next (or the clip's last).
        before, after = max(start - 1, 0), min(end, last)
        frames = np.arange(before, after + 1)
        span = after - before
        path = 0.5 * (ankle[frames] + toe[frames])
        progress = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path[:, [0, 2]], axis=0), axis=-1))])
        length = progress[-1]
        # Each end is a plant the foot is still at, or a frame it moves at (the clip's end; a plant at a
        # keyframe of the leg, which keeps the key's own speed); a swing that moves at both keeps its own.
        loose_start, loose_end = start == 0 or not free[before], end > last or not free[after]
        if (
            (loose_start and loose_end)
            or span < 2
            or not free[frames[1:-1]].all()
            or span / fps > config.step_duration
            or length < config.step_length
            or toe[frames, 1].max() > floor + config.step_height
        ):
            continue
        phase = np.linspace(0.0, 1.0, span + 1)
        # Each joint's height along the straight line between the swing's end frames.
        bases = [joint[before, 1] + (joint[after, 1] - joint[before, 1]) * phase for joint in (ankle, toe)]
        if not (loose_start or loose_end):
            share = minimum_jerk(phase)
            lift = step_lift(length, config) * np.sin(np.pi * phase)
            if ceiling is not None:
                lift = np.minimum(lift, np.clip(ceiling[frames] - bases[0], 0.0, None))
        else:  # at rest at one end only; its own speed at the other, no lift (both ends stay as they are)
            edge_step = progress[1] if loose_start else progress[-1] - progress[-2]
            share = edge_progress(phase, edge_step * span / length, loose_start)
            lift = np.zeros_like(phase)
        # Where along its own path the foot is at each frame: the own time at which it had covered that
        # much of the path (progress is non-decreasing; flat stretches resolve to their first frame).
        own_time = np.interp(share * length, progress, np.arange(span + 1.0))
        for joint, base in zip((ankle, toe), bases, strict=True):
            own = joint[frames].copy()
            warped = np.stack([np.interp(own_time, np.arange(span + 1.0), own[:, axis]) for axis in range(3)], axis=1)
            warped[:, 1] = np.maximum(warped[:, 1], base + lift)
            joint[frames[1:-1]] = warped[1:-1]  # the swing's end frames exactly as they were
    return ankle, toe


def clear_floor(
    ankle: np.ndarray,
    toe: np.ndarray,
    planted: np.ndarray,
    free: np.ndarray,
    fps: float,
    floor: float,
    config: SwingConfig = SwingConfig(),
) -> tuple[np.ndarray, np.ndarray]:
    """Ankle and toe targets (frames, 3) of one leg raised where the foot skims the floor: on frames that
    are free, not planted and where the toe moves faster than config.skim_speed, the toe is lifted to config.clearance
    above the floor; the lift (the same at the ankle, so the foot keeps its shape) is widened by a frame
    either side and smoothed (Whittaker), and is 0 at plants and at frames that are not free."""
    frames = len(toe)
    if frames < 4:
        return ankle, toe
    step = np.linalg.norm(np.diff(toe[:, [0, 2]], axis=0), axis=-1) * fps
    speed = np.concatenate([step[:1], np.maximum(step[1:], step[:-1]), step[-1:]])
    moving = free & ~planted & (speed > config.skim_speed)
    need = np.where(moving, np.clip(floor + config.clearance - toe[:, 1], 0.0, None), 0.0)
    if not need.any():
        return ankle, toe
    fixed = planted | ~free
    lift = smooth_envelope(need, fixed, 1, config.clearance_smoothing)
    lift[fixed] = 0.0
    ankle, toe = ankle.copy(), toe.copy()
    ankle[:, 1] += lift
    toe[:, 1] += lift
    return ankle, toe
