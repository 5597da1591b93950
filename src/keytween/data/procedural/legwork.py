# Long: ten leg families over one set of stepping and leaping helpers; apart they would import each other.
"""Legwork: stepping in place (jog, march with high knees, climbing imaginary stairs), jumps that move the
feet (jumping jacks, jump to the side, jump and turn), skipping, lunges, balancing on one leg, crouch-walking
and stumbling.

Jumps here are flights between two stances: each foot's place is given in the body's frame (to the left,
ahead) of a stance centre and heading, and in the air the feet and the pelvis travel from one stance to
the next together, so every landing puts the toes exactly where the next stance has them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from keytween.data.procedural.body import (
    EDGE_SECONDS,
    ELBOWS,
    GRAVITY,
    HEAD,
    KNEES,
    LEFT,
    NECK,
    RIGHT,
    SHOULDERS,
    SIDE,
    SIDE_NAMES,
    SPINE,
    TOE_AHEAD,
)
from keytween.data.procedural.locomotion import Gait, length_factors, stepping_track
from keytween.data.procedural.paths import path_plan
from keytween.data.procedural.pieces import fit_seconds, root_from_feet, swing_foot
from keytween.data.procedural.rig import track_joints
from keytween.data.procedural.rotations import forward, in_world, leftward
from keytween.data.procedural.timing import ease, smoothstep, snap, spline
from keytween.data.procedural.tracks import ActionContext, Segment, Track


# ------------------------------------------------------------------------------------- stepping in place
def _in_place(
    ctx: ActionContext, *, steps: int, period: float, swing: float, lift: float, reach: float, pitch: float, lead: int
) -> tuple[Track, np.ndarray, np.ndarray]:
    """Alternate feet lifting (toe `lift` m up, `reach` m forward at the top, the toes pointing down by
    `pitch`) and landing where they stood, `steps` times, one lift every `period` s, each in the air for
    `swing` periods. Returns the track, frame times and each foot's lift (0..1) over time (T, 2)."""
    first = EDGE_SECONDS + 0.1
    track, t = ctx.hold(first + (steps - 1) * period + swing * period + EDGE_SECONDS + 0.1)
    home = ctx.stance.toe.copy()
    h = ctx.stance.heading
    for k in range(steps):
        foot = lead if k % 2 == 0 else 1 - lead
        start = first + k * period
        duration = swing * period
        swing_foot(track, t, foot, start, duration, home[foot], ctx.stance.yaw[foot], lift, 0.25, 0.5)
        tau = np.clip((t - start) / duration, 0.0, 1.0)
        during = (t > start) & (t < start + duration)
        arc = np.sin(math.pi * tau) ** 2
        # Forward only while high (sin^2 against the height's sin): the toe never moves near the floor.
        track.toe[during, foot, 0] += (reach * arc * forward(h)[0])[during]
        track.toe[during, foot, 2] += (reach * arc * forward(h)[1])[during]
        track.foot_pitch[during, foot] = np.maximum(
            track.foot_pitch[during, foot], (pitch * np.sin(math.pi * tau))[during]
        )
    raised = np.clip(track.toe[..., 1] / lift, 0.0, 1.0)
    # The weight moves over the standing foot.
    sway = gaussian_filter1d(raised[:, RIGHT] - raised[:, LEFT], 2.0, mode="nearest")
    track.root_xz += (0.025 * sway)[:, None] * leftward(h)
    track.pelvis[:, 2] += 0.03 * sway
    return track, t, raised


def _pump_arms(track: Track, raised: np.ndarray, gain: float, elbow: float, active: np.ndarray) -> None:
    """Arms swing against the legs: the left arm forward while the right knee is up; elbows bend by `elbow`."""
    lead = gaussian_filter1d(raised[:, RIGHT] - raised[:, LEFT], 1.0, mode="nearest")
    track.body[:, SHOULDERS[LEFT], 0] += gain * lead
    track.body[:, SHOULDERS[RIGHT], 0] -= gain * lead
    track.body[:, list(ELBOWS), 1] += (elbow * active)[:, None]


def jog_in_place(ctx: ActionContext) -> Segment:
    """Jog on the spot: quick alternating steps with a short flight, heels kicking up a little, arms bent."""
    rng, style = ctx.rng, ctx.style
    period = rng.uniform(0.3, 0.36) / style.tempo
    steps = int(rng.integers(8, 19))
    steps = max(6, min(steps, int((ctx.max_seconds - 2 * EDGE_SECONDS - 0.6) / period)))
    lead = int(rng.integers(2))
    track, t, raised = _in_place(ctx, steps=steps, period=period, swing=1.2, lift=rng.uniform(0.14, 0.22),
                                 reach=-0.03, pitch=0.7, lead=lead)  # fmt: skip
    active = ease(t, EDGE_SECONDS, EDGE_SECONDS + 0.3) * (1 - ease(t, t[-1] - EDGE_SECONDS - 0.3, t[-1] - EDGE_SECONDS))
    airborne = gaussian_filter1d((track.toe[..., 1] > 1e-6).all(-1).astype(np.float64), 1.0)
    track.root_y = style.height - 0.03 * active + 0.025 * airborne
    track.pelvis[:, 0] += 0.06 * active
    _pump_arms(track, raised, 0.5 * style.energy, 1.3, active)
    return Segment("jog_in_place", track, {"steps": steps, "lead": SIDE_NAMES[lead]})


def march_in_place(ctx: ActionContext) -> Segment:
    """March on the spot with high knees (the thigh near horizontal), arms swinging."""
    rng, style = ctx.rng, ctx.style
    knees = str(rng.choice(["high", "high", "normal"]))
    period = rng.uniform(0.45, 0.6) / style.tempo
    steps = int(rng.integers(6, 15))
    steps = max(4, min(steps, int((ctx.max_seconds - 2 * EDGE_SECONDS - 0.8) / period)))
    lift = rng.uniform(0.3, 0.4) if knees == "high" else rng.uniform(0.16, 0.24)
    track, t, raised = _in_place(ctx, steps=steps, period=period, swing=0.85, lift=lift,
                                 reach=0.3 * lift, pitch=0.5, lead=int(rng.integers(2)))  # fmt: skip
    active = ease(t, EDGE_SECONDS, EDGE_SECONDS + 0.3) * (1 - ease(t, t[-1] - EDGE_SECONDS - 0.3, t[-1] - EDGE_SECONDS))
    track.pelvis[:, 0] -= 0.03 * active
    _pump_arms(track, raised, 0.9 * style.energy, 0.5, active)
    return Segment("march_in_place", track, {"steps": steps, "knees": knees})


def stairs_in_place(ctx: ActionContext) -> Segment:
    """Step up and down on the spot as if climbing stairs (the floor stays flat): each foot rises as onto
    a step and comes back down, the body leaning into the climb, the knees giving a little on each step."""
    rng, style = ctx.rng, ctx.style
    period = rng.uniform(0.6, 0.8) / style.tempo
    steps = int(rng.integers(4, 11))
    steps = max(4, min(steps, int((ctx.max_seconds - 2 * EDGE_SECONDS - 1.0) / period)))
    track, t, raised = _in_place(ctx, steps=steps, period=period, swing=0.75, lift=rng.uniform(0.22, 0.3),
                                 reach=0.14, pitch=0.25, lead=int(rng.integers(2)))  # fmt: skip
    active = ease(t, EDGE_SECONDS, EDGE_SECONDS + 0.4) * (1 - ease(t, t[-1] - EDGE_SECONDS - 0.4, t[-1] - EDGE_SECONDS))
    lean = rng.uniform(0.12, 0.22)
    track.pelvis[:, 0] += lean * active
    track.body[:, SPINE[1], 0] += 0.5 * lean * active
    track.body[:, NECK, 0] += 0.15 * active  # eyes on the steps
    # Knees stay a little bent, as on a stair, dipping as the raised foot comes down.
    track.root_y = style.height - (0.02 + 0.02 * raised.max(1)) * active
    _pump_arms(track, raised, 0.45 * style.energy, 0.35, active)
    return Segment("stairs_in_place", track, {"steps": steps})


# ------------------------------------------------------------------------------------- jumps between stances
@dataclass(frozen=True)
class _Place:
    """Where the body stands: pelvis ground centre, heading, and each foot's toe (left, ahead) in its frame."""

    center: np.ndarray
    heading: float
    feet: np.ndarray  # (2, 2): lateral (+ left), ahead
    splay: np.ndarray  # (2,) foot yaw relative to the heading

    def toes(self) -> np.ndarray:
        toe = np.zeros((2, 3))
        toe[:, [0, 2]] = self.center + in_world(self.heading, self.feet[:, 0], self.feet[:, 1])
        return toe


def _place(ctx: ActionContext) -> _Place:
    style = ctx.style
    feet = np.stack([SIDE * style.width, np.full(2, TOE_AHEAD)], -1)
    return _Place(ctx.stance.center(), ctx.stance.heading, feet, SIDE * style.splay)


def _leaps(
    ctx: ActionContext,
    places: list[_Place],
    *,
    height: float,
    crouch: float,
    push: float = 0.15,
    absorb: float = 0.3,
    first_crouch: float = 0.45,
    rebound: float = 0.2,
    arms: float = 1.0,
) -> tuple[Track, np.ndarray, list[tuple[float, float]], np.ndarray]:
    """Two-footed jumps from ctx's stance to places[0], then to places[1]...: crouch, push off, fly, land,
    absorb. Returns the track, frame times, flight spans, and the progress (T,) from one place to the next
    (k + fraction during the k-th jump)."""
    # One piece: every leap's crouch, push, flight and landing append to the same keys and clock.
    rng, style = ctx.rng, ctx.style
    y0 = style.height
    starts = [_place(ctx)] + places
    keys, ys, dys = [0.0, EDGE_SECONDS], [y0, y0], [0.0, 0.0]
    pkeys, ps, dps = [0.0, EDGE_SECONDS], [0.0, 0.0], [0.0, 0.0]
    flights: list[tuple[float, float]] = []
    time = EDGE_SECONDS
    for k in range(len(places)):
        flight = snap(2.0 * math.sqrt(2.0 * height * rng.uniform(0.9, 1.1) / GRAVITY))
        vy = GRAVITY * flight / 2.0
        v = 1.0 / (flight + (push + absorb) / 2.0)  # progress per second, constant in the air
        bottom = time + (first_crouch if k == 0 else rebound) / style.tempo
        take_off = snap(bottom + push)
        land = take_off + flight
        keys += [bottom, take_off, land, land + absorb]
        ys += [y0 - crouch, y0 + 0.02, y0 + 0.02, y0 - 0.6 * crouch]
        dys += [0.0, vy, -vy, 0.0]
        pkeys += [bottom, take_off, land, land + absorb]
        ps += [k, k + v * push / 2, k + 1 - v * absorb / 2, k + 1]
        dps += [0.0, v, v, 0.0]
        flights.append((take_off, land))
        time = land + absorb
    end = time + 0.45 + EDGE_SECONDS
    keys += [time + 0.45, end]
    ys += [y0, y0]
    dys += [0.0, 0.0]
    pkeys += [time + 0.45, end]
    ps += [len(places)] * 2
    dps += [0.0, 0.0]
    track, t = ctx.hold(end)
    track.root_y = spline(t, np.asarray(keys), np.asarray(ys), np.asarray(dys))
    progress = spline(t, np.asarray(pkeys), np.asarray(ps), np.asarray(dps))
    index = np.clip(np.floor(progress).astype(int), 0, len(places) - 1)
    frac = (progress - index)[:, None]
    a_center = np.stack([starts[i].center for i in index])
    b_center = np.stack([starts[i + 1].center for i in index])
    a_heading = np.array([starts[i].heading for i in index])
    b_heading = np.array([starts[i + 1].heading for i in index])
    track.root_xz = a_center + (b_center - a_center) * frac
    track.heading = a_heading + (b_heading - a_heading) * frac[:, 0]
    for k, (take_off, land) in enumerate(flights):
        a, b = starts[k], starts[k + 1]
        tau = np.clip((t - take_off) / (land - take_off), 0.0, 1.0)
        during, after = (t > take_off) & (t < land), t >= land
        center = a.center + (b.center - a.center) * tau[:, None]
        heading = a.heading + (b.heading - a.heading) * tau
        feet = a.feet + (b.feet - a.feet) * tau[:, None, None]
        toe = np.zeros((len(t), 2, 3))
        toe[..., [0, 2]] = center[:, None] + in_world(heading[:, None], feet[..., 0], feet[..., 1])
        toe[..., 1] = (track.root_y - (y0 + 0.02) + 0.06 * np.sin(math.pi * tau))[:, None]
        yaw = heading[:, None] + a.splay + (b.splay - a.splay) * tau[:, None]
        track.toe[during] = toe[during]
        track.foot_yaw[during] = yaw[during]
        track.toe[after] = b.toes()
        track.foot_yaw[after] = b.heading + b.splay
        pitch = 0.7 * (ease(t, take_off - push, take_off) * (t <= take_off) + (1 - smoothstep(tau / 0.8)) * during)
        track.foot_pitch += pitch[:, None]
    squat = np.clip((y0 - track.root_y) / max(crouch, 1e-3), 0.0, 1.0)
    track.pelvis[:, 0] += 0.45 * squat
    track.body[:, SPINE[1], 0] += 0.15 * squat
    track.body[:, NECK, 0] -= 0.3 * squat
    track.knee_out += 0.1 * squat[:, None]
    if arms:
        swing_keys, swing = [0.0, EDGE_SECONDS], [0.0, 0.0]
        for (take_off, land), bottom in zip(flights, keys[2 : 2 + 4 * len(flights) : 4], strict=True):
            swing_keys += [bottom, take_off, land]
            swing += [-0.6 * arms, 1.4 * arms, 0.3 * arms]
        swing_keys += [end - EDGE_SECONDS, end]
        swing += [0.0, 0.0]
        lift = spline(t, np.asarray(swing_keys), np.asarray(swing)) * style.energy
        track.body[:, list(SHOULDERS), 0] += lift[:, None]
        track.body[:, list(ELBOWS), 1] += 0.3 * np.abs(lift)[:, None]
    return track, t, flights, progress


def jumping_jacks(ctx: ActionContext) -> Segment:
    """Jumping jacks: jump the feet apart while the arms swing up overhead, jump them back together while
    the arms come down; two to eight times."""
    rng, style = ctx.rng, ctx.style
    count = int(rng.integers(2, 9))
    cycle = 2 * (0.1 + 0.25 + 0.15 + 0.06)  # two jumps (push, flight, absorb, rebound) per jack
    count = max(2, min(count, int((ctx.max_seconds - 2 * EDGE_SECONDS - 1.2) / cycle)))
    start = _place(ctx)
    apart = rng.uniform(0.2, 0.3)
    wide = _Place(start.center, start.heading, start.feet + np.array([[apart, 0.0], [-apart, 0.0]]),
                  start.splay + SIDE * 0.25)  # fmt: skip
    places = [wide, start] * count
    track, t, _, progress = _leaps(ctx, places, height=rng.uniform(0.06, 0.1), crouch=rng.uniform(0.05, 0.08),
                                   push=0.1, absorb=0.15, first_crouch=0.3, rebound=0.06, arms=0.0)  # fmt: skip
    # Arms follow the feet: up overhead while they are apart (progress near an odd number), down when together.
    spread = 0.5 - 0.5 * np.cos(math.pi * np.clip(progress, 0.0, len(places)))
    for side in (LEFT, RIGHT):
        shoulder = SHOULDERS[side]
        track.body[:, shoulder, 2] += spread * (2.8 - style.base[shoulder, 2])
        track.body[:, shoulder, 0] -= spread * style.base[shoulder, 0]
        track.body[:, ELBOWS[side], 1] += spread * 0.2
    return Segment("jumping_jacks", track, {"count": count})


def jump_side(ctx: ActionContext) -> Segment:
    """Jump sideways to the left or right with both feet, once or a few times."""
    rng = ctx.rng
    side = int(rng.integers(2))
    count = int(rng.choice([1, 1, 2, 3]))
    distance = rng.uniform(0.3, 0.6)
    place, places = _place(ctx), []
    for _ in range(count):
        place = _Place(place.center + distance * SIDE[side] * leftward(place.heading), place.heading,
                       place.feet, place.splay)  # fmt: skip
        places.append(place)
    track, _, _, _ = _leaps(ctx, places, height=rng.uniform(0.1, 0.2), crouch=rng.uniform(0.12, 0.2), arms=0.7)
    track.body[:, list(SHOULDERS), 2] += 0.1
    return Segment("jump_side", track, {"side": SIDE_NAMES[side], "count": count, "distance": round(distance, 1)})


def jump_turn(ctx: ActionContext) -> Segment:
    """Jump and turn in the air by 90 or 180 degrees to the left or right, landing on both feet."""
    rng = ctx.rng
    side = int(rng.integers(2))
    degrees = float(rng.choice([180.0, 180.0, 90.0]))
    count = int(rng.choice([1, 1, 2]))
    place, places = _place(ctx), []
    for _ in range(count):
        place = _Place(place.center, place.heading + SIDE[side] * math.radians(degrees), place.feet, place.splay)
        places.append(place)
    height = rng.uniform(0.22, 0.32) if degrees == 180 else rng.uniform(0.14, 0.24)
    track, _, _, _ = _leaps(ctx, places, height=height, crouch=rng.uniform(0.15, 0.22), arms=0.8)
    return Segment("jump_turn", track, {"side": SIDE_NAMES[side], "angle": round(degrees), "count": count})


# ------------------------------------------------------------------------------------- skipping
def skip(ctx: ActionContext) -> Segment:
    """Skip forward: step and hop on one foot, then on the other, the free knee swinging up high."""
    rng, style = ctx.rng, ctx.style
    cycles = int(rng.integers(4, 9))
    length, hop = rng.uniform(0.35, 0.5), rng.uniform(0.1, 0.2)
    stand, flight, land = rng.uniform(0.1, 0.14) / style.tempo, 0.2, rng.uniform(0.12, 0.16) / style.tempo
    cycle = stand + flight + land
    cycles = max(3, min(cycles, int((ctx.max_seconds - 2 * EDGE_SECONDS - 1.2) / cycle)))
    lead = int(rng.integers(2))
    h, center = ctx.stance.heading, ctx.stance.center()
    lift_first = EDGE_SECONDS + 0.1
    landings = lift_first + 0.45 + cycle * np.arange(cycles)  # each support foot lands, then hops
    end = landings[-1] + stand + flight + 0.5 + EDGE_SECONDS + 0.1
    track, t = ctx.hold(end)

    def toe_at(foot: int, distance: float) -> np.ndarray:
        toe = np.zeros(3)
        toe[[0, 2]] = center + distance * forward(h) + in_world(h, SIDE[foot] * style.width, TOE_AHEAD)
        return toe

    reached = 0.0
    for k in range(cycles):
        foot = lead if k % 2 == 0 else 1 - lead
        reached += (0.5 * length if k == 0 else length) + (hop if k else 0.0)
        lift_at = lift_first if k == 0 else landings[k - 1] + 0.03
        swing_foot(track, t, foot, lift_at, landings[k] - lift_at, toe_at(foot, reached), ctx.stance.yaw[foot],
                   rng.uniform(0.22, 0.3) if k else 0.12, 0.4, 0.45)  # fmt: skip
        # The hop: the support foot leaves the floor, carried forward by `hop`, and lands again.
        swing_foot(track, t, foot, landings[k] + stand, flight, toe_at(foot, reached + hop), ctx.stance.yaw[foot],
                   0.07, 0.5, 0.5)  # fmt: skip
    last = lead if (cycles - 1) % 2 == 0 else 1 - lead
    swing_foot(track, t, 1 - last, landings[-1] + 0.03, stand + flight + 0.35, toe_at(1 - last, reached + hop),
               ctx.stance.yaw[1 - last], 0.15, 0.3, 0.45)  # fmt: skip
    root_from_feet(track, style, 0.12)
    # Ballistic pelvis in each hop (both feet are off the floor), a dip on each landing.
    keys, ys, dys = [0.0, lift_first], [style.height, style.height], [0.0, 0.0]
    vy = GRAVITY * flight / 2.0
    for landing in landings:
        keys += [landing, landing + stand, landing + stand + flight, landing + stand + flight + 0.5 * land]
        ys += [style.height - 0.03, style.height, style.height, style.height - 0.04]
        dys += [0.0, vy, -vy, 0.0]
    keys += [end - EDGE_SECONDS, end]
    ys += [style.height] * 2
    dys += [0.0, 0.0]
    track.root_y = spline(t, np.asarray(keys), np.asarray(ys), np.asarray(dys))
    active = ease(t, lift_first, lift_first + 0.3) * (1 - ease(t, end - EDGE_SECONDS - 0.4, end - EDGE_SECONDS))
    track.pelvis[:, 0] += 0.08 * active
    ahead = ((track.toe[..., [0, 2]] - track.root_xz[:, None]) * forward(h)).sum(-1)
    lead_curve = gaussian_filter1d(ahead[:, RIGHT] - ahead[:, LEFT], 1.0, mode="nearest")
    track.body[:, SHOULDERS[LEFT], 0] += 1.4 * style.energy * lead_curve
    track.body[:, SHOULDERS[RIGHT], 0] -= 1.4 * style.energy * lead_curve
    track.body[:, list(ELBOWS), 1] += (0.9 * active)[:, None]
    return Segment("skip", track, {"count": cycles, "distance": round(reached + hop, 1)})


# ------------------------------------------------------------------------------------- lunges and balance
def lunge(ctx: ActionContext) -> Segment:
    """Step forward into a lunge on the left or right leg (the back knee nearly to the floor), push back
    up to standing; once to three times."""
    rng, style = ctx.rng, ctx.style
    leg = int(rng.integers(2))
    back = 1 - leg
    count = int(rng.choice([1, 1, 2, 3]))
    step, down, hold, up = 0.5 / style.tempo, rng.uniform(0.5, 0.7) / style.tempo, rng.uniform(0.2, 0.7), 0.55
    rep = 2 * step + down + hold + up
    count = max(1, min(count, int((ctx.max_seconds - 2 * EDGE_SECONDS) / rep)))
    track, t = ctx.hold(EDGE_SECONDS + count * rep + EDGE_SECONDS)
    h, center = ctx.stance.heading, ctx.stance.center()
    home = ctx.stance.toe[leg].copy()
    out = home.copy()
    distance = rng.uniform(0.7, 0.9)
    out[[0, 2]] += distance * forward(h)
    keys, levels, shifts = [0.0], [0.0], [0.0]
    time = EDGE_SECONDS
    for _ in range(count):
        swing_foot(track, t, leg, time, step, out, ctx.stance.yaw[leg], 0.1, 0.2)
        lowest = time + step + down
        keys += [time, time + step, lowest, lowest + hold, lowest + hold + up]
        levels += [0.0, 0.2, 1.0, 1.0, 0.2]
        shifts += [0.0, 0.7, 1.0, 1.0, 0.7]
        back_home = Track.hold(ctx.stance, style, len(t))
        back_home.toe[:, leg] = out
        swing_foot(back_home, t, leg, lowest + hold + up, step, home, ctx.stance.yaw[leg], 0.1, 0.2)
        returning = t >= lowest + hold + up
        track.toe[returning, leg] = back_home.toe[returning, leg]
        track.foot_pitch[returning, leg] = back_home.foot_pitch[returning, leg]
        time += rep
    keys.append(t[-1])
    levels.append(0.0)
    shifts.append(0.0)
    level = spline(t, np.asarray(keys), np.asarray(levels))
    # Between the feet and low: the front shin near vertical, the back knee above the floor; the pelvis
    # moves forward with the stepping foot, before it goes down.
    drop = rng.uniform(0.3, 0.38)
    shift = spline(t, np.asarray(keys), np.asarray(shifts))
    track.root_xz = center + (0.48 * distance * shift)[:, None] * forward(h)
    track.root_y = style.height - drop * level
    track.foot_pitch[:, back] = np.maximum(track.foot_pitch[:, back], 1.0 * level)
    track.knee_out[:, back] -= level * (style.splay + style.knee_out)
    track.pelvis[:, 0] += 0.05 * level
    track.body[:, list(SHOULDERS), 2] += (0.25 * level)[:, None]
    track.body[:, list(ELBOWS), 1] += (0.9 * level)[:, None]
    # Raise the pelvis until the back knee stays above the floor (the leg's IK is not linear in it).
    clearance = rng.uniform(0.07, 0.1)
    low = level > 0.8
    for _ in range(6):
        knee_y = float(track_joints(track)[low, KNEES[back], 1].min())
        if knee_y >= clearance - 1e-3:
            break
        track.root_y += (clearance - knee_y) * level
    return Segment("lunge", track, {"leg": SIDE_NAMES[leg], "count": count})


def balance(ctx: ActionContext) -> Segment:
    """Stand on one leg (left or right) for two to four seconds, the other knee raised in front or the
    foot lifted behind, arms out to the sides or down, with small corrections; put the foot back down."""
    rng, style = ctx.rng, ctx.style
    leg = int(rng.integers(2))
    free = 1 - leg
    pose = str(rng.choice(["knee", "back"]))
    arms = str(rng.choice(["out", "down"]))
    hold = fit_seconds(rng.uniform(2.0, 4.0), 1.2, ctx.max_seconds - 2 * EDGE_SECONDS - 1.6)
    shift, lift, lower = 0.45, 0.45, 0.45
    t0 = EDGE_SECONDS
    t1 = t0 + shift
    t2 = t1 + lift
    t3 = t2 + hold
    t4 = t3 + lower
    track, t = ctx.hold(t4 + shift + EDGE_SECONDS)
    h = ctx.stance.heading
    over = spline(t, np.array([0.0, t0, t1, t3, t4, t4 + shift]), np.array([0.0, 0.0, 1.0, 1.0, 1.0, 0.0]))
    up = spline(t, np.array([0.0, t1, t2, t3, t4]), np.array([0.0, 0.0, 1.0, 1.0, 0.0]))
    # Small corrections of the weight while standing on one foot.
    wobble = (np.sin(2 * math.pi * t / rng.uniform(0.9, 1.4)) + 0.5 * np.sin(2 * math.pi * t / 0.55)) * up
    track.root_xz += ((0.07 * SIDE[leg] * over + 0.01 * wobble)[:, None] * leftward(h)
                      + (0.008 * wobble)[:, None] * forward(h))  # fmt: skip
    track.pelvis[:, 2] += 0.03 * SIDE[leg] * over + 0.02 * wobble
    rest = ctx.stance.toe[free].copy()
    raised = rest.copy()
    if pose == "knee":
        raised[[0, 2]] += 0.22 * forward(h)
        raised[1] = rng.uniform(0.3, 0.42)
    else:
        raised[[0, 2]] -= 0.2 * forward(h)
        raised[1] = rng.uniform(0.25, 0.38)
    rising = smoothstep(up / 0.5)
    travel = smoothstep((up - 0.15) / 0.85)
    track.toe[:, free] = rest + (raised - rest) * travel[:, None]
    track.toe[:, free, 1] = raised[1] * rising
    track.foot_pitch[:, free] = 0.5 * up
    if arms == "out":
        track.body[:, list(SHOULDERS), 2] += (up * 1.1 * style.energy)[:, None]
        track.body[:, list(SHOULDERS), 2] += (0.08 * wobble)[:, None] * SIDE
    else:
        track.body[:, list(SHOULDERS), 2] += (0.15 * up)[:, None]
    track.body[:, HEAD, 0] += 0.1 * up
    params = {"leg": SIDE_NAMES[leg], "pose": pose, "arms": arms, "hold": round(hold, 1)}
    return Segment("balance", track, params)


# ------------------------------------------------------------------------------------- crouch-walk and stumble
def crouch_walk(ctx: ActionContext) -> Segment:
    """Walk forward crouched low (knees deeply bent, the trunk leaning forward), in short careful steps."""
    rng, style = ctx.rng, ctx.style
    pace = str(rng.choice(["slow", "normal"]))
    period = (rng.uniform(0.65, 0.8) if pace == "slow" else rng.uniform(0.5, 0.62)) / style.tempo
    length = rng.uniform(0.3, 0.42)
    low = rng.uniform(0.25, 0.33)
    gait = Gait(period, 0.8, 0.09, 0.3, low, rng.uniform(0.45, 0.6), 0.3, 0.5, 0.0, start=(0.5,), stop=(0.0, 0.6))
    steps = int(rng.integers(6, 12))
    while steps > 6 and (steps + 2) * period * 1.2 + 2 * EDGE_SECONDS > ctx.max_seconds:
        steps -= 1
    factors = length_factors(steps, gait, "alternate")
    plan = path_plan(ctx.stance, style.width + 0.03, style.splay, np.zeros_like, np.cumsum(factors) * length,
                     int(rng.integers(2)))  # fmt: skip
    track = stepping_track(ctx, gait, plan, factors, "alternate")
    low_level = np.clip((style.height - track.root_y) / low, 0.0, 1.0)
    track.knee_out += (0.25 * low_level)[:, None]
    track.body[:, SPINE[1], 0] += 0.15 * low_level
    track.body[:, NECK, 0] -= 0.35 * low_level  # looking ahead, not at the floor
    track.body[:, list(SHOULDERS), 0] += (0.3 * low_level)[:, None]
    track.body[:, list(ELBOWS), 1] += (0.6 * low_level)[:, None]
    return Segment("crouch_walk", track, {"pace": pace, "steps": steps})


def stumble(ctx: ActionContext) -> Segment:
    """Stumble forward or backward as if tripped or pushed: the trunk lurches, the arms fly out, two to four
    hurried steps catch the fall, and the body straightens up again."""
    rng, style = ctx.rng, ctx.style
    direction = str(rng.choice(["forward", "forward", "backward"]))
    steps = int(rng.integers(2, 5))
    period = rng.uniform(0.26, 0.32) / style.tempo
    gait = Gait(period, 0.85, 0.1, 0.2, 0.05, 0.0, 0.0, 0.0, 0.0, start=(1.0,), stop=(0.0,))
    lengths = np.concatenate([np.linspace(rng.uniform(0.45, 0.6), 0.3, steps), [0.0]])
    if direction == "backward":
        lengths *= 0.7
    distances = np.cumsum(lengths)
    travel = 0.0 if direction == "forward" else math.pi
    plan = path_plan(ctx.stance, style.width, style.splay, np.zeros_like, distances, int(rng.integers(2)), travel)
    factors = np.concatenate([np.ones(steps), [0.0]])
    track = stepping_track(ctx, gait, plan, factors, "alternate")
    t = ctx.times(track.frames)
    h = ctx.stance.heading
    start = EDGE_SECONDS + 0.05
    lurch = spline(t, np.array([0.0, start - 0.2, start + 0.15, start + steps * period, t[-1] - EDGE_SECONDS, t[-1]]),
                   np.array([0.0, 0.0, 1.0, 0.6, 0.0, 0.0]))  # fmt: skip
    sign = 1.0 if direction == "forward" else -1.0
    track.root_xz += (sign * 0.06 * lurch)[:, None] * forward(h)
    track.pelvis[:, 0] += sign * 0.3 * lurch
    track.body[:, SPINE[1], 0] += sign * 0.15 * lurch
    track.body[:, NECK, 0] -= sign * 0.2 * lurch
    track.root_y -= 0.05 * lurch
    flail = lurch * style.energy
    track.body[:, list(SHOULDERS), 0] += (flail * (0.9 if direction == "forward" else 1.3))[:, None]
    track.body[:, list(SHOULDERS), 2] += (flail * 0.6)[:, None]
    track.body[:, list(ELBOWS), 1] += (flail * 0.5)[:, None]
    return Segment("stumble", track, {"direction": direction, "steps": steps})
