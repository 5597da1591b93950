"""The route: where the root goes between its keyframes.

A generated root path that meets its keyframes only because the velocity-ratio correction pulled it
there wanders between them: it stalls, then sprints to catch up (root peaks of 2.5 m/s on real walks
whose own peak is 0.85), and it leaves the line the keys lie on. On Bandai-Namco's held-out clips with
keys every 2 s, following a smooth curve through the root keys took the mean joint error between the
keys from 22.6 to 7.7 cm (docs/results.md, "Real motion capture"). So between two root keyframes
closer together than `route_gap` seconds the pelvis follows a C2 cubic spline through the keys,
horizontally (its height and the body's pose stay the network's); over longer gaps, where the text
has room to choose the way (a circle, a detour), the network's own path is kept, fully from twice
`route_gap` on, with a smoothstep between.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.interpolate import CubicSpline

# The horizontal axes of the root path (x, z); y is the pelvis height.
HORIZONTAL = [0, 2]


def route_weights(keys: list[int], frames: int, fps: float, route_gap: float) -> np.ndarray:
    """Per frame (frames,), how much of the network's own path is kept: 0 inside a gap between root keys
    no longer than route_gap seconds, 1 in gaps of 2 * route_gap or more (smoothstep between) and outside
    the first and last keys."""
    keep = np.ones(frames)
    for start, end in zip(keys[:-1], keys[1:], strict=True):
        x = np.clip((end - start) / fps / route_gap - 1.0, 0.0, 1.0)
        keep[start : end + 1] = np.minimum(keep[start : end + 1], x * x * (3 - 2 * x))
    return keep


def follow_route(path: torch.Tensor, keys: list[int], targets: torch.Tensor, fps: float,
                 route_gap: float) -> torch.Tensor:  # fmt: skip
    """Root paths (batch, frames, 3) that meet targets (keys, 3) at the sorted frames `keys`, moved
    horizontally onto a C2 cubic spline through the targets wherever route_weights() keeps none of their
    own (the path itself elsewhere, blended in between). The spline's slope at the first and last key is
    the path's own there when the motion goes on beyond them (so the path continues smoothly), else
    its second derivative is 0. The keys stay exact."""
    if route_gap <= 0 or len(keys) < 2 or path.shape[1] < 3:
        return path
    frames = path.shape[1]
    keep = route_weights(keys, frames, fps, route_gap)
    if keep.min() >= 1.0:
        return path
    times = np.asarray(keys, np.float64)
    points = targets.double().cpu().numpy()[:, HORIZONTAL]
    everywhere = np.arange(frames, dtype=np.float64)
    out = path.clone()
    for b in range(path.shape[0]):
        own = path[b].double().cpu().numpy()[:, HORIZONTAL]
        # Slopes (per frame) of the path itself at the first and last key, where it goes on past them.
        first = (1, own[keys[0]] - own[keys[0] - 1]) if keys[0] > 0 else (2, np.zeros(2))
        last = (1, own[keys[-1] + 1] - own[keys[-1]]) if keys[-1] + 1 < frames else (2, np.zeros(2))
        spline = CubicSpline(times, points, bc_type=(first, last))(everywhere)
        blended = keep[:, None] * own + (1 - keep[:, None]) * spline
        out[b, :, HORIZONTAL] = torch.from_numpy(blended).to(out)
    out[:, keys] = targets.to(out)
    return out
