"""The skeleton solve: any motion's joints → a clean skeletal animation on one Skeleton that meets its keyframes.

The network (or another tool) gives world joints whose bones stretch, that pop to reach an imputed
keyframe for one frame, jitter and glide on the floor. solve() turns them into per-frame local
rotations plus a root path on a fixed Skeleton, in five steps:

1. Smooth: the root path loses its implausible jumps (despike_path), then a Whittaker smoother
   (penalised third differences, `smoothing`) and an optional bound on third differences (`max_jerk`,
   which leaves plausible motion exactly as it is) act on it and on the joints relative to it; the
   pinned entries of isolated keyframes get no weight, so the one-frame jump imputation leaves is not
   followed.
2. Fit: the smoothed joints' bone directions on the skeleton (skeleton.inverse_kinematics), where a
   bone the network collapsed to a fraction of its length takes its direction from the frames around
   (smoothing.steady_directions: a fixed-length forearm would swing with it in one frame); root
   keyframes are met by correcting the root path between them in proportion to its speed (the
   paper's velocity-ratio rule, corrections.correct_path); in generated motions (config.route_gap), the
   pelvis then follows a smooth curve through root keyframes that are close together (solve.route).
3. Reach: each keyed frame is posed alone by damped Gauss-Newton over the root translation and every
   joint's rotation (reach_pose; its keyframe joints met to float precision; raising the root costs
   more than moving it across, so a high hand key is met with the arm and the back); the root path is led to
   where those poses stand (velocity-ratio rule, smoothed), so a far hand key is reached by going there;
   each pose's change of every rotation and of the root is spread over `falloff` seconds around its
   key with a raised cosine (refinement.falloff_weights: 1 at the key, 0 at the others), so the whole
   body bends towards a key over the frames around it, never one joint at one frame.
4. Plant: foot contacts (the model's contact channels where given, else foot speed; and foot height, at
   a walk and away from foot keys the lower of the posed and the input's own, so feet the network stood
   on the floor count as on it where the skeleton's shorter legs leave them a few centimetres up;
   a foot that slows to a stop near the floor, and a foot keyed on the floor, in any case; in generated
   motions, config.slides, a toe skating along the floor with the body while the body passes over it;
   solve.contacts) hold each ankle and toe at one place per contact (in generated motions, config.ground,
   on the floor where the foot hovers over it throughout), the correction fading out before and after;
   a toe contact ends where the foot has glided on past it, and in generated motions a
   contact that lasts while the body travels more than a stance does is split into steps; between two
   plants the foot steps (solve.swing, in generated motions: config.swing; its own path re-timed with a
   minimum-jerk progress over at least the time its length needs, lifted clear of the floor; a moving
   foot still skimming the floor is raised clear of it); where a plant under the body (or any, under a
   running body) is beyond its leg's reach the pelvis is lowered, smoothly (config.pelvis_drop);
   analytic two-bone IK of each leg (soft near full extension, so a knee never locks in one frame)
   meets those targets and keeps the feet above the floor. A leg with a keyframed knee, ankle or toe is
   left as it is at that frame.
5. Check: a keyframe joint no body with these bones can meet (with the other keyframes) is met as
   closely as it allows, the others exactly, and reported (KeyframeMiss). Facing keyframes (a heading by
   the hips-and-shoulders rule) are met the same way, in step 3: the body turns towards them over the
   falloff window and meets them at their frame; one that contradicts its own frame's pinned joints is
   reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

from keytween.corrections import correct_path
from keytween.errors import InputError
from keytween.geometry import body_headings, heading_change
from keytween.motion import Keyframes
from keytween.skeleton import JOINT_NAMES, NUM_JOINTS, Skeleton, forward_kinematics, inverse_kinematics
from keytween.solve.config import SolveConfig
from keytween.solve.contacts import FOOT_JOINTS, detect_contacts
from keytween.solve.plant import plant_feet
from keytween.solve.plausible import KeyPlan, plausible_keys
from keytween.solve.reach import reach_keyframes, reach_pose
from keytween.solve.route import follow_route
from keytween.solve.smoothing import smooth_joints, smooth_through, steady_directions

__all__ = ["FACING", "FOOT_JOINTS", "KeyframeMiss", "SolveConfig", "SolveResult", "choose_skeleton",
           "detect_contacts", "facing_error", "reach_pose", "solve"]  # fmt: skip


# The joint name of a missed facing keyframe (its distance is an angle).
FACING = "facing"


@dataclass(frozen=True)
class KeyframeMiss:
    """A keyframe joint the skeleton cannot meet: where, and by how much (metres; radians for FACING)."""

    frame: int
    joint: str
    distance: float
    reason: str = ""  # why the solve moved this key (keytween.solve.plausible); "": the bones cannot meet it

    def describe(self) -> str:
        """One line for the CLI and reports."""
        if self.joint == FACING:
            return (
                f"keyframe at frame {self.frame}: the facing cannot be met with this skeleton and the "
                f"keyframe's joints; missed by {math.degrees(self.distance):.1f} degrees"
            )
        if self.reason:
            missed = f"missed by {100 * self.distance:.1f} cm because {self.reason}"
            return f"keyframe at frame {self.frame}: {self.joint} {missed}"
        return (
            f"keyframe at frame {self.frame}: {self.joint} cannot be reached with this skeleton "
            f"(and the other keyframes); missed by {100 * self.distance:.1f} cm"
        )


@dataclass
class SolveResult:
    """Skeletal animation of a batch: local rotations (batch, frames, 22, 3, 3), root path (batch, frames, 3),
    the joints FK gives (batch, frames, 22, 3), foot contacts (batch, frames, 4) and, per sample, the
    keyframe joints that could not be met (a list of one list for a single clip)."""

    rotations: np.ndarray
    root: np.ndarray
    joints: np.ndarray
    contacts: np.ndarray
    misses: list[list[KeyframeMiss]] = field(default_factory=list)


def solve(
    joints: np.ndarray | torch.Tensor,
    fps: float,
    skeleton: Skeleton | None = None,
    keyframes: Keyframes | None = None,
    contact_probabilities: np.ndarray | torch.Tensor | None = None,
    config: SolveConfig | None = None,
    contacts: np.ndarray | None = None,
    jump: bool = False,
) -> SolveResult:
    """The skeletal animation on `skeleton` (default: keytween's) closest to joints (frames, 22, 3) or
    (batch, frames, 22, 3) in world space, meeting every keyframe joint exactly where the skeleton can.

    contact_probabilities (batch, frames, 4) or (frames, 4): the model's foot-contact channels (left ankle,
    left toe, right ankle, right toe), refined by foot height and speed; None: contacts from foot height
    and speed alone. contacts (same shapes, bool): the contacts to hold, as they are (a motion's own,
    as keytween's NPZ stores them), instead of detecting any. Implausible keys (keytween.plausibility)
    are met where a grounded body at human speed meets them (config.plausible_keys,
    keytween.solve.plausible; jump: the prompt asks for one, keys above a standing body's reach are kept)
    and reported as missed, with the reason."""
    config = config or SolveConfig()
    skeleton = skeleton or Skeleton.default()
    data = torch.as_tensor(np.asarray(joints), dtype=torch.float64)
    single = data.ndim == 3
    if single:
        data = data[None]
    if data.ndim != 4 or data.shape[2:] != (NUM_JOINTS, 3) or data.shape[1] < 1:
        raise InputError(f"joints must have shape (frames, 22, 3) or (batch, frames, 22, 3), got {tuple(data.shape)}")
    if not torch.isfinite(data).all():
        raise InputError("joints contain NaN or infinite values")
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"fps must be a positive number, got {fps!r}")
    batch, frames = data.shape[:2]
    keyframes = keyframes if keyframes is not None else Keyframes.empty()
    keyframes.check_length(frames)
    contact_probabilities = _per_sample(contact_probabilities, batch, frames, np.float64)
    contacts = _per_sample(contacts, batch, frames, bool)
    plan = plausible_keys(keyframes, skeleton, fps, jump) if config.plausible_keys else KeyPlan(keyframes)
    targets, pinned, facing, facing_keyed = _dense_targets(plan.keyframes, frames)
    offsets = skeleton.tensor()

    smoothed = steady_directions(smooth_joints(data, pinned, fps, config), offsets, config.smoothing)
    rotations, root = inverse_kinematics(smoothed, offsets)
    root_keys = torch.nonzero(pinned[:, 0]).flatten().tolist()
    if root_keys:
        root, _ = correct_path(root, root_keys, targets[root_keys, 0])
        root = follow_route(root, root_keys, targets[root_keys, 0], fps, config.route_gap)
        root = smooth_through(root, root_keys, targets[root_keys, 0], config.smoothing)
    rotations, root = reach_keyframes(rotations, root, offsets, targets, pinned, fps, config, facing, facing_keyed)
    # The legs are solved in any case: with contacts off they only keep the feet above the floor.
    rotations, root, contacts = plant_feet(
        rotations,
        root,
        offsets,
        targets,
        pinned,
        contact_probabilities,
        contacts,
        fps,
        config,
        heights=smoothed[:, :, list(FOOT_JOINTS), 1].numpy(),
    )
    final = forward_kinematics(rotations, root, offsets)
    keyed = targets if not plan.moves else _dense_targets(keyframes, frames)[0]
    misses = [_misses(final[b], keyed, pinned, facing, facing_keyed, plan) for b in range(batch)]
    result = SolveResult(rotations.numpy(), root.numpy(), final.numpy(), contacts.numpy(), misses)
    if single:
        result = SolveResult(result.rotations[0], result.root[0], result.joints[0], result.contacts[0], misses)
    return result


def _per_sample(array, batch: int, frames: int, dtype) -> np.ndarray | None:
    """Per-frame foot values (frames, 4) or (batch, frames, 4) as (batch, frames, 4)."""
    if array is None:
        return None
    array = np.asarray(array, dtype)
    if array.ndim == 2:
        array = array[None]
    if array.shape[0] != batch or array.shape[1] < frames or array.shape[2:] != (4,):
        raise InputError(f"foot contacts must have shape ({batch}, {frames}, 4), got {array.shape}")
    return array[:, :frames]


def _dense_targets(keyframes: Keyframes, frames: int) -> tuple[torch.Tensor, ...]:
    """Targets (frames, 22, 3), the pinned mask (frames, 22), facing headings (frames,) and their mask."""
    positions, mask, facing, facing_mask = keyframes.dense(frames)
    return (
        torch.as_tensor(positions, dtype=torch.float64),
        torch.as_tensor(mask),
        torch.as_tensor(facing, dtype=torch.float64),
        torch.as_tensor(facing_mask),
    )


# A facing keyframe counts as met within this angle (radians; 0.006 degrees).
FACING_TOLERANCE = 1e-4


def _misses(
    joints: torch.Tensor,
    targets: torch.Tensor,
    pinned: torch.Tensor,
    facing: torch.Tensor,
    facing_keyed: torch.Tensor,
    plan: KeyPlan,
) -> list[KeyframeMiss]:
    distance = (joints - targets).norm(dim=-1)
    bad = pinned & (distance > 1e-4)
    misses = []
    for f, j in torch.nonzero(bad).tolist():
        move = plan.move_at(int(j), int(f))
        misses.append(KeyframeMiss(int(f), JOINT_NAMES[int(j)], float(distance[f, j]), move.reason() if move else ""))
    turn = facing_error(joints, facing)
    for f in torch.nonzero(facing_keyed & (turn > FACING_TOLERANCE)).flatten().tolist():
        misses.append(KeyframeMiss(int(f), FACING, float(turn[f])))
    return sorted(misses, key=lambda miss: miss.frame)


def facing_error(joints: torch.Tensor, facing: torch.Tensor) -> torch.Tensor:
    """The angle (radians, (frames,)) between the heading of poses (frames, 22, 3) and headings (frames,)."""
    return heading_change(facing, body_headings(joints)).abs()


def choose_skeleton(keyframes: Keyframes | None, given: Skeleton | None = None) -> Skeleton:
    """The skeleton a solve poses: the one given; else the one measured from the full-pose keyframes
    (Skeleton.from_joints over all of them); else keytween's default."""
    if given is not None:
        return given
    if keyframes is not None and len(keyframes):
        full = keyframes.joint_mask.all(axis=1)
        if full.any():
            return Skeleton.from_joints(keyframes.positions[full])
    return Skeleton.default()
