"""Gestures and the rest: wave, raise arms, bow, stretch, pick up, idle (punch and kick are in arms)."""

from __future__ import annotations

import math

import numpy as np

from keytween.data.procedural.body import (
    EDGE_SECONDS,
    ELBOWS,
    HEAD,
    LEFT,
    NECK,
    RIGHT,
    SHOULDERS,
    SIDE,
    SIDE_NAMES,
    SPINE,
    WRISTS,
)
from keytween.data.procedural.lowering import envelope
from keytween.data.procedural.pieces import fit_seconds
from keytween.data.procedural.rig import track_frame, track_joints
from keytween.data.procedural.rotations import forward, leftward
from keytween.data.procedural.timing import ease, spline
from keytween.data.procedural.tracks import ActionContext, Segment, Track


# ------------------------------------------------------------------------------------- gestures
def _gesture(
    ctx: ActionContext, raise_time: float, hold: float, lower_time: float
) -> tuple[Track, np.ndarray, np.ndarray]:
    """A standing track with a 0..1 level that rises, holds and comes back; and frame times."""
    t0 = EDGE_SECONDS
    track, t = ctx.hold(t0 + raise_time + hold + lower_time + EDGE_SECONDS)
    level = envelope(
        t,
        [(t0, 0.0), (t0 + raise_time, 1.0), (t0 + raise_time + hold, 1.0), (t0 + raise_time + hold + lower_time, 0.0)],
    )
    return track, t, level


def _which_arms(rng: np.random.Generator, both_chance: float) -> tuple[str, list[int]]:
    if rng.random() < both_chance:
        return "both", [LEFT, RIGHT]
    side = int(rng.integers(2))
    return SIDE_NAMES[side], [side]


def wave(ctx: ActionContext) -> Segment:
    """Raise a hand (or both) and wave, at shoulder height or high above the head."""
    rng, style = ctx.rng, ctx.style
    hand, sides = _which_arms(rng, 0.2)
    height = str(rng.choice(["high", "shoulder"]))
    waves = int(rng.integers(2, 6))
    period = rng.uniform(0.35, 0.5) / style.tempo
    track, t, level = _gesture(ctx, rng.uniform(0.45, 0.65), waves * period, rng.uniform(0.5, 0.7))
    start = EDGE_SECONDS + 0.3
    oscillation = np.sin(2 * math.pi * (t - start) / period) * ease(t, start, start + 0.3)
    for side in sides:
        shoulder, elbow = SHOULDERS[side], ELBOWS[side]
        if height == "high":
            track.body[:, shoulder, 2] += level * (2.4 - style.base[shoulder, 2])
            track.body[:, elbow, 2] += level * (0.4 + 0.35 * oscillation * style.energy)
        else:
            track.body[:, shoulder, 2] += level * (1.35 - style.base[shoulder, 2])
            track.body[:, elbow, 2] += level * (1.45 + 0.4 * oscillation * style.energy)
        track.body[:, shoulder, 0] += 0.3 * level
        track.body[:, WRISTS[side], 2] += 0.2 * level * oscillation
    track.body[:, HEAD, 2] += 0.08 * level * (SIDE[sides[0]] if len(sides) == 1 else 0.0)
    return Segment("wave", track, {"hand": hand, "height": height, "count": waves})


def raise_arms(ctx: ActionContext) -> Segment:
    """Raise one or both arms forward, out to the side or straight up, hold, lower them."""
    rng, style = ctx.rng, ctx.style
    arms, sides = _which_arms(rng, 0.5)
    direction = str(rng.choice(["up", "forward", "sideways"]))
    hold = fit_seconds(rng.uniform(0.6, 2.0), 0.3, ctx.max_seconds - 3.0)
    track, t, level = _gesture(ctx, rng.uniform(0.6, 0.9) / style.tempo, hold, rng.uniform(0.6, 0.9) / style.tempo)
    for side in sides:
        shoulder = SHOULDERS[side]
        if direction == "up":
            track.body[:, shoulder, 2] += level * (2.95 - style.base[shoulder, 2])
        elif direction == "forward":
            track.body[:, shoulder, 0] += level * (1.55 - style.base[shoulder, 0])
            track.body[:, shoulder, 2] -= level * (style.base[shoulder, 2] - 0.1)
        else:
            track.body[:, shoulder, 2] += level * (1.55 - style.base[shoulder, 2])
        track.body[:, ELBOWS[side], 1] -= level * style.base[ELBOWS[side], 1]
    return Segment("raise_arms", track, {"arms": arms, "direction": direction, "hold": round(hold, 1)})


def bow(ctx: ActionContext) -> Segment:
    """Bow forward from the hips, slightly or deeply, and straighten up."""
    rng, style = ctx.rng, ctx.style
    depth = str(rng.choice(["slight", "deep"]))
    angle = rng.uniform(0.35, 0.55) if depth == "slight" else rng.uniform(1.15, 1.5)
    track, t, level = _gesture(
        ctx, rng.uniform(0.7, 1.0) / style.tempo, rng.uniform(0.3, 1.2), rng.uniform(0.7, 1.0) / style.tempo
    )
    bend = angle * level
    track.pelvis[:, 0] += 0.55 * bend
    track.body[:, list(SPINE), 0] += (0.15 * bend)[:, None]
    track.body[:, NECK, 0] += 0.2 * bend
    track.root_xz -= (0.12 * bend)[:, None] * forward(ctx.stance.heading)
    track.body[:, list(SHOULDERS), 0] += (0.4 * bend)[:, None]
    return Segment("bow", track, {"depth": depth})


def stretch(ctx: ActionContext) -> Segment:
    """Stretch: arms overhead leaning back, arms up leaning to each side, or arms spread wide."""
    rng, style = ctx.rng, ctx.style
    kind = str(rng.choice(["overhead", "sides", "wide"]))
    hold = rng.uniform(1.2, 2.2) if kind == "sides" else rng.uniform(0.6, 1.5)
    track, t, level = _gesture(ctx, rng.uniform(0.7, 1.0), hold, rng.uniform(0.7, 1.0))
    for side in (LEFT, RIGHT):
        shoulder = SHOULDERS[side]
        target = 1.55 if kind == "wide" else 2.95
        track.body[:, shoulder, 2] += level * (target - style.base[shoulder, 2])
        track.body[:, ELBOWS[side], 1] -= level * style.base[ELBOWS[side], 1]
    if kind == "overhead":
        track.body[:, list(SPINE), 0] -= (0.08 * level)[:, None]
        track.body[:, NECK, 0] -= 0.2 * level
    elif kind == "wide":
        track.body[:, list(SPINE), 0] -= (0.06 * level)[:, None]
        track.body[:, list(SHOULDERS), 0] -= (0.3 * level)[:, None]
    else:
        first = rng.choice([-1.0, 1.0])
        t_mid = EDGE_SECONDS + 0.8
        lean = spline(
            t,
            np.array([t_mid, t_mid + hold / 4, t_mid + hold / 2, t_mid + 3 * hold / 4, t_mid + hold]),
            np.array([0.0, 1.0, 0.0, -1.0, 0.0]),
        )
        track.body[:, list(SPINE), 2] += (first * 0.15 * lean)[:, None]
    return Segment("stretch", track, {"kind": kind})


def pick_up(ctx: ActionContext) -> Segment:
    """Bend or crouch down, pick something up from the floor with one or both hands, stand up."""
    rng, style = ctx.rng, ctx.style
    hand, sides = _which_arms(rng, 0.3)
    crouch = bool(rng.random() < 0.5)
    down, up = rng.uniform(0.8, 1.1) / style.tempo, rng.uniform(0.8, 1.1) / style.tempo
    t0 = EDGE_SECONDS
    t1 = t0 + down
    t2 = t1 + rng.uniform(0.3, 0.6)
    t3 = t2 + up
    t4 = t3 + rng.uniform(0.5, 0.9)
    track, t = ctx.hold(t4 + EDGE_SECONDS)
    keys = np.array([0.0, t0, t1, t2, t3, t4])
    level = spline(t, keys, np.array([0.0, 0.0, 1.0, 1.0, 0.0, 0.0]))
    holding = spline(t, keys, np.array([0.0, 0.0, 0.0, 0.0, 1.0, 0.0]))
    h = ctx.stance.heading
    drop, pitch, spine = (0.36, 0.9, 0.15) if crouch else (0.16, 1.2, 0.2)
    track.root_xz -= ((0.18 if crouch else 0.2) * level)[:, None] * forward(h)
    track.pelvis[:, 0] += pitch * level
    track.body[:, list(SPINE), 0] += (spine * level)[:, None]
    track.body[:, NECK, 0] -= 0.3 * level
    track.knee_out += (0.3 * level if crouch else 0.0 * level)[:, None]
    # The reaching arms hang straight down from the bent trunk (and a little forward, towards the object).
    trunk = pitch + 3 * spine
    for side in sides:
        shoulder = SHOULDERS[side]
        track.body[:, shoulder, 0] += level * (trunk + 0.15 - style.base[shoulder, 0]) + holding * 0.6
        track.body[:, shoulder, 2] -= level * (style.base[shoulder, 2] - (0.25 if len(sides) == 2 else 0.1))
        track.body[:, ELBOWS[side], 1] += holding * 1.2 - level * style.base[ELBOWS[side], 1]
    # Come down as far as it takes for the hands to reach the object on the floor.
    track.root_y -= drop * level
    bottom = int(np.argmax(level))
    wrist = track_joints(track_frame(track, bottom))[0, [WRISTS[s] for s in sides], 1].min()
    track.root_y -= float(np.clip(wrist - rng.uniform(0.06, 0.12), 0.0, 0.25)) * level
    return Segment("pick_up", track, {"hand": hand, "crouch": crouch})


def idle(ctx: ActionContext) -> Segment:
    """Stand: still, looking around, or shifting weight from foot to foot."""
    rng = ctx.rng
    kind = str(rng.choice(["still", "look", "shift"]))
    seconds = fit_seconds(rng.uniform(1.8, 4.0), 1.8, ctx.max_seconds)
    track, t = ctx.hold(seconds)
    h = ctx.stance.heading
    breathing = np.sin(2 * math.pi * t / rng.uniform(3.0, 4.5) + rng.uniform(0, 2 * math.pi))
    track.body[:, SPINE[2], 0] += 0.02 * breathing
    track.body[:, list(SHOULDERS), 2] += 0.015 * breathing[:, None]
    inside = ease(t, 0.3, 0.9) * (1 - ease(t, seconds - 0.9, seconds - 0.3))
    if kind == "look":
        look = spline(
            t,
            np.array([0.3, 0.4 * seconds, 0.6 * seconds, seconds - 0.3]),
            np.array([0.0, 1.0, -1.0, 0.0]) * rng.choice([-1.0, 1.0]),
        )
        track.body[:, HEAD, 1] += 0.6 * look
        track.body[:, NECK, 1] += 0.3 * look
    elif kind == "shift":
        sway = np.sin(2 * math.pi * t / rng.uniform(1.6, 2.4)) * inside
        track.root_xz += (0.045 * sway)[:, None] * leftward(h)
        track.pelvis[:, 2] += 0.05 * sway
    else:
        track.root_xz += (0.01 * np.sin(2 * math.pi * t / 3.1) * inside)[:, None] * leftward(h)
    return Segment("idle", track, {"kind": kind})
