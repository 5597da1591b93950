"""Planted feet: foot contacts, where each foot is held, and the legs posed to hold it (two-bone IK)."""

from __future__ import annotations

import math

import numpy as np
import roma
import torch

from keytween.skeleton import PARENTS, Skeleton, forward_kinematics, rotation_between, world_rotations
from keytween.solve.config import SolveConfig
from keytween.solve.smoothing import smooth_envelope, whittaker
from keytween.solve.swing import clear_floor, fold_ceiling, swing_targets
from keytween.solve.swing import runs as _segments

# Foot joints in the order of the contact channels: left ankle, left toe, right ankle, right toe.
FOOT_JOINTS = (7, 10, 8, 11)
# Each leg: hip, knee, ankle, toe joints.
LEGS = ((1, 4, 7, 10), (2, 5, 8, 11))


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


def _ankle_over_toe(skeleton: Skeleton) -> float:
    """The rest height (m) of the ankle over the toes: how high an ankle stands when its foot is flat."""
    return max(0.0, -float(skeleton.offsets[10, 1]))


def _contact_heights(skeleton: Skeleton, config: SolveConfig) -> np.ndarray:
    """How high (m, above the floor) each foot joint (FOOT_JOINTS order) may be to touch it: contact_height,
    the ankles over their rest height above the toes."""
    return np.array([config.contact_height + _ankle_over_toe(skeleton), config.contact_height] * 2)


def detect_contacts(
    joints: np.ndarray, fps: float, skeleton: Skeleton, probabilities: np.ndarray | None, config: SolveConfig
) -> np.ndarray:
    """Foot contacts (frames, 4) of one clip (frames, 22, 3): low (within contact_height of the floor,
    ankles measured over their rest height above the toes), no faster than contact_speed (horizontally),
    and, where the model's contact channels are given (probabilities (frames, 4)), above 0.5 there; and
    in any case a foot that slows to a stop near the floor (a step) and, with config.slides, a toe that
    stays on the floor (a foot skating along it)."""
    feet = joints[:, list(FOOT_JOINTS)]  # (frames, 4, 3)
    height = feet[..., 1] - config.floor
    limit = _contact_heights(skeleton, config)
    step = np.linalg.norm(np.diff(feet[..., [0, 2]], axis=0), axis=-1) * fps
    speed = np.concatenate([step[:1], (step[1:] + step[:-1]) / 2, step[-1:]]) if len(step) else np.zeros_like(height)
    contacts = (height < limit) & (speed <= config.contact_speed)
    if probabilities is not None:
        contacts &= np.asarray(probabilities, np.float64)[: len(joints)] > 0.5
    contacts |= _steps(feet, height, speed, limit + STEP_MARGIN, config.contact_speed)
    if config.slides:
        contacts |= _slides(height, speed, joints[:, 0], limit, fps, contacts, config.contact_speed)
    return np.stack([_clean_contacts(contacts[:, k]) for k in range(4)], axis=1)


# A toe that stays within this height (m) of the floor ...
SLIDE_HEIGHT = 0.02
# ... for at least this long (s) stands on it, however fast it moves: real toes that low for that long
# are in stance (Bandai-Namco walks and runs: median 0.03 m/s, 90 % under 0.15 m/s), while a network's
# running foot often skates along the floor at the body's speed (3 m/s) and never slows to a step.
SLIDE_DURATION = 0.15
# Such a foot is held while the pelvis stays within this distance (m, horizontally) of where it was at
# the foot's slowest frame on the floor: a stance of real capture lasts while the pelvis travels 0.6-0.9
# m (0.6 s of a walk at 1.4 m/s, 0.2 s of a run at 3.3 m/s); a foot held longer could not be reached.
SLIDE_REACH = 0.35
# A skating foot moves with the body, no faster than this times the pelvis's speed; a swinging foot
# overtakes it (on average at twice its speed), and one that dips through the floor mid-swing is no stance.
SKATE_RATIO = 1.3


def _slides(
    height: np.ndarray,
    speed: np.ndarray,
    pelvis: np.ndarray,
    limit: np.ndarray,
    fps: float,
    found: np.ndarray,
    skate_speed: float,
) -> np.ndarray:
    """Contacts (frames, 4) where a toe (heights and horizontal speeds (frames, 4), FOOT_JOINTS order)
    stays within SLIDE_HEIGHT of the floor for SLIDE_DURATION or longer, skating (its median speed there
    above skate_speed, and no more than SKATE_RATIO times the pelvis's), with no contact of its foot
    found there by the other rules (found (frames, 4)): around the slowest frame of each such stretch,
    the frames of it while the pelvis (frames, 3) stays within SLIDE_REACH of where it was then; the toe
    on those frames, and its ankle where that is low too (below its contact height `limit`). A stretch
    with a contact already is a step the other rules placed (a network's walking foot often touches down
    twice in one stance: a second plant there would make it hop)."""
    slides = np.zeros(height.shape, dtype=bool)
    step = np.linalg.norm(np.diff(pelvis[:, [0, 2]], axis=0), axis=-1) * fps
    pelvis_speed = np.concatenate([step, step[-1:]]) if len(step) else np.zeros(len(pelvis))
    shortest = max(2, round(SLIDE_DURATION * fps))
    for ankle, toe in ((0, 1), (2, 3)):
        for start, end in _segments(height[:, toe] < SLIDE_HEIGHT):
            own = np.median(speed[start:end, toe])
            body = np.median(pelvis_speed[start:end])
            skating = own > skate_speed and own <= SKATE_RATIO * body
            if end - start < shortest or not skating or found[start:end, [ankle, toe]].any():
                continue
            centre = start + int(np.argmin(speed[start:end, toe]))
            away = np.linalg.norm((pelvis[start:end] - pelvis[centre])[:, [0, 2]], axis=-1)
            held = np.zeros(end - start, dtype=bool)
            first = last = centre - start
            while first > 0 and away[first - 1] <= SLIDE_REACH:
                first -= 1
            while last + 1 < end - start and away[last + 1] <= SLIDE_REACH:
                last += 1
            held[first : last + 1] = True
            slides[start:end, toe] = held
            slides[start:end, ankle] = held & (height[start:end, ankle] < limit[ankle])
    return slides


# A foot that slows to a stop near the floor is a step, whatever the contact channels say: within this
# much (m) above the contact height ...
STEP_MARGIN = 0.05
# ... the frames around its slowest one, while it stays within this distance (m) of where it was then.
STEP_RADIUS = 0.05


def _steps(feet: np.ndarray, height: np.ndarray, speed: np.ndarray, limit: np.ndarray, slowest: float) -> np.ndarray:
    """Contacts (frames, 4) at the steps of feet (frames, 4, 3) with heights and horizontal speeds
    (frames, 4): at each local minimum of speed no faster than `slowest` and below `limit` (4,), the run
    of frames around it that stays below the limit and within STEP_RADIUS of the foot's place there, and
    the frames either side of it in any case (a foot sliding through its step is held for three frames).
    A running foot, which the network lands at 0.2-1.5 m/s for two or three frames, is planted there."""
    frames = len(feet)
    steps = np.zeros((frames, 4), dtype=bool)
    for k in range(4):
        low = height[:, k] < limit[k]
        for t in range(frames):
            before = speed[t - 1, k] if t > 0 else np.inf
            after = speed[t + 1, k] if t + 1 < frames else np.inf
            if not (low[t] and speed[t, k] <= slowest and speed[t, k] <= before and speed[t, k] < after):
                continue
            near = low & (np.linalg.norm((feet[:, k] - feet[t, k])[:, [0, 2]], axis=-1) < STEP_RADIUS)
            near[max(0, t - 1) : t + 2] = low[max(0, t - 1) : t + 2]  # a step lasts three frames at least
            start, end = t, t + 1
            while start > 0 and near[start - 1]:
                start -= 1
            while end < frames and near[end]:
                end += 1
            steps[start:end, k] = True
    # A landing foot stops as a whole: a step of its ankle or its toe holds both.
    for ankle, toe in ((0, 1), (2, 3)):
        steps[:, ankle] = steps[:, toe] = steps[:, ankle] | steps[:, toe]
    return steps


# The fastest (m/s) a foot moves in the last frames before it lands: a plant next to a keyed frame of the
# foot lies no farther from the key than this allows.
LANDING_SPEED = 3.0
# A foot counts as held at its plant when the leg put it this close (m) to its target.
HELD = 1e-3
# A planted foot that strays no farther than this (m) from its place over the whole contact is left as it
# is, so a motion whose feet are already planted comes back unchanged; one that strays farther is held
# at its place on every frame of the contact (within the slack it would still drift 8 mm a frame).
PLANT_SLACK = 0.004


def _beyond(offset: np.ndarray, slack: float) -> np.ndarray:
    """Offsets (..., 3) shortened by `slack` (0 within it): what brings a point to within slack of its goal."""
    length = np.linalg.norm(offset, axis=-1, keepdims=True)
    return offset * np.clip(1 - slack / np.maximum(length, 1e-12), 0, None)


def _plant_targets(
    feet: np.ndarray,
    contacts: np.ndarray,
    free: np.ndarray,
    blend: int,
    floor: float,
    keys: np.ndarray,
    keyed: np.ndarray,
    step: float,
) -> np.ndarray:
    """Targets (frames, 3) of one foot joint with its own path feet (frames, 3): held at one place per
    contact (the median over the contact, not below the floor); before and after a contact the
    correction it needed at its first and last frame fades out with a smoothstep over `blend` frames, so a
    foot that is already still is left as it is and the targets never jump. A contact that holds a
    keyframe of this joint (keyed (frames,), keys (frames, 3)) is held at that keyframe; one within
    `blend` frames of such a keyframe is held no farther from it (horizontally) than `step` metres a
    frame between them, so the keyed foot is not followed by a leap to a plant elsewhere. Frames where
    `free` is False keep their own position."""
    frames = len(feet)
    correction = np.zeros((frames, 3))
    for start, end in _segments(contacts):
        held = np.flatnonzero(keyed[start:end])
        place = keys[start + held[0]].copy() if len(held) else np.median(feet[start:end], axis=0)
        # The frames within `blend` of the contact, each with the contact's frame it is nearest.
        around = [(t, start) for t in range(max(0, start - blend), start)] + [
            (t, end - 1) for t in range(end, min(frames, end + blend))
        ]
        if not len(held):
            place[1] = max(place[1], floor)
            near = [(abs(t - edge), t) for t, edge in around if keyed[t]]
            if near:
                gap, key = min(near)
                away = (place - keys[key]) * np.array([1.0, 0.0, 1.0])
                distance = float(np.linalg.norm(away))
                if distance > step * gap:
                    place -= away * (1 - step * gap / distance)
        # A foot already still within the slack keeps its own frames; one that drags farther is held.
        offset = place - feet[start:end]
        still = np.linalg.norm(offset, axis=-1).max() <= PLANT_SLACK
        correction[start:end] = _beyond(offset, PLANT_SLACK) if still else offset
        for t, edge in around:
            if contacts[t]:
                continue
            correction[t] += _fade(abs(t - edge), blend) * correction[edge]
    target = feet + correction
    target[:, 1] = np.maximum(target[:, 1], floor)
    return np.where(free[:, None], target, feet)


# Soft IK: a leg asked to reach within this fraction of its full length of being straight reaches a
# little less, approaching straight smoothly (exponentially) instead of locking the knee in one frame.
SOFT_REACH = 0.03


def _soft_reach(distance: torch.Tensor, length: float) -> torch.Tensor:
    """How far a chain of full length `length` reaches towards targets `distance` away: the distance
    itself up to length (1 - SOFT_REACH), then an exponential approach to the full length."""
    soft = SOFT_REACH * length
    start = length - soft
    eased = length - soft * torch.exp(-(distance - start).clamp_min(0) / soft)
    return torch.where(distance > start, eased, distance)


def _two_bone(hip, knee, ankle, target, upper: float, lower: float, side_axis):
    """World rotations (..., 3, 3) to apply at the hip and at the knee so that the ankle reaches the target
    (as near as the leg's length allows), bending in the leg's current plane; a straight leg bends about
    side_axis (..., 3), the thigh's own left-right axis."""
    eps = 1e-9

    def unit(v):
        return v / v.norm(dim=-1, keepdim=True).clamp_min(eps)

    def angle(u, v):
        return torch.acos((unit(u) * unit(v)).sum(-1).clamp(-1.0, 1.0))

    reach = _soft_reach((target - hip).norm(dim=-1), upper + lower)
    reach = reach.clamp(abs(upper - lower) + 1e-6, upper + lower - 1e-6)
    bend_now = angle(ankle - hip, knee - hip)
    knee_now = angle(hip - knee, ankle - knee)
    bend_new = torch.acos(((lower**2 - upper**2 - reach**2) / (-2 * upper * reach)).clamp(-1.0, 1.0))
    knee_new = torch.acos(((reach**2 - upper**2 - lower**2) / (-2 * upper * lower)).clamp(-1.0, 1.0))
    # Turning about cross(ankle - hip, knee - hip) by a positive angle opens the bend. A (nearly) straight
    # leg has no plane of its own: it bends as a knee does, forwards, about minus the thigh's left axis.
    plane = torch.linalg.cross(ankle - hip, knee - hip, dim=-1)
    straight = plane.norm(dim=-1, keepdim=True) < 1e-3 * upper * lower
    axis = torch.where(straight, -unit(side_axis), unit(plane))
    swing_axis = torch.linalg.cross(ankle - hip, target - hip, dim=-1)
    swing_ok = swing_axis.norm(dim=-1, keepdim=True) > 1e-9
    swing_axis = torch.where(swing_ok, unit(swing_axis), axis)
    swing = torch.where(swing_ok[..., 0], angle(ankle - hip, target - hip), torch.zeros_like(reach))
    at_hip = roma.rotvec_to_rotmat(swing_axis * swing[..., None]) @ roma.rotvec_to_rotmat(
        axis * (bend_new - bend_now)[..., None]
    )
    at_knee = roma.rotvec_to_rotmat(axis * (knee_new - knee_now)[..., None])
    return at_hip, at_knee


# The most (radians) the foot turns at the ankle in one frame to point its toe at a plant: a toe target
# farther round than this is a plant the foot has already left.
MAX_FOOT_TURN = math.radians(45.0)


def plant_feet(rotations, root, offsets, targets, pinned, probabilities, given, fps: float, config: SolveConfig):
    """Legs moved by two-bone IK so that planted feet stay where they are and no foot goes below the floor;
    where a planted foot lies beyond its leg's reach the pelvis is lowered (smoothly) until it does not.
    Returns rotations, root and the contacts the legs held."""
    batch, frames = rotations.shape[:2]
    joints = forward_kinematics(rotations, root, offsets).numpy()
    skeleton = Skeleton(offsets.numpy())
    lengths = skeleton.bone_lengths()
    ankle_over_toe = _ankle_over_toe(skeleton)
    contacts = np.zeros((batch, frames, 4), dtype=bool)
    blend = max(1, round(config.blend * fps))
    rotations, root = rotations.clone(), root.clone()
    for b in range(batch):
        if config.contacts and given is not None:
            contacts[b] = given[b]
        elif config.contacts:
            probability = None if probabilities is None else probabilities[b]
            contacts[b] = detect_contacts(joints[b], fps, skeleton, probability, config)
            # A foot keyed on the floor stands there at its keyframe, however the network moved it around.
            feet = list(FOOT_JOINTS)
            low = targets[:, feet, 1].numpy() - config.floor < _contact_heights(skeleton, config)
            contacts[b] |= pinned[:, feet].numpy() & low
        goals = []
        for side, (_, knee, ankle, toe) in enumerate(LEGS):
            free = ~pinned[:, [knee, ankle, toe]].any(-1).numpy()
            # The ankle joint stays half its rest height (over the toes) above the floor, the toes on it.
            floors = {ankle: config.floor + 0.5 * ankle_over_toe, toe: config.floor}
            ankle_target, toe_target = [
                _plant_targets(
                    joints[b, :, joint],
                    contacts[b, :, 2 * side + k],
                    free,
                    blend,
                    floors[joint],
                    targets[:, joint].numpy(),
                    pinned[:, joint].numpy(),
                    LANDING_SPEED / fps,
                )
                for k, joint in enumerate((ankle, toe))
            ]
            # Between two plants the foot steps: smooth timing along its own path, clear of the floor.
            if config.swing:
                planted = contacts[b, :, 2 * side] | contacts[b, :, 2 * side + 1]
                ceiling = fold_ceiling(joints[b, :, LEGS[side][0], 1], float(lengths[knee] + lengths[ankle]))
                ankle_target, toe_target = swing_targets(
                    ankle_target, toe_target, planted, free, fps, config.floor, ceiling
                )
                ankle_target, toe_target = clear_floor(ankle_target, toe_target, planted, free, fps, config.floor)
            # A planted toe with a lifting heel: the ankle turns about the toe, keeping the foot's length.
            around_toe = toe_target + lengths[toe] * _normalise(ankle_target - toe_target)
            toe_held = _plant_weight(contacts[b, :, 2 * side + 1], blend) * (
                1 - _plant_weight(contacts[b, :, 2 * side], blend)
            )
            ankle_target = ankle_target + (toe_held * free)[:, None] * (around_toe - ankle_target)
            goals.append((free, ankle_target, toe_target))
        drop = _pelvis_drop(joints[b], [goal[1] for goal in goals], lengths, pinned.any(-1).numpy(), fps)
        root[b, :, 1] -= torch.from_numpy(drop)
        for side, (free, ankle_target, toe_target) in enumerate(goals):
            ankle, toe = LEGS[side][2:]
            rotations[b] = _leg_ik(
                rotations[b],
                root[b],
                offsets,
                LEGS[side],
                torch.from_numpy(ankle_target),
                torch.from_numpy(toe_target),
                torch.from_numpy(free),
                config.floor,
            )
            # A contact counts only where the leg could hold the foot there (the result's own contacts).
            posed = forward_kinematics(rotations[b], root[b], offsets).numpy()
            for k, (joint, goal) in enumerate(((ankle, ankle_target), (toe, toe_target))):
                held = np.linalg.norm(posed[:, joint] - goal, axis=-1) < HELD
                contacts[b, :, 2 * side + k] &= held
    return rotations, root, torch.from_numpy(contacts)


# How much of the leg's full length (thigh + shin) a plant may use: a knee is never quite straight, and
# nearer straight than this the soft IK (SOFT_REACH) would fall short of the plant.
REACH = 1 - SOFT_REACH
# How far (m) the pelvis may be lowered to reach a planted foot ...
MAX_DROP = 0.15
# ... and over how long (s) that limit rises from 0 at a keyframe (whose pose the drop would move).
DROP_RAMP = 0.5


def _pelvis_drop(
    joints: np.ndarray, ankle_targets: list[np.ndarray], lengths: np.ndarray, keyed: np.ndarray, fps: float
) -> np.ndarray:
    """How far (frames,) to lower the pelvis of a clip (frames, 22, 3) so that each leg reaches its ankle
    target: the largest need of the two legs, spread over the frames around (a moving maximum, then
    Whittaker smoothing), at most MAX_DROP; 0 at keyframe frames (keyed (frames,)), which stay exact, and
    rising from there with a smoothstep over DROP_RAMP seconds, so the pelvis never drops in one frame
    next to a key (where a plant cannot be held in full, the foot gives a little)."""
    need = np.zeros(len(joints))
    for (hip, knee, ankle, _), target in zip(LEGS, ankle_targets, strict=True):
        reach = REACH * (lengths[knee] + lengths[ankle])
        offset = target - joints[:, hip]
        across = np.linalg.norm(offset[:, [0, 2]], axis=-1)
        fits = across < reach
        height = np.sqrt(np.clip(reach**2 - across**2, 0, None))
        need = np.maximum(need, np.where(fits, np.clip(-offset[:, 1] - height, 0, None), 0.0))
    if not need.any():
        return need
    smooth = np.minimum(smooth_envelope(need, keyed, 2, 16.0), MAX_DROP)
    if keyed.any():
        weights = np.where(keyed, 1e9, 1.0)[:, None]
        frames = np.arange(len(need))
        distance = np.abs(frames[:, None] - np.flatnonzero(keyed)[None, :]).min(axis=1)
        x = np.clip(distance / max(1.0, DROP_RAMP * fps), 0.0, 1.0)
        capped = np.minimum(smooth, MAX_DROP * x * x * (3 - 2 * x))
        smooth = np.clip(whittaker(capped[:, None], weights, 16.0)[:, 0], 0.0, MAX_DROP)
    return smooth * ~keyed


def _fade(gap: int, blend: int) -> float:
    """A smoothstep from 1 (gap 0: inside a contact) to 0 at blend + 1 frames from it."""
    x = 1.0 - gap / (blend + 1)
    return x * x * (3 - 2 * x)


def _plant_weight(contacts: np.ndarray, blend: int) -> np.ndarray:
    """How much each frame (frames,) is held by the contacts: 1 inside one, fading out over `blend` frames."""
    weight = np.zeros(len(contacts))
    for start, end in _segments(contacts):
        for t in range(max(0, start - blend), min(len(contacts), end + blend)):
            gap = start - t if t < start else max(0, t - end + 1)
            weight[t] = max(weight[t], _fade(gap, blend))
    return weight


def _normalise(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def _leg_chain(parent_world, hip_position, local, offsets, leg):
    """World rotations and positions of a leg's hip, knee, ankle and toe joints from the hip's parent's
    world rotation (frames, 3, 3), the hip position (frames, 3) and the leg's local rotations
    {joint: (frames, 3, 3)}: forward kinematics of the leg alone (the rest of the body does not move)."""
    hip, knee, ankle, toe = leg
    world, position = {}, {hip: hip_position}
    world[hip] = parent_world @ local[hip]
    for parent, child in ((hip, knee), (knee, ankle), (ankle, toe)):
        position[child] = position[parent] + (world[parent] @ offsets[child, :, None])[..., 0]
        if child != toe:
            world[child] = world[parent] @ local[child]
    return world, position


def _leg_ik(rotations, root, offsets, leg, ankle_target, toe_target, free, floor: float):
    """One clip's local rotations (frames, 22, 3, 3) with one leg posed to reach the ankle and toe targets,
    at the frames where `free` (frames,) is True; a toe still below the floor is then lifted onto it by
    turning the foot about the ankle."""
    hip, knee, ankle, toe = leg
    body = world_rotations(rotations)
    parent_world = body[PARENTS[hip]]
    hip_position = forward_kinematics(rotations, root, offsets)[:, hip]
    local = {joint: rotations[:, joint] for joint in (hip, knee, ankle)}
    world, position = _leg_chain(parent_world, hip_position, local, offsets, leg)
    lengths = offsets.norm(dim=-1)
    at_hip, at_knee = _two_bone(
        position[hip],
        position[knee],
        position[ankle],
        ankle_target,
        float(lengths[knee]),
        float(lengths[ankle]),
        world[hip][..., 0],
    )
    local[hip] = parent_world.transpose(-1, -2) @ at_hip @ world[hip]
    local[knee] = world[hip].transpose(-1, -2) @ at_knee @ world[hip] @ local[knee]
    # The foot: turned at the ankle so the toe points at its target.
    world, position = _leg_chain(parent_world, hip_position, local, offsets, leg)
    turn = roma.rotmat_to_rotvec(rotation_between(position[toe] - position[ankle], toe_target - position[ankle]))
    size = turn.norm(dim=-1, keepdim=True)
    turn = roma.rotvec_to_rotmat(turn * (MAX_FOOT_TURN / size.clamp_min(MAX_FOOT_TURN)))
    local[ankle] = world[knee].transpose(-1, -2) @ turn @ world[ankle]
    world, position = _leg_chain(parent_world, hip_position, local, offsets, leg)
    below = (position[toe][:, 1] < floor) & (position[ankle][:, 1] >= floor)
    if below.any():
        # The same horizontal direction, the toe on the floor: the smallest turn that lifts it there.
        foot = position[toe] - position[ankle]
        length = foot.norm(dim=-1)
        drop = torch.maximum(floor - position[ankle][:, 1], 1e-9 - length)
        flat = foot * torch.tensor([1.0, 0.0, 1.0], dtype=foot.dtype)
        across = (length**2 - drop**2).clamp_min(0).sqrt()
        lifted = flat / flat.norm(dim=-1, keepdim=True).clamp_min(1e-9) * across[:, None]
        lifted[:, 1] = drop
        lifted_rotation = world[knee].transpose(-1, -2) @ rotation_between(foot, lifted) @ world[ankle]
        local[ankle] = torch.where(below[:, None, None], lifted_rotation, local[ankle])
    out = rotations.clone()
    for joint in (hip, knee, ankle):
        out[:, joint] = torch.where(free[:, None, None], local[joint], rotations[:, joint])
    return out
