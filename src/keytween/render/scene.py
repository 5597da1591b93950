"""What a preview shows, before any drawing: each motion at the video rate, its ground grid, and where
every panel's camera looks."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from keytween.filters import gaussian_filter1d
from keytween.motion import Keyframes, Motion
from keytween.render.camera import Projector
from keytween.resample import resample_positions
from keytween.skeleton import KINEMATIC_CHAINS

GRID_SPACING = 0.5  # metres
FOLLOW_SMOOTHING_S = 0.5  # Gaussian sigma of the following camera's path, in seconds


def polyline_index(chains: Sequence[Sequence[int]], offset: int = 0) -> list[int]:
    """Row indices that draw several chains as one polyline; -1 picks the NaN row that breaks it."""
    index: list[int] = []
    for chain in chains:
        index += [offset + j for j in chain] + [-1]
    return index


BONE_INDEX = polyline_index(KINEMATIC_CHAINS)


def with_nan_row(points: np.ndarray) -> np.ndarray:
    return np.concatenate([points, np.full((1, points.shape[-1]), np.nan)])


def on_ground(points: np.ndarray) -> np.ndarray:
    ground = np.array(points, dtype=np.float64, copy=True)
    ground[..., 1] = 0.0
    return ground


def grid_segments(x_range: tuple[float, float], z_range: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Ground lines (y = 0) on multiples of the grid spacing that cover the given x and z ranges."""
    xs = np.arange(math.floor(x_range[0] / GRID_SPACING), math.ceil(x_range[1] / GRID_SPACING) + 1) * GRID_SPACING
    zs = np.arange(math.floor(z_range[0] / GRID_SPACING), math.ceil(z_range[1] / GRID_SPACING) + 1) * GRID_SPACING
    starts = [(x, 0.0, zs[0]) for x in xs] + [(xs[0], 0.0, z) for z in zs]
    ends = [(x, 0.0, zs[-1]) for x in xs] + [(xs[-1], 0.0, z) for z in zs]
    return np.array(starts), np.array(ends)


def video_frame_count(frames: int, source_fps: float, fps: float) -> int:
    """How many video frames at fps show a motion of that many frames at source_fps for the same duration."""
    return frames if fps == source_fps else max(1, math.floor(frames * fps / source_fps + 0.5))


def video_joints(joints: np.ndarray, source_fps: float, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Joints (n, 22, 3) at the video rate over the same duration, and the source frame shown at each (n,)."""
    frames = len(joints)
    if fps == source_fps:
        return joints, np.arange(frames, dtype=np.float64)
    count = video_frame_count(frames, source_fps, fps)
    lower, upper, weight = resample_positions(frames, source_fps, fps, count)
    source = np.minimum(lower + weight, frames - 1)
    weight = weight[:, None, None]
    return joints[lower] * (1 - weight) + joints[upper] * weight, source


@dataclass
class Scene:
    """One motion at the video rate, and where its camera looks at each video frame."""

    joints: np.ndarray  # (n, 22, 3)
    source_frames: np.ndarray  # (n,) the motion's (possibly fractional) frame shown at each video frame
    keyframes: Keyframes
    keyframe_at: dict[int, int]  # video frame -> keyframe index
    caption: str | None
    targets: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (n, 3), set by aim()
    follow: bool = False

    @classmethod
    def of(cls, motion: Motion, fps: float, caption: str | None) -> Scene:
        joints, source = video_joints(np.asarray(motion.joints, np.float64), motion.fps, fps)
        keyframes = motion.keyframes if motion.keyframes is not None else Keyframes.empty()
        keyframe_at: dict[int, int] = {}
        for i, frame in enumerate(keyframes.frames):
            keyframe_at.setdefault(min(math.floor(frame * fps / motion.fps + 0.5), len(joints) - 1), i)
        return cls(joints, source, keyframes, keyframe_at, caption)

    def fit_points(self, with_keyframes: bool) -> np.ndarray:
        """Points (n, P, 3) to keep in view at each frame: the pose, its shadow and (fixed camera) the keyframes."""
        points = np.concatenate([self.joints, on_ground(self.joints)], axis=1)
        if with_keyframes and not self.follow and self.keyframes.num_constraints:
            pinned = self.keyframes.positions[self.keyframes.joint_mask]
            points = np.concatenate([points, np.broadcast_to(pinned, (len(points), *pinned.shape))], axis=1)
        return points

    def aim(self, follow: bool, centre_y: float, sigma: float, with_keyframes: bool) -> None:
        """Set the camera targets: the smoothed root path, or the centre of everything shown."""
        self.follow = follow
        if follow:
            root = self.joints[:, 0, [0, 2]]
            if len(root) > 1:
                root = gaussian_filter1d(root, sigma, axis=0)
            self.targets = np.stack([root[:, 0], np.full(len(root), centre_y), root[:, 1]], axis=1)
        else:
            points = self.fit_points(with_keyframes).reshape(-1, 3)
            centre = (points.min(0) + points.max(0)) / 2
            self.targets = np.tile([centre[0], centre_y, centre[2]], (len(self.joints), 1))


def place_cameras(
    scenes: list[Scene], projectors: list[Projector], mode: str, fps: float, with_keyframes: bool
) -> tuple[float, bool]:
    """Aim every scene's camera and return one distance for all (so samples share a scale), and whether they follow."""
    centre_y = max(max(float(s.joints[..., 1].max()) for s in scenes), 0.5) / 2
    sigma = max(1.0, FOLLOW_SMOOTHING_S * fps)

    def distance(follow: bool) -> float:
        needed = 0.0
        for scene, projector in zip(scenes, projectors, strict=True):
            scene.aim(follow, centre_y, sigma, with_keyframes)
            needed = max(needed, projector.distance_needed(scene.fit_points(with_keyframes), scene.targets))
        return needed

    if mode == "fixed":
        return distance(False), False
    follow_distance = distance(True)
    if mode == "follow":
        return follow_distance, True
    fixed_distance = distance(False)
    if fixed_distance <= 1.5 * follow_distance:
        return fixed_distance, False
    return distance(True), True
