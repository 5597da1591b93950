"""What the motion encoder reads: world joints or training items as relative-layout feature rows at the
evaluator's fps, their normalizer (one std per feature group), and padded batches of rows."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from keytween.data import MotionItem
from keytween.errors import InputError
from keytween.evaluator.config import FEATURE_GROUPS, MIN_MOTION_FRAMES
from keytween.features import Normalizer, canonicalize, convert_layout, features_to_joints, joints_to_features
from keytween.geometry import check_joints


def check_fps(fps: float) -> float:
    if isinstance(fps, bool) or not isinstance(fps, int | float | np.number) or not math.isfinite(fps) or fps <= 0:
        raise InputError(f"fps must be a positive number, got {fps!r}")
    return float(fps)


def joints_rows(joints: np.ndarray, fps: float, evaluator_fps: float, name: str = "motion") -> np.ndarray:
    """Relative-layout features (frames-1, 263) of world joints (frames, 22, 3), resampled to evaluator_fps."""
    from keytween.resample import resample_joints

    check_joints(joints, min_frames=1, name=name)
    positions = np.asarray(joints, dtype=np.float64)
    if fps != evaluator_fps:
        positions = resample_joints(positions, fps, evaluator_fps)
    if len(positions) < MIN_MOTION_FRAMES:
        raise InputError(
            f"{name} is too short to embed: {len(joints)} frame(s) at {fps:g} fps are "
            f"{len(positions)} at the evaluator's {evaluator_fps:g} fps; it needs at least "
            f"{MIN_MOTION_FRAMES} ({MIN_MOTION_FRAMES / evaluator_fps:g} s)"
        )
    return joints_to_features(canonicalize(positions, floor=False), "humanml3d")


def item_rows(item: MotionItem, evaluator_fps: float) -> np.ndarray:
    """Relative-layout features (rows, 263) of a training item at evaluator_fps (converted, not re-encoded,
    when the item already has that frame rate)."""
    if item.fps == evaluator_fps:
        return np.asarray(convert_layout(item.features, "absolute", "humanml3d"), dtype=np.float32)
    joints = np.asarray(features_to_joints(item.features.astype(np.float64), "absolute"))
    return joints_rows(joints, item.fps, evaluator_fps, item.name)


def fit_normalizer(rows: Sequence[np.ndarray]) -> Normalizer:
    """Per-channel mean and per-group std over every row.

    As HumanML3D's cal_mean_variance (and so T2M's evaluators), each feature group shares one std, the
    mean of its channels' stds: a channel that hardly moves in the training data (the built-in corpus
    has several) would otherwise turn a millimetre of difference into a hundred standard deviations.
    """
    return Normalizer.fit_rows(rows, FEATURE_GROUPS)


def pad_rows(rows: Sequence[np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
    """Rows (n_i, C) → padded (batch, max n, C) float32 and mask (batch, max n)."""
    length = max(len(r) for r in rows)
    padded = np.zeros((len(rows), length, rows[0].shape[1]), np.float32)
    mask = np.zeros((len(rows), length), bool)
    for i, r in enumerate(rows):
        padded[i, : len(r)] = r
        mask[i, : len(r)] = True
    return torch.from_numpy(padded), torch.from_numpy(mask)
