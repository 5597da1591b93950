"""The benchmark's metrics of motions (docs/evaluation.md, "Metrics (columns)"): keyframe errors, foot skating,
jitter, bone lengths and foot glide (those of evaluator embeddings: keytween.metrics_embedding).

Conventions: world joints in metres, Y up, the ground at y = 0. The library returns SI units (metres,
m/s, m/s^3); report tables convert (x100 for cm). Every metric that involves time takes the clip's fps.

Joint arguments are one clip (frames, 22, 3), a batch (batch, frames, 22, 3) or a list (or tuple) of
clips of any lengths; NumPy arrays or torch tensors (any device, with or without grad). One clip gives
a float, a batch or a list gives one value per clip, shape (batch,). Per-clip values are means over
that clip; to pool over a test set weighted by entries, use keyframe_distances / FootContactTrace.

What the field does, and where we differ (the field's variants themselves, each named after its source,
are in keytween.metrics_field):
- Keyframe error: OmniControl/CondMDI's mean distance over the constrained entries. KPE aligns the
  root, KRE is the root alone (the paper's ablation table; its exact alignment is not published).
- Skating ratio: GMD's calculate_skating_ratio (copied into OmniControl, MaskControl, CondMDI): toe
  joints 10, 11; a step t -> t+1 skates when the toe is below 0.05 m in both frames and its horizontal
  speed exceeds 0.5 m/s both at that step and averaged over 5 steps; a step counts when either foot
  skates; the ratio is over the frames-1 steps. Differences: that code fixes fps = 20 (30 fps data
  then reads 2/3 of its real speeds) where we take the fps, and its window is 5 frames where ours is
  0.25 s (5 frames at 20 fps); it pads the speeds with zeros at the clip ends (scipy's
  uniform_filter1d, mode='constant'), which lowers the average there, where we average the steps
  that exist (edges="zeros" reproduces the field); it counts padding frames of a batch as steps.
- Jitter: the mean third difference times fps^3 of TransPose/PIP and motion generation papers, in
  m/s^3. TransPose/PIP print it in 10^2 m/s^3 (divide ours by 100), some code in 10 m/s^3 or km/s^3;
  the paper's 16.17 states no unit, so compare only with numbers computed here.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from keytween.errors import InputError
from keytween.motion import Keyframes
from keytween.skeleton import JOINT_INDEX, NUM_JOINTS, TOE_JOINTS

PELVIS = JOINT_INDEX["pelvis"]
# The field's foot-skating constants (GMD): toe height (m), toe horizontal speed (m/s), and the speed
# averaging window: 5 frames at HumanML3D's 20 fps, kept as a duration so other frame rates agree.
SKATING_HEIGHT = 0.05
SKATING_SPEED = 0.5
SKATING_WINDOW_S = 0.25

Edges = Literal["shrink", "zeros"]
EDGES: tuple[str, ...] = ("shrink", "zeros")


# ------------------------------------------------------------------------------------------ inputs
def _to_numpy(value: Any, name: str) -> np.ndarray:
    if hasattr(value, "detach") and hasattr(value, "cpu"):  # a torch tensor, on any device
        value = value.detach().cpu().numpy()
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise InputError(f"{name} must be a numeric array ({error})") from None


def _check_clip(clip: np.ndarray, min_frames: int, name: str, purpose: str) -> None:
    if clip.ndim != 3 or clip.shape[1:] != (NUM_JOINTS, 3):
        raise InputError(
            f"{name} must have shape (frames, {NUM_JOINTS}, 3) or (batch, frames, {NUM_JOINTS}, 3), got {clip.shape}"
        )
    if clip.shape[0] < min_frames:
        raise InputError(f"{name} has {clip.shape[0]} frame(s); {purpose} needs at least {min_frames}")
    if not np.isfinite(clip).all():
        raise InputError(f"{name} contains NaN or infinite values")


def _clips(joints: Any, min_frames: int, purpose: str) -> tuple[list[np.ndarray], bool]:
    """The clips in `joints`, each (frames, 22, 3) float64, and whether `joints` was a single clip."""
    if isinstance(joints, list | tuple):
        if not joints:
            raise InputError("joints is an empty list; give at least one clip")
        clips = [_to_numpy(clip, f"joints[{i}]") for i, clip in enumerate(joints)]
        for i, clip in enumerate(clips):
            _check_clip(clip, min_frames, f"joints[{i}]", purpose)
        return clips, False
    array = _to_numpy(joints, "joints")
    if array.ndim == 4:
        if array.shape[0] == 0:
            raise InputError("joints is an empty batch; give at least one clip")
        _check_clip(array[0], min_frames, "joints", purpose)
        if not np.isfinite(array).all():
            raise InputError("joints contains NaN or infinite values")
        return list(array), False
    _check_clip(array, min_frames, "joints", purpose)
    return [array], True


def _per_clip(values: list[float], single: bool) -> float | np.ndarray:
    return values[0] if single else np.asarray(values, dtype=np.float64)


def _check_fps(fps: Any) -> float:
    if isinstance(fps, bool) or not isinstance(fps, int | float | np.number) or not math.isfinite(fps) or fps <= 0:
        raise InputError(f"fps must be a positive number, got {fps!r}")
    return float(fps)


def _check_number(value: Any, name: str, minimum: float = 0.0) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.number) or not math.isfinite(value):
        raise InputError(f"{name} must be a finite number, got {value!r}")
    if value < minimum:
        raise InputError(f"{name} must be at least {minimum}, got {value!r}")
    return float(value)


def _keyframes_per_clip(keyframes: Keyframes | Sequence[Keyframes], count: int) -> list[Keyframes]:
    if isinstance(keyframes, Keyframes):
        return [keyframes] * count
    if isinstance(keyframes, Sequence) and not isinstance(keyframes, str):
        if not all(isinstance(k, Keyframes) for k in keyframes):
            raise InputError("keyframes must be a Keyframes or a list of Keyframes, one per clip")
        if len(keyframes) != count:
            raise InputError(f"got {len(keyframes)} Keyframes for {count} clip(s); give one per clip, or one for all")
        return list(keyframes)
    raise InputError(f"keyframes must be a Keyframes or a list of Keyframes, got {type(keyframes).__name__}")


# --------------------------------------------------------------------------------- keyframe errors
def _generated_and_target(clip: np.ndarray, keyframes: Keyframes) -> tuple[np.ndarray, np.ndarray]:
    """Generated and target positions at the keyframed frames, both (keyframes, 22, 3)."""
    keyframes.check_length(len(clip))
    return clip[keyframes.frames], keyframes.positions


def _mean_or_zero(distances: np.ndarray) -> float:
    return float(distances.mean()) if distances.size else 0.0


def _keyframe_metric(
    joints: Any, keyframes: Keyframes | Sequence[Keyframes], metric: Callable[[np.ndarray, Keyframes], float]
) -> float | np.ndarray:
    clips, single = _clips(joints, 1, "a keyframe metric")
    per_clip = _keyframes_per_clip(keyframes, len(clips))
    return _per_clip([metric(clip, k) for clip, k in zip(clips, per_clip, strict=True)], single)


def keyframe_distances(joints: Any, keyframes: Keyframes) -> np.ndarray:
    """World distance (m) at each constrained (frame, joint) entry of one clip (frames, 22, 3), shape (entries,)."""
    clips, single = _clips(joints, 1, "keyframe_distances")
    if not single:
        raise InputError("keyframe_distances takes one clip (frames, 22, 3); call it per clip to pool entries")
    (keyframes,) = _keyframes_per_clip(keyframes, 1)
    generated, target = _generated_and_target(clips[0], keyframes)
    return np.linalg.norm(generated - target, axis=-1)[keyframes.joint_mask]


def _keyframe_error(clip: np.ndarray, keyframes: Keyframes) -> float:
    generated, target = _generated_and_target(clip, keyframes)
    return _mean_or_zero(np.linalg.norm(generated - target, axis=-1)[keyframes.joint_mask])


def _max_keyframe_error(clip: np.ndarray, keyframes: Keyframes) -> float:
    generated, target = _generated_and_target(clip, keyframes)
    distances = np.linalg.norm(generated - target, axis=-1)[keyframes.joint_mask]
    return float(distances.max()) if distances.size else 0.0


def _kpe(clip: np.ndarray, keyframes: Keyframes) -> float:
    generated, target = _generated_and_target(clip, keyframes)
    # Where the pelvis is pinned, shift the generated pose so its pelvis meets the target's.
    pelvis_pinned = keyframes.joint_mask[:, PELVIS]
    shift = np.where(
        pelvis_pinned[:, None, None], generated[:, PELVIS : PELVIS + 1] - target[:, PELVIS : PELVIS + 1], 0
    )
    mask = keyframes.joint_mask.copy()
    mask[:, PELVIS] = False  # zero by construction where aligned; KRE reports it
    return _mean_or_zero(np.linalg.norm(generated - shift - target, axis=-1)[mask])


def _kre(clip: np.ndarray, keyframes: Keyframes) -> float:
    generated, target = _generated_and_target(clip, keyframes)
    pinned = keyframes.joint_mask[:, PELVIS]
    return _mean_or_zero(np.linalg.norm(generated[pinned, PELVIS] - target[pinned, PELVIS], axis=-1))


def keyframe_error(joints: Any, keyframes: Keyframes | Sequence[Keyframes]) -> float | np.ndarray:
    """Keyframe Error (m): mean world distance over the constrained (frame, joint) entries; 0.0 when there are none."""
    return _keyframe_metric(joints, keyframes, _keyframe_error)


def max_keyframe_error(joints: Any, keyframes: Keyframes | Sequence[Keyframes]) -> float | np.ndarray:
    """Largest world distance (m) over the constrained (frame, joint) entries; 0.0 when there are none."""
    return _keyframe_metric(joints, keyframes, _max_keyframe_error)


def max_facing_error(joints: Any, keyframes: Keyframes | Sequence[Keyframes]) -> float | np.ndarray:
    """Largest angle (radians) between the body's heading (hips-and-shoulders rule, geometry.facing_headings)
    and a facing keyframe's; 0.0 when no keyframe states a facing."""
    return _keyframe_metric(joints, keyframes, _max_facing_error)


def _max_facing_error(clip: np.ndarray, keyframes: Keyframes) -> float:
    from keytween.geometry import facing_headings

    frames = keyframes.frames[keyframes.facing_mask]
    if not len(frames):
        return 0.0
    if frames.max() >= len(clip):
        return math.inf
    turn = facing_headings(clip[frames]) - keyframes.facing[keyframes.facing_mask]
    return float(np.abs((turn + math.pi) % (2 * math.pi) - math.pi).max())


def kpe(joints: Any, keyframes: Keyframes | Sequence[Keyframes]) -> float | np.ndarray:
    """Keyframe Pose Error (m): mean distance over constrained non-pelvis entries after aligning pinned roots.

    At a keyframe that pins the pelvis, the generated pose is translated so its pelvis lies on the
    target pelvis before measuring the other pinned joints; at a keyframe that does not pin it there
    is no target root to align with, and the raw world distances count. Pelvis entries are left out
    (KRE measures them). 0.0 when there are no non-pelvis constraints.
    """
    return _keyframe_metric(joints, keyframes, _kpe)


def kre(joints: Any, keyframes: Keyframes | Sequence[Keyframes]) -> float | np.ndarray:
    """Keyframe Root Error (m): mean world pelvis distance over keyframes that pin the pelvis; 0.0 when none do."""
    return _keyframe_metric(joints, keyframes, _kre)


# ------------------------------------------------------------------------------------ foot skating
@dataclass(frozen=True)
class FootContactTrace:
    """Toe heights, horizontal speeds and skate flags of one clip, for plots and for pooling.

    Columns are the left and right toe (joints 10, 11). Row t of the per-step arrays describes the step
    from frame t to frame t + 1 (it starts at times[t]). Shapes: heights (frames, 2); speeds,
    mean_speeds, contact, skating (frames - 1, 2).
    """

    fps: float
    window_frames: int
    heights: np.ndarray
    speeds: np.ndarray
    mean_speeds: np.ndarray
    contact: np.ndarray
    skating: np.ndarray

    @property
    def times(self) -> np.ndarray:
        """Time of each frame in seconds, shape (frames,)."""
        return np.arange(len(self.heights)) / self.fps

    @property
    def skating_steps(self) -> np.ndarray:
        """Whether either foot skates at each step, shape (frames - 1,)."""
        return self.skating.any(axis=1)

    @property
    def ratio(self) -> float:
        """Fraction of steps where either foot skates."""
        return float(self.skating_steps.mean())


def window_frames(fps: float, window_s: float = SKATING_WINDOW_S) -> int:
    """The odd number of steps nearest window_s * fps (ties upwards; at least 1): 5 at 20 fps, 7 at 30."""
    fps = _check_fps(fps)
    window_s = _check_number(window_s, "window_s")
    return 2 * int(math.floor(window_s * fps / 2 + 1e-9)) + 1


def _window_mean(values: np.ndarray, size: int, edges: Edges) -> np.ndarray:
    """Centred moving mean over `size` rows of values (steps, 2)."""
    steps, half = len(values), size // 2
    cumulative = np.concatenate([np.zeros((1, values.shape[1])), np.cumsum(values, axis=0)])
    index = np.arange(steps)
    low, high = np.clip(index - half, 0, steps), np.clip(index + half + 1, 0, steps)
    counts = (high - low) if edges == "shrink" else np.full(steps, size)
    return (cumulative[high] - cumulative[low]) / counts[:, None]


def _trace(
    clip: np.ndarray, fps: float, height_threshold: float, speed_threshold: float, window: int, edges: Edges
) -> FootContactTrace:
    toes = clip[:, list(TOE_JOINTS)]  # (frames, 2, 3)
    heights = toes[:, :, 1]
    speeds = np.linalg.norm(np.diff(toes[:, :, [0, 2]], axis=0), axis=-1) * fps
    mean_speeds = _window_mean(speeds, window, edges)
    contact = (heights[:-1] < height_threshold) & (heights[1:] < height_threshold)
    skating = contact & (speeds > speed_threshold) & (mean_speeds > speed_threshold)
    return FootContactTrace(fps, window, heights, speeds, mean_speeds, contact, skating)


def _skating_settings(
    fps: Any, height_threshold: Any, speed_threshold: Any, window_s: Any, edges: Any
) -> tuple[float, float, float, int]:
    fps = _check_fps(fps)
    height_threshold = _check_number(height_threshold, "height_threshold", -math.inf)
    speed_threshold = _check_number(speed_threshold, "speed_threshold")
    if edges not in EDGES:
        raise InputError(f"edges must be one of {', '.join(EDGES)}, got {edges!r}")
    return fps, height_threshold, speed_threshold, window_frames(fps, window_s)


def foot_contact_trace(
    joints: Any,
    fps: float,
    height_threshold: float = SKATING_HEIGHT,
    speed_threshold: float = SKATING_SPEED,
    window_s: float = SKATING_WINDOW_S,
    edges: Edges = "shrink",
) -> FootContactTrace:
    """Per-step toe heights, horizontal speeds (m/s) and skate flags of one clip (frames, 22, 3); see skating_ratio."""
    settings = _skating_settings(fps, height_threshold, speed_threshold, window_s, edges)
    clips, single = _clips(joints, 2, "foot_contact_trace")
    if not single:
        raise InputError("foot_contact_trace takes one clip (frames, 22, 3); call it per clip")
    return _trace(clips[0], *settings, edges)


def skating_ratio(
    joints: Any,
    fps: float,
    height_threshold: float = SKATING_HEIGHT,
    speed_threshold: float = SKATING_SPEED,
    window_s: float = SKATING_WINDOW_S,
    edges: Edges = "shrink",
) -> float | np.ndarray:
    """Foot skating ratio: the fraction of the frames-1 steps where either toe slides on the ground.

    A step t -> t+1 of a toe (joints 10, 11) skates when the toe is below height_threshold (m above
    y = 0; put the motion on the ground first) at t and t+1 and its horizontal speed exceeds
    speed_threshold (m/s) both at that step and averaged over a centred window of window_s seconds
    (window_frames: 5 steps at 20 fps). window_s=0 gives the instantaneous variant. At the clip ends
    edges="shrink" averages the steps that exist; edges="zeros" pads with zero speed as GMD's code.
    """
    settings = _skating_settings(fps, height_threshold, speed_threshold, window_s, edges)
    clips, single = _clips(joints, 2, "skating_ratio")
    return _per_clip([_trace(clip, *settings, edges).ratio for clip in clips], single)


# ------------------------------------------------------------------------------------------ jitter
def jitter(joints: Any, fps: float) -> float | np.ndarray:
    """Jitter (m/s^3): mean norm of p[t+3] - 3p[t+2] + 3p[t+1] - p[t], times fps^3, over joints and frames."""
    fps = _check_fps(fps)
    clips, single = _clips(joints, 4, "jitter")
    values = []
    for clip in clips:
        # Nested differences: the same p[t+3] - 3p[t+2] + 3p[t+1] - p[t], but exactly 0 for a still joint.
        third = np.diff(clip, n=3, axis=0)
        values.append(float(np.linalg.norm(third, axis=-1).mean() * fps**3))
    return _per_clip(values, single)


# ------------------------------------------------------------------------------- animation measures
# Ankles and toes, the joints foot glide watches.
GLIDE_JOINTS = (7, 8, 10, 11)
GLIDE_HEIGHT = 0.05


def bone_length_deviation(joints: Any) -> float | np.ndarray:
    """Largest deviation (m) of any bone's length on any frame from that bone's median length in the clip."""
    from keytween.skeleton import PARENTS

    clips, single = _clips(joints, 1, "bone_length_deviation")
    values = []
    for clip in clips:
        lengths = np.linalg.norm(clip[:, 1:] - clip[:, list(PARENTS[1:])], axis=-1)
        values.append(float(np.abs(lengths - np.median(lengths, axis=0)).max()))
    return _per_clip(values, single)


def peak_joint_speed(joints: Any, fps: float) -> float | np.ndarray:
    """Largest speed (m/s) of any joint between two consecutive frames."""
    fps = _check_fps(fps)
    clips, single = _clips(joints, 2, "peak_joint_speed")
    return _per_clip([float(np.linalg.norm(np.diff(c, axis=0), axis=-1).max() * fps) for c in clips], single)


def peak_joint_acceleration(joints: Any, fps: float) -> float | np.ndarray:
    """Largest acceleration (m/s^2) of any joint: the norm of the second difference times fps^2."""
    fps = _check_fps(fps)
    clips, single = _clips(joints, 3, "peak_joint_acceleration")
    return _per_clip([float(np.linalg.norm(np.diff(c, n=2, axis=0), axis=-1).max() * fps**2) for c in clips], single)


def foot_glide(joints: Any, fps: float, height: float = GLIDE_HEIGHT) -> float | np.ndarray:
    """Foot glide (m/s): the median horizontal speed of the ankles and toes over the steps t -> t+1 where
    that joint is, at both frames, within `height` of the lowest it gets in the clip (a planted foot;
    for the toes that is the floor). Real capture: 0.004-0.07 m/s. 0.0 when no joint is ever that low."""
    fps = _check_fps(fps)
    height = _check_number(height, "height")
    clips, single = _clips(joints, 2, "foot_glide")
    values = []
    for clip in clips:
        feet = clip[:, list(GLIDE_JOINTS)]
        low = feet[..., 1] < feet[..., 1].min(axis=0, keepdims=True) + height
        steps = low[1:] & low[:-1]
        speeds = np.linalg.norm(np.diff(feet[..., [0, 2]], axis=0), axis=-1) * fps
        values.append(float(np.median(speeds[steps])) if steps.any() else 0.0)
    return _per_clip(values, single)


# A foot stands on the floor when its toe joint is within this height (m) of it.
ON_FLOOR_HEIGHT = 0.02


@dataclass(frozen=True)
class FootSlides:
    """How the toes move while on the floor (within `height` of the clip's lowest toe at both ends of a
    step t -> t+1): the median and the 90th percentile of their horizontal speed (m/s), and the longest
    slide (m): the most horizontal way a toe covers in one unbroken stretch on the floor."""

    median: float
    p90: float
    longest: float


def foot_slides(joints: np.ndarray, fps: float, height: float = ON_FLOOR_HEIGHT) -> FootSlides:
    """The FootSlides of one clip (frames, 22, 3); zeros when no toe is ever on the floor. The band is
    ON_FLOOR_HEIGHT, not foot_glide's 5 cm: a walk's swinging toe passes within 5 cm of the floor, and
    would count as a slide of a whole stride."""
    fps = _check_fps(fps)
    height = _check_number(height, "height")
    clips, single = _clips(joints, 2, "foot_slides")
    if not single:
        raise InputError("foot_slides takes one clip (frames, 22, 3); call it per clip")
    toes = clips[0][:, list(TOE_JOINTS)]
    low = toes[..., 1] < toes[..., 1].min() + height
    steps = low[1:] & low[:-1]
    way = np.linalg.norm(np.diff(toes[..., [0, 2]], axis=0), axis=-1)
    if not steps.any():
        return FootSlides(0.0, 0.0, 0.0)
    longest = 0.0
    for toe in range(steps.shape[1]):
        # The way along the floor of each unbroken stretch, restarted wherever the toe leaves it.
        stretches = np.split(np.where(steps[:, toe], way[:, toe], 0.0), np.flatnonzero(~steps[:, toe]))
        longest = max(longest, max(float(stretch.sum()) for stretch in stretches))
    speeds = way[steps] * fps
    return FootSlides(float(np.median(speeds)), float(np.percentile(speeds, 90)), longest)


def floor_penetration(joints: Any, floor: float = 0.0) -> float | np.ndarray:
    """How far (m) the lowest foot joint (ankles, toes) of the clip goes below the floor (0.0 when none does)."""
    floor = _check_number(floor, "floor", -math.inf)
    clips, single = _clips(joints, 1, "floor_penetration")
    return _per_clip([max(0.0, floor - float(clip[:, list(GLIDE_JOINTS), 1].min())) for clip in clips], single)


def feet_off_floor(joints: Any, floor: float = 0.0, height: float = ON_FLOOR_HEIGHT) -> float | np.ndarray:
    """The share (0-1) of a clip's frames on which neither toe joint is within `height` of the floor: a
    body standing, or walking, in the air (a run's flight counts too, as it does in real capture)."""
    floor = _check_number(floor, "floor", -math.inf)
    height = _check_number(height, "height")
    clips, single = _clips(joints, 1, "feet_off_floor")
    lowest = [clip[:, list(TOE_JOINTS), 1].min(axis=1) for clip in clips]
    return _per_clip([float((toe > floor + height).mean()) for toe in lowest], single)


def animation_report(joints: np.ndarray, fps: float) -> dict[str, float]:
    """The animation measures of one clip (frames, 22, 3) in report units (cm, m/s, m/s^2, m/s^3, cm/s, and
    % of frames for feet_off_floor); the toes on the floor by foot_slides: the median and the 90th
    percentile of their speed and the longest slide."""
    report = {
        "bone_length_deviation_cm": 100 * float(bone_length_deviation(joints)),
        "floor_penetration_cm": 100 * float(floor_penetration(joints)),
    }
    if len(joints) >= 2:
        report |= {"peak_joint_speed_m_per_s": float(peak_joint_speed(joints, fps))}
        slides = foot_slides(joints, fps)
        report |= {
            "foot_glide_cm_per_s": 100 * float(foot_glide(joints, fps)),
            "floor_glide_median_cm_per_s": 100 * slides.median,
            "floor_glide_p90_cm_per_s": 100 * slides.p90,
            "longest_foot_slide_cm": 100 * slides.longest,
        }
    report["feet_off_floor_pct"] = 100 * float(feet_off_floor(joints))
    if len(joints) >= 3:
        report["peak_joint_acceleration_m_per_s2"] = float(peak_joint_acceleration(joints, fps))
    if len(joints) >= 4:
        report["jitter_m_per_s3"] = float(jitter(joints, fps))
    return report
