"""Reading and writing motions by file type: HumanML3D feature .npy, joint .npy, keytween .npz, BVH.

The one door to every motion file, so it sits above the feature format it decodes; the motion core's own
formats are Motion.save / Motion.load (.npz) and keytween.bvh."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from keytween.bvh import Units, load_bvh, save_bvh
from keytween.errors import InputError
from keytween.features import FEATURE_DIM, Layout, check_layout, features_to_joints, joints_to_features
from keytween.motion import Motion
from keytween.skeleton import NUM_JOINTS, Skeleton

HUMANML3D_FPS = 20.0
MOTION_SUFFIXES = (".npz", ".npy", ".bvh")


def _suffix(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in MOTION_SUFFIXES:
        raise InputError(
            f"{path}: unsupported file type '{suffix or '(none)'}'; use one of {', '.join(MOTION_SUFFIXES)}"
        )
    return suffix


def load_npy(path: Path) -> np.ndarray:
    """A plain (never pickled) array from an .npy file; errors name the file. Its header is checked against
    the file's size before anything is allocated (a header may claim (10^10, 22, 3): 2.4 TiB)."""
    import math
    import tokenize

    if not path.is_file():
        raise InputError(f"{path}: file not found")
    try:
        with open(path, "rb") as handle:
            version = np.lib.format.read_magic(handle)
            if version not in ((1, 0), (2, 0)):
                raise InputError(f"{path}: .npy version {version}; 1.0 or 2.0 is read")
            read_header = (
                np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            )
            shape, _, dtype = read_header(handle)
            data_bytes = path.stat().st_size - handle.tell()
        if dtype.hasobject:
            raise InputError(f"{path}: holds Python objects, which are never loaded")
        if math.prod(shape) * dtype.itemsize > data_bytes:
            raise InputError(
                f"{path}: its header claims shape {shape}, more than its {data_bytes:,} bytes of data hold"
            )
        return np.load(path, allow_pickle=False)
    except InputError:
        raise
    except (ValueError, OSError, EOFError, SyntaxError, tokenize.TokenError) as error:
        raise InputError(f"{path}: not a readable .npy array ({str(error)[:200]})") from None


def load_motion(
    path: str | Path,
    layout: Layout = "humanml3d",
    fps: float | None = None,
    preset: str | None = None,
    mapping: str | Path | Mapping[str, str | list[str]] | None = None,
    scale: float | None = None,
) -> Motion:
    """A Motion from a .npz (keytween), a (T, 263) feature .npy, a (T, 22, 3) joint .npy or a .bvh.

    fps is the frame rate of a .npy (default 20) and the rate a .bvh or .npz is resampled to (default: its own).
    preset, mapping and scale say how a .bvh's joints map to ours (see keytween.bvh.load_bvh).
    """
    path = Path(path)
    check_layout(layout)
    suffix = _suffix(path)
    if suffix != ".bvh" and (preset is not None or mapping is not None or scale is not None):
        raise InputError(f"{path}: a joint preset, mapping or scale only applies to .bvh files")
    if suffix == ".bvh":
        return load_bvh(path, preset=preset, mapping=mapping, scale=scale, fps=fps)
    if suffix == ".npz":
        motion = Motion.load(path)
        if fps is not None and fps != motion.fps:
            from keytween.resample import resample_motion

            return resample_motion(motion, fps)
        return motion
    array = load_npy(path)
    rate = HUMANML3D_FPS if fps is None else fps
    try:
        if array.ndim == 2 and array.shape[1] == FEATURE_DIM:
            return Motion(np.asarray(features_to_joints(array.astype(np.float32), layout)), rate)
        if array.ndim == 3 and array.shape[1:] == (NUM_JOINTS, 3):
            return Motion(array, rate)
        if array.ndim == 2 and array.shape[1] == NUM_JOINTS * 3:
            return Motion(array.reshape(-1, NUM_JOINTS, 3), rate)
    except InputError as error:
        raise InputError(f"{path}: {error}") from None
    raise InputError(
        f"{path}: expected features (frames, {FEATURE_DIM}) or joints (frames, {NUM_JOINTS}, 3), "
        f"got an array of shape {array.shape}"
    )


def stated_length(path: str | Path) -> tuple[int, float] | None:
    """The frames and frame rate a .npz or .bvh states, read from its headers only (the arrays' headers, the
    BVH's lines up to 'Frame Time'), so a long motion can be refused before it is decoded; None where the
    file states no rate or its headers do not say (loading it then says why)."""
    import math

    from keytween.bvh.parse import bvh_stated_length
    from keytween.files import npz_shapes, read_npz

    path = Path(path)
    suffix = _suffix(path)
    if suffix == ".bvh":
        stated = bvh_stated_length(path)
        if stated is None or not (math.isfinite(stated[1]) and stated[1] > 0):
            return None
        return stated[0], 1.0 / stated[1]
    if suffix == ".npz":
        shape = npz_shapes(path, ["joints"]).get("joints")
        fps = read_npz(path, ["fps"]).get("fps")
        if not shape or fps is None or fps.size != 1 or fps.dtype.kind not in "biuf":
            return None
        rate = float(fps.reshape(()))
        return (shape[0], rate) if math.isfinite(rate) and rate > 0 else None
    return None


def load_motion_at(
    path: str | Path,
    fps: float,
    layout: Layout = "humanml3d",
    preset: str | None = None,
    mapping: str | Path | Mapping[str, str | list[str]] | None = None,
    scale: float | None = None,
) -> tuple[Motion, float | None]:
    """A motion file at a model's frame rate: the Motion, resampled by time (frame k at k / fps seconds,
    keytween.resample.resample_motion) when the file states another rate, and that rate (None when it was
    not resampled). A .npy states no rate: it is taken to be at fps."""
    from keytween.resample import resample_motion

    path = Path(path)
    motion = load_motion(path, layout, fps if _suffix(path) == ".npy" else None, preset, mapping, scale)
    if motion.fps == fps:
        return motion, None
    try:
        return resample_motion(motion, fps), motion.fps
    except InputError as error:
        raise InputError(f"{path}: {error}") from None


def load_skeleton(path: str | Path, **bvh) -> Skeleton:
    """The skeleton of a character from a file of it (.npz, .bvh, .npy): its own, or its median bone lengths.
    bvh: load_motion's preset, mapping and scale for a .bvh."""
    return load_motion(path, **bvh).skeletal().skeleton


def save_motion(
    motion: Motion, path: str | Path, kind: str = "auto", layout: Layout = "humanml3d", units: Units = "m"
) -> Path:
    """Write a Motion as .npz, .npy features (kind='features') or joints (kind='joints'), or .bvh in units m or cm."""
    path = Path(path)
    check_layout(layout)
    suffix = _suffix(path)
    if suffix == ".npz":
        return motion.save(path)
    if suffix == ".bvh":
        return save_bvh(motion, path, units=units)
    if kind == "auto":
        raise InputError(f"{path}: say whether the .npy holds features or joints")
    if kind == "features":
        array = joints_to_features(motion.joints, layout)
    elif kind == "joints":
        array = motion.joints
    else:
        raise InputError(f"unknown .npy content '{kind}'; choose features or joints")
    np.save(path, array, allow_pickle=False)
    return path
