"""The method rows of the evaluation tables, and the interpolation baselines (linear, and the field's Interp).

Every model row is one MotionGenerator (the main model or an ablation model) with one refinement mode of
keytween.refinement; the paper's rows map onto them as METHODS says. The baselines of other papers are
not reimplemented: "Imputation only" is CondMDI's way of meeting keyframes (imputation at every step,
no trajectory refinement) and "Gradient guidance" OmniControl's (soft gradient steps, no imputation),
both run with our network so that the rows differ only in how keyframes are enforced.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from keytween.errors import InputError
from keytween.geometry import facing_headings, rotate_y
from keytween.motion import Keyframes
from keytween.sampling import RefinementMode
from keytween.skeleton import NUM_JOINTS, forward_kinematics, standing_height

MODEL_ROLES: tuple[str, ...] = ("main", "locg", "glog")


@dataclass(frozen=True)
class Method:
    """A row: which model (None for the reference and the linear baseline) with which refinement."""

    key: str
    label: str
    model: str | None
    refinement: str | None
    paper_row: str
    solve: bool = False  # the skeleton solve after sampling (keytween's output); False: the network's joints
    # How the row edits (MotionGenerator.edit's mode): "local" changes only the windows around the moved
    # key; "inversion", the paper's editing, inverts and re-samples the whole clip. Only edit tables run
    # rows whose key is in EDIT_ONLY_KEYS.
    edit_mode: str = "local"

    @property
    def exact(self) -> bool:
        """True when the row meets every keyframe to < 1e-4 m by construction."""
        return self.model is None or RefinementMode.parse(self.refinement).exact


METHODS: tuple[Method, ...] = (
    Method("real", "Real (reference)", None, None, "Real (Ref)"),
    Method("linear", "Linear interpolation", None, None, "(not in the paper)"),
    Method("imputation", "Imputation only (CondMDI-style)", "main", "imputation", "CondMDI"),
    Method("gradient", "Gradient guidance (OmniControl-style)", "main", "gradient", "OmniControl"),
    Method("locg", "LocG", "locg", "none", "LocG (Local Guidance Only)"),
    Method("glog", "GloG", "glog", "none", "GloG (Global Guidance Only)"),
    Method("locg_glog", "LocG + GloG", "main", "none", "LocG + GloG"),
    Method("trar_uniform", "+ TraR (uniform)", "main", "trajectory-uniform", "(Fig. 6: uniform distribution)"),
    Method("trar", "+ TraR (velocity-ratio)", "main", "trajectory-velocity-ratio", "LocG + GloG + TraR"),
    Method("full_uniform", "Full, uniform weights", "main", "uniform", "(Fig. 6, with pose refinement)"),
    Method(
        "full_raw",
        "Full, network joints (no skeleton solve)",
        "main",
        "velocity-ratio",
        "Full (+ Pose Refinement) / Ours",
    ),
    Method(
        "full", "Full (ours, skeleton solve)", "main", "velocity-ratio", "(keytween's output: rigid skeleton)", True
    ),
    Method(
        "full_inversion",
        "Full, inversion editing (skeleton solve)",
        "main",
        "velocity-ratio",
        "Full (+ Pose Refinement) / Ours: the paper's editing",
        True,
        "inversion",
    ),
)
METHOD_KEYS: tuple[str, ...] = tuple(method.key for method in METHODS)
# The rows of the editing tables. Edits are local (MotionGenerator.edit's default): the solved row runs
# no network for a moved key; the network rows re-sample the frames around it (a DDIM inversion plus a
# sampling run, about four times a generation) with their own keyframe enforcement and blend them in;
# the paper's whole-clip inversion editing is a row of its own. The guidance and trajectory ablations
# are the generation tables' business.
EDIT_METHOD_KEYS: tuple[str, ...] = (
    "real", "imputation", "gradient", "locg_glog", "full_uniform", "full_raw", "full", "full_inversion",
)  # fmt: skip
# Rows that only edit (the generation tables leave them out).
EDIT_ONLY_KEYS: tuple[str, ...] = ("full_inversion",)
SOURCE_LABEL = "Source (unedited)"


def method(key: str) -> Method:
    """The row with this key."""
    for candidate in METHODS:
        if candidate.key == key:
            return candidate
    raise InputError(f"unknown method '{key}'; choose from {', '.join(METHOD_KEYS)}")


def parse_methods(text: str | None) -> tuple[str, ...]:
    """'all' (or None), or a comma-separated list of method keys, in METHODS order."""
    if text is None or text.strip() == "all":
        return METHOD_KEYS
    keys = [key.strip() for key in text.split(",") if key.strip()]
    if not keys:
        raise InputError(f"--methods is empty; give all or some of {', '.join(METHOD_KEYS)}")
    for key in keys:
        method(key)
    return tuple(key for key in METHOD_KEYS if key in keys)


# ---------------------------------------------------------------------------------- linear baseline
def _rest_offsets() -> np.ndarray:
    """Rest-pose joints relative to the pelvis (22, 3), facing +Z."""
    rest = forward_kinematics(
        torch.eye(3, dtype=torch.float64).expand(NUM_JOINTS, 3, 3),
        torch.tensor([0.0, standing_height(), 0.0], dtype=torch.float64),
    )
    return (rest - rest[0]).numpy()


def _turned(offsets: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Offsets (22, 3) turned about +Y to each heading (frames,) (0 faces +Z, pi/2 faces +X): (frames, 22, 3)."""
    return rotate_y(np.broadcast_to(offsets, (len(heading), *offsets.shape)), heading[:, None])


def _nearest_headings(keyframes: Keyframes, length: int) -> np.ndarray:
    """Per frame, the heading of the nearest keyframe that states one (a facing, or a full pose); +Z if none."""
    stated = keyframes.facing_mask.copy()
    headings = np.where(stated, keyframes.facing, 0.0)
    full = keyframes.joint_mask.all(axis=1) & ~stated
    if full.any():
        headings[full] = facing_headings(keyframes.positions[full])
    known = stated | full
    if not known.any():
        return np.zeros(length)
    frames = keyframes.frames[known]
    nearest = np.abs(np.arange(length)[:, None] - frames[None]).argmin(axis=1)
    return headings[known][nearest]


def _interpolate(frames: np.ndarray, values: np.ndarray, length: int) -> np.ndarray:
    """Values (F, 3) at sorted frames, linearly interpolated over `length` frames, held beyond the ends."""
    time = np.arange(length)
    return np.stack([np.interp(time, frames, values[:, d]) for d in range(3)], axis=-1)


def linear_interpolation(keyframes: Keyframes, length: int) -> np.ndarray:
    """The Linear baseline: world joints (length, 22, 3) that meet every keyframe, made without a model.

    Each joint pinned somewhere is interpolated linearly in world space between the frames that pin it
    and held before the first and after the last. A joint pinned nowhere rides on the pelvis with its
    rest-pose offset, turned to the heading of the nearest keyframe that states one (a facing, or a
    full pose; +Z when none does). When the pelvis itself is pinned nowhere, its path is interpolated
    from an estimate at each keyframe: the mean of the pinned joints' positions less their rest-pose
    offsets (with no keyframes at all the rest pose stands at the origin).
    """
    keyframes.check_length(length)
    if length < 1:
        raise InputError(f"the length must be at least 1 frame, got {length}")
    offsets = _rest_offsets()
    headings = _nearest_headings(keyframes, length)
    rest = _turned(offsets, headings)  # (length, 22, 3)
    pinned = keyframes.joint_mask
    if pinned[:, 0].any():
        rows = pinned[:, 0]
        root = _interpolate(keyframes.frames[rows], keyframes.positions[rows, 0], length)
    else:
        rows = pinned.any(axis=1)
        if rows.any():
            frames = keyframes.frames[rows]
            at_keys = rest[frames]  # the rest offsets at the keyframes' headings
            estimates = np.stack(
                [
                    (keyframes.positions[r][pinned[r]] - at_keys[i][pinned[r]]).mean(axis=0)
                    for i, r in enumerate(np.flatnonzero(rows))
                ]
            )
            root = _interpolate(frames, estimates, length)
        else:
            root = np.tile([0.0, standing_height(), 0.0], (length, 1))
    joints = root[:, None] + rest
    for joint in range(NUM_JOINTS):
        rows = pinned[:, joint]
        if rows.any():
            joints[:, joint] = _interpolate(keyframes.frames[rows], keyframes.positions[rows, joint], length)
    return joints
