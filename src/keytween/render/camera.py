"""The preview's camera: the view a user chooses (`Camera`) and the pinhole projection that draws it."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from keytween.errors import InputError

CameraMode = Literal["auto", "follow", "fixed"]
CAMERA_MODES: tuple[str, ...] = ("auto", "follow", "fixed")
FILL = 0.9  # the figure fills at most this share of each half-view
NEAR = 0.1  # metres in front of the camera


@dataclass(frozen=True)
class Camera:
    """The view: mode, azimuth about +Y from +Z, elevation and vertical field of view, all in degrees.

    'fixed' frames the whole motion from one place; 'follow' tracks the smoothed root at a distance that
    keeps every frame's pose in view; 'auto' is fixed unless that would make the figure much smaller.
    """

    mode: CameraMode = "auto"
    azimuth: float = 35.0
    elevation: float = 18.0
    fov: float = 40.0

    def __post_init__(self) -> None:
        if self.mode not in CAMERA_MODES:
            raise InputError(f"unknown camera mode '{self.mode}'; choose one of {', '.join(CAMERA_MODES)}")
        if not 0.0 < self.elevation < 89.0:
            raise InputError(f"camera elevation must lie in (0, 89) degrees, got {self.elevation:g}")
        if not 5.0 <= self.fov <= 120.0:
            raise InputError(f"camera field of view must lie in [5, 120] degrees, got {self.fov:g}")


class Projector:
    """A pinhole camera looking along a fixed direction at a target; image coordinates span [-1, 1]
    vertically and [-aspect, aspect] horizontally."""

    def __init__(self, camera: Camera, aspect: float) -> None:
        azimuth, elevation = math.radians(camera.azimuth), math.radians(camera.elevation)
        back = np.array(
            [math.sin(azimuth) * math.cos(elevation), math.sin(elevation), math.cos(azimuth) * math.cos(elevation)]
        )
        right = np.cross(-back, [0.0, 1.0, 0.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, -back)
        self.basis = np.stack([right, up, back])  # rows: image x, image y, towards the camera
        self.tan_half = math.tan(math.radians(camera.fov) / 2)
        self.aspect = aspect

    def local(self, points: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Camera-aligned coordinates (..., 3) of world points (..., 3) relative to the target."""
        return (points - target) @ self.basis.T

    def distance_needed(self, points: np.ndarray, targets: np.ndarray) -> float:
        """The least distance at which points (frames, P, 3) lie well inside the view of their frame's target."""
        local = self.local(points, targets[:, None, :])
        horizontal = np.abs(local[..., 0]) / (self.tan_half * self.aspect * FILL)
        vertical = np.abs(local[..., 1]) / (self.tan_half * FILL)
        need = local[..., 2] + np.maximum(horizontal, vertical)
        return float(max(need.max(), local[..., 2].max() + 3 * NEAR))

    def project(self, points: np.ndarray, target: np.ndarray, distance: float) -> tuple[np.ndarray, np.ndarray]:
        """Image coordinates (..., 2) of points (..., 3), NaN behind the near plane, and their nearness (...)."""
        local = self.local(points, target)
        depth = distance - local[..., 2]
        with np.errstate(invalid="ignore", divide="ignore"):
            image = local[..., :2] / (depth[..., None] * self.tan_half)
        image[~(depth > NEAR)] = np.nan
        return image, local[..., 2]

    def project_segments(self, starts: np.ndarray, ends: np.ndarray, target: np.ndarray, distance: float) -> np.ndarray:
        """One polyline (3L, 2) of the segments starts-ends (L, 3), NaN-separated, clipped to the near plane."""
        limit = 1.5 * NEAR
        depth_a = distance - self.local(starts, target)[:, 2]
        depth_b = distance - self.local(ends, target)[:, 2]
        with np.errstate(invalid="ignore", divide="ignore"):
            cut_a = np.clip((limit - depth_a) / (depth_b - depth_a), 0.0, 1.0)[:, None]
            cut_b = np.clip((limit - depth_b) / (depth_a - depth_b), 0.0, 1.0)[:, None]
        a = np.where((depth_a < limit)[:, None], starts + cut_a * (ends - starts), starts)
        b = np.where((depth_b < limit)[:, None], ends + cut_b * (starts - ends), ends)
        a[(depth_a < limit) & (depth_b < limit)] = np.nan
        points = np.stack([a, b, np.full_like(a, np.nan)], axis=1).reshape(-1, 3)
        return self.project(points, target, distance)[0]
