"""Lowering the body: squat, sit and kneel."""

from __future__ import annotations

import math

import numpy as np

from keytween.data.procedural.body import (
    EDGE_SECONDS,
    ELBOWS,
    HIP_OFFSETS,
    NECK,
    SHIN,
    SHOULDERS,
    SIDE_NAMES,
    SPINE,
    THIGH,
    TOE_OFFSET,
)
from keytween.data.procedural.pieces import fit_seconds, swing_foot
from keytween.data.procedural.rotations import forward, in_world, rot_x
from keytween.data.procedural.timing import ease, smoothstep, spline
from keytween.data.procedural.tracks import ActionContext, Segment, Track
from keytween.geometry import yaw_matrices


# ------------------------------------------------------------------------------------- lowering the body
def envelope(t: np.ndarray, phases: list[tuple[float, float]]) -> np.ndarray:
    """0..1 curve through keys (time, level), starting and ending at 0."""
    keys = np.array([0.0] + [p[0] for p in phases])
    values = np.array([0.0] + [p[1] for p in phases])
    return spline(t, keys, values)


def squat(ctx: ActionContext) -> Segment:
    """Squat down and stand up, once or a few times, arms forward or down."""
    rng, style = ctx.rng, ctx.style
    reps = int(rng.choice([1, 1, 2, 3]))
    depth = str(rng.choice(["deep", "shallow"]))
    drop = rng.uniform(0.3, 0.42) if depth == "deep" else rng.uniform(0.15, 0.25)
    arms = str(rng.choice(["forward", "down"], p=[0.6, 0.4]))
    phases, time = [(EDGE_SECONDS, 0.0)], EDGE_SECONDS
    for _ in range(reps):
        down, hold, up = rng.uniform(0.7, 1.0) / style.tempo, rng.uniform(0.1, 0.5), rng.uniform(0.6, 0.9) / style.tempo
        phases += [(time + down, 1.0), (time + down + hold, 1.0), (time + down + hold + up, 0.0)]
        time += down + hold + up + rng.uniform(0.0, 0.2)
    track, t = ctx.hold(time + EDGE_SECONDS)
    level = envelope(t, phases)
    h = ctx.stance.heading
    track.root_y -= drop * level
    track.root_xz -= (0.5 * drop * level)[:, None] * forward(h)
    track.pelvis[:, 0] += 1.1 * drop * level
    track.body[:, SPINE[1], 0] += 0.4 * drop * level
    track.body[:, NECK, 0] -= 0.6 * drop * level
    track.knee_out += (0.6 * drop * level)[:, None]
    if arms == "forward":
        track.body[:, list(SHOULDERS), 0] += (1.4 * level * style.energy)[:, None]
    return Segment("squat", track, {"count": reps, "depth": depth, "arms": arms})


def sit(ctx: ActionContext) -> Segment:
    """Sit down on a chair, stay seated a moment, stand back up."""
    rng, style = ctx.rng, ctx.style
    down, up = rng.uniform(1.0, 1.4) / style.tempo, rng.uniform(1.0, 1.4) / style.tempo
    hold = fit_seconds(rng.uniform(0.6, 2.5), 0.4, ctx.max_seconds - down - up - 2.2 * EDGE_SECONDS)
    seat, back = rng.uniform(0.5, 0.58), rng.uniform(0.26, 0.36)
    t0 = EDGE_SECONDS
    t1, t2 = t0 + down, t0 + down + hold
    t3 = t2 + up
    track, t = ctx.hold(t3 + EDGE_SECONDS)
    keys = np.array([0.0, t0, t0 + 0.5 * down, t1, t2, t2 + 0.45 * up, t3])
    y0 = style.height
    heights = np.array([y0, y0, 0.5 * (y0 + seat) + 0.03, seat, seat, 0.5 * (y0 + seat), y0])
    backs = np.array([0.0, 0.0, 0.55, 1.0, 1.0, 0.7, 0.0]) * back
    lean = np.array([0.0, 0.0, 0.6, 0.08, 0.08, 0.65, 0.0])
    hands = np.array([0.0, 0.0, 0.6, 1.0, 1.0, 0.5, 0.0])
    h = ctx.stance.heading
    track.root_y = spline(t, keys, heights)
    track.root_xz -= spline(t, keys, backs)[:, None] * forward(h)
    track.pelvis[:, 0] += spline(t, keys, lean)
    track.body[:, SPINE[1], 0] += 0.2 * spline(t, keys, lean)
    track.body[:, NECK, 0] -= 0.4 * spline(t, keys, lean)
    seated = spline(t, keys, hands)
    track.body[:, list(SHOULDERS), 0] += 0.55 * seated[:, None]
    track.body[:, list(ELBOWS), 1] += 0.7 * seated[:, None]
    track.knee_out += 0.12 * seated[:, None]
    return Segment("sit", track, {"hold": round(hold, 1)})


def kneel(ctx: ActionContext) -> Segment:
    """Step one foot back, kneel on that knee, stay a moment, rise and bring the foot back."""
    rng, style = ctx.rng, ctx.style
    knee = int(rng.integers(2))
    h = ctx.stance.heading
    step, down, up = 0.6 / style.tempo, rng.uniform(0.9, 1.2) / style.tempo, rng.uniform(0.9, 1.2) / style.tempo
    hold = fit_seconds(rng.uniform(0.8, 2.0), 0.5, ctx.max_seconds - 2 * step - down - up - 2.2 * EDGE_SECONDS)
    back = rng.uniform(0.7, 0.85)
    t0 = EDGE_SECONDS
    t1 = t0 + step
    t2 = t1 + down
    t3 = t2 + hold
    t4 = t3 + up
    t5 = t4 + step
    track, t = ctx.hold(t5 + EDGE_SECONDS)
    start_toe = ctx.stance.toe[knee].copy()
    start_yaw = ctx.stance.yaw[knee]
    back_toe = start_toe.copy()
    back_toe[[0, 2]] -= back * forward(h)
    swing_foot(track, t, knee, t0, step, back_toe, start_yaw, 0.1, 0.2)
    # Where the pelvis must be for this knee to rest on the ground, the thigh near vertical.
    toe_pitch = 1.05
    ankle = back_toe - yaw_matrices(start_yaw) @ rot_x(toe_pitch) @ TOE_OFFSET
    knee_y = 0.07
    knee_xz = ankle[[0, 2]] + math.sqrt(SHIN**2 - (ankle[1] - knee_y) ** 2) * forward(h)
    hip_xz = knee_xz + THIGH * math.sin(0.12) * forward(h)
    low_xz = hip_xz - in_world(h, HIP_OFFSETS[knee, 0], 0.0)
    low_y = knee_y + THIGH * math.cos(0.12) - HIP_OFFSETS[knee, 1]
    center = ctx.stance.center()
    # Lunge (pelvis between the feet) once the foot is back, then down onto the knee; and back up.
    lunge_xz = center - 0.45 * back * forward(h)
    lunge_y = style.height - 0.12
    keys = np.array([0.0, t0, t1, t2, t3, t4, t5])
    weights = np.array([[1, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1], [0, 1, 0], [1, 0, 0]], dtype=np.float64)
    blend = spline(t, keys, weights)
    track.root_xz = blend[:, :1] * center + blend[:, 1:2] * lunge_xz + blend[:, 2:] * low_xz
    track.root_y = blend[:, 0] * style.height + blend[:, 1] * lunge_y + blend[:, 2] * low_y
    level = blend[:, 2] + 0.15 * blend[:, 1]
    kneeling = (t > t1) & (t < t4)
    track.foot_pitch[kneeling, knee] = 0.2 + (toe_pitch - 0.2) * smoothstep((level[kneeling] - 0.15) / 0.85)
    back_track = Track.hold(ctx.stance, style, len(t))
    back_track.toe[:, knee] = back_toe
    swing_foot(back_track, t, knee, t4, step, start_toe, start_yaw, 0.1, 0.0)
    returning = t >= t4
    track.toe[returning, knee] = back_track.toe[returning, knee]
    track.foot_pitch[returning, knee] = np.maximum(
        back_track.foot_pitch[returning, knee], 0.2 * (1 - ease(t[returning], t4, t4 + 0.5 * step))
    )
    track.pelvis[:, 0] += 0.1 * level
    # The kneeling leg bends straight ahead (not over its turned-out foot), so the knee meets the floor.
    track.knee_out[:, knee] += level * (-style.splay - style.knee_out)
    track.body[:, NECK, 0] += 0.15 * level
    track.body[:, SHOULDERS[1 - knee], 0] += 0.5 * level
    track.body[:, ELBOWS[1 - knee], 1] += 0.8 * level
    return Segment("kneel", track, {"knee": SIDE_NAMES[knee], "hold": round(hold, 1)})
