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

Keys that are not full poses have no Interp baseline, but a keyed wrist has a path of its own: the linear
interpolation of its keys. Where a wrist is keyed on every keyed frame (the pelvis and wrists keyed, say)
and there is a key to hold out, the same second pass measures, per wrist, how far the model's wrist and
the straight line between the kept keys of that wrist land from its held-out keys (`wrist_plan`,
`WristCheck`); each wrist the straight line met more closely is led along the line between all its keys
by its own arm (`reach_wrists`: the shoulder and elbow turned, the elbow in the plane the take's elbow
bends in), the rest of the body as the model made it. A wrist keyed at a frame stands on its key there
either way, so every key stays met.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from keytween.interpolation import slerp_interpolation
from keytween.motion import Keyframes
from keytween.skeleton import JOINT_INDEX, PARENTS, Skeleton, forward_kinematics, rotation_between, world_rotations
from keytween.solve import SolveConfig, SolveResult, solve

WRISTS = ("left_wrist", "right_wrist")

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


@dataclass(frozen=True)
class WristCheck:
    """One sample's check of its keyed wrists (keys that are not full poses): the held-out key frames and,
    per wrist, the mean distance (cm) of the model's take and of the straight line between the wrist's kept
    keys from its held-out keys."""

    held_frames: tuple[int, ...]
    wrists: tuple[str, ...]
    model_cm: tuple[float, ...]
    interpolation_cm: tuple[float, ...]

    @property
    def led(self) -> tuple[str, ...]:
        """The wrists led along the straight line between their keys: those it met more closely."""
        pairs = zip(self.wrists, self.model_cm, self.interpolation_cm, strict=True)
        return tuple(wrist for wrist, model, line in pairs if line < model)

    @property
    def chosen(self) -> str:
        """ "interpolation" where a wrist is led along the line between its keys, else "model"."""
        return "interpolation" if self.led else "model"

    def to_dict(self) -> dict:
        return {
            **asdict(self),
            **{name: list(getattr(self, name)) for name in ("held_frames", "wrists", "model_cm", "interpolation_cm")},
            "led": list(self.led),
            "chosen": self.chosen,
        }

    def describe(self, sample: int) -> str:
        held = ", ".join(str(frame) for frame in self.held_frames)
        figures = "; ".join(
            f"{wrist}: the line {line:.1f} cm, the model {model:.1f} cm"
            for wrist, model, line in zip(self.wrists, self.model_cm, self.interpolation_cm, strict=True)
        )
        if not self.led:
            return f"sample {sample}: the model's wrists (held-out keys at frame(s) {held}: {figures})"
        return (
            f"sample {sample}: {' and '.join(self.led)} along the straight line between its keys (held-out keys at "
            f"frame(s) {held}: {figures}); --no-interpolation-floor keeps the model's take"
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


def wrist_plan(keyframes: Keyframes | None) -> tuple[Keyframes, np.ndarray, tuple[str, ...]] | None:
    """For keys that are not all full poses: the keys the check samples from, the frames it holds out (as
    held_out) and the wrists keyed on every keyed frame; None where no wrist is, or no key lies between the
    first and the last."""
    if keyframes is None or len(keyframes) < 3 or keyframes.joint_mask.all():
        return None
    wrists = tuple(name for name in WRISTS if keyframes.joint_mask[:, JOINT_INDEX[name]].all())
    if not wrists:
        return None
    full = Keyframes(keyframes.frames, keyframes.positions, np.ones_like(keyframes.joint_mask))
    kept, held = held_out(full)
    rows = np.isin(keyframes.frames, kept.frames)
    subset = Keyframes(
        keyframes.frames[rows],
        keyframes.positions[rows],
        keyframes.joint_mask[rows],
        keyframes.facing[rows],
        keyframes.facing_mask[rows],
    )
    return subset, held, wrists


def wrist_paths(keyframes: Keyframes, length: int, wrists: tuple[str, ...]) -> np.ndarray:
    """Each wrist's straight line between its keys, (len(wrists), length, 3): linear in time between two
    keys, the nearest key's position before the first and after the last."""
    order = np.argsort(keyframes.frames, kind="stable")
    frames, time = keyframes.frames[order], np.arange(length)
    paths = np.empty((len(wrists), length, 3))
    for row, name in enumerate(wrists):
        keys = keyframes.positions[order, JOINT_INDEX[name]]
        paths[row] = np.stack([np.interp(time, frames, keys[:, axis]) for axis in range(3)], axis=-1)
    return paths


def floor_plan(
    keyframes: Keyframes | None,
) -> tuple[Keyframes, np.ndarray] | tuple[Keyframes, np.ndarray, tuple[str, ...]] | None:
    """The check generation makes for these keys: held_out's for full poses, else wrist_plan's, else None."""
    return held_out(keyframes) or wrist_plan(keyframes)


def wrist_error_cm(paths: np.ndarray, keyframes: Keyframes, frames: np.ndarray, wrists: tuple[str, ...]) -> np.ndarray:
    """Per motion and wrist, the mean distance (cm) of the wrist's path (paths (batch, len(wrists), frames,
    3)) from its keys at `frames` (batch, len(wrists))."""
    rows = np.array([int(np.flatnonzero(keyframes.frames == frame)[0]) for frame in frames])
    keys = keyframes.positions[rows][:, [JOINT_INDEX[name] for name in wrists]].transpose(1, 0, 2)  # (wrists, held, 3)
    return 100 * np.linalg.norm(paths[:, :, frames] - keys[None], axis=-1).mean(axis=-1)


def wrists_of(joints: np.ndarray, wrists: tuple[str, ...]) -> np.ndarray:
    """The wrists' paths (batch, len(wrists), frames, 3) of motions' joints (batch, frames, 22, 3)."""
    return joints[:, :, [JOINT_INDEX[name] for name in wrists]].transpose(0, 2, 1, 3)


def reach_wrists(
    rotations: np.ndarray, root: np.ndarray, skeleton: Skeleton, paths: np.ndarray, wrists: tuple[str, ...]
) -> np.ndarray:
    """Local rotations (frames, 22, 3, 3) that lead each wrist along its path (len(wrists), frames, 3) with
    its own arm: the shoulder and the elbow turned so that the wrist lies on its path where the arm reaches
    it (else as far towards it as the straightened arm goes), the elbow in the plane of the shoulder, the
    path and the motion's own elbow; every other joint and the root as they are. Where a path passes through
    the wrist already (at its keys) the arm is left as it is."""
    local = torch.tensor(np.asarray(rotations), dtype=torch.float64)
    place = torch.as_tensor(np.asarray(root), dtype=torch.float64)
    offsets = torch.as_tensor(np.array(skeleton.offsets), dtype=torch.float64)
    for name, path in zip(wrists, paths, strict=True):
        wrist = JOINT_INDEX[name]
        elbow = PARENTS[wrist]
        shoulder = PARENTS[elbow]
        joints = forward_kinematics(local, place, offsets)
        world = world_rotations(local)
        at, bend, hand = joints[:, shoulder], joints[:, elbow], joints[:, wrist]
        target = torch.as_tensor(path, dtype=torch.float64)
        upper = (bend - at).norm(dim=-1, keepdim=True)
        lower = (hand - bend).norm(dim=-1, keepdim=True)
        reach = target - at
        distance = reach.norm(dim=-1, keepdim=True)
        towards = reach / distance.clamp_min(1e-9)
        distance = distance.clamp((upper - lower).abs() + 1e-9, upper + lower - 1e-9)
        across = (bend - at) - ((bend - at) * towards).sum(-1, keepdim=True) * towards
        across = across / across.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        along = (upper**2 - lower**2 + distance**2) / (2 * distance)
        height = (upper**2 - along**2).clamp_min(0.0).sqrt()
        new_bend = at + along * towards + height * across
        turn_upper = rotation_between(bend - at, new_bend - at)
        forearm = (turn_upper @ (hand - bend)[..., None])[..., 0]
        turn_lower = rotation_between(forearm, at + distance * towards - new_bend)
        shoulder_world = turn_upper @ world[shoulder]
        elbow_world = turn_lower @ turn_upper @ world[elbow]
        local[:, shoulder] = world[PARENTS[shoulder]].transpose(-1, -2) @ shoulder_world
        local[:, elbow] = shoulder_world.transpose(-1, -2) @ elbow_world
    return local.numpy()


def pose_error_cm(joints: np.ndarray, keyframes: Keyframes, frames: np.ndarray) -> np.ndarray:
    """Per motion of joints (batch, frames, 22, 3), the mean distance (cm) of its pose about the pelvis
    from the keys' at `frames` (keyed frames of full poses)."""
    rows = np.array([int(np.flatnonzero(keyframes.frames == frame)[0]) for frame in frames])
    keys = keyframes.positions[rows]
    about = joints[:, frames] - joints[:, frames, :1]
    wanted = keys - keys[:, :1]
    return 100 * np.linalg.norm(about - wanted[None], axis=-1).mean(axis=(1, 2))
