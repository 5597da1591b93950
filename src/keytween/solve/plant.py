"""The plant stage (plant): where each foot is held while in contact (keytween.solve.contacts finds the
contacts), how it steps between plants (keytween.solve.swing), and the legs posed to hold it (two-bone IK);
no foot goes below the floor. Its guarantee: a foot joint the result counts as planted stays within 1 cm of
where it stands over each contact, and no foot joint lies below the floor (tests/test_solve_stages.py)."""

# Long: the plants, the steps between them and the leg IK share each leg's targets frame by frame.

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import torch

from keytween.rotations import rotmat_to_rotvec, rotvec_to_rotmat
from keytween.skeleton import KINEMATICS_CHUNK, PARENTS, Skeleton, forward_kinematics, rotation_between
from keytween.solve.contacts import (
    FOOT_JOINTS,
    LEGS,
    ContactConfig,
    ankle_over_toe,
    contact_heights,
    detect_contacts,
    horizontal_speed,
    keyed_landings,
    split_glides,
    toe_pivots,
)
from keytween.solve.smoothing import smooth_envelope, whittaker
from keytween.solve.stages import SolveState
from keytween.solve.swing import SwingConfig, clear_floor, fold_ceiling, support, swing_targets, widen_swings
from keytween.solve.swing import runs as _segments


@dataclass(frozen=True)
class PlantConfig:
    """Settings of the plant stage (and of contacts.detect_contacts)."""

    contacts: bool = True  # plant feet while in contact; off, the legs only keep the feet above the floor
    contact_height: float = 0.05  # m above the floor (toes; ankles: plus their rest height over the toes)
    contact_speed: float = 1.5  # m/s: faster feet are not planted (the network's stance feet glide at 0.4-1.5)
    blend: float = 0.25  # seconds over which a plant blends in and out
    floor: float = 0.0  # height of the floor (m)
    falloff: float = 0.5  # seconds around a foot's keyframe over which the foot is eased to it
    # Re-time each foot's swing between plants (keytween.solve.swing); a contact that lasts while the body
    # travels more than a stance does is split into steps. Generation: a network's feet land late and drag;
    # a motion being edited or cleaned keeps its own steps.
    swing: bool = False
    # Plant a toe that stays on the floor however fast it moves (contacts._slides), and lift a toe that skates
    # along the floor off its plants (PlantConfig.skim_*). Generation: a network's running foot skates along
    # the floor; a motion being edited or cleaned keeps its timing.
    slides: bool = False
    # Lower the pelvis where a planted foot lies beyond its leg's reach. Off in `keytween cleanup`: a
    # captured body's legs are its own, and holding a real stance foot's heel down through its roll lowered a
    # real walk by 5 cm on average (its peak acceleration 45 -> 118 m/s^2).
    pelvis_drop: bool = True
    # Lower a planted foot that hovers over the floor through a whole contact onto it. Generation: a
    # network's body fitted to other bones, or led up to a keyed pelvis, stands its feet in the air; a
    # motion being edited or cleaned keeps its feet's heights (a capture's floor may lie a little off y = 0).
    ground: bool = False
    # The fastest (m/s) a foot moves in the last frames before it lands: a plant next to a keyed frame of the
    # foot lies no farther from the key than this allows.
    landing_speed: float = 3.0
    held: float = 1e-3  # m: a foot counts as held at its plant when the leg put it this close to its target
    # A planted foot that strays no farther than this (m) from its place over the whole contact is left as it
    # is, so a motion whose feet are already planted comes back unchanged; one that strays farther is held at
    # its place on every frame of the contact (within the slack it would still drift 8 mm a frame).
    plant_slack: float = 0.004
    # A contact whose foot never comes this close (m) to the floor hovers: with ground, its place is lowered
    # onto the floor. A closer one (a captured foot a few millimetres up) keeps its place.
    hover: float = 0.01
    # Soft IK: a leg asked to reach within this fraction of its full length of being straight reaches a
    # little less, approaching straight smoothly (exponentially) instead of locking the knee in one frame;
    # a plant may use the leg's length less this fraction before the pelvis is lowered.
    soft_reach: float = 0.03
    # The most (degrees) the foot turns at the ankle in one frame to point its toe at a plant: a toe target
    # farther round than this is a plant the foot has already left.
    max_foot_turn: float = 45.0
    # With ground: a body under the floor is raised until its pelvis is this high (m) over it (a body sitting on
    # the floor: 0.1-0.2) and no joint of its trunk, head or arms is under it (_lift_out_of_floor).
    pelvis_floor: float = 0.1
    max_drop: float = 0.15  # m: the most the pelvis is lowered to reach a planted foot ...
    drop_ramp: float = 0.5  # ... and over how long (s) that limit rises from 0 at a keyframe
    drop_smoothing: float = 16.0  # Whittaker weight that spreads the drop over the frames around
    # At up to a walking pace (ContactConfig.walking_pace, averaged over a second) a planted ankle out of its leg's
    # reach far from under the body is a heel that should rise (a stride's end, or its start), not a reason to
    # lower the body: the leg reaches as far as it can and the heel lifts towards the hip. Without the drop
    # there generated walks are nearer real capture (Bandai-Namco protocol, full keys: 7.57 -> 6.94 cm). A
    # running body's feet land far from its hips at speed; there the drop stays (without it a run sample's
    # feet skated at 20 cm/s), as it does, at any pace, for a foot within this distance (m, horizontally) of
    # its hip: a standing or crouching body whose planted feet are out of reach is lowered onto them.
    under_body: float = 0.25
    # With ground, a knee the leg's IK would put lower than this (m) over the floor bends towards where it was
    # instead (_pole_two_bone): a folded leg's plane turned over by a plant far from the network's foot (a body sitting
    # on the floor) swung its knees through the floor at 10-14 m/s (benchmarks/hard_keys.py, sit_floor).
    knee_clearance: float = 0.05
    aim_height: float = 0.005  # m: a toe target this high over the floor is met at its height by the foot's pitch
    # A toe on the floor (within skim_band of it: keytween.metrics.foot_slides' band) that travels more than
    # skim_slide (m) along it in one stretch, off its plants, is a foot skating: a heel held while the network
    # turned the foot about it, a step that leaves or lands along the floor. Its moving frames (more than
    # skim_step m a frame) lift the toe skim_lift over the floor by the foot's pitch (a heel pivot, a toe
    # clearing the floor), faded in and out over skim_fade frames; keyed frames stay as they are. With slides
    # only (generation): benchmarks/hard_keys.py's longest slides were such toes (a heel held while the toe
    # swept 15-23 cm a frame round it; a toe leaving or landing along the floor).
    skim_band: float = 0.02
    skim_slide: float = 0.06
    skim_step: float = 0.004
    skim_lift: float = 0.03
    skim_fade: int = 2
    detection: ContactConfig = ContactConfig()  # when a foot is in contact (keytween.solve.contacts)
    stepping: SwingConfig = SwingConfig()  # how a foot steps between plants (keytween.solve.swing)


def plant(state: SolveState, config: PlantConfig) -> SolveState:
    """The state with its legs posed to hold the planted feet (plant_feet) and the contacts they held. The
    legs are solved in any case: with contacts off they only keep the feet above the floor."""
    rotations, root, contacts = plant_feet(
        state.rotations, state.root, state.offsets, state.targets, state.pinned, state.probabilities,
        state.given_contacts, state.fps, config, heights=state.smoothed[:, :, list(FOOT_JOINTS), 1].numpy(),
        jump=state.jump,
    )  # fmt: skip
    return replace(state, rotations=rotations, root=root, contacts=contacts)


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
    lift: np.ndarray,
    slack: float,
) -> np.ndarray:
    """Targets (frames, 3) of one foot joint with its own path feet (frames, 3): held at one place per
    contact (the median over the contact, not below the floor); before and after a contact the
    correction it needed at its first and last frame fades out with a smoothstep over `blend` frames, so a
    foot that is already still is left as it is and the targets never jump. A contact that holds a
    keyframe of this joint (keyed (frames,), keys (frames, 3)) is held at that keyframe; one within
    `blend` frames of such a keyframe is held no farther from it (horizontally) than `step` metres a
    frame between them, so the keyed foot is not followed by a leap to a plant elsewhere. A contact's
    place is lowered by `lift` (frames,; at the contact's first frame), how far its foot hovers over the
    floor throughout it. Frames where `free` is False keep their own position."""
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
            place[1] = max(place[1] - lift[start], floor)
            near = [(abs(t - edge), t) for t, edge in around if keyed[t]]
            if near:
                gap, key = min(near)
                away = (place - keys[key]) * np.array([1.0, 0.0, 1.0])
                distance = float(np.linalg.norm(away))
                if distance > step * gap:
                    place -= away * (1 - step * gap / distance)
        # A foot already still within the slack keeps its own frames; one that drags farther is held.
        offset = place - feet[start:end]
        still = np.linalg.norm(offset, axis=-1).max() <= slack
        correction[start:end] = _beyond(offset, slack) if still else offset
        for t, edge in around:
            if contacts[t]:
                continue
            correction[t] += _fade(abs(t - edge), blend) * correction[edge]
    target = feet + correction
    target[:, 1] = np.maximum(target[:, 1], floor)
    return np.where(free[:, None], target, feet)


def _hover(
    ankle: np.ndarray, toe: np.ndarray, planted: np.ndarray, floor: float, rest: float, hover: float
) -> np.ndarray:
    """How far (frames,) each contact of a foot (planted (frames,): its ankle's or its toe's) hovers over the
    floor: the least, over the contact's frames, of the toe's height (toe (frames,)) and the ankle's
    height (ankle (frames,)) less its rest height over the toes (`rest`), above `floor`, where that is
    more than `hover`; 0 elsewhere. A generated body fitted to bones other than the network's, or led up to
    a keyed pelvis, would otherwise stand its planted feet a few centimetres in the air."""
    lift = np.zeros(len(planted))
    above = np.minimum(toe - floor, ankle - floor - rest)
    for start, end in _segments(planted):
        lowest = float(above[start:end].min())
        if lowest > hover:
            lift[start:end] = lowest
    return lift


def _soft_reach(distance: torch.Tensor, length: float, soft_reach: float) -> torch.Tensor:
    """How far a chain of full length `length` reaches towards targets `distance` away: the distance
    itself up to length (1 - soft_reach), then an exponential approach to the full length."""
    soft = soft_reach * length
    start = length - soft
    eased = length - soft * torch.exp(-(distance - start).clamp_min(0) / soft)
    return torch.where(distance > start, eased, distance)


def _two_bone(hip, knee, ankle, target, upper: float, lower: float, side_axis, soft_reach: float):
    """World rotations (..., 3, 3) to apply at the hip and at the knee so that the ankle reaches the target
    (as near as the leg's length allows), bending in the leg's current plane; a straight leg bends about
    side_axis (..., 3), the thigh's own left-right axis."""
    eps = 1e-9

    def unit(v):
        return v / v.norm(dim=-1, keepdim=True).clamp_min(eps)

    def angle(u, v):
        return torch.acos((unit(u) * unit(v)).sum(-1).clamp(-1.0, 1.0))

    reach = _soft_reach((target - hip).norm(dim=-1), upper + lower, soft_reach)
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
    at_hip = rotvec_to_rotmat(swing_axis * swing[..., None]) @ rotvec_to_rotmat(axis * (bend_new - bend_now)[..., None])
    at_knee = rotvec_to_rotmat(axis * (knee_new - knee_now)[..., None])
    return at_hip, at_knee


def _lift_out_of_floor(rotations, root, offsets, keyed: np.ndarray, fps: float, config: PlantConfig):
    """The root path (batch, frames, 3) raised where the body lies under the floor: by what puts its pelvis
    PlantConfig.pelvis_floor over the floor and no joint of its trunk, head or arms under it (the legs' IK then
    folds the knees and feet onto it), spread over the frames around
    (_key_ramp: 0 at keyed frames, keyed (frames,), rising from there over PlantConfig.drop_ramp). A network's
    body sitting down on the floor put its pelvis under it (benchmarks/hard_keys.py, sit_floor: down to -0.2 m,
    73-76 of 120 frames), and the legs holding its feet on the floor folded through it at 10-14 m/s."""
    joints = forward_kinematics(rotations, root, offsets).numpy()
    legs = {joint for leg in LEGS for joint in leg[1:]}  # the knees and feet: the legs' IK folds them
    body = [joint for joint in range(joints.shape[2]) if joint not in legs]
    lowest = joints[:, :, body, 1].min(axis=2) - config.floor
    need = np.maximum(config.pelvis_floor - (joints[:, :, 0, 1] - config.floor), -lowest).clip(0.0, None)
    if not need.any():
        return root
    root = root.clone()
    away = _key_distance(keyed) >= config.drop_ramp * fps  # beyond the ramps: the whole need
    for b in range(len(need)):
        if need[b].any():
            smooth = smooth_envelope(need[b], keyed, 2, config.drop_smoothing)
            lift = np.minimum(smooth, _key_ramp(keyed, fps, config, smooth.max())) * ~keyed
            root[b, :, 1] += torch.from_numpy(np.maximum(lift, need[b] * away))
    return root


def _key_distance(keyed: np.ndarray) -> np.ndarray:
    """(frames,) how many frames each frame lies from the nearest keyed one (keyed (frames,)); inf without keys."""
    keys = np.flatnonzero(keyed)
    if not len(keys):
        return np.full(len(keyed), np.inf)
    frames = np.arange(len(keyed))
    after = np.searchsorted(keys, frames).clip(max=len(keys) - 1)
    before = (after - 1).clip(min=0)
    return np.minimum(np.abs(keys[after] - frames), np.abs(frames - keys[before])).astype(np.float64)


def _key_ramp(keyed: np.ndarray, fps: float, config: PlantConfig, height: float) -> np.ndarray:
    """(frames,) a smoothstep that is 0 at each keyed frame (keyed (frames,)) and rises to `height` over
    config.drop_ramp seconds from it (`height` everywhere without keys): a correction held under it keeps the
    keys exact and never jumps next to them."""
    x = np.clip(_key_distance(keyed) / max(1.0, config.drop_ramp * fps), 0.0, 1.0)
    return height * x * x * (3 - 2 * x)


def _pole_two_bone(hip, knee, ankle, target, upper: float, lower: float, soft_reach: float):
    """The rotations of _two_bone (world, at the hip and at the knee) for a knee placed in the plane through
    the hip, the target and the knee's current position (a pole-vector solve): the knee stays on the side of
    the hip-target line where it is, as near to where it was as the leg's lengths allow."""
    eps = 1e-9

    def unit(v):
        return v / v.norm(dim=-1, keepdim=True).clamp_min(eps)

    span = target - hip
    reach = _soft_reach(span.norm(dim=-1), upper + lower, soft_reach)
    reach = reach.clamp(abs(upper - lower) + 1e-6, upper + lower - 1e-6)
    along = unit(span)
    pole = knee - hip
    across = unit(pole - (pole * along).sum(-1, keepdim=True) * along)
    a = (upper**2 - lower**2 + reach**2) / (2 * reach)
    h = (upper**2 - a**2).clamp_min(0).sqrt()
    new_knee = hip + a[..., None] * along + h[..., None] * across
    new_ankle = hip + reach[..., None] * along
    at_hip = rotation_between(pole, new_knee - hip)
    shank = at_hip.transpose(-1, -2) @ (new_ankle - new_knee)[..., None]
    at_knee = rotation_between(ankle - knee, shank[..., 0])
    return at_hip, at_knee


def plant_feet(
    rotations,
    root,
    offsets,
    targets,
    pinned,
    probabilities,
    given,
    fps: float,
    config: PlantConfig,
    heights=None,
    jump: bool = False,
):
    """Legs moved by two-bone IK so that planted feet stay where they are and no foot goes below the floor;
    where a planted foot lies beyond its leg's reach the pelvis is lowered (smoothly) until it does not.
    heights (batch, frames, 4; FOOT_JOINTS order): the input motion's own foot heights, before its fit to
    the skeleton's bones and the keyframe steps; contacts are found by the lower of those and the posed
    feet's (a network's legs a few centimetres longer than the skeleton's, or a body led up to a keyed
    pelvis, would otherwise carry feet that stood on the floor up into the air, both at once), at a walk
    (ContactConfig.walking_pace) and away from keyframes of the foot, where the key says how high it is
    (the posed height at the key, blending to the lower one over the falloff). With swings and
    SwingConfig.support, a body that walks (and jump False: the prompt asks for no jump) keeps a foot in
    contact at every frame (swing.support), and no step takes frames from a plant while the other foot swings.
    Returns rotations, root and the contacts the legs held."""
    batch, frames = rotations.shape[:2]
    if config.ground:
        root = _lift_out_of_floor(rotations, root, offsets, pinned.any(-1).numpy(), fps, config)
    joints = forward_kinematics(rotations, root, offsets).numpy()
    feet = list(FOOT_JOINTS)
    carried = None
    if heights is not None:
        carried = np.clip(joints[:, :, feet, 1] - np.asarray(heights, np.float64), 0, None)
        carried *= (1 - _near_keys(pinned[:, feet].numpy(), config.falloff * fps))[None]
        # Only at a walk: a running network's feet skim the floor between its strides (contacts._slides).
        carried *= np.stack([_pace(joints[b, :, 0], fps) < config.detection.walking_pace for b in range(batch)])[
            ..., None
        ]
    skeleton = Skeleton(offsets.numpy())
    contacts = np.zeros((batch, frames, 4), dtype=bool)
    # Copied once the contacts are found (a long clip's rotations and its joints with the feet lowered are not
    # held at once).
    copied = False
    for b in range(batch):
        if config.contacts and given is not None:
            contacts[b] = given[b]
        elif config.contacts:
            probability = None if probabilities is None else probabilities[b]
            found = joints[b].copy()
            if carried is not None:
                found[:, feet, 1] -= carried[b]
            contacts[b] = _found_contacts(found, joints[b], targets, pinned, probability, fps, skeleton, config)
            del found
        if not copied:
            rotations, root, copied = rotations.clone(), root.clone(), True
        supported = config.contacts and given is None and config.swing and config.stepping.support and not jump
        walking = _pace(joints[b, :, 0], fps) <= config.detection.walking_pace if supported else np.zeros(frames, bool)
        _pose_supported(b, rotations, root, offsets, joints, contacts, targets, pinned, skeleton, fps, config, walking)
    return rotations, root, torch.from_numpy(contacts)


def _pose_supported(b, rotations, root, offsets, joints, contacts, targets, pinned, skeleton, fps, config, walking):
    """Clip b's legs posed (in place: rotations, root, contacts) as its contacts say; where that leaves a
    walking body (walking (frames,)) with both feet up, posed again with support (swing.support's contacts, and
    no step taking frames from a plant while the other foot swings), with the hovering frames lowered
    (_lower_hovering), and with each alone, in that order until one leaves none: the pose with the fewest
    frames with both feet up is kept among those no worse than the first at its slides, pops at keys, speed
    and acceleration (_figures, _no_worse)."""
    frames = joints.shape[1]
    lengths = skeleton.bone_lengths()
    nowhere = np.zeros(frames, bool)
    if not walking.any():  # no support asked for (edits, cleanup, a jump) or no walking: posed once, no copies
        _pose_legs(b, rotations, root, offsets, joints, contacts, targets, pinned, skeleton, lengths, fps, config,
                   nowhere, nowhere)  # fmt: skip
        return
    found = contacts[b].copy()
    start_pose = (rotations[b].clone(), root[b].clone())
    _pose_legs(b, rotations, root, offsets, joints, contacts, targets, pinned, skeleton, lengths, fps, config,
               nowhere, nowhere)  # fmt: skip
    plain = _figures(rotations[b], root[b], offsets, pinned, fps, config, walking)
    if not plain[0]:
        return
    best = (plain, rotations[b].clone(), root[b].clone(), contacts[b].copy())
    leg_keyed = np.stack([pinned[:, list(leg[1:])].any(-1).numpy() for leg in LEGS], axis=1)
    supported = support(
        found, walking, leg_keyed, joints[b][:, [leg[3] for leg in LEGS], 1], joints[b, :, 0],
        config.detection.max_stance_travel,
    )  # fmt: skip
    for steps, lower in ((True, True), (False, True), (True, False)):
        contacts[b] = supported if steps else found
        rotations[b], root[b] = start_pose[0].clone(), start_pose[1].clone()
        _pose_legs(b, rotations, root, offsets, joints, contacts, targets, pinned, skeleton, lengths, fps, config,
                   walking if steps else nowhere, walking if lower else nowhere)  # fmt: skip
        figures = _figures(rotations[b], root[b], offsets, pinned, fps, config, walking)
        if figures[0] < best[0][0] and _no_worse(figures, plain):
            best = (figures, rotations[b].clone(), root[b].clone(), contacts[b].copy())
            if not figures[0]:
                break  # a foot down at every walking frame: the others are not tried
    rotations[b], root[b], contacts[b] = best[1], best[2], best[3]


def _figures(rotations, root, offsets, pinned, fps: float, config: PlantConfig, walking) -> tuple:
    """What _no_worse compares of a clip's pose (rotations (frames, 22, 3, 3), root (frames, 3)): the walking
    frames (walking (frames,)) with both toes over 5 cm, the longest slide of a toe on the floor (m,
    keytween.metrics.foot_slides), the largest pop at a key (half the second difference of a keyed joint, m),
    and the peak joint speed (m/s) and acceleration (m/s^2)."""
    from keytween.metrics import foot_slides, peak_joint_acceleration, peak_joint_speed

    joints = forward_kinematics(rotations, root, offsets).numpy()
    toes = joints[:, [leg[3] for leg in LEGS], 1].min(axis=1) - config.floor
    keyed = pinned.numpy()
    second = np.zeros(keyed.shape)
    second[1:-1] = np.linalg.norm(joints[:-2] - 2 * joints[1:-1] + joints[2:], axis=-1) / 2
    return (
        int((walking & (toes > 0.05)).sum()),
        foot_slides(joints, fps).longest,
        float((second * keyed).max()),
        float(peak_joint_speed(joints, fps)),
        float(peak_joint_acceleration(joints, fps)),
    )


def _no_worse(figures: tuple, plain: tuple) -> bool:
    """Whether a pose's _figures are no worse than the plain pose's: its longest slide at most 2 cm longer (and
    within 10 cm), its pop at a key at most 5 mm larger, its peak speed and acceleration at most 2 % higher or
    within 12 m/s and 150 m/s^2."""
    _, slide, pop, speed, acceleration = figures
    _, slide0, pop0, speed0, acceleration0 = plain
    return (
        slide <= max(slide0, min(slide0 + 0.02, 0.10))
        and pop <= pop0 + 0.005
        and speed <= max(1.02 * speed0, 12.0)
        and acceleration <= max(1.02 * acceleration0, 150.0)
    )


def _pose_legs(
    b, rotations, root, offsets, joints, contacts, targets, pinned, skeleton, lengths, fps, config, steps, lower
):
    """Clip b's legs posed (in place: rotations, root and its contacts, which keep those the legs held) to its
    contacts' plants and steps, the pelvis lowered where a plant is out of reach (pelvis_drop), skating toes
    lifted (slides); where `steps` (frames,) is True no plant gives a frame to a swing while the other foot
    swings, and where `lower` (frames,) is True the pelvis is lowered where both toes hover (_lower_hovering)."""
    frames = joints.shape[1]
    goals = []
    for side, leg in enumerate(LEGS):
        # A plant gives no frame to a swing while the other foot is off the floor (at a walk, with support).
        other = contacts[b, :, 2 * (1 - side) : 2 * (1 - side) + 2].any(-1)
        foot = contacts[b, :, 2 * side : 2 * side + 2]
        goals.append(_foot_goals(joints[b], foot, targets, pinned, leg, skeleton, fps, config, steps & ~other))
    drop = (
        _pelvis_drop(joints[b], [goal[1] for goal in goals], lengths, pinned.any(-1).numpy(), fps, config)
        if config.pelvis_drop
        else np.zeros(frames)
    )
    root[b, :, 1] -= torch.from_numpy(drop)
    leg_goals = []
    for side, (free, ankle_target, toe_target) in enumerate(goals):
        ankle, toe = LEGS[side][2:]
        leg_goal = [torch.from_numpy(array) for array in (ankle_target, toe_target, free)]
        # A pose's leg is its own: a long clip's legs are posed KINEMATICS_CHUNK frames at a time, in place.
        for start in range(0, frames, KINEMATICS_CHUNK):
            piece = slice(start, start + KINEMATICS_CHUNK)
            part = [goal[piece] for goal in leg_goal]
            _leg_ik(rotations[b, piece], root[b, piece], offsets, LEGS[side], *part, config.floor, config,
                    out=rotations[b, piece])  # fmt: skip
        # A contact counts only where the leg could hold the foot there (the result's own contacts).
        for k, (joint, goal) in enumerate(((ankle, ankle_target), (toe, toe_target))):
            posed = _chain(rotations[b], root[b], offsets, joint)[1].numpy()
            held = np.linalg.norm(posed - goal, axis=-1) < config.held
            contacts[b, :, 2 * side + k] &= held
        leg_goals.append(leg_goal)
    if config.slides:
        rotations[b] = _lift_all_skims(rotations[b], root[b], offsets, leg_goals, contacts[b], config)
    if lower.any():
        _lower_hovering(rotations[b], root[b], offsets, leg_goals, contacts[b], lower, pinned, fps, config)


def _lower_hovering(rotations, root, offsets, leg_goals, contacts, walking, pinned, fps: float, config: PlantConfig):
    """Where a walking body (walking (frames,)) still has both toes over SwingConfig.support_above, the pelvis
    lowered (in place: root (frames, 3), and rotations (frames, 22, 3, 3), whose legs are posed again) until
    the lower toe is at SwingConfig.support_height: smoothly (Whittaker), at most PlantConfig.max_drop, 0 at every keyed
    frame and rising from there over PlantConfig.drop_ramp, so every key stays exact. A foot held at a plant
    (contacts (frames, 4)) stays there; off its plants a foot comes down with the body. What the pelvis may not
    be lowered (at and next to a key) the lower foot reaches down for, where its leg is free."""
    posed = forward_kinematics(rotations, root, offsets).numpy()
    toes = posed[:, [leg[3] for leg in LEGS], 1].min(axis=1) - config.floor
    aim = config.stepping.support_height
    need = np.where(walking & (toes > config.stepping.support_above), toes - aim, 0.0)
    if not need.any():
        return
    keyed = pinned.any(-1).numpy()
    smooth = np.minimum(smooth_envelope(need, keyed, 1, config.drop_smoothing), config.max_drop)
    smooth = np.minimum(smooth, _key_ramp(keyed, fps, config, config.max_drop))
    drop = np.clip(smooth, 0.0, config.max_drop) * ~keyed
    # What the drop leaves (at a key, in the ramps to it, and next to a plant, where a foot comes down with the
    # body only in part) the lower foot's leg reaches down for, where it is free: that foot's targets are
    # lowered by it, spread over the frames around (0 at its plants).
    fade = max(1, config.stepping.support_fade)
    planted = [contacts[:, 2 * side : 2 * side + 2].any(-1) for side in range(2)]
    free = [leg_goals[side][2].numpy() for side in range(2)]
    follows = [drop * (1 - _plant_weight(planted[side], fade)) for side in range(2)]
    left = posed[:, [leg[3] for leg in LEGS], 1] - config.floor - np.stack(follows, axis=1) - aim
    left = np.where((need > 0)[:, None], np.clip(left, 0.0, None), 0.0)
    reach_down = [np.zeros(len(need)), np.zeros(len(need))]
    for start, end in _segments(left.min(axis=1) > 1e-6):
        sides = [side for side in range(2) if free[side][start:end].all() and not planted[side][start:end].any()]
        if not sides:
            continue
        side = min(sides, key=lambda k: float(left[start:end, k].mean()))
        part = np.zeros(len(need))
        part[start:end] = left[start:end, side]
        fixed = planted[side] | ~free[side]
        part = smooth_envelope(part, fixed, 1, config.drop_smoothing)
        part[fixed] = 0.0
        reach_down[side] = np.maximum(reach_down[side], part)
    if not drop.any() and not any(extra.any() for extra in reach_down):
        return
    root[:, 1] -= torch.from_numpy(drop)
    for side, leg in enumerate(LEGS):
        ankle_target, toe_target, leg_free = (goal.clone() for goal in leg_goals[side])
        off_plant = follows[side] + reach_down[side]
        # Off its plants a foot comes down with the body, but no lower than the height the drop aims at (or
        # its own, where that is lower): it does not start to skim the floor.
        toe_low = torch.minimum(toe_target[:, 1], torch.full_like(toe_target[:, 1], config.floor + aim))
        lowered = torch.maximum(toe_target[:, 1] - torch.from_numpy(off_plant), toe_low)
        ankle_target[:, 1] -= toe_target[:, 1] - lowered
        toe_target[:, 1] = lowered
        moved = leg_free & torch.from_numpy((drop > 0) | (reach_down[side] > 0))
        _leg_ik(rotations, root, offsets, leg, ankle_target, toe_target, moved, config.floor, config, out=rotations)


def _lift_all_skims(rotations, root, offsets, leg_goals, contacts, config: PlantConfig):
    """One clip's rotations (frames, 22, 3, 3) with each leg posed again where its toe skates (_lift_skims);
    leg_goals: each leg's [ankle target, toe target, free] tensors (its toe targets replaced by the lifted ones);
    contacts (frames, 4) the held ones. The
    floor's band is counted from the lowest toe of the clip (as keytween.metrics.foot_slides counts it)."""
    posed = forward_kinematics(rotations, root, offsets).numpy()
    base = max(config.floor, float(posed[:, [leg[3] for leg in LEGS], 1].min()))
    for side, leg in enumerate(LEGS):
        ankle, toe = leg[2:]
        goal = list(leg_goals[side])
        for _ in range(3):  # a lift splits a stretch; what is left of it may still skate
            lifted = _lift_skims(
                posed[:, ankle],
                posed[:, toe],
                goal[1].numpy(),
                goal[2].numpy(),
                contacts[:, 2 * side + 1],
                base,
                config,
            )
            if lifted is None:
                break
            # Posed again on the lifted frames alone: the foot's turn is limited a call, and the other frames
            # would turn on towards their targets.
            changed = torch.from_numpy((lifted != goal[1].numpy()).any(-1))
            goal[1] = torch.from_numpy(lifted)
            rotations = _leg_ik(
                rotations, root, offsets, leg, goal[0], goal[1], goal[2] & changed, config.floor, config
            )
            posed = forward_kinematics(rotations, root, offsets).numpy()
        leg_goals[side][1] = goal[1]  # the lifted toe targets are the leg's from now on (_lower_hovering)
    return rotations


def _lift_skims(ankle, toe, target, free, planted, base: float, config: PlantConfig):
    """The toe's targets (frames, 3) with its skating frames lifted off the floor (PlantConfig.skim_*), or None
    where it skates nowhere: ankle and toe (frames, 3) the posed foot, free (frames,) the frames its leg may
    move, planted (frames,) where the toe is held at a plant, base (m) the height the band is counted from. A
    lifted target lies where the posed foot points, pitched up about its ankle: the lift turns the foot up, not
    round."""
    frames = len(toe)
    low = toe[:, 1] < base + config.skim_band
    way = np.linalg.norm(np.diff(toe[:, [0, 2]], axis=0), axis=-1)
    moving = np.zeros(frames, bool)
    moving[1:] |= way > config.skim_step
    moving[:-1] |= way > config.skim_step
    chosen = np.zeros(frames, bool)
    for start, end in _segments(low[1:] & low[:-1]):  # steps start..end-1: frames start..end
        if way[start:end].sum() > config.skim_slide:
            chosen[start : end + 1] |= moving[start : end + 1]
    chosen &= free & ~planted
    if not chosen.any():
        return None
    fade = config.skim_fade
    lift = np.zeros(frames)
    for t in np.flatnonzero(chosen):
        for u in range(max(0, t - fade), min(frames, t + fade + 1)):
            lift[u] = max(lift[u], config.skim_lift * _fade(abs(u - t), fade))
    lift *= free & ~planted
    foot = toe - ankle
    length = np.linalg.norm(foot, axis=-1)
    rise = np.clip(base + lift - ankle[:, 1], -length, length)
    pitched = ankle + _normalise(foot * np.array([1.0, 0.0, 1.0])) * np.sqrt(length**2 - rise**2)[:, None]
    pitched[:, 1] = ankle[:, 1] + rise
    raise_ = (lift > 0) & (toe[:, 1] < base + lift - 1e-4)
    if not raise_.any():
        return None
    return np.where(raise_[:, None], pitched, target)


def _found_contacts(found, joints, targets, pinned, probability, fps: float, skeleton: Skeleton, config: PlantConfig):
    """The contacts (frames, 4) of one clip: detect_contacts on its joints with the carried feet lowered
    (found (frames, 22, 3)), a foot keyed on the floor in contact at its key (and its other joint, where the
    keyed pose puts that on the floor too), landings just before or after such a key made one stance with
    it, stances the body travels too far over split into steps (with config.swing), and toe contacts
    shortened where the foot has glided on past its toe (contacts.toe_pivots). joints (frames, 22, 3): the
    posed joints."""
    lengths = skeleton.bone_lengths()
    contacts = detect_contacts(found, fps, skeleton, probability, config)
    # A foot keyed on the floor stands there at its keyframe, however the network moved it around.
    feet = list(FOOT_JOINTS)
    keyed = pinned[:, feet].numpy()
    keys = targets[:, feet].numpy()
    heights = contact_heights(skeleton, config)
    low = keys[..., 1] - config.floor < heights
    contacts |= keyed & low
    # The foot's other joint stands with it where the keyed pose puts it on the floor too (a toe
    # keyed alone: its heel down), so both are held at the keyed pose, not the heel elsewhere.
    posed_low = joints[:, feet, 1] - config.floor < heights
    for side in range(2):
        pair = slice(2 * side, 2 * side + 2)
        contacts[:, pair] |= (keyed & low)[:, pair].any(-1, keepdims=True) & posed_low[:, pair]
    contacts = keyed_landings(contacts, joints[:, feet], keys, keyed & low, fps, config.detection)
    if config.swing:  # the swings make steps of the gaps; without them a gap would be a jump
        contacts = split_glides(contacts, joints, keyed, config.detection.max_stance_travel)
    for side, (_, _, ankle, toe) in enumerate(LEGS):
        foot = contacts[:, 2 * side : 2 * side + 2]
        foot_keyed = keyed[:, 2 * side : 2 * side + 2].any(-1)
        foot[:] = toe_pivots(
            foot, joints[:, ankle], joints[:, toe], float(lengths[toe]), foot_keyed, config.detection.toe_slack
        )
    return contacts


def _foot_goals(joints, foot, targets, pinned, leg, skeleton: Skeleton, fps: float, config: PlantConfig, keep=None):
    """Where one leg's ankle and toe go on each frame (frames, 3 each) of a clip (joints (frames, 22, 3)),
    with the frames its leg may move (free (frames,)): held at its plants (foot (frames, 2), its ankle's
    and toe's contacts; a view, so plants a swing takes frames from are cleared in the caller's array),
    stepping between them, and pivoting on a held toe; keep (frames,): frames whose plants may not be given to
    a swing (None: any). Returns (free, ankle target, toe target)."""
    _, knee, ankle, toe = leg
    lengths = skeleton.bone_lengths()
    blend = max(1, round(config.blend * fps))
    free = ~pinned[:, [knee, ankle, toe]].any(-1).numpy()
    # The ankle joint stays half its rest height (over the toes) above the floor, the toes on it.
    rest = ankle_over_toe(skeleton)
    floors = {ankle: config.floor + 0.5 * rest, toe: config.floor}

    # A contact holding a keyframe of either joint of the foot holds both at the keyed frame's pose.
    foot_keyed = pinned[:, [ankle, toe]].any(-1).numpy()
    keyed_pose = {joint: np.where(pinned[:, joint].numpy()[:, None], targets[:, joint].numpy(), joints[:, joint])
                  for joint in (ankle, toe)}  # fmt: skip

    def held():
        lift = (
            _hover(joints[:, ankle, 1], joints[:, toe, 1], foot.any(-1), config.floor, rest, config.hover)
            if config.ground
            else np.zeros(len(joints))
        )
        return [
            _plant_targets(
                joints[:, joint],
                foot[:, k],
                free,
                blend,
                floors[joint],
                keyed_pose[joint],
                foot_keyed,
                config.landing_speed / fps,
                lift,
                config.plant_slack,
            )
            for k, joint in enumerate((ankle, toe))
        ]

    ankle_target, toe_target = held()
    # Between two plants the foot steps: smooth timing along its own path, clear of the floor; a step too
    # long for the frames between its plants takes some of theirs.
    if config.swing:
        steps = config.stepping
        fixed = ~free if keep is None else ~free | keep
        release = widen_swings(foot.any(-1), ankle_target, toe_target, fixed, fps, steps)
        if release.any():
            foot[release] = False
            ankle_target, toe_target = held()
        planted = foot.any(-1)
        ceiling = fold_ceiling(joints[:, leg[0], 1], float(lengths[knee] + lengths[ankle]), steps)
        ankle_target, toe_target = swing_targets(
            ankle_target, toe_target, planted, free, fps, config.floor, ceiling, steps
        )
        ankle_target, toe_target = clear_floor(ankle_target, toe_target, planted, free, fps, config.floor, steps)
    # A planted toe with a lifting heel: the foot pivots on the toe, turned as the network turned it.
    around_toe = _pivot(toe_target, joints[:, ankle] - joints[:, toe], lengths[toe], floors[ankle])
    toe_held = _plant_weight(foot[:, 1], blend) * (1 - _plant_weight(foot[:, 0], blend))
    ankle_target = ankle_target + (toe_held * free)[:, None] * (around_toe - ankle_target)
    ankle_target, toe_target = _ease_to_keys(ankle_target, toe_target, targets, pinned, leg, free, config.falloff * fps)
    return free, ankle_target, toe_target


def _ease_to_keys(ankle_target, toe_target, targets, pinned, leg, free, window: float):
    """The foot's targets (frames, 3 each) moved towards each key of its ankle or toe over `window` frames
    around it (a raised cosine, 1 at the key): by what separates the key from where the plants and steps
    would have put the joint at its frame (the mean of the targets of its nearest free frames), so the
    keyed foot is reached over the frames around its key, not in one frame. A foot keyed at its toe alone
    moves its ankle with it, and the other way round."""
    _, _, ankle, toe = leg
    frames = len(free)
    keyed = {joint: pinned[:, joint].numpy() for joint in (ankle, toe)}
    free_frames = np.flatnonzero(free)
    if not free_frames.size or not (keyed[ankle].any() or keyed[toe].any()):
        return ankle_target, toe_target
    span = max(window, 1.0)
    # Keys near each other share the frames between: their shifts are averaged where their weights add
    # up to more than 1.
    shifted = {ankle: np.zeros((frames, 3)), toe: np.zeros((frames, 3))}
    total = np.zeros(frames)
    for frame in np.flatnonzero(keyed[ankle] | keyed[toe]):
        before, after = free_frames[free_frames < frame], free_frames[free_frames > frame]
        nearest = [part for part in (before[-1:], after[:1]) if part.size and abs(int(part[0]) - frame) <= span]
        if not nearest:
            continue
        near = np.concatenate(nearest)
        distance = np.abs(np.arange(frames) - frame)
        weight = np.where(distance < span, 0.5 * (1 + np.cos(np.pi * distance / span)), 0.0) * free
        shifts = {
            joint: targets[frame, joint].numpy() - own[near].mean(axis=0)
            for joint, own in ((ankle, ankle_target), (toe, toe_target))
            if keyed[joint][frame]
        }
        for joint in (ankle, toe):
            shifted[joint] += weight[:, None] * shifts.get(joint, next(iter(shifts.values())))
        total += weight
    scale = 1 / np.maximum(total, 1.0)[:, None]
    return ankle_target + shifted[ankle] * scale, toe_target + shifted[toe] * scale


def _pace(pelvis: np.ndarray, fps: float) -> np.ndarray:
    """The pelvis's horizontal speed (frames,) of a path (frames, 3), averaged over a second around each
    frame."""
    speed = horizontal_speed(pelvis, fps)
    half = max(1, round(0.5 * fps))
    padded = np.pad(speed, half, mode="edge")
    return np.convolve(padded, np.ones(2 * half + 1) / (2 * half + 1), mode="valid")


def _near_keys(keyed: np.ndarray, window: float) -> np.ndarray:
    """(frames, 4): 1 on a keyed frame of each foot's joints (keyed (frames, 4), FOOT_JOINTS order; both
    joints of a foot count for both), falling linearly to 0 `window` frames from the nearest one."""
    near = np.zeros(keyed.shape)
    for side in range(2):
        distance = _key_distance(keyed[:, 2 * side : 2 * side + 2].any(-1))
        near[:, 2 * side : 2 * side + 2] = np.clip(1 - distance / max(window, 1.0), 0, 1)[:, None]
    return near


def _pelvis_drop(
    joints: np.ndarray,
    ankle_targets: list[np.ndarray],
    lengths: np.ndarray,
    keyed: np.ndarray,
    fps: float,
    config: PlantConfig = PlantConfig(),
) -> np.ndarray:
    """How far (frames,) to lower the pelvis of a clip (frames, 22, 3) so that each leg reaches its ankle
    target: the largest need of the two legs, spread over the frames around (a moving maximum, then
    Whittaker smoothing), at most config.max_drop; 0 at keyframe frames (keyed (frames,)), which stay exact, and
    rising from there with a smoothstep over config.drop_ramp seconds, so the pelvis never drops in one frame
    next to a key (where a plant cannot be held in full, the foot gives a little). A walking body is
    lowered only for a foot under it (within config.under_body of the hip, horizontally): see PlantConfig.under_body."""
    need = np.zeros(len(joints))
    max_drop = config.max_drop
    running = _pace(joints[:, 0], fps) > config.detection.walking_pace
    for (hip, knee, ankle, _), target in zip(LEGS, ankle_targets, strict=True):
        reach = (1 - config.soft_reach) * (lengths[knee] + lengths[ankle])
        offset = target - joints[:, hip]
        across = np.linalg.norm(offset[:, [0, 2]], axis=-1)
        fits = across < reach
        height = np.sqrt(np.clip(reach**2 - across**2, 0, None))
        counts = running | (across < config.under_body)
        need = np.maximum(need, np.where(fits & counts, np.clip(-offset[:, 1] - height, 0, None), 0.0))
    if not need.any():
        return need
    smooth = np.minimum(smooth_envelope(need, keyed, 2, config.drop_smoothing), max_drop)
    if keyed.any():
        weights = np.where(keyed, 1e9, 1.0)[:, None]
        capped = np.minimum(smooth, _key_ramp(keyed, fps, config, max_drop))
        smooth = np.clip(whittaker(capped[:, None], weights, config.drop_smoothing)[:, 0], 0.0, max_drop)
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


def _pivot(toe: np.ndarray, foot: np.ndarray, length: float, lowest: float) -> np.ndarray:
    """Ankle positions (frames, 3) of a foot standing on its toe at `toe` (frames, 3), pointing along the
    network's own foot `foot` (frames, 3; toe to ankle) and `length` long, its ankle raised to `lowest`
    where it would be lower (the same heading, a steeper foot). The direction comes from the network's
    rigid foot rather than from the ankle's target: a foot that slides on past its held toe would swing
    that direction over the toe in a frame."""
    ankle = toe + length * _normalise(foot)
    rise = np.clip(lowest - toe[:, 1], -length, length)
    low = ankle[:, 1] < lowest
    heading = _normalise(foot * np.array([1.0, 0.0, 1.0])) * np.sqrt(length**2 - rise**2)[:, None]
    raised = toe + heading + rise[:, None] * np.array([0.0, 1.0, 0.0])
    return np.where(low[:, None], raised, ankle)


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


def _toe_aim(position, ankle: int, toe: int, toe_target, floor: float, aim_height: float):
    """(frames, 3) where the foot points: at the toe's target; where that would put a toe whose target is
    off the floor lower than its target (the target nearer the ankle than the foot is long, below it),
    towards it horizontally and up so that the toe is at its target's height."""
    length = (position[toe] - position[ankle]).norm(dim=-1)
    toward = toe_target - position[ankle]
    rise = torch.minimum(torch.maximum(toward[:, 1], -length), length)
    across = toward * torch.tensor([1.0, 0.0, 1.0], dtype=toward.dtype)
    span = across.norm(dim=-1, keepdim=True)
    aim = across / span.clamp_min(1e-9) * (length**2 - rise**2).clamp_min(0).sqrt()[:, None]
    aim[:, 1] = rise
    pointed = toward[:, 1] * length / toward.norm(dim=-1).clamp_min(1e-9)  # the toe's rise aimed at the target
    lifted = (span[:, 0] > 1e-6) & (toe_target[:, 1] > floor + aim_height) & (pointed < rise)
    return torch.where(lifted[:, None], aim, toward)


def _chain(rotations, root, offsets, joint: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The world rotation (frames, 3, 3) and position (frames, 3) of one joint of a clip (local rotations
    (frames, 22, 3, 3), root (frames, 3)): forward kinematics down its chain from the root alone, the same
    products as forward_kinematics makes (not every joint's, 158 MB at the 100,000-frame limit)."""
    path = [joint]
    while PARENTS[path[-1]] >= 0:
        path.append(PARENTS[path[-1]])
    path.reverse()
    world, position = rotations[:, 0], root
    for child in path[1:]:
        position = position + (world @ offsets[child, :, None])[..., 0]
        world = world @ rotations[:, child]
    return world, position


def _leg_ik(
    rotations, root, offsets, leg, ankle_target, toe_target, free, floor: float, config=PlantConfig(), out=None
):
    """One clip's local rotations (frames, 22, 3, 3) with one leg posed to reach the ankle and toe targets,
    at the frames where `free` (frames,) is True; a toe still below the floor is then lifted onto it by
    turning the foot about the ankle. out: where to write them (rotations itself, changed in place); None: a
    copy."""
    hip, knee, ankle, toe = leg
    parent_world = _chain(rotations, root, offsets, PARENTS[hip])[0]
    hip_position = _chain(rotations, root, offsets, hip)[1]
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
        config.soft_reach,
    )
    # With ground (generation), a knee the bend in the leg's own plane would put under the floor (a folded leg
    # whose plant lies far from the network's foot: a body sitting down) bends towards where the knee was.
    thigh = position[knee] - position[hip]
    low = (position[hip] + (at_hip @ thigh[..., None])[..., 0])[:, 1] < floor + config.knee_clearance
    if config.ground and low.any():
        pole_hip, pole_knee = _pole_two_bone(
            position[hip], position[knee], position[ankle], ankle_target, float(lengths[knee]),
            float(lengths[ankle]), config.soft_reach,
        )  # fmt: skip
        at_hip = torch.where(low[:, None, None], pole_hip, at_hip)
        at_knee = torch.where(low[:, None, None], pole_knee, at_knee)
    local[hip] = parent_world.transpose(-1, -2) @ at_hip @ world[hip]
    local[knee] = world[hip].transpose(-1, -2) @ at_knee @ world[hip] @ local[knee]
    # The foot: turned at the ankle so the toe points at its target, at its target's height (the ankle's and
    # the toe's targets lie nearer or farther than the foot's length where their plants and swings differ:
    # aimed at the target itself, a lifted toe pointed down into the floor, a swing skimming it).
    world, position = _leg_chain(parent_world, hip_position, local, offsets, leg)
    turn = rotmat_to_rotvec(
        rotation_between(
            position[toe] - position[ankle], _toe_aim(position, ankle, toe, toe_target, floor, config.aim_height)
        )
    )
    size = turn.norm(dim=-1, keepdim=True)
    most = math.radians(config.max_foot_turn)
    turn = rotvec_to_rotmat(turn * (most / size.clamp_min(most)))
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
    out = rotations.clone() if out is None else out
    for joint in (hip, knee, ankle):
        out[:, joint] = torch.where(free[:, None, None], local[joint], rotations[:, joint])
    return out
