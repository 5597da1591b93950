"""The skeleton solve: any motion's joints → a clean skeletal animation on one Skeleton that meets its keyframes.

The network (or another tool) gives world joints whose bones stretch, that pop to reach an imputed
keyframe for one frame, jitter and glide on the floor. solve() turns them into per-frame local
rotations plus a root path on a fixed Skeleton, in five steps:

1. Smooth: the root path loses its implausible jumps (despike_path), then a Whittaker smoother
   (penalised third differences, `smoothing`) and an optional bound on third differences (`max_jerk`,
   which leaves plausible motion exactly as it is) act on it and on the joints relative to it; the
   pinned entries of isolated keyframes get no weight, so the one-frame jump imputation leaves is not
   followed.
2. Fit: the smoothed joints' bone directions on the skeleton (skeleton.inverse_kinematics); root
   keyframes are met by correcting the root path between them in proportion to its speed (the
   paper's velocity-ratio rule, refinement.correct_path).
3. Reach: each pinned joint's displacement to its target is spread over `falloff` seconds around its
   keyframe with a raised cosine (refinement.falloff_weights: 1 at the keyframe, 0 at the joint's other
   keyframes); every frame that gets one is posed by damped Gauss-Newton over the root translation and
   every joint's rotation (reach_pose), the keyframes' own entries met to float precision, so the whole
   body bends towards a key over the frames around it.
4. Plant: foot contacts (the model's contact channels where given, else foot speed; and foot height)
   hold each ankle and toe at one place per contact, the correction fading out before and after;
   analytic two-bone IK of each leg meets those targets and keeps the feet above the floor. A leg with
   a keyframed knee, ankle or toe is left as it is at that frame.
5. Check: a keyframe joint no body with these bones can meet (with the other keyframes) is met as
   closely as it allows, the others exactly, and reported (KeyframeMiss).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np
import roma
import torch
from scipy.linalg import solveh_banded

from keytween.errors import InputError
from keytween.motion import Keyframes
from keytween.refinement import correct_path, falloff_weights
from keytween.skeleton import (
    CHILDREN,
    JOINT_NAMES,
    NUM_JOINTS,
    PARENTS,
    Skeleton,
    forward_kinematics,
    inverse_kinematics,
    rotation_between,
)

# Foot joints in the order of the contact channels: left ankle, left toe, right ankle, right toe.
FOOT_JOINTS = (7, 10, 8, 11)
# Each leg: hip, knee, ankle, toe joints.
LEGS = ((1, 4, 7, 10), (2, 5, 8, 11))
# How much a joint's rotation (or the root's translation, per metre) costs in the reach step: the limbs
# bend first, the spine and the whole body less, so a hand target is reached with the arm and a bend.
ROOT_TRANSLATION_COST = 8.0
JOINT_COST = {0: 6.0, 3: 3.0, 6: 3.0, 9: 3.0, 12: 3.0, 15: 3.0, 13: 2.0, 14: 2.0}
# A keyframe is met when its joints are within this distance of their targets (metres).
TOLERANCE = 1e-5


@dataclass(frozen=True)
class SolveConfig:
    """Settings of the skeleton solve (saved in reports)."""

    smoothing: float = 16.0  # Whittaker weight on third differences (the network's frame-to-frame noise); 0: none
    max_jerk: float = math.inf  # m/s^3 per coordinate: third differences beyond it are smoothed away; inf: none
    falloff: float = 0.5  # seconds around a keyframe over which the body reaches it
    contacts: bool = True  # plant feet while in contact
    contact_height: float = 0.05  # m above the floor (toes; ankles: plus their rest height over the toes)
    contact_speed: float = 1.0  # m/s: faster feet are not planted (the network's stance feet glide at 0.4-0.8)
    blend: float = 0.25  # seconds over which a plant blends in and out
    floor: float = 0.0  # height of the floor (m)
    reach_iterations: int = 30  # damped Gauss-Newton iterations per keyframe frame

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if isinstance(value, bool) or (name == "max_jerk" and value == math.inf):
                continue
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise InputError(f"solve setting {name} must be a finite number, got {value!r}")
            if name != "floor" and value < 0:
                raise InputError(f"solve setting {name} must be >= 0, got {value!r}")


@dataclass(frozen=True)
class KeyframeMiss:
    """A keyframe joint the skeleton cannot meet: where, and by how much (metres)."""

    frame: int
    joint: str
    distance: float

    def describe(self) -> str:
        """One line for the CLI and reports."""
        return (f"keyframe at frame {self.frame}: {self.joint} cannot be reached with this skeleton "
                f"(and the other keyframes); missed by {100 * self.distance:.1f} cm")  # fmt: skip


@dataclass
class SolveResult:
    """Skeletal animation of a batch: local rotations (batch, frames, 22, 3, 3), root path (batch, frames, 3),
    the joints FK gives (batch, frames, 22, 3), foot contacts (batch, frames, 4) and, per sample, the
    keyframe joints that could not be met (a list of one list for a single clip)."""

    rotations: np.ndarray
    root: np.ndarray
    joints: np.ndarray
    contacts: np.ndarray
    misses: list[list[KeyframeMiss]] = field(default_factory=list)


def solve(
    joints: np.ndarray | torch.Tensor,
    fps: float,
    skeleton: Skeleton | None = None,
    keyframes: Keyframes | None = None,
    contact_probabilities: np.ndarray | torch.Tensor | None = None,
    config: SolveConfig | None = None,
    contacts: np.ndarray | None = None,
) -> SolveResult:
    """The skeletal animation on `skeleton` (default: keytween's) closest to joints (frames, 22, 3) or
    (batch, frames, 22, 3) in world space, meeting every keyframe joint exactly where the skeleton can.

    contact_probabilities (batch, frames, 4) or (frames, 4): the model's foot-contact channels (left ankle,
    left toe, right ankle, right toe), refined by foot height and speed; None: contacts from foot height
    and speed alone. contacts (same shapes, bool): the contacts to hold, as they are (a motion's own,
    as keytween's NPZ stores them), instead of detecting any."""
    config = config or SolveConfig()
    skeleton = skeleton or Skeleton.default()
    data = torch.as_tensor(np.asarray(joints), dtype=torch.float64)
    single = data.ndim == 3
    if single:
        data = data[None]
    if data.ndim != 4 or data.shape[2:] != (NUM_JOINTS, 3) or data.shape[1] < 1:
        raise InputError(f"joints must have shape (frames, 22, 3) or (batch, frames, 22, 3), got {tuple(data.shape)}")
    if not torch.isfinite(data).all():
        raise InputError("joints contain NaN or infinite values")
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"fps must be a positive number, got {fps!r}")
    batch, frames = data.shape[:2]
    keyframes = keyframes if keyframes is not None else Keyframes.empty()
    keyframes.check_length(frames)
    contact_probabilities = _per_sample(contact_probabilities, batch, frames, np.float64)
    contacts = _per_sample(contacts, batch, frames, bool)
    targets, pinned = _dense_targets(keyframes, frames)
    offsets = skeleton.tensor()

    smoothed = _smooth(data, pinned, fps, config)
    rotations, root = inverse_kinematics(smoothed, offsets)
    root_keys = torch.nonzero(pinned[:, 0]).flatten().tolist()
    if root_keys:
        root, _ = correct_path(root, root_keys, targets[root_keys, 0])
        root = _smooth_through(root, root_keys, targets[root_keys, 0], config.smoothing)
    rotations, root = _reach(rotations, root, offsets, targets, pinned, fps, config)
    # The legs are solved in any case: with contacts off they only keep the feet above the floor.
    rotations, root, contacts = _plant(rotations, root, offsets, targets, pinned, contact_probabilities, contacts,
                                       fps, config)  # fmt: skip
    final = forward_kinematics(rotations, root, offsets)
    misses = [_misses(final[b], targets, pinned) for b in range(batch)]
    result = SolveResult(rotations.numpy(), root.numpy(), final.numpy(), contacts.numpy(), misses)
    if single:
        result = SolveResult(result.rotations[0], result.root[0], result.joints[0], result.contacts[0], misses)
    return result


def _per_sample(array, batch: int, frames: int, dtype) -> np.ndarray | None:
    """Per-frame foot values (frames, 4) or (batch, frames, 4) as (batch, frames, 4)."""
    if array is None:
        return None
    array = np.asarray(array, dtype)
    if array.ndim == 2:
        array = array[None]
    if array.shape[0] != batch or array.shape[1] < frames or array.shape[2:] != (4,):
        raise InputError(f"foot contacts must have shape ({batch}, {frames}, 4), got {array.shape}")
    return array[:, :frames]


def _dense_targets(keyframes: Keyframes, frames: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Targets (frames, 22, 3) and the pinned mask (frames, 22)."""
    positions, mask, _, _ = keyframes.dense(frames)
    return torch.as_tensor(positions, dtype=torch.float64), torch.as_tensor(mask)


def _misses(joints: torch.Tensor, targets: torch.Tensor, pinned: torch.Tensor) -> list[KeyframeMiss]:
    distance = (joints - targets).norm(dim=-1)
    bad = pinned & (distance > 1e-4)
    return [KeyframeMiss(int(f), JOINT_NAMES[int(j)], float(distance[f, j])) for f, j in torch.nonzero(bad).tolist()]


# ------------------------------------------------------------------------------------------ smoothing
def _third_difference_band(frames: int, smoothing: float) -> np.ndarray:
    """Upper band storage (for solveh_banded / cholesky_banded) of smoothing * D3^T D3, D3 the
    (frames-3, frames) third difference."""
    d = np.diff(np.eye(frames), n=3, axis=0)
    gram = smoothing * d.T @ d
    band = np.zeros((4, frames))
    for k in range(4):
        band[3 - k, k:] = np.diagonal(gram, offset=k)
    return band


def _by_weight_pattern(weights: np.ndarray):
    """(pattern (frames,), its columns) for each distinct column of weights (frames, channels)."""
    patterns, inverse = np.unique(weights.T, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    return [(pattern, np.flatnonzero(inverse == p)) for p, pattern in enumerate(patterns)]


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
        result[:, columns] = solveh_banded(system, pattern[:, None] * values[:, columns], check_finite=False)
    return result


def limit_jerk(values: np.ndarray, weights: np.ndarray, max_third: float, stiffness: float = 100.0,
               iterations: int = 50) -> np.ndarray:  # fmt: skip
    """values (frames, channels) changed as little as possible (weighted by weights in [0, 1]) so that no
    third difference exceeds max_third in magnitude (a soft bound of the given stiffness): argmin_x
    sum w (x - y)^2 + stiffness * sum max(0, |D3 x| - max_third)^2 per channel, by alternating between
    z = clip(D3 x) and the banded solve (W + s D3'D3) x = W y + s D3' z. A signal whose third differences
    are all within the bound comes back exactly as it was."""
    frames = len(values)
    if frames < 4 or not math.isfinite(max_third):
        return values.copy()
    from scipy.linalg import cho_solve_banded, cholesky_banded

    d3 = np.diff(np.eye(frames), n=3, axis=0)
    band = _third_difference_band(frames, stiffness)
    result = values.copy()
    for pattern, columns in _by_weight_pattern(weights):
        x = values[:, columns]
        if np.abs(d3 @ x).max() <= max_third:
            continue
        system = band.copy()
        system[-1] += pattern + 1e-12
        factor = cholesky_banded(system, check_finite=False)
        data = pattern[:, None] * x
        for _ in range(iterations):
            third = d3 @ x
            if np.abs(third).max() <= max_third * 1.01:
                break
            x = cho_solve_banded((factor, False), data + stiffness * (d3.T @ np.clip(third, -max_third, max_third)))
        result[:, columns] = x
    return result


def _smooth(joints: torch.Tensor, pinned: torch.Tensor, fps: float, config: SolveConfig) -> torch.Tensor:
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
        channels = np.concatenate([despike_path(clip[:, 0], fps), (clip[:, 1:] - clip[:, :1]).reshape(frames, -1)], 1)
        channels = limit_jerk(whittaker(channels, weights, config.smoothing), weights, max_third)
        root = channels[:, :3]
        out[b, :, 0] = torch.from_numpy(root)
        out[b, :, 1:] = torch.from_numpy(channels[:, 3:].reshape(frames, NUM_JOINTS - 1, 3) + root[:, None])
    return out


def _smooth_through(path: torch.Tensor, keys: list[int], targets: torch.Tensor, smoothing: float) -> torch.Tensor:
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


# A root velocity this far (m/s) from the median of its neighbours is a jump no body makes.
ROOT_JUMP = 1.5


def despike_path(path: np.ndarray, fps: float, window: int = 3) -> np.ndarray:
    """A root path (frames, 3) whose frame-to-frame velocities that differ from the median of the
    2 * window + 1 velocities around it by more than ROOT_JUMP m/s are replaced by that median (a Hampel
    filter), integrated again from the first frame. A path with no such jump comes back unchanged."""
    if len(path) < 3:
        return path.copy()
    velocity = np.diff(path, axis=0)
    count = len(velocity)
    # A full window everywhere, shifted inwards at the ends, so that a jump in the last frames is outvoted.
    size = min(count, 2 * window + 1)
    starts = np.clip(np.arange(count) - window, 0, count - size)
    median = np.stack([np.median(velocity[start : start + size], axis=0) for start in starts])
    jumps = np.linalg.norm(velocity - median, axis=-1) * fps > ROOT_JUMP
    if not jumps.any():
        return path.copy()
    velocity = np.where(jumps[:, None], median, velocity)
    return np.concatenate([path[:1], path[:1] + np.cumsum(velocity, axis=0)])


# -------------------------------------------------------------------------------------------- reach
def _world_rotations(rotations: torch.Tensor) -> list[torch.Tensor]:
    world = [rotations[..., 0, :, :]]
    for j in range(1, NUM_JOINTS):
        world.append(world[PARENTS[j]] @ rotations[..., j, :, :])
    return world


def _descendants() -> torch.Tensor:
    """(22, 22) bool: [k, j] when joint k lies below joint j (k != j)."""
    below = torch.zeros(NUM_JOINTS, NUM_JOINTS, dtype=torch.bool)
    for k in range(NUM_JOINTS):
        a = PARENTS[k]
        while a >= 0:
            below[k, a] = True
            a = PARENTS[a]
    return below


_BELOW = _descendants()
# Joints whose rotation moves some other joint (leaves move nothing).
_MOVERS = [j for j in range(NUM_JOINTS) if CHILDREN[j]]


def _skew(v: torch.Tensor) -> torch.Tensor:
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    zero = torch.zeros_like(x)
    return torch.stack([torch.stack([zero, -z, y], -1), torch.stack([z, zero, -x], -1),
                        torch.stack([-y, x, zero], -1)], -2)  # fmt: skip


def reach_pose(
    rotations: torch.Tensor,
    root: torch.Tensor,
    offsets: torch.Tensor,
    targets: torch.Tensor,
    importance: torch.Tensor,
    iterations: int = 30,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Poses (n, 22, 3, 3) local rotations and (n, 3) roots changed as little as possible (in the costs of
    ROOT_TRANSLATION_COST / JOINT_COST) so that FK meets targets (n, 22, 3) wherever importance (n, 22) is
    above 0. Entries of importance 1 are hard: after a first solve that trades every target off by its
    importance, a second one from there meets the hard ones alone, exactly. Where they still miss, the
    entry missed most is out of reach: it is left out and the others are met from the pose that went as
    far as it could towards all of them (repeated for up to MAX_DROPPED entries)."""
    if rotations.shape[0] == 0 or not bool((importance > 0).any()):
        return rotations, root
    hard = (importance >= 1).to(torch.float64)
    if bool(((importance > 0) & (importance < 1)).any()):
        # A compromise never converges to zero: a few steps give the hard pass its starting pose.
        rotations, root = _gauss_newton(rotations, root, offsets, targets, importance.to(torch.float64),
                                        max(1, iterations // 3))  # fmt: skip
    reached_rotations, reached_root = _gauss_newton(rotations, root, offsets, targets, hard, iterations)
    # A pose that still misses may sit in a local minimum: start it again from the inverse kinematics of
    # its joints with the pinned ones moved onto their targets, and keep whichever start meets more.
    distance = (targets - forward_kinematics(reached_rotations, reached_root, offsets)).norm(dim=-1)
    stuck = torch.nonzero(((distance > TOLERANCE) & (hard > 0)).any(-1)).flatten()
    if len(stuck):
        moved = torch.where(hard[stuck, :, None] > 0, targets[stuck],
                            forward_kinematics(reached_rotations[stuck], reached_root[stuck], offsets))  # fmt: skip
        start_rotations, start_root = inverse_kinematics(moved, offsets)
        best = (distance[stuck] * hard[stuck]).sum(-1)
        for turn in RESTART_TURNS:
            # The same start with the whole body turned about the pelvis: pins that leave the pelvis one
            # degree of freedom can hold a near-solution on the wrong side of it.
            turned = start_rotations.clone()
            turned[:, 0] = roma.rotvec_to_rotmat(torch.tensor(turn, dtype=torch.float64)) @ turned[:, 0]
            again_rotations, again_root = _gauss_newton(turned, start_root, offsets, targets[stuck], hard[stuck],
                                                        iterations)  # fmt: skip
            again = (targets[stuck] - forward_kinematics(again_rotations, again_root, offsets)).norm(dim=-1)
            score = (again * hard[stuck]).sum(-1)
            better = score < best
            reached_rotations[stuck[better]] = again_rotations[better]
            reached_root[stuck[better]] = again_root[better]
            best = torch.minimum(best, score)
            if bool((best < TOLERANCE).all()):
                break
    met_rotations, met_root, weight = reached_rotations, reached_root, hard
    for _ in range(MAX_DROPPED):
        distance = (targets - forward_kinematics(met_rotations, met_root, offsets)).norm(dim=-1)
        missing = ((distance > TOLERANCE) & (weight > 0)).any(-1)
        if not missing.any():
            break
        # The entry missed the most in each pose that misses is the one out of reach: leave it out and
        # meet the others from the pose that went as far as it could towards every target.
        worst = torch.where(weight > 0, distance, -1.0).argmax(-1)
        weight = weight.clone()
        weight[torch.nonzero(missing).flatten(), worst[missing]] = 0.0
        met_rotations, met_root = _gauss_newton(reached_rotations, reached_root, offsets, targets, weight, iterations)
    return met_rotations, met_root


def _gauss_newton(rotations, root, offsets, targets, weight, iterations: int):
    """Damped Gauss-Newton (Levenberg-Marquardt) on the root translation and a rotation vector per joint,
    minimising the weighted squared distances of FK's joints to targets plus the cost-weighted change;
    each pose stops once it has converged (the others go on)."""
    n = rotations.shape[0]
    cost = torch.ones(3 + 3 * len(_MOVERS), dtype=torch.float64)
    cost[:3] = ROOT_TRANSLATION_COST
    for i, j in enumerate(_MOVERS):
        cost[3 + 3 * i : 6 + 3 * i] = JOINT_COST.get(j, 1.0)
    scale = cost.rsqrt()
    all_rows = weight.repeat_interleave(3, dim=1)  # (n, 66)
    damping = torch.full((n,), 1e-3, dtype=torch.float64)
    rotations, root = rotations.clone(), root.clone()
    joints = forward_kinematics(rotations, root, offsets)
    error = ((targets - joints).reshape(n, -1) * all_rows).square().sum(-1)
    for _ in range(iterations):
        active = torch.nonzero(error >= (1e-2 * TOLERANCE) ** 2).flatten()
        if len(active) == 0:
            break
        m = len(active)
        rot, rt, pos, rows = rotations[active], root[active], joints[active], all_rows[active]
        residual = (targets[active] - pos).reshape(m, -1) * rows
        world = torch.stack(_world_rotations(rot), dim=1)  # (m, 22, 3, 3)
        jacobian = torch.zeros(m, NUM_JOINTS, 3, 3 + 3 * len(_MOVERS), dtype=torch.float64)
        jacobian[:, :, :, :3] = torch.eye(3, dtype=torch.float64)
        for i, j in enumerate(_MOVERS):
            # d joint_k / d rotation vector of joint j: -[p_k - p_j]x G_j for k below j (0 elsewhere).
            block = -_skew(pos - pos[:, j : j + 1]) @ world[:, j : j + 1]  # (m, 22, 3, 3)
            jacobian[:, :, :, 3 + 3 * i : 6 + 3 * i] = block * _BELOW[:, j, None, None].to(block)
        scaled = jacobian.reshape(m, NUM_JOINTS * 3, -1) * rows[..., None] * scale
        normal = scaled.transpose(-1, -2) @ scaled
        system = normal + damping[active, None, None] * torch.eye(normal.shape[-1], dtype=torch.float64)
        step = torch.linalg.solve(system, (scaled.transpose(-1, -2) @ residual[..., None]))[..., 0] * scale
        step = step.clamp(-0.5, 0.5)
        trial_root = rt + step[:, :3]
        trial = rot.clone()
        trial[:, _MOVERS] = rot[:, _MOVERS] @ roma.rotvec_to_rotmat(step[:, 3:].reshape(m, len(_MOVERS), 3))
        trial_joints = forward_kinematics(trial, trial_root, offsets)
        trial_error = ((targets[active] - trial_joints).reshape(m, -1) * rows).square().sum(-1)
        better = trial_error < error[active]
        keep = active[better]
        rotations[keep], root[keep], joints[keep] = trial[better], trial_root[better], trial_joints[better]
        error[keep] = trial_error[better]
        damping[active] = torch.where(better, damping[active] * 0.3, damping[active] * 10).clamp(1e-12, 1e8)
    return rotations, root


# Turns (rotation vectors, radians) of the pelvis from which reach_pose starts a pose again that missed.
RESTART_TURNS: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 0.0, 1.0),
    (0.0, 0.0, -1.0), (0.0, 3.1, 0.0),
)  # fmt: skip
# How many unreachable entries of one pose reach_pose leaves out, one at a time, to meet the others.
MAX_DROPPED = 4
# Importance of the in-between targets that carry a keyframe's displacement to the frames around it.
SOFT = 0.05


def _reach(rotations, root, offsets, targets, pinned, fps: float, config: SolveConfig):
    """Each pinned joint's displacement to its target (from the fitted motion, at its keyframe) spread to
    the frames around with a raised cosine per joint (refinement.falloff_weights: 1 at the joint's
    keyframes, 0 at its other keyframes); every frame that gets one is posed by reach_pose, the
    keyframes' own entries as hard targets and the spread ones as soft, so the body reaches over the
    whole window with the whole chain."""
    if not pinned.any():
        return rotations, root
    batch, frames = rotations.shape[:2]
    own = forward_kinematics(rotations, root, offsets)  # (batch, frames, 22, 3)
    displacement = torch.where(pinned[..., None], targets - own, torch.zeros_like(own))
    spread = torch.zeros_like(own)
    reached = torch.zeros(frames, NUM_JOINTS, dtype=torch.bool)
    radius = config.falloff * fps
    for j in torch.nonzero(pinned.any(0)).flatten().tolist():
        weights = falloff_weights(pinned[:, j], radius)  # (frames, frames)
        spread[:, :, j] = torch.einsum("tf,bfc->btc", weights, displacement[:, :, j])
        reached[:, j] = weights.sum(-1) > 0
    goal = own + spread
    goal[..., 1] = goal[..., 1].clamp_min(config.floor)  # a displacement spread past its key stays above the floor
    goal = torch.where(pinned[..., None], targets, goal)  # exact targets, whatever the rounding of the spread
    importance = torch.where(pinned, 1.0, torch.where(reached, SOFT, 0.0))
    posed = torch.nonzero(reached.any(-1)).flatten()
    n = len(posed)
    start_rot = rotations[:, posed].reshape(batch * n, NUM_JOINTS, 3, 3)
    start_root = root[:, posed].reshape(batch * n, 3)
    new_rot, new_root = reach_pose(start_rot, start_root, offsets, goal[:, posed].reshape(batch * n, NUM_JOINTS, 3),
                                   importance[posed].repeat(batch, 1), config.reach_iterations)  # fmt: skip
    rotations, root = rotations.clone(), root.clone()
    rotations[:, posed] = new_rot.reshape(batch, n, NUM_JOINTS, 3, 3)
    root[:, posed] = new_root.reshape(batch, n, 3)
    return rotations, root


# -------------------------------------------------------------------------------------------- plant
def _segments(flags: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) runs of True in a 1-D bool array."""
    padded = np.concatenate([[False], flags, [False]])
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def _clean_contacts(flags: np.ndarray) -> np.ndarray:
    """Contacts with one-frame gaps filled and one-frame contacts dropped."""
    flags = flags.copy()
    for start, end in _segments(~flags):
        if end - start == 1 and start > 0 and end < len(flags):
            flags[start:end] = True
    for start, end in _segments(flags):
        if end - start == 1:
            flags[start:end] = False
    return flags


def detect_contacts(
    joints: np.ndarray, fps: float, skeleton: Skeleton, probabilities: np.ndarray | None, config: SolveConfig
) -> np.ndarray:
    """Foot contacts (frames, 4) of one clip (frames, 22, 3): low (within contact_height of the floor,
    ankles measured over their rest height above the toes), no faster than contact_speed (horizontally),
    and, where the model's contact channels are given (probabilities (frames, 4)), above 0.5 there."""
    ankle_over_toe = max(0.0, -float(skeleton.offsets[10, 1]))
    feet = joints[:, list(FOOT_JOINTS)]  # (frames, 4, 3)
    height = feet[..., 1] - config.floor
    limit = np.array([config.contact_height + ankle_over_toe, config.contact_height] * 2)
    step = np.linalg.norm(np.diff(feet[..., [0, 2]], axis=0), axis=-1) * fps
    speed = np.concatenate([step[:1], (step[1:] + step[:-1]) / 2, step[-1:]]) if len(step) else np.zeros_like(height)
    contacts = (height < limit) & (speed <= config.contact_speed)
    if probabilities is not None:
        contacts &= np.asarray(probabilities, np.float64)[: len(joints)] > 0.5
    return np.stack([_clean_contacts(contacts[:, k]) for k in range(4)], axis=1)


# A foot counts as held at its plant when the leg put it this close (m) to its target.
HELD = 1e-3
# A planted foot may stray this far (m) from its place: closer frames are left as they are, so a motion
# whose feet are already planted comes back unchanged.
PLANT_SLACK = 0.004


def _beyond(offset: np.ndarray, slack: float) -> np.ndarray:
    """Offsets (..., 3) shortened by `slack` (0 within it): what brings a point to within slack of its goal."""
    length = np.linalg.norm(offset, axis=-1, keepdims=True)
    return offset * np.clip(1 - slack / np.maximum(length, 1e-12), 0, None)


def _plant_targets(
    feet: np.ndarray, contacts: np.ndarray, free: np.ndarray, blend: int, floor: float, keys: np.ndarray,
    keyed: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """Targets (frames, 3) of one foot joint with its own path feet (frames, 3): held at one place per
    contact (the median over the contact, not below the floor); before and after a contact the
    correction it needed at its first and last frame fades out with a smoothstep over `blend` frames, so a
    foot that is already still is left as it is and the targets never jump. A contact that holds a
    keyframe of this joint (keyed (frames,), keys (frames, 3)) is held at that keyframe. Frames where
    `free` is False keep their own position."""
    frames = len(feet)
    correction = np.zeros((frames, 3))
    for start, end in _segments(contacts):
        held = np.flatnonzero(keyed[start:end])
        place = keys[start + held[0]].copy() if len(held) else np.median(feet[start:end], axis=0)
        if not len(held):
            place[1] = max(place[1], floor)
        correction[start:end] = _beyond(place - feet[start:end], PLANT_SLACK)
        for t, edge in [(t, start) for t in range(max(0, start - blend), start)] + [
            (t, end - 1) for t in range(end, min(frames, end + blend))
        ]:
            if contacts[t]:
                continue
            x = 1.0 - abs(t - edge) / (blend + 1)
            correction[t] += x * x * (3 - 2 * x) * correction[edge]
    target = feet + correction
    target[:, 1] = np.maximum(target[:, 1], floor)
    return np.where(free[:, None], target, feet)


def _two_bone(hip, knee, ankle, target, upper: float, lower: float, side_axis):
    """World rotations (..., 3, 3) to apply at the hip and at the knee so that the ankle reaches the target
    (as near as the leg's length allows), bending in the leg's current plane; a straight leg bends about
    side_axis (..., 3), the thigh's own left-right axis."""
    eps = 1e-9

    def unit(v):
        return v / v.norm(dim=-1, keepdim=True).clamp_min(eps)

    def angle(u, v):
        return torch.acos((unit(u) * unit(v)).sum(-1).clamp(-1.0, 1.0))

    reach = (target - hip).norm(dim=-1).clamp(abs(upper - lower) + 1e-6, upper + lower - 1e-6)
    bend_now = angle(ankle - hip, knee - hip)
    knee_now = angle(hip - knee, ankle - knee)
    bend_new = torch.acos(((lower**2 - upper**2 - reach**2) / (-2 * upper * reach)).clamp(-1.0, 1.0))
    knee_new = torch.acos(((reach**2 - upper**2 - lower**2) / (-2 * upper * lower)).clamp(-1.0, 1.0))
    # Turning about cross(ankle - hip, knee - hip) by a positive angle opens the bend. A (nearly) straight
    # leg has no plane of its own: it bends as a knee does, forwards, about minus the thigh's left axis.
    plane = torch.linalg.cross(ankle - hip, knee - hip, dim=-1)
    straight = plane.norm(dim=-1, keepdim=True) < 1e-3 * upper * lower
    axis = torch.where(straight, -unit(side_axis), unit(plane))
    swing_axis = torch.linalg.cross(ankle - hip, target - hip, dim=-1)
    swing_ok = swing_axis.norm(dim=-1, keepdim=True) > 1e-9
    swing_axis = torch.where(swing_ok, unit(swing_axis), axis)
    swing = torch.where(swing_ok[..., 0], angle(ankle - hip, target - hip), torch.zeros_like(reach))
    at_hip = roma.rotvec_to_rotmat(swing_axis * swing[..., None]) @ roma.rotvec_to_rotmat(
        axis * (bend_new - bend_now)[..., None]
    )
    at_knee = roma.rotvec_to_rotmat(axis * (knee_new - knee_now)[..., None])
    return at_hip, at_knee


# The most (radians) the foot turns at the ankle in one frame to point its toe at a plant: a toe target
# farther round than this is a plant the foot has already left.
MAX_FOOT_TURN = math.radians(45.0)


def _plant(rotations, root, offsets, targets, pinned, probabilities, given, fps: float, config: SolveConfig):
    """Legs moved by two-bone IK so that planted feet stay where they are and no foot goes below the floor;
    where a planted foot lies beyond its leg's reach the pelvis is lowered (smoothly) until it does not.
    Returns rotations, root and the contacts the legs held."""
    batch, frames = rotations.shape[:2]
    joints = forward_kinematics(rotations, root, offsets).numpy()
    skeleton = Skeleton(offsets.numpy())
    lengths = skeleton.bone_lengths()
    ankle_over_toe = max(0.0, -float(skeleton.offsets[10, 1]))
    contacts = np.zeros((batch, frames, 4), dtype=bool)
    blend = max(1, round(config.blend * fps))
    rotations, root = rotations.clone(), root.clone()
    for b in range(batch):
        if config.contacts and given is not None:
            contacts[b] = given[b]
        elif config.contacts:
            probability = None if probabilities is None else probabilities[b]
            contacts[b] = detect_contacts(joints[b], fps, skeleton, probability, config)
        goals = []
        for side, (_, knee, ankle, toe) in enumerate(LEGS):
            free = ~pinned[:, [knee, ankle, toe]].any(-1).numpy()
            # The ankle joint stays half its rest height (over the toes) above the floor, the toes on it.
            floors = {ankle: config.floor + 0.5 * ankle_over_toe, toe: config.floor}
            ankle_target, toe_target = [
                _plant_targets(
                    joints[b, :, joint],
                    contacts[b, :, 2 * side + k],
                    free,
                    blend,
                    floors[joint],
                    targets[:, joint].numpy(),
                    pinned[:, joint].numpy(),
                )
                for k, joint in enumerate((ankle, toe))
            ]
            # A planted toe with a lifting heel: the ankle turns about the toe, keeping the foot's length.
            around_toe = toe_target + lengths[toe] * _normalise(ankle_target - toe_target)
            toe_held = _plant_weight(contacts[b, :, 2 * side + 1], blend) * (
                1 - _plant_weight(contacts[b, :, 2 * side], blend)
            )
            ankle_target = ankle_target + (toe_held * free)[:, None] * (around_toe - ankle_target)
            goals.append((free, ankle_target, toe_target))
        drop = _pelvis_drop(joints[b], [goal[1] for goal in goals], lengths, pinned.any(-1).numpy())
        root[b, :, 1] -= torch.from_numpy(drop)
        for side, (free, ankle_target, toe_target) in enumerate(goals):
            ankle, toe = LEGS[side][2:]
            rotations[b] = _leg_ik(rotations[b], root[b], offsets, LEGS[side], torch.from_numpy(ankle_target),
                                   torch.from_numpy(toe_target), torch.from_numpy(free), config.floor)  # fmt: skip
            # A contact counts only where the leg could hold the foot there (the result's own contacts).
            posed = forward_kinematics(rotations[b], root[b], offsets).numpy()
            for k, (joint, goal) in enumerate(((ankle, ankle_target), (toe, toe_target))):
                held = np.linalg.norm(posed[:, joint] - goal, axis=-1) < HELD
                contacts[b, :, 2 * side + k] &= held
    return rotations, root, torch.from_numpy(contacts)


# How much of the leg's full length (thigh + shin) a plant may use: a knee is never quite straight.
REACH = 0.995
# How far (m) the pelvis may be lowered to reach a planted foot.
MAX_DROP = 0.15


def _pelvis_drop(joints: np.ndarray, ankle_targets: list[np.ndarray], lengths: np.ndarray,
                 keyed: np.ndarray) -> np.ndarray:  # fmt: skip
    """How far (frames,) to lower the pelvis of a clip (frames, 22, 3) so that each leg reaches its ankle
    target: the largest need of the two legs, spread over the frames around (a moving maximum, then
    Whittaker smoothing), at most MAX_DROP, and 0 at keyframe frames (keyed (frames,)), which stay exact."""
    need = np.zeros(len(joints))
    for (hip, knee, ankle, _), target in zip(LEGS, ankle_targets, strict=True):
        reach = REACH * (lengths[knee] + lengths[ankle])
        offset = target - joints[:, hip]
        across = np.linalg.norm(offset[:, [0, 2]], axis=-1)
        fits = across < reach
        height = np.sqrt(np.clip(reach**2 - across**2, 0, None))
        need = np.maximum(need, np.where(fits, np.clip(-offset[:, 1] - height, 0, None), 0.0))
    if not need.any():
        return need
    window = 2
    padded = np.pad(need, window, mode="edge")
    widened = np.max(np.stack([padded[i : i + len(need)] for i in range(2 * window + 1)]), axis=0)
    weights = np.where(keyed, 1e9, 1.0)[:, None]
    smooth = whittaker(np.where(keyed, 0.0, widened)[:, None], weights, 16.0)[:, 0]
    return np.clip(smooth, 0.0, MAX_DROP) * ~keyed


def _plant_weight(contacts: np.ndarray, blend: int) -> np.ndarray:
    weight = np.zeros(len(contacts))
    for start, end in _segments(contacts):
        for t in range(max(0, start - blend), min(len(contacts), end + blend)):
            if start <= t < end:
                w = 1.0
            else:
                gap = start - t if t < start else t - end + 1
                x = 1.0 - gap / (blend + 1)
                w = x * x * (3 - 2 * x)
            weight[t] = max(weight[t], w)
    return weight


def _normalise(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def _leg_chain(parent_world, hip_position, local, offsets, leg):
    """World rotations and positions of a leg's hip, knee, ankle and toe joints from the hip's parent's
    world rotation (frames, 3, 3), the hip position (frames, 3) and the leg's local rotations
    {joint: (frames, 3, 3)}: forward kinematics of the leg alone (the rest of the body does not move)."""
    hip, knee, ankle, toe = leg
    world, position = {}, {hip: hip_position}
    world[hip] = parent_world @ local[hip]
    for parent, child in ((hip, knee), (knee, ankle), (ankle, toe)):
        position[child] = position[parent] + (world[parent] @ offsets[child, :, None])[..., 0]
        if child != toe:
            world[child] = world[parent] @ local[child]
    return world, position


def _leg_ik(rotations, root, offsets, leg, ankle_target, toe_target, free, floor: float):
    """One clip's local rotations (frames, 22, 3, 3) with one leg posed to reach the ankle and toe targets,
    at the frames where `free` (frames,) is True; a toe still below the floor is then lifted onto it by
    turning the foot about the ankle."""
    hip, knee, ankle, toe = leg
    body = _world_rotations(rotations)
    parent_world = body[PARENTS[hip]]
    hip_position = forward_kinematics(rotations, root, offsets)[:, hip]
    local = {joint: rotations[:, joint] for joint in (hip, knee, ankle)}
    world, position = _leg_chain(parent_world, hip_position, local, offsets, leg)
    lengths = offsets.norm(dim=-1)
    at_hip, at_knee = _two_bone(position[hip], position[knee], position[ankle], ankle_target,
                                float(lengths[knee]), float(lengths[ankle]), world[hip][..., 0])  # fmt: skip
    local[hip] = parent_world.transpose(-1, -2) @ at_hip @ world[hip]
    local[knee] = world[hip].transpose(-1, -2) @ at_knee @ world[hip] @ local[knee]
    # The foot: turned at the ankle so the toe points at its target.
    world, position = _leg_chain(parent_world, hip_position, local, offsets, leg)
    turn = roma.rotmat_to_rotvec(rotation_between(position[toe] - position[ankle], toe_target - position[ankle]))
    size = turn.norm(dim=-1, keepdim=True)
    turn = roma.rotvec_to_rotmat(turn * (MAX_FOOT_TURN / size.clamp_min(MAX_FOOT_TURN)))
    local[ankle] = world[knee].transpose(-1, -2) @ turn @ world[ankle]
    world, position = _leg_chain(parent_world, hip_position, local, offsets, leg)
    below = (position[toe][:, 1] < floor) & (position[ankle][:, 1] >= floor)
    if below.any():
        # The same horizontal direction, the toe on the floor: the smallest turn that lifts it there.
        foot = position[toe] - position[ankle]
        length = foot.norm(dim=-1)
        drop = torch.maximum(floor - position[ankle][:, 1], 1e-9 - length)
        flat = foot * torch.tensor([1.0, 0.0, 1.0], dtype=foot.dtype)
        across = (length**2 - drop**2).clamp_min(0).sqrt()
        lifted = flat / flat.norm(dim=-1, keepdim=True).clamp_min(1e-9) * across[:, None]
        lifted[:, 1] = drop
        lifted_rotation = world[knee].transpose(-1, -2) @ rotation_between(foot, lifted) @ world[ankle]
        local[ankle] = torch.where(below[:, None, None], lifted_rotation, local[ankle])
    out = rotations.clone()
    for joint in (hip, knee, ankle):
        out[:, joint] = torch.where(free[:, None, None], local[joint], rotations[:, joint])
    return out


def choose_skeleton(keyframes: Keyframes | None, given: Skeleton | None = None) -> Skeleton:
    """The skeleton a solve poses: the one given; else the one measured from the full-pose keyframes
    (Skeleton.from_joints over all of them); else keytween's default."""
    if given is not None:
        return given
    if keyframes is not None and len(keyframes):
        full = keyframes.joint_mask.all(axis=1)
        if full.any():
            return Skeleton.from_joints(keyframes.positions[full])
    return Skeleton.default()
