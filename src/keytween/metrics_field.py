"""The field's variants of the metrics whose definition differs between papers, each named after its source.

keytween.metrics holds our own definitions; these are the ones published tables were computed with,
so a number can stand next to a paper's in kind (the data and the learned evaluator still differ).
Each function is defined from the source's formula (docs/evaluation.md, "Field variants"):

- skating_ratio_gmd: GMD's calculate_skating_ratio (data_loaders/humanml/utils/metrics.py, copied
  into OmniControl and CondMDI): fps fixed at 20, a window of 5 steps padded with zero speed, and the
  ratio over a batch padded to 196 frames (195 steps), whatever the clip's own length.
- jitter_root_fixed: TransPose's jitter (articulate/evaluator.py FullMotionEvaluator, called without a
  translation by TransPose's evaluate.py): the mean third difference times fps^3 with the root at the
  origin on every frame, over all joints (the root's own, 0, included). TransPose prints it in
  10^2 m/s^3; this returns m/s^3. The world variant (with the root's translation) is metrics.jitter.
- kre_xz: GMD's compute_kps_error and CondMDI's compute_kps_error_arbitrary(traj_only=True): the
  pelvis's horizontal (x-z) distance at the keyframes. The 3D variant is metrics.kre.
- keyframe_error_all_joints: CondMDI's keyframe error (compute_kps_error_arbitrary(traj_only=False)
  and calculate_keyframe_error): at each keyframe the mean 3D distance of all 22 joints to the ground
  truth, pinned or not; the mean over keyframes, per clip. OmniControl's control error (control_l2
  summed over the mask / mask.sum()) is metrics.keyframe_error, the mean over the pinned entries.
- kpe_with_pelvis: KPE with the pelvis entries counted (0 where the pose is aligned on them), as a
  root-aligned MPJPE over all joints counts its aligned joint (TransPose's joint position error).
  metrics.kpe leaves them out.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from keytween.errors import InputError
from keytween.metrics import (
    PELVIS,
    _clips,
    _generated_and_target,
    _keyframe_metric,
    _keyframes_per_clip,
    _mean_or_zero,
    _per_clip,
    _to_numpy,
    jitter,
    skating_ratio,
)
from keytween.motion import Keyframes
from keytween.skeleton import NUM_JOINTS

# GMD's constants: the frame rate its code assumes, its window in frames and HumanML3D's padded length.
GMD_FPS = 20.0
GMD_WINDOW_FRAMES = 5
GMD_PADDED_FRAMES = 196
# TransPose prints jitter in 10^2 m/s^3.
TRANSPOSE_JITTER_UNIT = 100.0


def skating_ratio_gmd(joints: Any, pad_to: int | None = GMD_PADDED_FRAMES) -> float | np.ndarray:
    """Foot skating ratio as GMD's code computes it: toes 10, 11 below 0.05 m in both frames of a step and
    faster than 0.5 m/s at that step and over a centred 5-step window (zero speed beyond the ends), with
    speeds read at 20 fps whatever the clip's rate; the skating steps divided by pad_to - 1 (the batch is
    padded to 196 frames; a padded frame holds the last pose, so it never skates). pad_to=None divides by
    the clip's own frames - 1. Clips longer than pad_to are refused (the field crops them first)."""
    clips, single = _clips(joints, 2, "skating_ratio_gmd")
    if pad_to is not None:
        if isinstance(pad_to, bool) or not isinstance(pad_to, int | np.integer) or pad_to < 2:
            raise InputError(f"pad_to must be a whole number >= 2 or None, got {pad_to!r}")
        longest = max(len(clip) for clip in clips)
        if longest > pad_to:
            raise InputError(f"a clip has {longest} frames, more than pad_to ({pad_to}); crop it first")
    # At 20 fps a window of 0.25 s is GMD's 5 steps; the clip's own ratio, then re-based on the padded steps.
    window_s = GMD_WINDOW_FRAMES / GMD_FPS
    ratios = []
    for clip in clips:
        ratio = float(skating_ratio(clip, GMD_FPS, window_s=window_s, edges="zeros"))
        ratios.append(ratio if pad_to is None else ratio * (len(clip) - 1) / (pad_to - 1))
    return _per_clip(ratios, single)


def jitter_root_fixed(joints: Any, fps: float) -> float | np.ndarray:
    """TransPose's jitter (m/s^3): the mean norm of the third difference times fps^3 over all joints and
    frames, with the pelvis moved to the origin on every frame (the body's turning stays in)."""
    clips, single = _clips(joints, 4, "jitter_root_fixed")
    rooted = [clip - clip[:, PELVIS : PELVIS + 1] for clip in clips]
    return _per_clip([float(jitter(clip, fps)) for clip in rooted], single)


def _kre_xz(clip: np.ndarray, keyframes: Keyframes) -> float:
    generated, target = _generated_and_target(clip, keyframes)
    pinned = keyframes.joint_mask[:, PELVIS]
    offsets = generated[pinned, PELVIS][:, [0, 2]] - target[pinned, PELVIS][:, [0, 2]]
    return _mean_or_zero(np.linalg.norm(offsets, axis=-1))


def kre_xz(joints: Any, keyframes: Keyframes | Sequence[Keyframes]) -> float | np.ndarray:
    """GMD's / CondMDI's root error (m): the pelvis's horizontal (x-z) distance, mean over the keyframes
    that pin the pelvis; 0.0 when none do."""
    return _keyframe_metric(joints, keyframes, _kre_xz)


def _kpe_with_pelvis(clip: np.ndarray, keyframes: Keyframes) -> float:
    generated, target = _generated_and_target(clip, keyframes)
    pelvis_pinned = keyframes.joint_mask[:, PELVIS]
    shift = np.where(
        pelvis_pinned[:, None, None], generated[:, PELVIS : PELVIS + 1] - target[:, PELVIS : PELVIS + 1], 0
    )
    return _mean_or_zero(np.linalg.norm(generated - shift - target, axis=-1)[keyframes.joint_mask])


def kpe_with_pelvis(joints: Any, keyframes: Keyframes | Sequence[Keyframes]) -> float | np.ndarray:
    """KPE (m) with the pelvis entries counted: the mean over every pinned entry after moving each pose so
    its pelvis lies on a pinned target pelvis (where the pelvis is not pinned, the world distances)."""
    return _keyframe_metric(joints, keyframes, _kpe_with_pelvis)


def keyframe_error_all_joints(
    joints: Any, ground_truth: Any, keyframes: Keyframes | Sequence[Keyframes]
) -> float | np.ndarray:
    """CondMDI's keyframe error (m): at each keyframe's frame the mean 3D distance of all 22 joints to the
    ground truth (frames, 22, 3), the joints the keyframe leaves free included; the mean over keyframes.
    joints and ground_truth are clips, batches or lists of the same lengths; 0.0 with no keyframes."""
    clips, single = _clips(joints, 1, "keyframe_error_all_joints")
    if isinstance(ground_truth, list | tuple):
        truths = [_to_numpy(clip, f"ground_truth[{i}]") for i, clip in enumerate(ground_truth)]
    else:
        array = _to_numpy(ground_truth, "ground_truth")
        truths = [array] if array.ndim == 3 else list(array)
    if len(truths) != len(clips):
        raise InputError(f"got {len(truths)} ground-truth clip(s) for {len(clips)} clip(s); give one per clip")
    per_clip = _keyframes_per_clip(keyframes, len(clips))
    values = []
    for index, (clip, truth, keys) in enumerate(zip(clips, truths, per_clip, strict=True)):
        if truth.shape != clip.shape or truth.shape[1:] != (NUM_JOINTS, 3):
            raise InputError(f"ground_truth[{index}] has shape {truth.shape}; it must match the clip's {clip.shape}")
        if not np.isfinite(truth).all():
            raise InputError(f"ground_truth[{index}] contains NaN or infinite values")
        keys.check_length(len(clip))
        distances = np.linalg.norm(clip[keys.frames] - truth[keys.frames], axis=-1)  # (keyframes, 22)
        values.append(_mean_or_zero(distances.mean(axis=1)) if len(keys.frames) else 0.0)
    return _per_clip(values, single)
