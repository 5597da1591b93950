"""Corrections at keyframes, shared by the sampler's refinement and the skeleton solve: a path moved to
pass through its keyed positions (correct_path: the paper's velocity-ratio rule) and the falloff of a
key's correction over the frames around it (falloff_weights)."""

from __future__ import annotations

import math

import torch

from keytween.errors import InputError


def correct_path(
    path: torch.Tensor, keys: list[int], target: torch.Tensor, mode: str = "velocity-ratio", eps: float = 1e-6
) -> tuple[torch.Tensor, torch.Tensor]:
    """A path (batch, frames, 3) moved to pass through target (keys, 3) at the frames `keys` (sorted);
    returns (path, weights (batch, frames, 3)).

    Segment i between keyframes n_{i-1} < n_i: the end-point error Δr = target_i − r_{n_i} is spread
    over the segment's velocities, w_{n,d} = |v_{n,d}| / Σ|v_{m,d}| (velocity-ratio; uniform when the sum
    is ~0 or mode='uniform'). Frames before the first keyframe move with it; frames after the last one
    keep their velocities.
    """
    if mode not in ("uniform", "velocity-ratio"):
        raise InputError(f"trajectory refinement mode must be uniform or velocity-ratio, got '{mode}'")
    batch, frames = path.shape[:2]
    weights = torch.zeros(batch, frames, 3, dtype=torch.float64, device=path.device)
    root = path.double()
    target = target.to(root)
    velocity = root[:, 1:] - root[:, :-1]
    out = root.clone()
    first = keys[0]
    out[:, : first + 1] = root[:, : first + 1] + (target[0] - root[:, first])[:, None]
    for i in range(1, len(keys)):
        start, end = keys[i - 1], keys[i]
        segment = velocity[:, start:end]  # velocities into frames start+1 .. end
        error = target[i] - (target[i - 1] + segment.sum(1))
        if mode == "velocity-ratio":
            magnitude = segment.abs()
            total = magnitude.sum(1, keepdim=True)
            uniform = torch.full_like(magnitude, 1.0 / (end - start))
            w = torch.where(total > eps * (end - start), magnitude / total.clamp_min(1e-30), uniform)
        else:
            w = torch.full_like(segment, 1.0 / (end - start))
        weights[:, start + 1 : end + 1] = w
        out[:, start + 1 : end + 1] = target[i - 1] + torch.cumsum(segment + w * error[:, None], dim=1)
        out[:, end] = target[i]  # exact, whatever the rounding of the cumulative sum
    last = keys[-1]
    if last + 1 < frames:
        out[:, last + 1 :] = target[-1] + torch.cumsum(velocity[:, last:], dim=1)
    return out, weights


def falloff_weights(keyed: torch.Tensor, radius: float) -> torch.Tensor:
    """(frames, frames) weights W[n, f] of keyframe f at frame n for one pattern of keyed frames
    (frames,) bool: a raised cosine 0.5 (1 + cos(pi |n - f| / h)) inside |n - f| < h, 0 outside, where
    on each side of f, h = min(radius, distance from f to the nearest other keyed frame on that side).
    So W[f, f] = 1 and every keyframe's weight is 0 at the other keyframes: a keyed frame keeps exactly
    its own correction; a key close to another on one side still fades out over `radius` on its other side."""
    frames = keyed.shape[0]
    index = torch.arange(frames, dtype=torch.float64, device=keyed.device)
    offset = index[:, None] - index[None, :]  # [n, f]: n - f
    distance = offset.abs()
    others = keyed[:, None] & keyed[None, :] & (distance > 0)
    after = torch.where(others & (offset > 0), distance, torch.inf).min(dim=0).values  # next key after f
    before = torch.where(others & (offset < 0), distance, torch.inf).min(dim=0).values  # previous key before f
    half_width = torch.where(offset > 0, after.clamp(max=radius)[None, :], before.clamp(max=radius)[None, :])
    ratio = distance / half_width.clamp(min=1e-9)
    weights = torch.where(ratio < 1, 0.5 * (1 + torch.cos(math.pi * ratio.clamp(max=1))), torch.zeros_like(ratio))
    return weights * keyed[None, :].to(weights.dtype)
