"""The records actions are made of: a performer's Style, where the feet stand (Stance), the animation
channels of a stretch of motion (Track, cross-faded between actions), and an action's context and result."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from keytween.data.procedural.body import ELBOWS, FPS, NECK, SHOULDERS, SIDE, SPINE, TOE_AHEAD
from keytween.data.procedural.rotations import forward, in_world
from keytween.data.procedural.timing import smoothstep


# ------------------------------------------------------------------------------------- records
@dataclass(frozen=True)
class Style:
    """Per-clip body habits shared by all its actions, so one clip looks like one person."""

    height: float  # neutral pelvis height (m)
    width: float  # lateral distance of each toe from the pelvis centre (m)
    splay: float  # outward turn of each foot (rad)
    tempo: float  # speed factor of every action
    energy: float  # amplitude factor of gestures
    knee_out: float  # how far the knees point outward (rad)
    base: np.ndarray  # (22, 3) neutral anatomical angles of the upper body (see Track.body)


def sample_style(rng: np.random.Generator) -> Style:
    """A random, plausible Style."""
    base = np.zeros((22, 3))
    base[list(SHOULDERS), 0] = rng.uniform(0.0, 0.12, 2)
    base[list(SHOULDERS), 2] = rng.uniform(0.12, 0.25, 2)
    base[list(ELBOWS), 1] = rng.uniform(0.12, 0.4, 2)
    base[list(SPINE), 0] = rng.uniform(-0.02, 0.04, 3)
    base[NECK, 0] = rng.uniform(-0.05, 0.08)
    return Style(
        height=0.92 - rng.uniform(0.012, 0.03),
        width=rng.uniform(0.085, 0.13),
        splay=rng.uniform(0.03, 0.2),
        tempo=rng.uniform(0.9, 1.1),
        energy=rng.uniform(0.85, 1.15),
        knee_out=rng.uniform(0.0, 0.1),
        base=base,
    )


@dataclass(frozen=True)
class Stance:
    """Where both feet stand: toe positions (2, 3) on the ground and foot yaws (2,), left then right."""

    toe: np.ndarray
    yaw: np.ndarray

    @property
    def heading(self) -> float:
        """Heading of the body standing on these feet (the mean foot yaw)."""
        return float(self.yaw.mean())

    def center(self) -> np.ndarray:
        """Ground (x, z) of the pelvis of a body standing neutrally on these feet."""
        return self.toe[:, [0, 2]].mean(0) - TOE_AHEAD * forward(self.heading)


def neutral_stance(center: np.ndarray, heading: float, style: Style) -> Stance:
    """Feet side by side under a pelvis at ground point center (x, z) with this heading."""
    toe = np.zeros((2, 3))
    toe[:, [0, 2]] = center + in_world(heading, SIDE * style.width, np.full(2, TOE_AHEAD))
    return Stance(toe, heading + SIDE * style.splay)


@dataclass
class Track:
    """Animation channels of a stretch of motion, one row per frame.

    body holds anatomical angles (radians) per joint: spine, neck, head (forward bend, twist to the
    left, bend to the right); collars and wrists (Euler x, y, z, mirrored for the right side);
    shoulders (forward raise, twist, raise out to the side: 0 hangs, pi/2 is horizontal); elbows
    (twist, bend, lift of the forearm towards the arm's up side). Leg rows are unused: the rig solves
    the legs from the toe targets.
    """

    root_xz: np.ndarray  # (T, 2) pelvis ground position
    root_y: np.ndarray  # (T,) pelvis height before the rig lowers it for reach
    heading: np.ndarray  # (T,) pelvis yaw, unwrapped (0 faces +Z, pi/2 faces +X)
    pelvis: np.ndarray  # (T, 3) pelvis tilt in its heading frame: forward bend, twist left, bend right
    toe: np.ndarray  # (T, 2, 3) world toe targets, left then right
    foot_yaw: np.ndarray  # (T, 2)
    foot_pitch: np.ndarray  # (T, 2) heel raise (the foot turns about its toe)
    knee_out: np.ndarray  # (T, 2) outward turn of each knee's bending plane
    body: np.ndarray  # (T, 22, 3) anatomical angles, see above

    @property
    def frames(self) -> int:
        """Number of frames."""
        return len(self.root_y)

    @classmethod
    def hold(cls, stance: Stance, style: Style, frames: int) -> Track:
        """Standing still on a stance in the style's neutral pose."""
        center = stance.center()
        return cls(
            root_xz=np.tile(center, (frames, 1)),
            root_y=np.full(frames, style.height),
            heading=np.full(frames, stance.heading),
            pelvis=np.zeros((frames, 3)),
            toe=np.tile(stance.toe, (frames, 1, 1)),
            foot_yaw=np.tile(stance.yaw, (frames, 1)),
            foot_pitch=np.zeros((frames, 2)),
            knee_out=np.full((frames, 2), style.knee_out),
            body=np.tile(style.base, (frames, 1, 1)),
        )

    def end_stance(self) -> Stance:
        """The stance of the last frame."""
        toe = self.toe[-1].copy()
        toe[:, 1] = 0.0
        return Stance(toe, self.foot_yaw[-1].copy())

    def extended(self, frames: int) -> Track:
        """This track with its last frame held for `frames` more frames."""
        return replace(
            self,
            **{
                f.name: np.concatenate([getattr(self, f.name), np.repeat(getattr(self, f.name)[-1:], frames, 0)])
                for f in fields(self)
            },
        )


def crossfade(tracks: list[Track], overlaps: list[int]) -> tuple[Track, list[int]]:
    """One track from consecutive tracks, each overlapping the next by overlaps[i] frames in which the
    channels are blended with a smoothstep; returns it and the frame where each track starts (the middle
    of its overlap)."""
    result = tracks[0]
    starts = [0]
    for track, overlap in zip(tracks[1:], overlaps, strict=True):
        weight = smoothstep((np.arange(overlap) + 1.0) / (overlap + 1.0))
        merged = {}
        for f in fields(Track):
            a, b = getattr(result, f.name), getattr(track, f.name)
            w = weight.reshape((-1,) + (1,) * (a.ndim - 1))
            blend = (1.0 - w) * a[len(a) - overlap :] + w * b[:overlap]
            merged[f.name] = np.concatenate([a[: len(a) - overlap], blend, b[overlap:]])
        starts.append(result.frames - overlap + overlap // 2)
        result = Track(**merged)
    return result, starts


@dataclass
class Segment:
    """One generated action: its channels and the parameters its captions describe."""

    family: str
    track: Track
    params: dict


@dataclass
class ActionContext:
    """What a generator needs: randomness, the body's style, where the feet stand, the time it may take."""

    rng: np.random.Generator
    style: Style
    stance: Stance
    max_seconds: float = 10.0
    fps: float = FPS

    def frames(self, seconds: float) -> int:
        """Frames covering [0, seconds]."""
        return int(math.ceil(seconds * self.fps - 1e-9)) + 1

    def times(self, frames: int) -> np.ndarray:
        """Frame times (seconds)."""
        return np.arange(frames) / self.fps

    def hold(self, seconds: float) -> tuple[Track, np.ndarray]:
        """A neutral track of this duration and its frame times."""
        frames = self.frames(seconds)
        return Track.hold(self.stance, self.style, frames), self.times(frames)
