"""The route stage (route): where the root goes between its keyframes.

The fitted root path is corrected to meet the root keys (the paper's velocity-ratio rule,
refinement.correct_path), led along a curve through close keys (follow_route, below) and smoothed through
them (smoothing.smooth_through). Its guarantee: the root keys are met exactly, and a root that already
moves on its route (a straight line at a steady speed through its keys) is left as it is
(tests/test_solve_stages.py).

A generated root path that meets its keyframes only because the velocity-ratio correction pulled it
there wanders between them: it stalls, then sprints to catch up (root peaks of 2.5 m/s on real walks
whose own peak is 0.85), and it leaves the line the keys lie on. On Bandai-Namco's held-out clips with
keys every 2 s, following a smooth curve through the root keys took the mean joint error between the
keys from 22.6 to 7.7 cm (with the model and solve of then; CHANGELOG.md, 2026-12-16). So between two root keyframes
closer together than `route_gap` seconds the pelvis follows a C2 cubic spline through the keys,
horizontally (its height and the body's pose stay the network's); over longer gaps, where the text
has room to choose the way (a circle, a detour), the network's own path is kept, fully from twice
`route_gap` on, with a smoothstep between. Kept, that path is *paced* (`pace_path`): re-timed along its
own arc length with a smoothed speed, so its shape stays and its stall-then-sprint goes (a walk keyed
only 9 s apart stalled to 0.1 m/s and sprinted at 8 m/s into its end key).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch

from keytween.corrections import correct_path
from keytween.filters import gaussian_filter1d
from keytween.solve.smoothing import smooth_through
from keytween.solve.stages import SolveState

# The horizontal axes of the root path (x, z); y is the pelvis height.
HORIZONTAL = [0, 2]


@dataclass(frozen=True)
class RouteConfig:
    """Settings of the route stage."""

    # Seconds: root keyframes this close are joined by a smooth curve; 0 keeps the motion's own path between
    # them (cleanup, edits; generation: keytween.solve.config.PRESETS).
    route_gap: float = 0.0
    # Seconds: the standard deviation of the Gaussian that smooths a kept path's speed (pace_path). Real
    # walking changes speed by 10-20 % within a step and over seconds when it starts or stops.
    pace_sigma: float = 0.5
    smoothing: float = 16.0  # Whittaker weight with which the path is smoothed through its keys; 0: none


def route(state: SolveState, config: RouteConfig) -> SolveState:
    """The state with its root path through the root keys: corrected to them (correct_path), on a curve
    through close ones (follow_route) and smoothed through them (smooth_through)."""
    keys = state.root_keys
    if not keys:
        return state
    targets = state.targets[keys, 0]
    root, _ = correct_path(state.root, keys, targets)
    root = follow_route(root, keys, targets, state.fps, config.route_gap, config.pace_sigma)
    return replace(state, root=smooth_through(root, keys, targets, config.smoothing))


def pace_path(path: np.ndarray, keys: list[int], fps: float, sigma: float = RouteConfig.pace_sigma) -> np.ndarray:
    """The horizontal path (frames, 2) re-timed along its own arc length: between consecutive keys (and
    from the first frame to the first key, from the last key to the end) the speed is smoothed by a
    Gaussian of `sigma` seconds and scaled to cover the same distance, so every point the path passes at a
    key, at its first and at its last frame stays where and when it was, and its shape is kept."""
    frames = len(path)
    if frames < 3 or sigma <= 0:
        return path
    bounds = sorted({0, frames - 1, *(k for k in keys if 0 <= k < frames)})
    out = path.copy()
    for start, end in zip(bounds[:-1], bounds[1:], strict=True):
        if end - start < 2:
            continue
        piece = path[start : end + 1]
        steps = np.linalg.norm(np.diff(piece, axis=0), axis=-1)
        total = steps.sum()
        if total <= 1e-9:
            continue
        paced = gaussian_filter1d(steps, sigma * fps)
        paced *= total / paced.sum()
        along = np.concatenate([[0.0], np.cumsum(steps)])
        wanted = np.concatenate([[0.0], np.cumsum(paced)])
        wanted[-1] = along[-1]
        # Where the path stands still `along` repeats; np.interp needs it increasing.
        along = along + np.arange(len(along)) * 1e-12
        wanted = wanted + np.arange(len(wanted)) * 1e-12
        out[start : end + 1] = np.stack([np.interp(wanted, along, piece[:, a]) for a in range(2)], axis=-1)
    return out


def route_weights(keys: list[int], frames: int, fps: float, route_gap: float) -> np.ndarray:
    """Per frame (frames,), how much of the network's own path is kept: 0 inside a gap between root keys
    no longer than route_gap seconds, 1 in gaps of 2 * route_gap or more (smoothstep between) and outside
    the first and last keys."""
    keep = np.ones(frames)
    for start, end in zip(keys[:-1], keys[1:], strict=True):
        x = np.clip((end - start) / fps / route_gap - 1.0, 0.0, 1.0)
        keep[start : end + 1] = np.minimum(keep[start : end + 1], x * x * (3 - 2 * x))
    return keep


def follow_route(
    path: torch.Tensor,
    keys: list[int],
    targets: torch.Tensor,
    fps: float,
    route_gap: float,
    pace_sigma: float = RouteConfig.pace_sigma,
) -> torch.Tensor:
    """Root paths (batch, frames, 3) that meet targets (keys, 3) at the sorted frames `keys`, moved
    horizontally onto a C2 cubic spline through the targets wherever route_weights() keeps none of their
    own (the path itself, paced by pace_path, elsewhere; blended in between). The spline's slope at
    the first and last key is the path's own there when the motion goes on beyond them (so the path
    continues smoothly), else its second derivative is 0. The keys stay exact."""
    if route_gap <= 0 or len(keys) < 2 or path.shape[1] < 3:
        return path
    frames = path.shape[1]
    keep = route_weights(keys, frames, fps, route_gap)
    times = np.asarray(keys, np.float64)
    points = targets.double().cpu().numpy()[:, HORIZONTAL]
    everywhere = np.arange(frames, dtype=np.float64)
    out = path.clone()
    for b in range(path.shape[0]):
        own = path[b].double().cpu().numpy()[:, HORIZONTAL]
        blended = pace_path(own, keys, fps, pace_sigma)
        if keep.min() < 1.0:
            # Slopes (per frame) of the path itself at the first and last key, where it goes on past them.
            first = (1, own[keys[0]] - own[keys[0] - 1]) if keys[0] > 0 else (2, np.zeros(2))
            last = (1, own[keys[-1] + 1] - own[keys[-1]]) if keys[-1] + 1 < frames else (2, np.zeros(2))
            from scipy.interpolate import CubicSpline  # here: its import costs most of a second, needed with keys

            spline = CubicSpline(times, points, bc_type=(first, last))(everywhere)
            blended = keep[:, None] * blended + (1 - keep[:, None]) * spline
        out[b, :, HORIZONTAL] = torch.from_numpy(blended).to(out)
    out[:, keys] = targets.to(out)
    return out
