"""Foot contacts: when each foot joint touches the floor, from the model's contact channels, foot height and
speed (detect_contacts); a held toe's contact ended where the foot has glided on past it (toe_pivots); a
contact that lasts while the body travels farther than a stance does split into steps (split_glides);
a foot that lands just before a keyframe on the floor lands at the key (keyed_landings). Where a
contact holds the foot and how the leg holds it is keytween.solve.plant."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from keytween.skeleton import Skeleton
from keytween.solve.swing import runs as _segments


class DetectionSettings(Protocol):
    """What contact detection reads of the plant stage's settings (keytween.solve.plant.PlantConfig is one)."""

    floor: float
    contact_height: float
    contact_speed: float
    slides: bool
    detection: ContactConfig


# Foot joints in the order of the contact channels: left ankle, left toe, right ankle, right toe.
FOOT_JOINTS = (7, 10, 8, 11)
# Each leg: hip, knee, ankle, toe joints.
LEGS = ((1, 4, 7, 10), (2, 5, 8, 11))


@dataclass(frozen=True)
class ContactConfig:
    """Settings of contact detection (part of the plant stage: PlantConfig.detection)."""

    # A toe that stays within this height (m) of the floor for at least slide_duration (s) stands on it,
    # however fast it moves: real toes that low for that long are in stance (Bandai-Namco walks and runs:
    # median 0.03 m/s, 90 % under 0.15 m/s), while a network's running foot often skates along the floor at
    # the body's speed (3 m/s) and never slows to a step.
    slide_height: float = 0.02
    slide_duration: float = 0.15
    # Such a foot is held while the pelvis stays within this distance (m, horizontally) of where it was at
    # the foot's slowest frame on the floor: a stance of real capture lasts while the pelvis travels 0.6-0.9
    # m (0.6 s of a walk at 1.4 m/s, 0.2 s of a run at 3.3 m/s); a foot held longer could not be reached.
    slide_reach: float = 0.35
    # A walking body's pelvis moves slower than this (m/s); a running one faster. A toe that skates on after
    # a step is held through it only under a walking body (the plant stage's rules for walks use it too).
    walking_pace: float = 2.0
    # A skating foot moves with the body, no faster than this times the pelvis's speed; a swinging foot
    # overtakes it (on average at twice its speed), and one that dips through the floor mid-swing is no stance.
    skate_ratio: float = 1.3
    # A foot that slows to a stop near the floor is a step, whatever the contact channels say: within
    # step_margin (m) above the contact height, the frames around its slowest one, while it stays within
    # step_radius (m) of where it was then.
    step_margin: float = 0.05
    step_radius: float = 0.05
    # A foot lands where it slows to contact_speed, or, under a fast body, to this fraction of the pelvis's
    # speed: a network's running foot (pelvis at 3-5 m/s) often lands at 1.5-2.5 m/s and glides on; a walk's
    # pelvis (under 2 m/s) leaves the limit at contact_speed.
    landing_ratio: float = 0.5
    # A toe held with its heel up lets the ankle turn about it, so the foot's own ankle stays within the
    # foot's length of the held toe, plus this slack (m; the toe's own glide).
    toe_slack: float = 0.05
    # A foot's contact lasts while the body travels no farther than this (m, the pelvis's horizontal path): a
    # real stance lasts while the pelvis travels 0.6-0.9 m (0.6 s of a walk at 1.4 m/s), and a network whose
    # feet glide along with the body for 2 m "in contact" had each foot held at one place for all of it.
    max_stance_travel: float = 0.9
    # A foot that lands this shortly (s) before a keyframe that puts it on the floor lands at the key: no
    # real step takes so little time, and a network that lands its foot a few frames before the key, 20-30
    # cm off it, would otherwise glide it there along the floor (a run sample: 38 cm/s) ...
    keyed_landing_gap: float = 0.15
    # ... where it lands this close (m, horizontally) to the key; farther off, the landing is a step of its own.
    keyed_landing_radius: float = 0.35


def _clean_contacts(flags: np.ndarray) -> np.ndarray:
    """Contacts with one-frame gaps filled and one-frame contacts dropped."""
    flags = flags.copy()
    for start, end in _segments(~flags):
        if end - start == 1 and start > 0 and end < len(flags):
            flags[start:end] = True
    for start, end in _segments(flags):
        if end - start == 1:
            flags[start:end] = False
    return flags


def ankle_over_toe(skeleton: Skeleton) -> float:
    """The rest height (m) of the ankle over the toes: how high an ankle stands when its foot is flat."""
    return max(0.0, -float(skeleton.offsets[10, 1]))


def contact_heights(skeleton: Skeleton, config: DetectionSettings) -> np.ndarray:
    """How high (m, above the floor) each foot joint (FOOT_JOINTS order) may be to touch it: contact_height,
    the ankles over their rest height above the toes."""
    return np.array([config.contact_height + ankle_over_toe(skeleton), config.contact_height] * 2)


def detect_contacts(
    joints: np.ndarray, fps: float, skeleton: Skeleton, probabilities: np.ndarray | None, config: DetectionSettings
) -> np.ndarray:
    """Foot contacts (frames, 4) of one clip (frames, 22, 3): low (within contact_height of the floor,
    ankles measured over their rest height above the toes), no faster than contact_speed (horizontally),
    and, where the model's contact channels are given (probabilities (frames, 4)), above 0.5 there; and
    in any case a foot that slows to a stop near the floor (a step) and, with config.slides, a toe that
    stays on the floor (a foot skating along it)."""
    feet = joints[:, list(FOOT_JOINTS)]  # (frames, 4, 3)
    height = feet[..., 1] - config.floor
    limit = contact_heights(skeleton, config)
    step = np.linalg.norm(np.diff(feet[..., [0, 2]], axis=0), axis=-1) * fps
    speed = np.concatenate([step[:1], (step[1:] + step[:-1]) / 2, step[-1:]]) if len(step) else np.zeros_like(height)
    contacts = (height < limit) & (speed <= config.contact_speed)
    if probabilities is not None:
        contacts &= np.asarray(probabilities, np.float64)[: len(joints)] > 0.5
    pelvis_speed = horizontal_speed(joints[:, 0], fps)
    rules = config.detection
    slowest = np.maximum(config.contact_speed, rules.landing_ratio * pelvis_speed)
    contacts |= _steps(feet, height, speed, limit + rules.step_margin, slowest, rules.step_radius)
    if config.slides:
        contacts |= _slides(
            height, speed, joints[:, 0], pelvis_speed, limit, fps, contacts, config.contact_speed, rules
        )
    return np.stack([_clean_contacts(contacts[:, k]) for k in range(4)], axis=1)


def horizontal_speed(path: np.ndarray, fps: float) -> np.ndarray:
    """The horizontal speed (m/s, (frames,)) of a path (frames, 3) from each frame to the next, the last
    frame's repeating the one before it; 0 for a single frame."""
    step = np.linalg.norm(np.diff(path[:, [0, 2]], axis=0), axis=-1) * fps
    return np.concatenate([step, step[-1:]]) if len(step) else np.zeros(len(path))


def _slides(
    height: np.ndarray,
    speed: np.ndarray,
    pelvis: np.ndarray,
    pelvis_speed: np.ndarray,
    limit: np.ndarray,
    fps: float,
    found: np.ndarray,
    skate_speed: float,
    config: ContactConfig = ContactConfig(),
) -> np.ndarray:
    """Contacts (frames, 4) where a toe (heights and horizontal speeds (frames, 4), FOOT_JOINTS order)
    stays within config.slide_height of the floor for config.slide_duration or longer, skating (its median
    speed there above skate_speed, and no more than config.skate_ratio times the pelvis's), with no contact of its foot
    found there by the other rules (found (frames, 4)): around the slowest frame of each such stretch,
    the frames of it while the pelvis (frames, 3; its horizontal speed pelvis_speed (frames,)) stays
    within config.slide_reach of where it was then; the toe on those frames, and its ankle where that is low too
    (below its contact height `limit`). A stretch
    with a contact already holds a step the other rules placed (a network's walking foot often touches down
    twice in one stance: a second plant there would make it hop); where the toe skates on along the floor
    with the body before or after that step, for slide_duration or longer, at a walk (walking_pace), the
    whole stretch is one contact, which split_glides cuts into steps if the body travels too far over it
    (a network's feet that shuffle together after a step were otherwise both left to swing, the body in
    the air)."""
    slides = np.zeros(height.shape, dtype=bool)
    shortest = max(2, round(config.slide_duration * fps))
    for ankle, toe in ((0, 1), (2, 3)):
        for start, end in _segments(height[:, toe] < config.slide_height):
            placed = found[start:end, [ankle, toe]].any(-1)
            rest = ~placed
            if rest.sum() < shortest:
                continue
            own = np.median(speed[start:end, toe][rest])
            body = np.median(pelvis_speed[start:end][rest])
            if not (own > skate_speed and own <= config.skate_ratio * body):
                continue
            if placed.any():
                if body >= config.walking_pace:  # a run's toe skims the floor into its next stride
                    continue
                slides[start:end, toe] = rest
                slides[start:end, ankle] = rest & (height[start:end, ankle] < limit[ankle])
                continue
            centre = start + int(np.argmin(speed[start:end, toe]))
            away = np.linalg.norm((pelvis[start:end] - pelvis[centre])[:, [0, 2]], axis=-1)
            held = np.zeros(end - start, dtype=bool)
            first = last = centre - start
            while first > 0 and away[first - 1] <= config.slide_reach:
                first -= 1
            while last + 1 < end - start and away[last + 1] <= config.slide_reach:
                last += 1
            held[first : last + 1] = True
            slides[start:end, toe] = held
            slides[start:end, ankle] = held & (height[start:end, ankle] < limit[ankle])
    return slides


def _step_run(foot: np.ndarray, low: np.ndarray, t: int, radius: float) -> tuple[int, int]:
    """The frames [start, end) around a step's slowest frame t of a foot's path (frames, 3) that stay below the
    limit (low (frames,)) and within `radius` (m, horizontally) of its place at t, and t's neighbours in any
    case. Measured in a window around t that grows until the run ends inside it: a step's cost is its own
    length, not the clip's (every step measured against every frame was quadratic: minutes at 100,000)."""
    frames, width = len(foot), 64
    while True:
        lo, hi = max(0, t - width), min(frames, t + width + 1)
        near = low[lo:hi] & (np.linalg.norm((foot[lo:hi] - foot[t])[:, [0, 2]], axis=-1) < radius)
        first, last = max(lo, t - 1), min(hi, t + 2)
        near[first - lo : last - lo] = low[first:last]  # a step lasts three frames at least
        before, after = near[: t - lo][::-1], near[t - lo + 1 :]
        left = int(np.argmin(before)) if not before.all() else len(before)
        right = int(np.argmin(after)) if not after.all() else len(after)
        if (left < len(before) or lo == 0) and (right < len(after) or hi == frames):
            return t - left, t + 1 + right
        width *= 4


def _steps(
    feet: np.ndarray, height: np.ndarray, speed: np.ndarray, limit: np.ndarray, slowest: np.ndarray, radius: float
) -> np.ndarray:
    """Contacts (frames, 4) at the steps of feet (frames, 4, 3) with heights and horizontal speeds
    (frames, 4): at each local minimum of speed no faster than `slowest` (frames,) and below `limit` (4,), the run
    of frames around it that stays below the limit and within `radius` (m) of the foot's place there, and
    the frames either side of it in any case (a foot sliding through its step is held for three frames).
    A running foot, which the network lands at 0.2-2.5 m/s for two or three frames, is planted there."""
    frames = len(feet)
    steps = np.zeros((frames, 4), dtype=bool)
    padded = np.concatenate([np.full((1, 4), np.inf), speed, np.full((1, 4), np.inf)])
    low = height < limit
    minima = low & (speed <= slowest[:, None]) & (speed <= padded[:-2]) & (speed < padded[2:])
    for k in range(4):
        for t in np.flatnonzero(minima[:, k]):
            start, end = _step_run(feet[:, k], low[:, k], int(t), radius)
            steps[start:end, k] = True
    # A landing foot stops as a whole: a step of its ankle or its toe holds both.
    for ankle, toe in ((0, 1), (2, 3)):
        steps[:, ankle] = steps[:, toe] = steps[:, ankle] | steps[:, toe]
    return steps


def toe_pivots(
    foot: np.ndarray,
    ankle: np.ndarray,
    toe: np.ndarray,
    length: float,
    keyed: np.ndarray,
    toe_slack: float = ContactConfig.toe_slack,
) -> np.ndarray:
    """A foot's contacts (frames, 2: ankle, toe) with each toe contact shortened at its ends while, on its
    first or last frame, the ankle is not in contact and the foot's own ankle (frames, 3) is farther
    (horizontally) from the place the toe is held (the median of the toe's own path (frames, 3) over the
    contact) than the foot's length plus toe_slack: the network's foot has glided on past its toe, and
    holding the toe back would leave the step after it a few frames to catch up in. A contact that holds a
    keyframe of the foot (keyed (frames,)) is kept."""
    foot = foot.copy()
    for start, end in _segments(foot[:, 1]):
        if keyed[start:end].any():
            continue
        first, last = start, end
        while first < last:
            place = np.median(toe[first:last], axis=0)
            away = np.linalg.norm((ankle[first:last] - place)[:, [0, 2]], axis=-1)
            far = (away > length + toe_slack) & ~foot[first:last, 0]
            if far[0]:
                first += 1
            elif far[-1]:
                last -= 1
            else:
                break
        foot[start:first, 1] = foot[last:end, 1] = False
    return foot


def split_glides(
    contacts: np.ndarray, joints: np.ndarray, keyed: np.ndarray, max_travel: float = ContactConfig.max_stance_travel
) -> np.ndarray:
    """Contacts (frames, 4) of one clip (joints (frames, 22, 3)) with each foot's contact (its ankle's or
    its toe's) over which the pelvis travels farther than max_travel (m) split into as many stances of
    equal travel as that needs, by a frame without contact between them, which the swings widen into
    steps; the right foot's splits fall half a stance after the left's, so feet that shuffle together step
    in turn. No split falls on a keyed frame of the foot (keyed (frames, 4))."""
    contacts = contacts.copy()
    step = np.linalg.norm(np.diff(joints[:, 0, [0, 2]], axis=0), axis=-1)
    travel = np.concatenate([[0.0], np.cumsum(step)])
    for side in range(2):
        foot = contacts[:, 2 * side : 2 * side + 2]
        fixed = keyed[:, 2 * side : 2 * side + 2].any(-1)
        for start, end in _segments(foot.any(-1)):
            covered = travel[end - 1] - travel[start]
            pieces = int(np.ceil(covered / max_travel))
            if pieces < 2:
                continue
            # The right foot's stances are shifted by half a stance: one more, half as long at each end.
            marks = travel[start] + (np.arange(1, pieces + side) - 0.5 * side) * covered / pieces
            for mark in marks:
                t = int(np.searchsorted(travel, mark))
                free = [u for u in (t, t + 1, t - 1) if start < u < end - 1 and not fixed[u]]
                if free:
                    foot[free[0]] = False
    return contacts


def keyed_landings(
    contacts: np.ndarray,
    feet: np.ndarray,
    keys: np.ndarray,
    keyed_low: np.ndarray,
    fps: float,
    config: ContactConfig = ContactConfig(),
) -> np.ndarray:
    """Contacts (frames, 4) where each contact of a foot (its ankle's or its toe's) that ends less than
    config.keyed_landing_gap before a contact holding a keyframe of that foot on the floor (keyed_low (frames,
    4); keys (frames, 4, 3) the keyed places), with its place (the median of feet (frames, 4, 3),
    FOOT_JOINTS order) within config.keyed_landing_radius of the key, is one stance with it: the keyed joints in
    contact from the landing to the keyed contact's end (held at the key), the foot's other joint not in
    contact before the keyed contact. So is a contact that starts as shortly after a keyed one, that near
    the key: the foot stays on its key through it (held there) instead of leaping to a place of its own
    in a frame; a contact farther off, or later, keeps its place: the foot steps off."""
    contacts = contacts.copy()
    gap = max(1, round(config.keyed_landing_gap * fps))
    for side in range(2):
        joints = slice(2 * side, 2 * side + 2)
        pieces = _segments(contacts[:, joints].any(-1))
        for (start, end), (after, last) in zip(pieces[:-1], pieces[1:], strict=True):
            if after - end > gap:
                continue
            keyed = np.argwhere(keyed_low[after:last, joints])
            if len(keyed):
                t, k = keyed[0]
                place = np.median(feet[start:end, 2 * side + k], axis=0)
                if np.linalg.norm((place - keys[after + t, 2 * side + k])[[0, 2]]) > config.keyed_landing_radius:
                    continue
                for joint in range(2 * side, 2 * side + 2):
                    if keyed_low[after:last, joint].any():
                        contacts[start:last, joint] = True
                    else:
                        contacts[start:after, joint] = False
                continue
            keyed = np.argwhere(keyed_low[start:end, joints])
            if not len(keyed):
                continue
            t, k = keyed[-1]
            place = np.median(feet[after:last, 2 * side + k], axis=0)
            if np.linalg.norm((place - keys[start + t, 2 * side + k])[[0, 2]]) > config.keyed_landing_radius:
                continue
            for joint in range(2 * side, 2 * side + 2):
                if keyed_low[start:end, joint].any():
                    contacts[start:last, joint] = True
                else:
                    contacts[after:last, joint] = False
    return contacts
