"""The interpolation floor: with dense full-pose keys, a take is never further from the user's own keys than
their interpolation.

A learned in-betweener helps on motion like what it trained on and can hurt elsewhere: on Bandai-Namco's
dataset 1 (never trained on; gestures held in place, bows, kicks) the model's take between full-pose keys
2 s apart is further from the capture than interpolating the keys is, on dataset 2's test split it is
closer (docs/model-card.md). Which of the two holds for a user's keys is not known in advance, but the
keys themselves can tell: generate() holds out every other interior key (`held_out`), samples from the
rest with the same text and seeds, and measures both the model's take and the Interp baseline
(keytween.interpolation), made skeletal as the fallback would be, against the held-out poses, about the
pelvis (once every key is back, both roots are joined through the root keys much alike, so the pose is
what tells them apart). A sample whose take missed the held-out poses by more than interpolation did is
replaced by the interpolation of all its keys made skeletal (`interpolation_fallback`), unless that
fallback's feet still glide along the floor (`FLOOR_GLIDE_CM_S`). Every decision is reported
(GenerationInfo.floor; report.json's "interpolation_floor").

The fallback steps: interpolating a walk's keys slides its feet along the floor, so the skeleton solve
(`FLOOR_SOLVE`) plants each foot where the interpolation's own foot stands still and wherever the sample's
own take (the model's) stood that foot on the floor, and re-times the foot's swing between plants, a
contact held while the body travels on split into steps. The check's fallback from the kept keys takes
the check pass's contacts, the final one the sample's own.

It applies where interpolation is defined and the check has a key to hold out: every keyed frame a full
pose, at least one key between the first and the last. It costs a second sampling pass.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from keytween.interpolation import slerp_interpolation
from keytween.motion import Keyframes
from keytween.skeleton import Skeleton
from keytween.solve import SolveConfig, SolveResult, solve

# How the interpolation of the keys is made skeletal: planted feet, keys met, nothing smoothed away (it is
# smooth already), no pelvis lowered (its legs are the keys' own), and, as in generation, each foot's swing
# re-timed between plants with a toe skating on the floor planted too (an interpolated walk's feet slide).
FLOOR_SOLVE = SolveConfig(smoothing=0.0, pelvis_drop=False, swing=True, slides=True)
# cm/s: the most foot glide (keytween.metrics.foot_glide) the fallback may have. A fallback whose feet still
# slide along the floor once planted (a run's keys 2 s apart: no plant holds a foot moving at running speed)
# is no animation, however close its poses; real capture glides 0.4-7 cm/s (docs/model-card.md).
FLOOR_GLIDE_CM_S = 5.0


@dataclass(frozen=True)
class FloorCheck:
    """One sample's check: the held-out key frames, the mean distance (cm, pose about the pelvis, over their
    joints) of the model's take and of interpolation from the other keys, and the fallback's foot glide."""

    held_frames: tuple[int, ...]
    model_cm: float
    interpolation_cm: float
    interpolation_glide_cm_s: float = 0.0  # the foot glide of the fallback (all keys, feet planted)

    @property
    def chosen(self) -> str:
        """ "interpolation" when it met the held-out keys more closely than the model and its feet glide no
        more than real capture's (FLOOR_GLIDE_CM_S), else "model"."""
        closer = self.interpolation_cm < self.model_cm
        return "interpolation" if closer and self.interpolation_glide_cm_s <= FLOOR_GLIDE_CM_S else "model"

    def to_dict(self) -> dict:
        return {**asdict(self), "held_frames": list(self.held_frames), "chosen": self.chosen}

    def describe(self, sample: int) -> str:
        held = ", ".join(str(frame) for frame in self.held_frames)
        if self.chosen == "model":
            return (
                f"sample {sample}: the model's take (held-out keys at frame(s) {held} met to {self.model_cm:.1f} cm "
                f"about the pelvis; interpolation {self.interpolation_cm:.1f} cm)"
            )
        return (
            f"sample {sample}: interpolation of the keys, stepping where the take stood (it met the held-out keys at "
            f"frame(s) {held} "
            f"to {self.interpolation_cm:.1f} cm about the pelvis, the model to {self.model_cm:.1f} cm); "
            "--no-interpolation-floor keeps the model's take"
        )


def interpolation_fallback(
    keyframes: Keyframes, length: int, fps: float, skeleton: Skeleton, contacts: np.ndarray
) -> SolveResult:
    """The Interp baseline of full-pose keys made skeletal (FLOOR_SOLVE), once per sample: each foot planted
    where the interpolation's own foot stands still or where that sample's take stood it (contacts
    (batch, frames, 4) bool: left ankle, left toe, right ankle, right toe), its swings re-timed between
    plants. Every key is met as the skeleton solve meets keys."""
    joints = slerp_interpolation(keyframes, length)[None]
    own = solve(joints, fps, skeleton, keyframes, None, FLOOR_SOLVE).contacts  # (1, frames, 4)
    batch = np.repeat(joints, len(contacts), axis=0)
    return solve(batch, fps, skeleton, keyframes, None, FLOOR_SOLVE, contacts=own | np.asarray(contacts, bool))


def held_out(keyframes: Keyframes | None) -> tuple[Keyframes, np.ndarray] | None:
    """The keys the check samples from and the frames it holds out (every other key between the first and
    the last, starting with the second), or None where the check does not apply: a keyed frame that is not
    a full pose, or no key between the first and the last."""
    if keyframes is None or len(keyframes) < 3 or not keyframes.joint_mask.all():
        return None
    order = np.argsort(keyframes.frames, kind="stable")
    held = order[1:-1][0::2]
    kept = np.setdiff1d(np.arange(len(keyframes)), held)
    subset = Keyframes(
        keyframes.frames[kept],
        keyframes.positions[kept],
        keyframes.joint_mask[kept],
        keyframes.facing[kept],
        keyframes.facing_mask[kept],
    )
    return subset, np.sort(keyframes.frames[held])


def pose_error_cm(joints: np.ndarray, keyframes: Keyframes, frames: np.ndarray) -> np.ndarray:
    """Per motion of joints (batch, frames, 22, 3), the mean distance (cm) of its pose about the pelvis
    from the keys' at `frames` (keyed frames of full poses)."""
    rows = np.array([int(np.flatnonzero(keyframes.frames == frame)[0]) for frame in frames])
    keys = keyframes.positions[rows]
    about = joints[:, frames] - joints[:, frames, :1]
    wanted = keys - keys[:, :1]
    return 100 * np.linalg.norm(about - wanted[None], axis=-1).mean(axis=(1, 2))
