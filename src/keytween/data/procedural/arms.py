# Long: each arm family is a short generator over the same hand-target helpers; split, they would import each other.
"""Arm actions, the hands placed by inverse kinematics (armik): clap, point, throw, catch, reach, push, pull,
carry, arm circles, and punches and kicks at real speeds and reaches.

Hand targets are authored in the pelvis's ground frame (to its left, above the floor, ahead), so the
words for sides always match: the body's left is +X at heading 0, a "left" action moves left_wrist.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from keytween.data.procedural.armik import Reach, body_points, reach_all, reach_to, shoulder_positions, wrist_positions
from keytween.data.procedural.body import (
    COLLARS,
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
from keytween.data.procedural.pieces import fit_seconds, root_from_feet, swing_foot
from keytween.data.procedural.rotations import forward, in_world, leftward
from keytween.data.procedural.timing import ease, spline
from keytween.data.procedural.tracks import ActionContext, Segment, Track

# Above the pelvis: the shoulders and the middle of the chest in a neutral stance (m).
SHOULDER_ABOVE_PELVIS = 0.46
CHEST_ABOVE_PELVIS = 0.3


def which_hands(rng: np.random.Generator, both_chance: float) -> tuple[str, list[int]]:
    """'both' and both sides, or one side's name and that side."""
    if rng.random() < both_chance:
        return "both", [LEFT, RIGHT]
    side = int(rng.integers(2))
    return SIDE_NAMES[side], [side]


def shoulder_height(ctx: ActionContext) -> float:
    return ctx.style.height + SHOULDER_ABOVE_PELVIS


def _bob(track: Track, ctx: ActionContext) -> np.ndarray:
    """How far (T,) the pelvis is above its neutral height: hand targets ride with the body."""
    return track.root_y - ctx.style.height


def aim(track: Track, side: int, level: np.ndarray, direction: np.ndarray) -> Reach:
    """The goal (for reach_all) that straightens arm `side` along a direction (T, 3) given as (left, up,
    ahead) in the pelvis's frame."""
    direction = np.broadcast_to(direction, (track.frames, 3))
    direction = direction / np.linalg.norm(direction, axis=-1, keepdims=True)
    # Aimed beyond the arm's reach from where the shoulder is (the trunk may lean): the arm straightens.
    shoulder = shoulder_positions(track, side)
    reach = in_world(track.heading, direction[:, 0], direction[:, 2]) * 0.65
    target = shoulder + np.stack([reach[:, 0], 0.65 * direction[:, 1], reach[:, 1]], -1)
    return Reach(side, target, level)


# ------------------------------------------------------------------------------------- clap
def clap(ctx: ActionContext) -> Segment:
    """Bring the hands together in front of the chest and clap a number of times."""
    rng, style = ctx.rng, ctx.style
    count = int(rng.integers(2, 7))
    period = rng.uniform(0.32, 0.5) / style.tempo
    height = str(rng.choice(["chest", "high"], p=[0.75, 0.25]))
    raise_time, lower_time = rng.uniform(0.45, 0.6), rng.uniform(0.45, 0.65)
    t0 = EDGE_SECONDS
    first = t0 + raise_time
    track, t = ctx.hold(first + count * period + lower_time + EDGE_SECONDS)
    last = first + (count - 0.5) * period
    level = envelope(t, [(t0, 0.0), (first, 1.0), (last, 1.0), (first + count * period + lower_time, 0.0)])
    # Apart half a period before each clap, together at it; the wrists stay a palm's width apart.
    keys = [0.0, first - 0.25 * period]
    gaps = [0.22, 0.22]
    for k in range(count):
        keys += [first + k * period, first + (k + 0.55) * period]
        gaps += [0.035, rng.uniform(0.17, 0.25)]
    gap = spline(t, np.array(keys), np.array(gaps))
    y = (shoulder_height(ctx) - 0.22 if height == "chest" else shoulder_height(ctx) + 0.3) + _bob(track, ctx)
    ahead = 0.3 if height == "chest" else 0.22
    reach_all(track, [Reach(side, body_points(track, SIDE[side] * gap, y, ahead), level) for side in (LEFT, RIGHT)])
    track.body[:, NECK, 0] += 0.08 * level
    return Segment("clap", track, {"count": count, "height": height})


# ------------------------------------------------------------------------------------- point
def point(ctx: ActionContext) -> Segment:
    """Point with one hand: forward, out to that hand's side, or up; the head turns to look there."""
    rng, style = ctx.rng, ctx.style
    side = int(rng.integers(2))
    direction = str(rng.choice(["forward", "side", "up"]))
    hold = fit_seconds(rng.uniform(0.8, 2.0), 0.5, ctx.max_seconds - 2.5)
    raise_time = rng.uniform(0.45, 0.65) / style.tempo
    lower_time = rng.uniform(0.5, 0.7) / style.tempo
    t0 = EDGE_SECONDS
    track, t = ctx.hold(t0 + raise_time + hold + lower_time + EDGE_SECONDS)
    up = t0 + raise_time
    level = envelope(t, [(t0, 0.0), (up, 1.0), (up + hold, 1.0), (up + hold + lower_time, 0.0)])
    vector = {
        "forward": np.array([0.1 * SIDE[side], 0.05, 1.0]),
        "side": np.array([SIDE[side], 0.05, 0.2]),
        "up": np.array([0.25 * SIDE[side], 1.0, 0.3]),
    }[direction]
    reach_all(track, [aim(track, side, level, vector)])
    if direction == "side":
        track.body[:, HEAD, 1] += 0.55 * SIDE[side] * level
        track.body[:, NECK, 1] += 0.25 * SIDE[side] * level
    elif direction == "up":
        track.body[:, NECK, 0] -= 0.35 * level
        track.body[:, HEAD, 0] -= 0.25 * level
    track.body[:, WRISTS[side], 2] += 0.15 * level  # the index finger leads: the hand bends a little back
    named = SIDE_NAMES[side] if direction == "side" else direction
    return Segment("point", track, {"hand": SIDE_NAMES[side], "direction": named})


# ------------------------------------------------------------------------------------- throw
def throw(ctx: ActionContext) -> Segment:
    """Throw a ball overhand: step forward with the opposite foot, wind the hand back behind the head,
    whip it forward over the shoulder and follow through; the back foot then closes."""
    rng, style = ctx.rng, ctx.style
    side = int(rng.integers(2))
    front = 1 - side
    h = ctx.stance.heading
    step = rng.uniform(0.25, 0.4)
    t0 = EDGE_SECONDS
    wind = t0 + rng.uniform(0.55, 0.75) / style.tempo  # the hand is cocked behind the head
    release = wind + rng.uniform(0.14, 0.2)
    follow = release + rng.uniform(0.2, 0.3)
    close = follow + rng.uniform(0.35, 0.5)
    end = close + 0.55 + EDGE_SECONDS
    track, t = ctx.hold(end)
    start_toe = ctx.stance.toe
    front_toe = start_toe[front].copy()
    front_toe[[0, 2]] += step * forward(h)
    swing_foot(track, t, front, t0 + 0.1, wind - t0 - 0.05, front_toe, ctx.stance.yaw[front], 0.09, 0.2)
    back_toe = start_toe[side].copy()
    back_toe[[0, 2]] += step * forward(h)
    swing_foot(track, t, side, close, 0.45, back_toe, ctx.stance.yaw[side], 0.08, 0.35)
    root_from_feet(track, style, 0.2, ctx.fps)
    # The weight rides back onto the rear foot while winding up and forward onto the front foot to throw.
    shift = spline(t, np.array([t0, wind, release, follow, close, close + 0.45]),
                   np.array([0.0, -0.08, 0.1, 0.12, 0.05, 0.0]))  # fmt: skip
    track.root_xz += shift[:, None] * forward(h)
    twist = spline(t, np.array([t0, wind, release, follow + 0.1, close + 0.3]), np.array([0.0, 1.0, -0.6, -0.8, 0.0]))
    track.body[:, SPINE[1], 1] += SIDE[side] * 0.3 * twist
    track.body[:, SPINE[2], 1] += SIDE[side] * 0.25 * twist
    track.pelvis[:, 1] += SIDE[side] * 0.15 * twist
    lean = spline(t, np.array([t0, wind, follow, close + 0.3]), np.array([0.0, -0.1, 0.3, 0.0]))
    track.pelvis[:, 0] += lean
    y = shoulder_height(ctx)
    lateral = SIDE[side] * spline(t, np.array([t0, wind, release, follow]), np.array([0.25, 0.28, 0.18, -0.12]))
    height = spline(t, np.array([t0, wind, release, follow]), np.array([y - 0.4, y + 0.15, y + 0.15, y - 0.45]))
    ahead = spline(t, np.array([t0, wind, release, follow]), np.array([0.0, -0.3, 0.45, 0.3]))
    level = envelope(t, [(t0, 0.0), (wind - 0.2, 1.0), (follow, 1.0), (close + 0.45, 0.0)])
    reach_to(track, side, body_points(track, lateral, height, ahead), level, prefer=np.array([0.4, 0.6, 1.2, 1.4]))
    # The other arm points ahead while winding up and tucks in during the throw.
    guide = envelope(t, [(t0, 0.0), (wind, 1.0), (release, 0.6), (close + 0.45, 0.0)])
    track.body[:, SHOULDERS[front], 0] += 1.1 * guide
    track.body[:, ELBOWS[front], 1] += 0.5 * guide
    return Segment("throw", track, {"hand": SIDE_NAMES[side], "step": round(step, 2)})


# ------------------------------------------------------------------------------------- catch
def catch(ctx: ActionContext) -> Segment:
    """Reach both hands forward to catch something at chest height or above the head, then draw it in."""
    rng, style = ctx.rng, ctx.style
    height = str(rng.choice(["chest", "high"], p=[0.7, 0.3]))
    t0 = EDGE_SECONDS
    ready = t0 + rng.uniform(0.4, 0.6) / style.tempo
    caught = ready + rng.uniform(0.3, 0.7)
    drawn = caught + rng.uniform(0.3, 0.45)
    hold = drawn + rng.uniform(0.4, 0.9)
    lower = hold + rng.uniform(0.5, 0.7)
    track, t = ctx.hold(lower + EDGE_SECONDS)
    y0 = shoulder_height(ctx) - 0.15 if height == "chest" else shoulder_height(ctx) + 0.35
    keys = np.array([t0, ready, caught, drawn, lower])
    ahead = spline(t, keys, np.array([0.3, 0.45, 0.45, 0.22, 0.22]))
    up = spline(t, keys, np.array([y0, y0, y0, shoulder_height(ctx) - 0.25, shoulder_height(ctx) - 0.3]))
    gap = spline(t, keys, np.array([0.2, 0.14, 0.08, 0.09, 0.1]))
    level = envelope(t, [(t0, 0.0), (ready, 1.0), (hold, 1.0), (lower, 0.0)])
    reach_all(track, [Reach(side, body_points(track, SIDE[side] * gap, up, ahead), level) for side in (LEFT, RIGHT)])
    # The catch's impact: the body gives a little as the hands draw in.
    give = envelope(t, [(caught, 0.0), (drawn, 1.0), (lower, 0.0)])
    track.pelvis[:, 0] += 0.08 * level - 0.06 * give
    track.body[:, NECK, 0] -= (0.2 if height == "high" else 0.0) * level
    return Segment("catch", track, {"height": height})


# ------------------------------------------------------------------------------------- reach
def reach(ctx: ActionContext) -> Segment:
    """Reach out with one hand or both, as far as the body allows: forward leaning in, up on the toes, or
    out to the side bending towards it."""
    rng, style = ctx.rng, ctx.style
    hand, sides = which_hands(rng, 0.3)
    direction = str(rng.choice(["forward", "up", "side"]))
    if direction == "side" and hand == "both":
        hand, sides = SIDE_NAMES[int(rng.integers(2))], [int(rng.integers(2))]
        hand = SIDE_NAMES[sides[0]]
    out_time = rng.uniform(0.6, 0.9) / style.tempo
    hold = fit_seconds(rng.uniform(0.5, 1.5), 0.4, ctx.max_seconds - 3.0)
    back_time = rng.uniform(0.6, 0.9) / style.tempo
    t0 = EDGE_SECONDS
    track, t = ctx.hold(t0 + out_time + hold + back_time + EDGE_SECONDS)
    level = envelope(t, [(t0, 0.0), (t0 + out_time, 1.0), (t0 + out_time + hold, 1.0),
                         (t0 + out_time + hold + back_time, 0.0)])  # fmt: skip
    h = ctx.stance.heading
    if direction == "forward":
        track.pelvis[:, 0] += 0.3 * level
        track.root_xz -= (0.05 * level)[:, None] * forward(h)
        track.body[:, list(SPINE), 0] += (0.05 * level)[:, None]
        track.body[:, NECK, 0] -= 0.25 * level
    elif direction == "up":
        track.foot_pitch += (0.35 * level)[:, None]  # up on the toes: the heels rise, the toes stay
        track.root_y += 0.05 * level
        track.body[:, NECK, 0] -= 0.3 * level
    else:
        side = sides[0]
        track.body[:, list(SPINE), 2] -= (SIDE[side] * 0.1 * level)[:, None]
        track.root_xz += (SIDE[side] * 0.04 * level)[:, None] * leftward(h)
        track.body[:, COLLARS[side], 2] += 0.15 * level
    goals = []
    for side in sides:
        if direction != "side":
            track.body[:, COLLARS[side], 1] -= 0.2 * level  # the shoulder blade slides forward: a longer reach
        vector = {"forward": [0.15 * SIDE[side], 0.0, 1.0], "up": [0.12 * SIDE[side], 1.0, 0.1],
                  "side": [SIDE[side], 0.2, 0.1]}[direction]  # fmt: skip
        goals.append(aim(track, side, level, np.asarray(vector)))
    reach_all(track, goals)
    params = {"hand": hand, "direction": SIDE_NAMES[sides[0]] if direction == "side" else direction}
    return Segment("reach", track, params)


# ------------------------------------------------------------------------------------- push and pull
def _push_or_pull(ctx: ActionContext, family: str) -> Segment:
    rng, style = ctx.rng, ctx.style
    count = int(rng.choice([1, 1, 2, 3]))
    t0 = EDGE_SECONDS
    ready = t0 + rng.uniform(0.45, 0.6) / style.tempo
    stroke, recover = rng.uniform(0.45, 0.7) / style.tempo, rng.uniform(0.45, 0.65) / style.tempo
    near, far = 0.2, 0.62
    keys, ahead, lean = [t0, ready], [near if family == "push" else far] * 2, [0.0, 0.0]
    time = ready
    for _ in range(count):
        keys += [time + stroke, time + stroke + 0.2]
        ahead += [far if family == "push" else near] * 2
        lean += [1.0, 1.0]
        time += stroke + 0.2
        if _ < count - 1:
            keys.append(time + recover)
            ahead.append(near if family == "push" else far)
            lean.append(0.0)
            time += recover
    done = time + rng.uniform(0.5, 0.7)
    track, t = ctx.hold(done + EDGE_SECONDS)
    level = envelope(t, [(t0, 0.0), (ready, 1.0), (time, 1.0), (done, 0.0)])
    path = spline(t, np.array(keys), np.array(ahead))
    effort = spline(t, np.array(keys), np.array(lean)) * level
    h = ctx.stance.heading
    sign = 1.0 if family == "push" else -1.0
    # Leaning into a push (the pelvis goes forward, the trunk tips in); leaning back against a pull.
    track.root_xz += (sign * 0.07 * effort)[:, None] * forward(h)
    track.pelvis[:, 0] += sign * 0.12 * effort
    track.root_y -= 0.03 * effort
    y = shoulder_height(ctx) - 0.12 - 0.03 * effort
    reach_all(track, [Reach(side, body_points(track, SIDE[side] * 0.2, y, path), level) for side in (LEFT, RIGHT)])
    return Segment(family, track, {"count": count})


def push(ctx: ActionContext) -> Segment:
    """Push something away with both hands from the chest, leaning in, once or a few times."""
    return _push_or_pull(ctx, "push")


def pull(ctx: ActionContext) -> Segment:
    """Take hold with both hands out in front and pull towards the chest, leaning back."""
    return _push_or_pull(ctx, "pull")


# ------------------------------------------------------------------------------------- carry
def carry_pose(track: Track, ctx: ActionContext, level: np.ndarray, width: float, height: str) -> None:
    """Both hands on the sides of a box held in front (at the waist or the chest), riding with the body."""
    y = ctx.style.height + (0.12 if height == "waist" else 0.3) + _bob(track, ctx)
    prefer = np.array([0.6, -0.2, 0.2, 1.3])
    reach_all(track, [Reach(side, body_points(track, SIDE[side] * width / 2, y, 0.3), level, prefer)
                      for side in (LEFT, RIGHT)])  # fmt: skip


def carry(ctx: ActionContext) -> Segment:
    """Pick a box up from the floor with both hands and hold it in front, or walk carrying it, or both."""
    from keytween.data.procedural.locomotion import locomotion_track, steps_within

    rng, style = ctx.rng, ctx.style
    kind = str(rng.choice(["lift", "walk", "lift_walk"]))
    width = rng.uniform(0.3, 0.45)
    height = str(rng.choice(["waist", "chest"]))
    t0 = EDGE_SECONDS
    params: dict = {"kind": kind, "height": height}
    if kind != "walk":
        down = t0 + rng.uniform(0.8, 1.1) / style.tempo
        grip = down + rng.uniform(0.25, 0.45)
        up = grip + rng.uniform(0.8, 1.1) / style.tempo
        track, t = ctx.hold(up + rng.uniform(0.5, 1.2) + EDGE_SECONDS)
        bend = envelope(t, [(t0, 0.0), (down, 1.0), (grip, 1.0), (up, 0.0)])
        h = ctx.stance.heading
        track.root_y -= 0.38 * bend
        track.root_xz -= (0.16 * bend)[:, None] * forward(h)
        track.pelvis[:, 0] += 0.8 * bend
        track.body[:, list(SPINE), 0] += (0.12 * bend)[:, None]
        track.body[:, NECK, 0] -= 0.3 * bend
        track.knee_out += (0.35 * bend)[:, None]
        # The hands go down to the sides of the box on the floor, then the box comes up with the body.
        carried = ctx.style.height + (0.12 if height == "waist" else 0.3)
        keys = np.array([t0, down, grip, up])
        y = spline(t, keys, np.array([ctx.style.height - 0.05, 0.17, 0.17, carried])) + ease(t, grip, up) * _bob(
            track, ctx
        )
        ahead = spline(t, keys, np.array([0.2, 0.42, 0.42, 0.3]))
        level = envelope(t, [(t0, 0.0), (down - 0.3, 1.0), (t[-1] + 1.0, 1.0)])
        bottom = int(np.argmax(bend))
        for _ in range(2):  # come down as far as it takes for the hands to reach the box
            posed = replace(track, body=track.body.copy())
            prefer = np.array([0.8, -0.2, 0.2, 0.8])
            reach_all(posed, [Reach(side, body_points(posed, SIDE[side] * width / 2, y, ahead), level, prefer)
                              for side in (LEFT, RIGHT)])  # fmt: skip
            low = min(wrist_positions(posed, side)[bottom, 1] for side in (LEFT, RIGHT))
            if low < 0.2:
                break
            track.root_y -= float(np.clip(low - 0.17, 0.0, 0.15)) * bend
        track = posed
        if kind == "lift_walk" and ctx.max_seconds - t[-1] < 4.5:
            kind = params["kind"] = "lift"  # no time left to walk with it
        if kind == "lift":
            return Segment("carry", track, params)
        ctx = ActionContext(rng, style, track.end_stance(), ctx.max_seconds - t[-1], ctx.fps)
        lifted = track
    pace = str(rng.choice(["slow", "normal"]))
    speed = rng.uniform(0.6, 0.85) if pace == "slow" else rng.uniform(0.9, 1.2)
    from keytween.data.procedural.locomotion import gait_for

    steps = steps_within(ctx, gait_for("walk", speed, style.tempo).step_time, 5, 9)
    walking = locomotion_track(ctx, "walk", speed=speed, steps=steps)
    whole = np.ones(walking.frames)
    if kind == "walk":
        t = ctx.times(walking.frames)
        whole = envelope(t, [(0.1, 0.0), (EDGE_SECONDS, 1.0), (t[-1] + 1.0, 1.0)])
    carry_pose(walking, ctx, whole, width, height)
    params.update({"steps": steps, "pace": pace})
    if kind == "walk":
        return Segment("carry", walking, params)
    from keytween.data.procedural.tracks import crossfade

    combined, _ = crossfade([lifted, walking], [int(round(0.3 * ctx.fps))])
    return Segment("carry", combined, params)


# ------------------------------------------------------------------------------------- arm circles
def arm_circles(ctx: ActionContext) -> Segment:
    """Both arms straight out to the sides, circling forward or backward, small or large."""
    rng, style = ctx.rng, ctx.style
    direction = str(rng.choice(["forward", "backward"]))
    size = str(rng.choice(["small", "large"]))
    count = int(rng.integers(3, 9))
    period = (rng.uniform(0.5, 0.75) if size == "small" else rng.uniform(0.9, 1.3)) / style.tempo
    count = max(2, min(count, int((ctx.max_seconds - 2.4) / period)))  # within the time it may take
    t0 = EDGE_SECONDS
    first = t0 + rng.uniform(0.5, 0.7)
    track, t = ctx.hold(first + count * period + rng.uniform(0.5, 0.7) + EDGE_SECONDS)
    level = envelope(t, [(t0, 0.0), (first, 1.0), (first + count * period, 1.0), (t[-1] - EDGE_SECONDS, 0.0)])
    radius = 0.25 if size == "small" else 0.6
    # Forward circles: over the top the hands move forward, at the bottom backward.
    phase = 2 * math.pi * np.clip(t - first, 0.0, count * period) / period
    turn = 1.0 if direction == "forward" else -1.0
    ramp = ease(t, first - 0.2, first + 0.3) * (1 - ease(t, first + count * period - 0.3, first + count * period))
    up = radius * (np.cos(phase) - 1.0) * ramp + 0.05
    ahead = turn * radius * np.sin(phase) * ramp
    reach_all(track, [aim(track, side, level, np.stack([np.full(track.frames, SIDE[side]), up, ahead], -1))
                      for side in (LEFT, RIGHT)])  # fmt: skip
    return Segment("arm_circles", track, {"direction": direction, "size": size, "count": count})


# ------------------------------------------------------------------------------------- punch
def punch(ctx: ActionContext) -> Segment:
    """From a boxing guard, punch with one hand, the other, or both in turn: straight punches (jabs and
    crosses, the arm fully extended at several metres a second, the trunk turning behind it) or uppercuts."""
    rng, style = ctx.rng, ctx.style
    hand = str(rng.choice(["left", "right", "alternating"]))
    kind = str(rng.choice(["straight", "straight", "uppercut"]))
    count = int(rng.integers(2, 7)) if hand == "alternating" else int(rng.integers(1, 4))
    first = int(rng.integers(2))
    period = rng.uniform(0.4, 0.6) / style.tempo
    t0 = EDGE_SECONDS
    start = t0 + 0.55
    track, t = ctx.hold(start + count * period + 0.55 + EDGE_SECONDS)
    guard = envelope(t, [(t0, 0.0), (start - 0.1, 1.0), (start + count * period, 1.0), (t[-1] - EDGE_SECONDS, 0.0)])
    y = shoulder_height(ctx)
    lateral = np.tile(SIDE * 0.14, (track.frames, 1))
    height = np.full((track.frames, 2), y - 0.12)
    ahead = np.full((track.frames, 2), 0.24)
    twist = np.zeros(track.frames)
    sides = []
    for k in range(count):
        side = (first + k) % 2 if hand == "alternating" else SIDE_NAMES.index(hand)
        sides.append(SIDE_NAMES[side])
        hit = start + k * period
        if kind == "straight":
            out = np.array([hit, hit + 0.1, hit + 0.16, hit + 0.34])
            strike = spline(t, out, np.array([0.0, 1.0, 1.0, 0.0]))
            ahead[:, side] += 0.5 * strike
            lateral[:, side] -= SIDE[side] * 0.12 * strike
            height[:, side] += 0.06 * strike
        else:
            out = np.array([hit - 0.12, hit, hit + 0.12, hit + 0.2, hit + 0.38])
            dip = spline(t, out, np.array([0.0, 1.0, 0.0, 0.0, 0.0]))
            strike = spline(t, out, np.array([0.0, 0.0, 1.0, 1.0, 0.0]))
            height[:, side] += -0.25 * dip + 0.1 * strike
            ahead[:, side] += 0.08 * strike - 0.02 * dip
            lateral[:, side] -= SIDE[side] * 0.1 * strike
            track.root_y -= 0.04 * dip
        twist -= SIDE[side] * strike
        track.body[:, COLLARS[side], 1] -= 0.3 * strike  # the shoulder drives forward
    # The trunk turns behind the punch: the punching shoulder goes forward.
    track.body[:, SPINE[1], 1] += 0.2 * twist
    track.body[:, SPINE[2], 1] += 0.15 * twist
    track.pelvis[:, 1] += 0.12 * twist
    track.body[:, list(SPINE), 0] += 0.05 * guard[:, None]
    track.body[:, NECK, 0] += 0.1 * guard
    goals = []
    for side in (LEFT, RIGHT):
        target = body_points(track, lateral[:, side], height[:, side] + _bob(track, ctx), ahead[:, side])
        goals.append(Reach(side, target, guard, np.array([0.5, 0.3, 0.35, 2.0])))
        track.body[:, WRISTS[side], 0] += 0.2 * guard
    reach_all(track, goals)
    params = {"hand": hand, "count": count, "kind": kind, "first": SIDE_NAMES[first], "sides": sides}
    return Segment("punch", track, params)


# ------------------------------------------------------------------------------------- kick
def kick(ctx: ActionContext) -> Segment:
    """Shift onto one foot and kick with the other leg, forward (a front kick) or out to the side (a side
    kick), low or high (the ankle up to hip height or above), once or twice."""
    rng, style = ctx.rng, ctx.style
    leg = int(rng.integers(2))
    count = int(rng.choice([1, 1, 2]))
    kind = str(rng.choice(["front", "side"], p=[0.65, 0.35]))
    height = str(rng.choice(["low", "high"]))
    toe_y = rng.uniform(0.5, 0.65) if height == "low" else rng.uniform(0.9, 1.1)
    h = ctx.stance.heading
    out = rng.uniform(0.65, 0.78)
    t0 = EDGE_SECONDS + 0.3
    # Toe path (height, ahead, to the kicking leg's side): lift the knee (chamber), snap out, recoil.
    keys, path, pitches = [0.0, t0, t0 + 0.12], [(0.0, 0.0, 0.0)] * 2 + [(0.08, -0.01, 0.0)], [0.0, 0.2, 0.4]
    chamber = (0.45, 0.15, 0.05) if kind == "front" else (0.5, 0.05, 0.2)
    extended = (toe_y, out, 0.05) if kind == "front" else (toe_y, 0.05, out)
    time = t0 + 0.12 + 0.28 / style.tempo
    keys.append(time)
    path.append(chamber)
    pitches.append(0.3)
    for _ in range(count):
        keys += [time + 0.16, time + 0.26, time + 0.44]
        path += [extended, extended, chamber]
        pitches += [-0.5, -0.5, 0.3]
        time += 0.44
    keys += [time + 0.32, time + 0.45]
    path += [(0.08, 0.0, 0.0), (0.0, 0.0, 0.0)]
    pitches += [0.2, 0.0]
    track, t = ctx.hold(keys[-1] + EDGE_SECONDS + 0.2)
    keys_a = np.asarray(keys)
    toe = spline(t, keys_a, np.asarray(path))
    track.toe[:, leg, 1] = toe[:, 0]
    track.toe[:, leg, [0, 2]] = ctx.stance.toe[leg, [0, 2]] + in_world(h, SIDE[leg] * toe[:, 2], toe[:, 1])
    track.foot_pitch[:, leg] = spline(t, keys_a, np.asarray(pitches))
    if kind == "side":
        track.foot_yaw[:, leg] += SIDE[leg] * 1.2 * np.clip(toe[:, 2] / out, 0.0, 1.0)  # the foot blade leads
    shift = envelope(t, [(EDGE_SECONDS, 0.0), (t0, 1.0), (keys[-2], 1.0), (keys[-1] + 0.2, 0.0)])
    track.root_xz -= (0.08 * SIDE[leg] * shift)[:, None] * leftward(h)
    extension = np.clip((toe[:, 0] - 0.1) / max(toe_y - 0.1, 0.1), 0.0, 1.0)
    if kind == "front":
        track.pelvis[:, 0] -= (0.15 + 0.2 * (toe_y - 0.5)) * extension  # the trunk leans back against the kick
        track.root_xz -= (0.05 * extension)[:, None] * forward(h)
    else:
        track.pelvis[:, 2] += SIDE[leg] * (0.25 + 0.5 * (toe_y - 0.5)) * extension  # leaning away from the kick
        track.root_xz -= (0.06 * SIDE[leg] * extension)[:, None] * leftward(h)
        track.pelvis[:, 1] -= SIDE[leg] * 0.3 * extension
    track.body[:, list(SHOULDERS), 2] += 0.35 * shift[:, None] * style.energy
    track.body[:, list(ELBOWS), 1] += 1.2 * shift[:, None]
    track.body[:, list(SHOULDERS), 0] += 0.5 * shift[:, None]
    return Segment("kick", track, {"leg": SIDE_NAMES[leg], "count": count, "height": height, "kind": kind})


# ------------------------------------------------------------------------------------- walking while ...
def walk_while(ctx: ActionContext) -> Segment:
    """Walk forward while doing something with the arms: waving one hand above the head, or clapping."""
    from keytween.data.procedural.locomotion import gait_for, locomotion_track, steps_within

    rng, style = ctx.rng, ctx.style
    activity = str(rng.choice(["wave", "clap"]))
    speed = rng.uniform(0.8, 1.25)
    steps = steps_within(ctx, gait_for("walk", speed, style.tempo).step_time, 4, 10)
    track = locomotion_track(ctx, "walk", speed=speed, steps=steps)
    t = ctx.times(track.frames)
    start, stop = EDGE_SECONDS + 0.2, t[-1] - EDGE_SECONDS - 0.3
    level = envelope(t, [(EDGE_SECONDS - 0.2, 0.0), (start, 1.0), (stop, 1.0), (t[-1] - 0.2, 0.0)])
    params: dict = {"activity": activity, "steps": steps}
    if activity == "wave":
        side = int(rng.integers(2))
        period = rng.uniform(0.4, 0.55) / style.tempo
        swing = np.sin(2 * math.pi * (t - start) / period) * ease(t, start, start + 0.3)
        y = shoulder_height(ctx) + 0.38 + _bob(track, ctx)
        target = body_points(track, SIDE[side] * (0.3 + 0.12 * swing * style.energy), y, 0.05)
        reach_to(track, side, target, level, prefer=np.array([0.3, 0.0, 2.2, 0.6]))
        params["hand"] = SIDE_NAMES[side]
    else:
        period = rng.uniform(0.4, 0.55) / style.tempo
        count = max(2, int((stop - start - 0.3) / period))
        keys, gaps = [0.0, start + 0.2 - 0.25 * period], [0.22, 0.22]
        for k in range(count):
            keys += [start + 0.2 + k * period, start + 0.2 + (k + 0.55) * period]
            gaps += [0.035, 0.2]
        gap = spline(t, np.array(keys), np.array(gaps))
        y = shoulder_height(ctx) - 0.22 + _bob(track, ctx)
        reach_all(track, [Reach(side, body_points(track, SIDE[side] * gap, y, 0.3), level) for side in (LEFT, RIGHT)])
        params["count"] = count
    return Segment("walk_while", track, params)


__all__ = [
    "arm_circles", "carry", "catch", "clap", "kick", "point", "pull", "punch", "push", "reach", "throw", "walk_while",
]  # fmt: skip
