"""The smooth stage of the skeleton solve (smooth): the joints smoothed (the root path de-spiked, then
Whittaker smoothing and an optional bound on third differences, the pinned entries of isolated keyframes
weighing nothing), bone directions steadied where the network's bone collapses, and the result fitted to
the skeleton's bones (skeleton.inverse_kinematics). Also the smoothers the other stages use.

Its guarantee: a clip that FK made on the skeleton, with no jump of the root and no short bone, is fitted
back exactly when smoothing is 0 (tests/test_solve_stages.py)."""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, replace

import numpy as np
import torch
from scipy.linalg import solveh_banded

from keytween.skeleton import NUM_JOINTS, PARENTS, inverse_kinematics
from keytween.solve.stages import SolveState

# The third difference's coefficients: (D3 x)[r] = -x[r] + 3 x[r+1] - 3 x[r+2] + x[r+3].
THIRD_DIFFERENCE = np.array([-1.0, 3.0, -3.0, 1.0])


@dataclass(frozen=True)
class SmoothConfig:
    """Settings of the smooth stage."""

    smoothing: float = 16.0  # Whittaker weight on third differences (the network's frame-to-frame noise); 0: none
    max_jerk: float = math.inf  # m/s^3 per coordinate: third differences beyond it are smoothed away; inf: none
    # A root velocity this far (m/s) from the median of its neighbours is a jump no body makes (despike_path).
    root_jump: float = 1.5
    # A bone of the network's joints shorter than this fraction of the skeleton's bone gives a direction only
    # partly to be trusted (fully below trustless_bone of it): the network shrinks a forearm from 0.45 m to
    # 0.07 m and back within four frames, and the direction of so short a bone swings a fixed-length forearm
    # through a one-frame pop of the hand (steady_directions).
    short_bone: float = 0.5
    trustless_bone: float = 0.1


def smooth(state: SolveState, config: SmoothConfig) -> SolveState:
    """The state with its joints smoothed (smooth_joints), short bones steadied (steady_directions) and
    fitted to the skeleton: smoothed, rotations and root set."""
    smoothed = steady_directions(smooth_joints(state.joints, state.pinned, state.fps, config), state.offsets, config)
    rotations, root = inverse_kinematics(smoothed, state.offsets)
    return replace(state, smoothed=smoothed, rotations=rotations, root=root)


def _third_difference_band(frames: int, smoothing: float) -> np.ndarray:
    """Upper band storage (for solveh_banded / cholesky_banded) of smoothing * D3^T D3, D3 the
    (frames-3, frames) third difference: each row r of D3 adds c c^T (c = THIRD_DIFFERENCE) to the block
    of frames r..r+3, so the band is summed row by row in O(frames), never as a dense matrix."""
    band = np.zeros((4, frames))
    rows = frames - 3
    if rows > 0:
        c = THIRD_DIFFERENCE
        for a in range(4):
            for b in range(a, 4):
                band[3 - (b - a), b : b + rows] += c[a] * c[b]
    return smoothing * band


def third_difference(values: np.ndarray) -> np.ndarray:
    """D3 @ values for values (frames, channels): (frames - 3, channels), without forming D3."""
    return np.diff(values, n=3, axis=0)


def third_difference_transposed(rows: np.ndarray, frames: int) -> np.ndarray:
    """D3^T @ rows for rows (frames - 3, channels): (frames, channels), without forming D3 (which is
    frames x frames: 80 GB at the 100,000-frame limit)."""
    out = np.zeros((frames, *rows.shape[1:]), dtype=np.result_type(rows, np.float64))
    for offset, coefficient in enumerate(THIRD_DIFFERENCE):
        out[offset : offset + len(rows)] += coefficient * rows
    return out


def _by_weight_pattern(weights: np.ndarray):
    """(pattern (frames,), its columns) for each distinct column of weights (frames, channels), a column at a
    time by a digest of its bytes (np.unique over the transposed columns made copies of them all: 195 MB at the
    100,000-frame limit); each channel's solve is its own, so the order of the patterns changes nothing."""
    groups: dict[bytes, list[list[int]]] = {}
    for column in range(weights.shape[1]):
        values = np.ascontiguousarray(weights[:, column])
        same = groups.setdefault(hashlib.blake2b(values.tobytes(), digest_size=16).digest(), [])
        for members in same:
            if np.array_equal(weights[:, members[0]], values):
                members.append(column)
                break
        else:
            same.append([column])
    return [(weights[:, members[0]].copy(), np.array(members)) for same in groups.values() for members in same]


# Values (frames x channels) a banded solve works on at a time: a long motion's channels go a few at a time
# (each channel's solve is its own, so the numbers are the same), the temporaries a few MB each, not the
# 53 MB of all 66 channels at the 100,000-frame limit.
SOLVE_VALUES = 1 << 20


def _column_groups(columns: np.ndarray, frames: int) -> list[np.ndarray]:
    """columns in groups of at most SOLVE_VALUES // frames (at least one)."""
    size = max(1, SOLVE_VALUES // max(frames, 1))
    return [columns[start : start + size] for start in range(0, len(columns), size)]


def whittaker(values: np.ndarray, weights: np.ndarray, smoothing: float) -> np.ndarray:
    """Whittaker smoothing of values (frames, channels) with data weights (frames, channels) in [0, 1]:
    argmin_x sum w (x - y)^2 + smoothing * sum (third difference of x)^2, per channel (one banded solve
    per pattern of weights)."""
    if smoothing == 0 or len(values) < 4:
        return values.copy()
    band = _third_difference_band(len(values), smoothing)
    result = np.empty_like(values)
    for pattern, columns in _by_weight_pattern(weights):
        system = band.copy()
        system[-1] += pattern + 1e-12
        for group in _column_groups(columns, len(values)):
            result[:, group] = solveh_banded(system, pattern[:, None] * values[:, group], check_finite=False)
    return result


def smooth_envelope(need: np.ndarray, fixed: np.ndarray, window: int, smoothing: float) -> np.ndarray:
    """A correction need (frames,) >= 0 spread over the frames around: widened by a moving maximum over
    `window` frames either side, then Whittaker-smoothed with the `fixed` frames (frames,) held at 0
    (weight 1e9), and never below 0 (the pelvis drop of a plant, a foot's lift off the floor)."""
    padded = np.pad(need, window, mode="edge")
    widened = np.max(np.stack([padded[i : i + len(need)] for i in range(2 * window + 1)]), axis=0)
    weights = np.where(fixed, 1e9, 1.0)[:, None]
    return np.clip(whittaker(np.where(fixed, 0.0, widened)[:, None], weights, smoothing)[:, 0], 0.0, None)


def limit_jerk(
    values: np.ndarray, weights: np.ndarray, max_third: float, stiffness: float = 100.0, iterations: int = 50
) -> np.ndarray:
    """values (frames, channels) changed as little as possible (weighted by weights in [0, 1]) so that no
    third difference exceeds max_third in magnitude (a soft bound of the given stiffness): argmin_x
    sum w (x - y)^2 + stiffness * sum max(0, |D3 x| - max_third)^2 per channel, by alternating between
    z = clip(D3 x) and the banded solve (W + s D3'D3) x = W y + s D3' z. A signal whose third differences
    are all within the bound comes back exactly as it was. Memory and time are linear in frames (D3 is
    applied as differences, the system is banded)."""
    frames = len(values)
    if frames < 4 or not math.isfinite(max_third):
        return values.copy()
    from scipy.linalg import cho_solve_banded, cholesky_banded

    band = _third_difference_band(frames, stiffness)
    result = values.copy()
    for pattern, columns in _by_weight_pattern(weights):
        groups = _column_groups(columns, frames)  # solved a few at a time; the bound checked over all of them
        if _largest_third(result, groups) <= max_third:
            continue
        system = band.copy()
        system[-1] += pattern + 1e-12
        factor = cholesky_banded(system, check_finite=False)
        for _ in range(iterations):
            if _largest_third(result, groups) <= max_third * 1.01:
                break
            for group in groups:
                kept = third_difference_transposed(
                    np.clip(third_difference(result[:, group]), -max_third, max_third), frames
                )
                result[:, group] = cho_solve_banded(
                    (factor, False), pattern[:, None] * values[:, group] + stiffness * kept
                )
    return result


def _largest_third(values: np.ndarray, groups: list[np.ndarray]) -> float:
    """The largest third difference in size of values (frames, channels) over the columns of groups."""
    return max(float(np.abs(third_difference(values[:, group])).max()) for group in groups)


def smooth_joints(joints: torch.Tensor, pinned: torch.Tensor, fps: float, config: SmoothConfig) -> torch.Tensor:
    """Joints (batch, frames, 22, 3) smoothed: the root path, after its implausible jumps are taken out
    (despike_path), and the joints relative to it, by whittaker() with config.smoothing and then
    limit_jerk() with config.max_jerk. The pinned entries of a keyframe whose neighbouring frames do not
    pin the same joint get no weight (imputation sets them alone, so they jump)."""
    batch, frames = joints.shape[:2]
    if frames < 4:
        return joints.clone()
    keyed = pinned.numpy()
    before = np.zeros_like(keyed)
    before[1:] = keyed[:-1]
    after = np.zeros_like(keyed)
    after[:-1] = keyed[1:]
    isolated = keyed & ~before & ~after
    weights = np.repeat(np.where(isolated, 0.0, 1.0), 3, axis=1)  # (frames, 66)
    weights[:, :3] = 1.0  # the root: root keyframes are met by correct_path afterwards
    max_third = config.max_jerk / fps**3
    out = joints.clone()
    for b in range(batch):
        clip = joints[b].numpy()
        channels = np.concatenate(
            [despike_path(clip[:, 0], fps, config.root_jump), (clip[:, 1:] - clip[:, :1]).reshape(frames, -1)], 1
        )
        channels = limit_jerk(whittaker(channels, weights, config.smoothing), weights, max_third)
        root = channels[:, :3]
        out[b, :, 0] = torch.from_numpy(root)
        out[b, :, 1:] = torch.from_numpy(channels[:, 3:].reshape(frames, NUM_JOINTS - 1, 3) + root[:, None])
    return out


def smooth_through(path: torch.Tensor, keys: list[int], targets: torch.Tensor, smoothing: float) -> torch.Tensor:
    """Paths (batch, frames, 3) smoothed by whittaker() while passing exactly through targets (keys, 3) at
    the key frames: the velocity-ratio correction can put much of a segment's error into a few fast
    frames, and this spreads the kink it leaves."""
    if smoothing == 0 or path.shape[1] < 4:
        return path
    weights = np.ones((path.shape[1], 3))
    weights[keys] = 1e9
    out = path.clone()
    for b in range(path.shape[0]):
        out[b] = torch.from_numpy(whittaker(path[b].numpy(), weights, smoothing))
    out[:, keys] = targets.to(out)
    return out


def despike_path(
    path: np.ndarray, fps: float, root_jump: float = SmoothConfig.root_jump, window: int = 3
) -> np.ndarray:
    """A root path (frames, 3) whose frame-to-frame velocities that differ from the median of the
    2 * window + 1 velocities around it by more than root_jump m/s are replaced by that median (a Hampel
    filter), integrated again from the first frame. A path with no such jump comes back unchanged."""
    if len(path) < 3:
        return path.copy()
    velocity = np.diff(path, axis=0)
    count = len(velocity)
    # A full window everywhere, shifted inwards at the ends, so that a jump in the last frames is outvoted.
    size = min(count, 2 * window + 1)
    starts = np.clip(np.arange(count) - window, 0, count - size)
    median = np.median(velocity[starts[:, None] + np.arange(size)], axis=1)  # (count, 3)
    jumps = np.linalg.norm(velocity - median, axis=-1) * fps > root_jump
    if not jumps.any():
        return path.copy()
    velocity = np.where(jumps[:, None], median, velocity)
    return np.concatenate([path[:1], path[:1] + np.cumsum(velocity, axis=0)])


def steady_directions(joints: torch.Tensor, offsets: torch.Tensor, config: SmoothConfig) -> torch.Tensor:
    """Joints (batch, frames, 22, 3) whose bone directions, where a bone is short (below config.short_bone
    of its length in offsets (22, 3); not trusted at all below config.trustless_bone), lean towards the
    Whittaker-smoothed directions of that bone on the frames around, in which the short frames weigh
    little; elsewhere the directions are kept exactly.
    Each joint is rebuilt from its parent with the bone's own length, so only the directions
    inverse_kinematics reads change, and a clip with no short bone comes back unchanged."""
    batch, frames = joints.shape[:2]
    smoothing, short_bone, trustless_bone = config.smoothing, config.short_bone, config.trustless_bone
    if frames < 4 or smoothing == 0:
        return joints
    lengths = offsets.norm(dim=-1).numpy()[1:]  # (21,)
    parents = list(PARENTS[1:])
    out = joints.clone()
    for b in range(batch):
        clip = joints[b].numpy()
        bones = clip[:, 1:] - clip[:, parents]  # (frames, 21, 3)
        size = np.linalg.norm(bones, axis=-1)
        ratio = size / lengths
        if ratio.min() >= short_bone:
            continue
        trust = np.clip((ratio - trustless_bone) / (short_bone - trustless_bone), 0.0, 1.0) ** 2  # (frames, 21)
        direction = bones / np.maximum(size, 1e-9)[..., None]
        smooth = whittaker(
            direction.reshape(frames, -1), np.repeat(np.maximum(trust, 1e-3), 3, axis=1), smoothing
        ).reshape(frames, -1, 3)
        mixed = trust[..., None] * direction + (1 - trust[..., None]) * smooth
        mixed /= np.maximum(np.linalg.norm(mixed, axis=-1, keepdims=True), 1e-9)
        steady = np.where((ratio >= short_bone)[..., None], direction, mixed)
        rebuilt = clip.copy()
        for j in range(1, NUM_JOINTS):
            rebuilt[:, j] = rebuilt[:, PARENTS[j]] + size[:, j - 1, None] * steady[:, j - 1]
        out[b] = torch.from_numpy(rebuilt)
    return out
