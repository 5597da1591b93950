"""Local edits: change what the plan says may change (pipeline.edit_plan), keep every other frame as it was.

edit_locally() makes the edited motion in six steps:

1. Nothing changes (no changed key, no new text): the source itself, with the plan's keys. Otherwise
   the edit is posed on the source's skeleton (Motion.skeletal: a source whose bones change length,
   such as one resampled in time, is met where its bones keep their lengths).
2. Re-sample (where a new text applies, and in mode "resample" for key changes too): the source is
   DDIM-inverted with per-step corrections (EditingMixin.invert) and sampled again under the same
   conditions except the changes: every frame of weight 0 is a dense full-body keyframe at the source's
   pose (imputed at every step, in inversion and sampling alike), the plan's keys are met, inversion
   hears the source's text and values, sampling the new ones. Where nothing changed, sampling retraces
   the inversion; inside the windows the network redraws the motion towards the change. Otherwise the
   source's own joints go on: on the shipped model, the network's redraw of a window around one moved
   key reaches farther than the solve's (docs/design.md).
3. Solve each window alone (keytween.solve), from a few frames before it to a few after, on the
   source's skeleton: its keys, the source's full poses at the frames of weight 0 around it (anchors),
   and the source's foot contacts held as they are (where a new text applies: the re-sampled motion's
   own, from the network's contact channels).
4. Blend: each frame's local rotations and root move from the source's towards the solved ones by the
   plan's weight (rotation vectors of the change scaled, so 0 is the source's own rotation and 1 the
   solve's); frames of weight 0 are not touched.
5. Meet the keys again: every key frame inside a window is posed by reach_pose, and the change spread
   over the frames around it with a raised cosine that is 0 at the window's edge and at the other keys
   (corrections.falloff_weights), so keys where the blend was partial are met exactly too.
6. Keep standing feet down: inside key windows (not where a new text applies: it redraws the steps),
   where the source's toe was on the floor, each foot is brought back by its leg's IK to no higher
   than the source's (faded out around keys of that leg), so reaching for a key does not lift a
   standing foot (on the benchmark this took the worst change of the share of frames with both feet
   off the floor from +3.3 to +0.8 points). Where a leg is too nearly straight to bring its foot down
   (the pelvis moved away from it), the pelvis is lowered by what the foot still stands too high,
   smoothly and not at key frames (on the benchmark's pelvis move: from +2.5 points to +0.0).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
import roma
import torch

from keytween.corrections import falloff_weights
from keytween.errors import InputError
from keytween.features import CONTACT, features_to_joints
from keytween.geometry import facing_headings, heading_vectors
from keytween.metrics import ON_FLOOR_HEIGHT
from keytween.motion import Keyframes, Motion
from keytween.pipeline.edit_plan import EditPlan
from keytween.pipeline.results import GenerationInfo, GenerationResult, Progress
from keytween.refinement import Constraints, Placement
from keytween.sampling import SamplingConfig
from keytween.skeleton import JOINT_NAMES, Skeleton, forward_kinematics
from keytween.solve import FACING, KeyframeMiss, SolveConfig, facing_error, solve
from keytween.solve.contacts import LEGS
from keytween.solve.plant import _leg_ik
from keytween.solve.reach import reach_pose

# Frames of the source solved with each window on either side of it, as full-pose anchors.
ANCHOR_FRAMES = 3
# A key counts as met within this distance (m), as the skeleton solve counts it.
MET_TOLERANCE = 1e-4
FACING_TOLERANCE = 1e-4


def edit_locally(
    generator,
    motion: Motion,
    plan: EditPlan,
    text: str,
    sampling: SamplingConfig,
    fixed_point_iters: int,
    progress: Progress | None,
    correction: bool,
    resample: bool,
    skeleton_solve: SolveConfig | None,
) -> GenerationResult:
    """The source changed where `plan` allows and kept elsewhere (the module's docstring); resample False:
    no network (the skeleton solve alone). generator: the MotionGenerator whose network, inversion and sampling loop
    run; skeleton_solve None blends the network's decoded joints into the source's own joints (resample must
    then be True: nothing else makes the change) instead of solving."""
    started = time.perf_counter()
    # The network's joints alone (no solve) need no skeleton: the source's own joints are blended with them.
    source = motion.skeletal() if skeleton_solve is not None else motion
    keys = plan.keyframes
    info = GenerationInfo(0.0, sampling, 0, Placement(), None, skeleton_solve, 0.0, ((),), plan)
    if plan.unchanged:  # the motion as it came, joints and all (a non-skeletal one too)
        unchanged = Motion(
            motion.joints, motion.fps, text or None, keys if len(keys) else None, motion.skeleton,
            motion.rotations, motion.contacts,
        )  # fmt: skip
        return GenerationResult((unchanged,), replace(info, seconds=time.perf_counter() - started, solve=None))
    weight = plan.weight
    joints = np.asarray(source.joints, np.float64)
    probabilities = None
    if resample:
        joints, probabilities = _resample(
            generator, source, plan, text, sampling, fixed_point_iters, progress, correction
        )
    if skeleton_solve is None:
        if not resample:
            raise ValueError("a local edit without the skeleton solve re-samples its windows (resample=True)")
        blended = joints * weight[:, None, None] + np.asarray(source.joints, np.float64) * (1 - weight[:, None, None])
        blended[weight == 0] = source.joints[weight == 0]
        edited = Motion(blended, source.fps, text or None, keys if len(keys) else None)
        return GenerationResult((edited,), replace(info, seconds=time.perf_counter() - started))
    solve_started = time.perf_counter()
    rotations = torch.as_tensor(source.rotations, dtype=torch.float64).clone()
    root = torch.as_tensor(source.joints[:, 0], dtype=torch.float64).clone()
    offsets = source.skeleton.tensor()
    contacts = None if source.contacts is None else source.contacts.copy()
    texted = np.zeros(len(weight), bool)  # where a new text applies: the source's contacts and feet need not hold
    if plan.text_range is not None:
        texted[plan.text_range[0] : plan.text_range[1]] = True
    for start, end in _segments(plan):
        solved = _solve_segment(source, joints, probabilities, keys, weight, start, end, skeleton_solve, texted)
        part = torch.as_tensor(weight[start:end], dtype=torch.float64)
        changing = torch.nonzero(part > 0).flatten() + start
        share = torch.as_tensor(weight[changing.numpy()], dtype=torch.float64)
        local = changing - start
        turn = roma.rotmat_to_rotvec(rotations[changing].transpose(-1, -2) @ torch.as_tensor(solved.rotations)[local])
        rotations[changing] = rotations[changing] @ roma.rotvec_to_rotmat(share[:, None, None] * turn)
        root[changing] += share[:, None] * (torch.as_tensor(solved.root)[local] - root[changing])
        if contacts is not None:
            contacts[changing.numpy()] = solved.contacts[local.numpy()]
    rotations, root = _meet_keys(rotations, root, offsets, keys, weight, skeleton_solve, source.fps)
    kept_feet = np.where(texted, 0.0, weight)
    rotations, root = _keep_feet_down(rotations, root, offsets, source, keys, kept_feet, skeleton_solve, source.fps)
    kept = keys if len(keys) else None
    rotations, root = rotations.numpy(), root.numpy()
    edited = Motion.from_pose(rotations, root, source.skeleton, source.fps, text or None, kept, contacts)
    misses = _misses(edited.joints, keys)
    solve_seconds = time.perf_counter() - solve_started
    info = replace(info, seconds=time.perf_counter() - started, solve_seconds=solve_seconds, misses=(misses,))
    return GenerationResult((edited,), info)


def _resample(generator, source: Motion, plan: EditPlan, text: str, sampling, fixed_point_iters, progress, correction):
    """World joints (frames, 22, 3) and contact channels (frames, 4) of the network's re-sampling: the frames
    of weight 0 pinned to the source, the plan's keys met; inverted under the source's values and text."""
    length = source.num_frames
    still = np.flatnonzero(plan.weight == 0)
    anchors = Keyframes.from_joints(source.joints, still) if len(still) else Keyframes.empty()
    network_keys = _merge(plan.keyframes, anchors)
    inverted_keys = _source_values(source, network_keys)
    placement = Placement.for_keyframes(Keyframes.from_joints(source.joints, [0], with_facing=True))
    constraints = Constraints(network_keys, length, placement, generator.device)
    inverted = Constraints(inverted_keys, length, placement, generator.device)
    padded = generator._source_features(source, placement)
    source_text = source.text or ""
    latent, corrections = generator.invert(
        padded, [source_text], inverted, length, sampling.steps, fixed_point_iters, sampling.guidance(),
        correction, sampling.timestep_spacing,
    )  # fmt: skip
    features, _ = generator._sample(
        [text], constraints, length, latent, sampling, generator.normalizer.denormalize(padded), progress,
        corrections=corrections,
    )  # fmt: skip
    features = features[0, :length]
    joints = placement.to_world(features_to_joints(features.double(), "absolute").cpu().numpy())
    return joints, features[:, CONTACT].double().cpu().numpy()


def _merge(keys: Keyframes, anchors: Keyframes) -> Keyframes:
    """keys with the full-pose anchors added (an anchor replaces a key at its frame: both are the source's)."""
    if not len(anchors):
        return keys
    taken = np.isin(keys.frames, anchors.frames)
    frames = np.concatenate([keys.frames[~taken], anchors.frames])
    return Keyframes(
        frames,
        np.concatenate([keys.positions[~taken], anchors.positions]),
        np.concatenate([keys.joint_mask[~taken], anchors.joint_mask]),
        np.concatenate([keys.facing[~taken], anchors.facing]),
        np.concatenate([keys.facing_mask[~taken], anchors.facing_mask]),
    )


def _source_values(source: Motion, keys: Keyframes) -> Keyframes:
    """keys' entries with the source's own values (facings: its headings)."""
    headings = facing_headings(np.asarray(source.joints, np.float64))[keys.frames]
    positions = np.asarray(source.joints, np.float64)[keys.frames]
    return Keyframes(keys.frames, positions, keys.joint_mask, headings, keys.facing_mask)


def _segments(plan: EditPlan) -> list[tuple[int, int]]:
    """The [start, end) ranges solved: each window with ANCHOR_FRAMES of the source either side, joined
    where they overlap."""
    length = plan.weight.shape[0]
    segments: list[list[int]] = []
    for start, end in plan.windows:
        start, end = max(0, start - ANCHOR_FRAMES), min(length, end + ANCHOR_FRAMES)
        if segments and start <= segments[-1][1]:
            segments[-1][1] = end
        else:
            segments.append([start, end])
    return [(a, b) for a, b in segments]


def _solve_segment(
    source: Motion, joints, probabilities, keys: Keyframes, weight, start: int, end: int, config, texted
):
    """The skeleton solve of frames [start, end) of `joints` on the source's skeleton: the keys inside, the
    source's full poses at the frames of weight 0, the source's contacts held as they are (where a new
    text applies in the segment, `texted`: the contacts of the re-sampled motion instead)."""
    frames = np.arange(start, end)
    inside = (keys.frames >= start) & (keys.frames < end)
    local_keys = Keyframes(
        keys.frames[inside] - start, keys.positions[inside], keys.joint_mask[inside], keys.facing[inside],
        keys.facing_mask[inside],
    )  # fmt: skip
    still = frames[weight[start:end] == 0]
    anchors = Keyframes.from_joints(np.asarray(source.joints, np.float64)[start:end], still - start)
    segment_keys = _merge(local_keys, anchors)
    contacts = None if source.contacts is None or texted[start:end].any() else source.contacts[start:end]
    chances = None if probabilities is None or contacts is not None else probabilities[start:end]
    return solve(joints[start:end], source.fps, source.skeleton, segment_keys, chances, config, contacts=contacts)


def _meet_keys(rotations, root, offsets, keys: Keyframes, weight, config: SolveConfig, fps: float):
    """rotations (frames, 22, 3, 3) and root (frames, 3) with every key inside a window met (reach_pose) and
    each key's change spread with falloff_weights, 0 at the frames of weight 0 and at the other keys."""
    if not len(keys):
        return rotations, root
    positions, mask, facing, facing_mask = keys.dense(len(weight))
    inside = torch.as_tensor((mask.any(-1) | facing_mask) & (weight > 0))
    keyed = torch.nonzero(inside).flatten()
    if not len(keyed):
        return rotations, root
    index = keyed.numpy()
    key_rot, key_root = reach_pose(
        rotations[keyed], root[keyed], offsets, torch.as_tensor(positions[index]),
        torch.as_tensor(mask[index], dtype=torch.float64), config.reach_iterations,
        heading_vectors(torch.as_tensor(facing[index])), torch.as_tensor(facing_mask[index], dtype=torch.float64),
    )  # fmt: skip
    fixed = inside | torch.as_tensor(weight == 0)
    radius = max(1.0, config.falloff * fps)
    spread = falloff_weights(fixed, radius)[:, keyed]  # (frames, k)
    spread[torch.as_tensor(weight == 0)] = 0.0
    change = roma.rotmat_to_rotvec(rotations[keyed].transpose(-1, -2) @ key_rot)  # (k, 22, 3)
    moving = torch.nonzero(spread.sum(-1) > 0).flatten()
    rotations, root = rotations.clone(), root.clone()
    rotations[moving] = rotations[moving] @ roma.rotvec_to_rotmat(torch.einsum("tk,kjc->tjc", spread[moving], change))
    root[moving] = root[moving] + spread[moving] @ (key_root - root[keyed])
    rotations[keyed], root[keyed] = key_rot, key_root
    return rotations, root


def _keep_feet_down(rotations, root, offsets, source: Motion, keys: Keyframes, weight, config: SolveConfig, fps: float):
    """rotations (frames, 22, 3, 3) and root (frames, 3) with each foot inside a window lowered, by its leg's
    IK, to no higher than the source's where the source's toe was on the floor (within ON_FLOOR_HEIGHT of its
    lowest), so a change does not lift a standing foot off it; faded out around keys of that leg (they place
    it). Where a leg is too nearly straight to lower its foot so (the pelvis moved away from it), the pelvis
    is lowered by what the foot still stands too high, smoothly, and not at all at key frames or outside the
    windows; the feet kept down are then posed again where they were to be."""
    joints = forward_kinematics(rotations, root, offsets)
    own = torch.as_tensor(np.asarray(source.joints, np.float64))
    _, mask, _, _ = keys.dense(len(weight))
    radius = max(1.0, config.falloff * fps)
    index = np.arange(len(weight))
    shares = []
    for leg in LEGS:
        _, knee, ankle, toe = leg
        keyed = np.flatnonzero(mask[:, [knee, ankle, toe]].any(-1))
        near = np.zeros(len(weight))
        for frame in keyed:
            distance = np.abs(index - frame) / radius
            near = np.maximum(near, np.where(distance < 1, 0.5 * (1 + np.cos(np.pi * np.minimum(distance, 1))), 0.0))
        on_floor = own[:, toe, 1] < own[:, toe, 1].min() + ON_FLOOR_HEIGHT
        share = torch.as_tensor((1 - near) * (weight > 0)) * on_floor
        shares.append(share)
        rise = torch.stack([(joints[:, j, 1] - own[:, j, 1]).clamp_min(0) for j in (ankle, toe)], -1)  # (frames, 2)
        free = (share > 0) & (rise.max(-1).values > 0)
        if not free.any():
            continue
        ankle_target, toe_target = joints[:, ankle].clone(), joints[:, toe].clone()
        ankle_target[:, 1] -= share * rise[:, 0]
        toe_target[:, 1] -= share * rise[:, 1]
        rotations = _leg_ik(rotations, root, offsets, leg, ankle_target, toe_target, free, -math.inf)
        joints = forward_kinematics(rotations, root, offsets)
    return _lower_pelvis_to_reach(rotations, root, offsets, own, joints, shares, keys, weight)


# Frames over which the pelvis's drop for a foot out of reach fades in from a key frame or a window's edge,
# and the half-width (frames) of the smoothing of the drop.
DROP_RAMP_FRAMES = 5
DROP_SMOOTHING_FRAMES = 2
# The most (m) the pelvis is lowered so: a foot left farther than that by a larger move is left as it is.
MAX_DROP = 0.02


def _lower_pelvis_to_reach(rotations, root, offsets, own, joints, shares, keys: Keyframes, weight):
    """_keep_feet_down's last step: where a foot to be kept down (shares: per leg, (frames,)) still stands
    higher than the source's own, the root lowered by that much (dilated and smoothed over a few frames,
    faded to 0 at key frames and at frames of weight 0), and the legs of the feet kept down (and of any the
    drop would take under the floor) posed by IK to where their feet were to be before it."""
    targets, remaining = [], torch.zeros(len(weight), dtype=torch.float64)
    for (_, _, ankle, toe), share in zip(LEGS, shares, strict=True):
        goal = {}
        for joint in (ankle, toe):
            rise = (joints[:, joint, 1] - own[:, joint, 1]).clamp_min(0) * share
            goal[joint] = joints[:, joint].clone()
            goal[joint][:, 1] -= rise
            remaining = torch.maximum(remaining, torch.where(share > 0, rise, torch.zeros_like(rise)))
        targets.append(goal)
    if float(remaining.max()) < MET_TOLERANCE:
        return rotations, root
    width = DROP_SMOOTHING_FRAMES
    padded = np.pad(remaining.clamp_max(MAX_DROP).numpy(), width)
    dilated = np.max([padded[i : i + len(weight)] for i in range(2 * width + 1)], axis=0)
    kernel = np.hanning(2 * width + 3)[1:-1]
    smoothed = np.convolve(np.pad(dilated, width, mode="edge"), kernel / kernel.sum(), mode="valid")
    fixed = weight == 0
    fixed[keys.frames[(keys.frames >= 0) & (keys.frames < len(weight))]] = True
    index = np.arange(len(weight))
    if fixed.any():
        distance = np.abs(index[:, None] - np.flatnonzero(fixed)[None, :]).min(-1).astype(np.float64)
    else:
        distance = np.full(len(weight), np.inf)
    fade = 0.5 * (1 - np.cos(np.pi * np.minimum(distance / DROP_RAMP_FRAMES, 1.0)))
    drop = torch.as_tensor(smoothed * fade)
    moving = drop > 0
    if not moving.any():
        return rotations, root
    root = root.clone()
    root[:, 1] -= drop
    for leg, goal, share in zip(LEGS, targets, shares, strict=True):
        _, _, ankle, toe = leg
        # A foot kept down goes back to its goal; another goes down with the pelvis unless that takes it
        # near the floor (a swing skimming it, or under it); posing a leg again is not idempotent near
        # straight (the IK's soft reach lifts the foot), so the others are left as they are.
        under = goal[toe][:, 1] - drop < own[:, toe, 1].min() + ON_FLOOR_HEIGHT
        again = moving & ((share > 0) | under)
        if again.any():
            rotations = _leg_ik(rotations, root, offsets, leg, goal[ankle], goal[toe], again, -math.inf)
    return rotations, root


def _misses(joints: np.ndarray, keys: Keyframes) -> tuple[KeyframeMiss, ...]:
    """The key joints (and facings) the edited joints (frames, 22, 3) miss."""
    misses = []
    for row, frame in enumerate(int(f) for f in keys.frames):
        for joint in np.flatnonzero(keys.joint_mask[row]):
            distance = float(np.linalg.norm(joints[frame, joint] - keys.positions[row, joint]))
            if distance > MET_TOLERANCE:
                misses.append(KeyframeMiss(frame, JOINT_NAMES[joint], distance))
        if keys.facing_mask[row]:
            turn = float(facing_error(torch.as_tensor(joints[frame : frame + 1], dtype=torch.float64),
                                      torch.tensor([keys.facing[row]], dtype=torch.float64))[0])  # fmt: skip
            if turn > FACING_TOLERANCE:
                misses.append(KeyframeMiss(frame, FACING, turn))
    return tuple(misses)


def check_local_skeleton(source: Motion, skeleton: Skeleton | None) -> None:
    """A local edit keeps the source's bones: refuse another skeleton."""
    if skeleton is None:
        return
    own = source.skeletal().skeleton
    if own.offsets.shape != skeleton.offsets.shape or not np.allclose(own.offsets, skeleton.offsets, atol=1e-6):
        raise InputError(
            "a local edit keeps the source's skeleton (its untouched frames stay as they were); "
            "use --mode inversion to pose the edit on another skeleton"
        )
