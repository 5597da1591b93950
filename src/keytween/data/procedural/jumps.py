"""Jumps: ballistic flights and the actions jump forward, jump in place and hop."""

from __future__ import annotations

import math

import numpy as np

from keytween.data.procedural.body import (
    EDGE_SECONDS,
    ELBOWS,
    GRAVITY,
    LEFT,
    NECK,
    RIGHT,
    SHOULDERS,
    SIDE,
    SIDE_NAMES,
    SPINE,
    TOE_AHEAD,
)
from keytween.data.procedural.rotations import forward, in_world, leftward
from keytween.data.procedural.timing import ease, smoothstep, snap, spline
from keytween.data.procedural.tracks import ActionContext, Segment, Track


# ------------------------------------------------------------------------------------- jumps
def _ballistic(rng: np.random.Generator, height: float) -> tuple[float, float]:
    """Take-off speed (m/s) and flight time (s, on the frame grid) of a jump this high."""
    flight = snap(2.0 * math.sqrt(2.0 * height / GRAVITY))
    return GRAVITY * flight / 2.0, flight


def _jumps(
    ctx: ActionContext,
    feet: tuple[int, ...],
    *,
    count: int,
    distance: float,
    height: float,
    crouch: float,
    lead_in: float = 0.0,
    lead_out: float = 0.0,
    arm_swing: float = 1.0,
) -> tuple[Track, np.ndarray, list[tuple[float, float]]]:
    """Crouch, push off, fly, land and absorb `count` times, moving `distance` (m) forward each time,
    on the given feet (a foot not listed is left where it stands, for the caller to move). Returns the
    track, frame times and flight spans."""
    # One piece: every jump's crouch, push, flight and landing append to the same spline keys and clock.
    rng, style = ctx.rng, ctx.style
    h, y0 = ctx.stance.heading, style.height
    first_crouch, rebound = rng.uniform(0.4, 0.55) / style.tempo, rng.uniform(0.16, 0.24) / style.tempo
    push, absorb = 0.15, rng.uniform(0.25, 0.35)
    rise = 0.02 if len(feet) == 2 else 0.0
    keys, ys, dys, ss, dss = [0.0, EDGE_SECONDS + lead_in], [y0, y0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]
    flights: list[tuple[float, float]] = []
    time, travelled = EDGE_SECONDS + lead_in, 0.0
    for k in range(count):
        vy, flight = _ballistic(rng, height * rng.uniform(0.9, 1.1))
        vx = distance / (push / 2 + flight + absorb / 2)
        bottom = time + (first_crouch if k == 0 else rebound)
        take_off = snap(bottom + push)
        land = take_off + flight
        keys += [bottom, take_off, land, land + absorb]
        ys += [y0 - crouch, y0 + rise, y0 + rise, y0 - 0.6 * crouch]
        dys += [0.0, vy, -vy, 0.0]
        ss += [travelled, travelled + vx * push / 2, travelled + vx * (push / 2 + flight), travelled + distance]
        dss += [0.0, vx, vx, 0.0]
        flights.append((take_off, land))
        time, travelled = land + absorb, travelled + distance
    keys += [time + 0.45, time + 0.45 + lead_out + EDGE_SECONDS]
    ys += [y0, y0]
    dys += [0.0, 0.0]
    ss += [travelled, travelled]
    dss += [0.0, 0.0]
    track, t = ctx.hold(keys[-1])
    keys_a = np.asarray(keys)
    root_y = spline(t, keys_a, np.asarray(ys), np.asarray(dys))
    ahead = spline(t, keys_a, np.asarray(ss), np.asarray(dss))
    track.root_y = root_y
    track.root_xz = ctx.stance.center() + ahead[:, None] * forward(h)
    stand = ctx.stance.toe.copy()
    for take_off, land in flights:
        tau = (t - take_off) / (land - take_off)
        during, after = (tau > 0) & (tau < 1), tau >= 1
        # The feet cover the whole jump in the air, so they swing forward of the pelvis to land.
        a_off, a_land = spline(np.array([take_off, land]), keys_a, np.asarray(ss), np.asarray(dss))
        shift = distance * (np.clip((ahead - a_off) / (a_land - a_off), 0, 1) if distance > 0 else 0 * tau)
        for foot in feet:
            toe = np.tile(stand[foot], (len(t), 1))
            toe[:, [0, 2]] += shift[:, None] * forward(h)
            toe[:, 1] = root_y - (y0 + rise) + 0.08 * np.sin(math.pi * np.clip(tau, 0, 1))
            track.toe[during, foot] = toe[during]
            track.foot_pitch[:, foot] += 0.7 * (
                ease(t, take_off - push, take_off) * (tau <= 0) + (1 - smoothstep(tau / 0.8)) * during
            )
        stand[list(feet), 0] += distance * forward(h)[0]
        stand[list(feet), 2] += distance * forward(h)[1]
        for foot in feet:
            track.toe[after, foot] = stand[foot]
    # Arms: back while crouching, up through take-off, forward on landing.
    swing_keys = [0.0, EDGE_SECONDS]
    swing = [0.0, 0.0]
    for (take_off, land), bottom in zip(flights, keys_a[2 : 2 + 4 * count : 4], strict=True):
        swing_keys += [bottom, take_off, land]
        swing += [-0.7 * arm_swing, (1.5 if distance > 0 else 2.3) * arm_swing, 0.4 * arm_swing]
    swing_keys += [keys[-1] - EDGE_SECONDS, keys[-1]]
    swing += [0.0, 0.0]
    arms = spline(t, np.asarray(swing_keys), np.asarray(swing)) * style.energy
    track.body[:, list(SHOULDERS), 0] += arms[:, None]
    track.body[:, list(ELBOWS), 1] += 0.3 * np.abs(arms)[:, None]
    squat = np.clip((y0 - root_y) / max(crouch, 1e-3), 0.0, 1.0)
    track.pelvis[:, 0] += 0.45 * squat
    track.body[:, SPINE[1], 0] += 0.15 * squat
    track.body[:, NECK, 0] -= 0.3 * squat
    track.knee_out += 0.1 * squat[:, None]
    return track, t, flights


def jump_forward(ctx: ActionContext) -> Segment:
    """Jump forward with both feet, once or a few times."""
    rng = ctx.rng
    count = int(rng.choice([1, 1, 2, 3]))
    distance = rng.uniform(0.5, 1.2)
    track, _, _ = _jumps(
        ctx,
        (LEFT, RIGHT),
        count=count,
        distance=distance,
        height=rng.uniform(0.12, 0.22),
        crouch=rng.uniform(0.14, 0.22),
    )
    return Segment("jump_forward", track, {"count": count, "distance": round(distance * count, 1)})


def jump_in_place(ctx: ActionContext) -> Segment:
    """Jump straight up with both feet, one to four times."""
    rng = ctx.rng
    count = int(rng.integers(1, 5))
    track, _, _ = _jumps(
        ctx, (LEFT, RIGHT), count=count, distance=0.0, height=rng.uniform(0.12, 0.3), crouch=rng.uniform(0.12, 0.2)
    )
    return Segment("jump_in_place", track, {"count": count})


def hop(ctx: ActionContext) -> Segment:
    """Hop on one leg, in place or moving forward, the other foot held up behind."""
    rng, style = ctx.rng, ctx.style
    leg = int(rng.integers(2))
    free = 1 - leg
    count = int(rng.integers(2, 6))
    distance = 0.0 if rng.random() < 0.5 else rng.uniform(0.15, 0.3)
    track, t, flights = _jumps(
        ctx,
        (leg,),
        count=count,
        distance=distance,
        height=rng.uniform(0.07, 0.12),
        crouch=rng.uniform(0.06, 0.1),
        lead_in=0.5,
        lead_out=0.5,
        arm_swing=0.3,
    )
    h = ctx.stance.heading
    # Balance over the standing foot, and lift the other foot up behind from the first hop to the last.
    lift_start, lift_end = EDGE_SECONDS + 0.05, flights[-1][1] + 0.35
    up = ease(t, lift_start, lift_start + 0.4) * (1 - ease(t, lift_end, lift_end + 0.4))
    track.root_xz += (0.075 * SIDE[leg] * up)[:, None] * leftward(h)
    raised = np.zeros((len(t), 3))
    raised[:, [0, 2]] = track.root_xz + in_world(h, SIDE[free] * style.width * 0.8, TOE_AHEAD - 0.18)
    raised[:, 1] = track.root_y - style.height + rng.uniform(0.2, 0.3)
    rest = track.toe[:, free].copy()
    # Home is where the foot stood, then (once the foot is up) beside the standing foot's last landing.
    home = ctx.stance.toe[free] + (track.toe[-1, leg] - ctx.stance.toe[leg])
    rest[t > 0.5 * (flights[0][0] + flights[-1][1])] = home
    # The toe rises before it travels, and is back down only once it is home (no sliding near the floor).
    track.toe[:, free] = rest + (raised - rest) * smoothstep((up - 0.15) / 0.85)[:, None]
    track.toe[:, free, 1] = rest[:, 1] + (raised[:, 1] - rest[:, 1]) * smoothstep(up / 0.5)
    track.foot_pitch[:, free] = 0.6 * up
    track.body[:, list(SHOULDERS), 2] += 0.5 * up[:, None] * style.energy
    return Segment("hop", track, {"leg": SIDE_NAMES[leg], "count": count, "moving": distance > 0})
