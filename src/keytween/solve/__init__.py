"""The skeleton solve: any motion's joints → a clean skeletal animation on one Skeleton that meets its keyframes.

The network (or another tool) gives world joints whose bones stretch, that pop to reach an imputed
keyframe for one frame, jitter and glide on the floor. solve() turns them into per-frame local
rotations plus a root path on a fixed Skeleton by running a list of named stages (keytween.solve.stages),
each a module with one entry function, its own typed config and a contract test
(tests/test_solve_stages.py):

1. keys (keytween.solve.plausible; only with SolveConfig.plausible_keys): implausible keys moved to where
   a grounded body at human speed meets them, the choice the same in every sample.
2. smooth (keytween.solve.smoothing): the root path de-spiked, the joints Whittaker-smoothed (the pinned
   entries of isolated keyframes weigh nothing, so imputation's one-frame jump is not followed), bones the
   network collapsed given the directions of the frames around, and the result fitted to the bones.
3. route (keytween.solve.route): the root path corrected to the root keys (velocity-ratio rule), on a
   smooth curve through close ones (generation), smoothed through them.
4. reach (keytween.solve.reach): each keyed frame posed alone (damped Gauss-Newton over the root and every
   rotation; raising the root costs more than moving it across), the body led to where those poses stand
   and each pose's change spread over `falloff` seconds around its key; facing keys the same way.
5. plant (keytween.solve.plant, with keytween.solve.contacts and keytween.solve.swing): foot contacts held
   at one place each, steps between them (generation), the pelvis lowered to a plant beyond a leg's reach,
   two-bone IK of the legs, feet above the floor; a leg keyed at a frame is left as it is there.
6. check (keytween.solve.check): the final joints and the keys they miss (KeyframeMiss), with the reason
   where the key policy moved a key.

SolveConfig (keytween.solve.config) is the flat form callers pass and reports save; its plan() is the stage
list. Generation and cleanup are two presets of that one list (keytween.solve.config.PRESETS).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

from keytween.errors import InputError
from keytween.motion import Keyframes
from keytween.skeleton import NUM_JOINTS, Skeleton
from keytween.solve.check import FACING, KeyframeMiss, facing_error
from keytween.solve.config import PRESETS, SolveConfig
from keytween.solve.contacts import FOOT_JOINTS, detect_contacts
from keytween.solve.plausible import KeyPlan
from keytween.solve.reach import reach_pose
from keytween.solve.stages import SolveState, Stage, StagePlan, dense_targets, run_plan

__all__ = ["FACING", "FOOT_JOINTS", "PRESETS", "KeyframeMiss", "SolveConfig", "SolveResult", "Stage", "StagePlan",
           "choose_skeleton", "detect_contacts", "facing_error", "reach_pose", "solve"]  # fmt: skip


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
    config: SolveConfig | StagePlan | None = None,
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
    and reported as missed, with the reason. config: the settings (SolveConfig, default: the cleanup
    preset) or a stage list of its own (keytween.solve.stages.StagePlan)."""
    plan = (config or SolveConfig()).plan() if not isinstance(config, tuple) else config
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
    targets, pinned, facing, facing_keyed = dense_targets(keyframes, frames)
    state = SolveState(
        data, fps, skeleton, skeleton.tensor(), keyframes, KeyPlan(keyframes), targets, pinned, facing, facing_keyed,
        contact_probabilities, contacts, jump,
    )  # fmt: skip
    state = run_plan(state, plan)
    rotations, root, final, misses = state.rotations, state.root, state.final, state.misses
    contacts = state.contacts if state.contacts is not None else torch.zeros(batch, frames, 4, dtype=torch.bool)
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
