"""The refinement figure (.png): a root path before and after trajectory refinement, seen from above, and
the per-frame correction weights (or the correction itself). A static plot; it shares nothing with the
video previews but their colours."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from keytween.errors import InputError
from keytween.files import atomic_write
from keytween.render.panels import HIGHLIGHT, LEFT


def _root_array(values: np.ndarray, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 3 or len(array) == 0:
        raise InputError(f"{name} must have shape (frames, 3), got {array.shape}")
    if not np.isfinite(array).all():
        raise InputError(f"{name} contains NaN or infinite values")
    return array


def _checked(
    before_root: np.ndarray,
    after_root: np.ndarray,
    weights: np.ndarray | None,
    keyframe_frames: Sequence[int] | np.ndarray,
    path: Path,
    fps: float | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
    """plot_refinement's inputs checked: the two roots, the weights (or None) and the keyframe frames."""
    if path.suffix.lower() != ".png":
        raise InputError(f"{path}: the refinement figure is written as .png")
    if not path.parent.is_dir():
        raise InputError(f"{path}: folder {path.parent} does not exist")
    if fps is not None and not (math.isfinite(fps) and fps > 0):
        raise InputError(f"fps must be a positive number, got {fps!r}")
    before, after = _root_array(before_root, "before_root"), _root_array(after_root, "after_root")
    if before.shape != after.shape:
        raise InputError(f"before_root {before.shape} and after_root {after.shape} must have the same shape")
    per_frame = None if weights is None else _root_array(weights, "weights")
    if per_frame is not None and per_frame.shape != before.shape:
        raise InputError(f"weights {per_frame.shape} must have the shape of the roots {before.shape}")
    frames = np.asarray(keyframe_frames).reshape(-1)
    if frames.size and not np.issubdtype(frames.dtype, np.integer):
        raise InputError("keyframe frames must be whole numbers")
    frames = np.unique(frames.astype(np.int64))
    bad = [int(f) for f in frames if not 0 <= f < len(before)]
    if bad:
        raise InputError(f"keyframe frames {bad} are outside the {len(before)} frames [0, {len(before)})")
    return before, after, per_frame, frames


def plot_refinement(
    before_root: np.ndarray,
    after_root: np.ndarray,
    weights: np.ndarray | None,
    keyframe_frames: Sequence[int] | np.ndarray,
    path: str | Path,
    fps: float | None = None,
    title: str | None = None,
) -> Path:
    """Write a PNG: the root path (frames, 3) on the ground before and after refinement, and per-frame weights.

    weights (frames, 3) are the correction weights per dimension; without them the second panel shows the
    correction itself, after - before, per dimension in metres.
    """
    path = Path(path)
    before, after, per_frame, frames = _checked(before_root, after_root, weights, keyframe_frames, path, fps)
    figure = Figure(figsize=(11.0, 4.6), dpi=110, facecolor="white", layout="constrained")
    FigureCanvasAgg(figure)
    ground, series = figure.subplots(1, 2, width_ratios=(1.1, 1.0))
    # A true top view: looking down -Y with +X up the page, +Z (the rest pose's forward) points right.
    ground.plot(before[:, 2], before[:, 0], color="#718096", ls="--", lw=1.6, label="before refinement")
    ground.plot(after[:, 2], after[:, 0], color=LEFT, lw=2.0, label="after refinement")
    ground.plot(after[:1, 2], after[:1, 0], ls="none", marker="o", color="#2d3748", ms=6, label="start")
    if frames.size:
        for f in frames:
            ground.plot([before[f, 2], after[f, 2]], [before[f, 0], after[f, 0]], color=HIGHLIGHT, lw=1.0, alpha=0.8)
            ground.annotate(
                str(int(f)),
                (after[f, 2], after[f, 0]),
                textcoords="offset points",
                xytext=(4, 4),
                fontsize=8,
                color="#744210",
            )
        ground.plot(
            after[frames, 2],
            after[frames, 0],
            ls="none",
            marker="*",
            ms=11,
            color=HIGHLIGHT,
            mec="#744210",
            mew=0.6,
            label="keyframes",
        )
        ground.plot(before[frames, 2], before[frames, 0], ls="none", marker="o", ms=4, color="#718096")
    ground.set_aspect("equal", adjustable="datalim")
    ground.set_xlabel("z (m), forward")
    ground.set_ylabel("x (m), left")
    ground.set_title("root path on the ground, seen from above")
    ground.grid(alpha=0.3)
    ground.legend(fontsize=8, loc="best")

    values = per_frame if per_frame is not None else after - before
    time = np.arange(len(before))
    for dim, (name, colour) in enumerate(zip("xyz", ("#c53030", "#2f855a", LEFT), strict=True)):
        series.plot(time, values[:, dim], color=colour, lw=1.6, label=name)
    for f in frames:
        series.axvline(f, color=HIGHLIGHT, lw=1.0, ls=":", alpha=0.9)
    series.set_xlim(0, max(len(before) - 1, 1))
    series.set_xlabel("frame" + (f" ({fps:g} fps)" if fps else ""))
    series.set_ylabel("correction weight" if per_frame is not None else "correction (m)")
    series.set_title(
        "per-frame correction weights" if per_frame is not None else "per-frame correction, after - before"
    )
    series.grid(alpha=0.3)
    series.legend(fontsize=8, title="dimension", title_fontsize=8)
    rate = f" at {fps:g} fps" if fps else ""
    figure.suptitle(title or f"trajectory refinement: {len(before)} frames{rate}, {frames.size} keyframes", fontsize=11)
    return atomic_write(path, lambda temp: figure.savefig(temp, format="png"))
