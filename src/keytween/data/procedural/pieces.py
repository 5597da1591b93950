"""Pieces the action families share: a foot's swing to a new place, the pelvis following the feet or
the stance, arm swing, and durations fitted to the room left in a clip."""

from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import gaussian_filter1d

from keytween.data.procedural.body import ELBOWS, FPS, LEFT, RIGHT, SHOULDERS, SIDE, SPINE, TOE_AHEAD
from keytween.data.procedural.rotations import forward, in_world
from keytween.data.procedural.timing import ease, smoothstep, spline
from keytween.data.procedural.tracks import ActionContext, Stance, Style, Track


# ------------------------------------------------------------------------------------- shared pieces
def swing_foot(
    track: Track,
    t: np.ndarray,
    foot: int,
    lift_at: float,
    duration: float,
    toe: np.ndarray,
    yaw: float,
    lift: float,
    push_pitch: float,
    peak: float = 0.5,
) -> None:
    """Move a foot to a new toe position and yaw: heel raise before lift-off, then a swing that rises
    before it travels and travels before it lands (so a toe near the ground never moves fast). The toe
    is highest at fraction `peak` of the swing (early for running: the heel kicks up behind)."""
    before = t < lift_at
    last = np.flatnonzero(before)[-1] if before.any() else 0
    start_toe, start_yaw = track.toe[last, foot].copy(), track.foot_yaw[last, foot]
    raise_time = min(0.25, 0.45 * duration)
    tau = np.clip((t - lift_at) / duration, 0.0, 1.0)
    shape = math.log(0.5) / math.log(peak)
    # The toe travels only while it is higher than the skating threshold (5 cm) plus a margin.
    low = math.asin(min(0.06 / lift, 1.0)) / math.pi
    rise, fall = low ** (1 / shape), (1 - low) ** (1 / shape)
    progress = smoothstep((tau - rise) / (fall - rise))
    during = (t >= lift_at) & (t <= lift_at + duration)
    after = t > lift_at + duration
    heel = ease(t, lift_at - raise_time, lift_at) * push_pitch
    track.foot_pitch[before, foot] = np.maximum(track.foot_pitch[before, foot], heel[before])
    position = start_toe + (toe - start_toe) * progress[:, None]
    position[:, 1] = lift * np.sin(math.pi * tau**shape)
    track.toe[during, foot] = position[during]
    track.toe[after, foot] = toe
    track.foot_yaw[during | after, foot] = (start_yaw + (yaw - start_yaw) * progress)[during | after]
    track.foot_pitch[during, foot] = (push_pitch * (1.0 - smoothstep(tau / 0.6)))[during]
    track.foot_pitch[after, foot] = 0.0


def root_from_feet(track: Track, style: Style, sigma_seconds: float, fps: float = FPS) -> None:
    """Pelvis ground position and heading that follow the feet: the centre each foot implies, averaged
    and smoothed over time."""
    heading = (track.foot_yaw - SIDE * style.splay).mean(1)
    implied = track.toe[..., [0, 2]] - in_world(heading[:, None], SIDE * style.width, np.full(2, TOE_AHEAD))
    sigma = max(sigma_seconds * fps, 0.5)
    track.root_xz = gaussian_filter1d(implied.mean(1), sigma, axis=0, mode="nearest")
    track.heading = gaussian_filter1d(heading, sigma, mode="nearest")


def root_over_stance(
    track: Track,
    ctx: ActionContext,
    plan: list[tuple[int, np.ndarray, float]],
    lifts: np.ndarray,
    lands: np.ndarray,
    over: float,
) -> None:
    """Pelvis ground path and heading of an alternating gait: over each stance foot at fraction `over`
    of its stance (an inverted pendulum), still before the first lift-off and after the last landing."""
    style, fps = ctx.style, ctx.fps
    end = (track.frames - 1) / fps
    keys, centers, headings = [0.0, float(lifts[0])], [ctx.stance.center()] * 2, [ctx.stance.heading] * 2
    count = len(plan)
    for k in range(count - 1):
        foot, toe, yaw = plan[k]
        heading = yaw - SIDE[foot] * style.splay
        # This foot's stance lasts until it steps again (or, for the last full step, until the closing step lands).
        next_lift = lifts[k + 2] if k + 2 < count else lands[-1]
        keys.append(lands[k] + over * (next_lift - lands[k]))
        centers.append(toe[[0, 2]] - in_world(heading, SIDE[foot] * style.width, TOE_AHEAD))
        headings.append(heading)
    order = [plan[-1][0], plan[-2][0]]
    final = Stance(np.stack([plan[-1][1], plan[-2][1]])[order], np.array([plan[-1][2], plan[-2][2]])[order])
    centers[-1], headings[-1] = final.center(), final.heading
    keys.append(max(end, keys[-1] + 0.05))
    centers.append(final.center())
    headings.append(final.heading)
    track.root_xz = spline(t_of(track, fps), np.asarray(keys), np.asarray(centers))
    track.heading = spline(t_of(track, fps), np.asarray(keys), np.asarray(headings))


def t_of(track: Track, fps: float = FPS) -> np.ndarray:
    """Frame times (seconds) of a track."""
    return np.arange(track.frames) / fps


def arm_swing(track: Track, gain: float, elbow: float, fps: float = FPS) -> None:
    """Arms swing opposite to the legs (the left arm forward while the right foot is ahead); `elbow` adds
    a bend that grows with the speed of the gait."""
    ahead = ((track.toe[..., [0, 2]] - track.root_xz[:, None]) * forward(track.heading)[:, None]).sum(-1)
    lead = gaussian_filter1d(ahead[:, RIGHT] - ahead[:, LEFT], 1.0, mode="nearest")
    track.body[:, SHOULDERS[LEFT], 0] += gain * lead
    track.body[:, SHOULDERS[RIGHT], 0] -= gain * lead
    track.body[:, list(ELBOWS), 1] += elbow
    # The pelvis turns with the leading leg and the chest turns back against it.
    track.pelvis[:, 1] += 0.12 * lead
    track.body[:, SPINE[2], 1] -= 0.1 * lead


def fit_seconds(seconds: float, shortest: float, room: float) -> float:
    """A duration cut down to the room left in the clip, but never below `shortest`."""
    return float(max(shortest, min(seconds, room)))
