"""Floor work: sit down on the floor (legs crossed or stretched out) and stand up, lie down on the back and
get up, crawl on hands and knees.

Poses are keyed: the pelvis (ahead of the start centre, height, tilt), spine, arms and knees follow
splines through key poses, while each foot moves between places on the floor so that its toe rises
before it travels and travels only while it is clear of the floor. Hands that must touch the floor
(crawling) get their arm angles from a small damped least-squares IK on keytween's own forward
kinematics, so the wrists land on their targets and never go below the floor.
"""

from __future__ import annotations

import math
from dataclasses import fields, replace

import numpy as np

from keytween.data.procedural.body import (
    EDGE_SECONDS,
    ELBOWS,
    HIP_OFFSETS,
    KNEES,
    LEFT,
    NECK,
    RIGHT,
    SHIN,
    SHOULDERS,
    SIDE,
    SPINE,
    THIGH,
    TOE_OFFSET,
    WRISTS,
)
from keytween.data.procedural.pieces import fit_seconds
from keytween.data.procedural.rig import track_joints
from keytween.data.procedural.rotations import euler_xyz, forward, in_world, rot_x
from keytween.data.procedural.timing import smoothstep, spline
from keytween.data.procedural.tracks import ActionContext, Segment, Track
from keytween.geometry import yaw_matrices

# Heights (m) of joint centres above the floor for a body resting on it.
HIP_SEATED = 0.1  # hip joints of a body sitting on the floor
PELVIS_LYING = 0.11  # the pelvis of a body lying on its back
WRIST_ON_FLOOR = 0.05  # a wrist whose palm rests on the floor
KNEE_ON_FLOOR = 0.07  # a knee resting on the floor


# ------------------------------------------------------------------------------------- keyed poses
def keyed(t: np.ndarray, keys: list[float], values: list) -> np.ndarray:
    """A spline through (keys, values) sampled at t (values may be arrays)."""
    return spline(t, np.asarray(keys), np.asarray(values, dtype=np.float64))


def move_foot(
    track: Track,
    t: np.ndarray,
    foot: int,
    start: float,
    end: float,
    toe: np.ndarray,
    yaw: float,
    pitch: float,
    knee_out: float | None = None,
) -> None:
    """Move a foot between two places on or near the floor over [start, end]: the toe rises (or the foot
    tips) first, travels while it is clear of the floor and settles last, so it never slides on it."""
    before = t < start
    last = np.flatnonzero(before)[-1] if before.any() else 0
    toe0, yaw0, pitch0 = track.toe[last, foot].copy(), track.foot_yaw[last, foot], track.foot_pitch[last, foot]
    knee0 = track.knee_out[last, foot]
    u = np.clip((t - start) / (end - start), 0.0, 1.0)
    rising = toe[1] > toe0[1]
    settle = smoothstep(u / 0.3) if rising else smoothstep((u - 0.7) / 0.3)
    travel = smoothstep((u - 0.25) / 0.5)
    height = toe0[1] + (toe[1] - toe0[1]) * settle + 0.08 * np.sin(math.pi * np.clip((u - 0.1) / 0.8, 0.0, 1.0))
    span = t >= start
    track.toe[span, foot, 0] = (toe0[0] + (toe[0] - toe0[0]) * travel)[span]
    track.toe[span, foot, 2] = (toe0[2] + (toe[2] - toe0[2]) * travel)[span]
    track.toe[span, foot, 1] = height[span]
    track.foot_yaw[span, foot] = (yaw0 + (yaw - yaw0) * travel)[span]
    track.foot_pitch[span, foot] = (pitch0 + (pitch - pitch0) * smoothstep(u))[span]
    if knee_out is not None:
        track.knee_out[span, foot] = (knee0 + (knee_out - knee0) * smoothstep(u))[span]


def hips_of(root: np.ndarray, heading: float, tilt: float) -> np.ndarray:
    """World hip joints (2, 3) of a pelvis at root (3,) with this heading and forward tilt."""
    rotation = yaw_matrices(np.asarray(heading)) @ euler_xyz(np.array([tilt, 0.0, 0.0]))
    return root + (rotation @ HIP_OFFSETS[..., None])[..., 0]


def _ground(center: np.ndarray, heading: float, lateral: float, ahead: float, y: float) -> np.ndarray:
    point = np.zeros(3)
    point[[0, 2]] = center + in_world(heading, lateral, ahead)
    point[1] = y
    return point


def _legs_out(ctx: ActionContext, root: np.ndarray, tilt: float) -> tuple[np.ndarray, float]:
    """Toe targets (2, 3) of legs stretched out along the floor from a seated pelvis, and their pitch
    (the toes pointing up, the heels on the floor)."""
    h, pitch = ctx.stance.heading, -1.2
    hips = hips_of(root, h, tilt)
    toes = np.zeros((2, 3))
    for foot in (LEFT, RIGHT):
        ankle = hips[foot].copy()
        ankle[[0, 2]] += 0.96 * (THIGH + SHIN) * forward(h) + 0.03 * SIDE[foot] * in_world(h, 1.0, 0.0)
        ankle[1] = 0.075
        toes[foot] = ankle + yaw_matrices(np.asarray(h)) @ rot_x(np.asarray(pitch)) @ TOE_OFFSET
    return toes, pitch


def _sitting(ctx: ActionContext, legs: str, lie: bool) -> tuple[Track, dict]:
    """Sit down on the floor (and, if `lie`, lie back), stay, and stand up again."""
    rng, style = ctx.rng, ctx.style
    h, center, y0 = ctx.stance.heading, ctx.stance.center(), style.height
    down, up = rng.uniform(1.2, 1.5) / style.tempo, rng.uniform(1.3, 1.6) / style.tempo
    fold = 0.7 / style.tempo
    back = rng.uniform(0.42, 0.5)
    recline = rng.uniform(0.9, 1.2) / style.tempo if lie else 0.0
    fixed = EDGE_SECONDS * 2 + down + up + 2 * fold + 2 * recline + 0.3
    hold = fit_seconds(rng.uniform(1.0, 3.0), 0.6, ctx.max_seconds - fixed - 0.1)
    t0 = EDGE_SECONDS
    t_seat = t0 + down  # seated with the knees up
    t_fold = t_seat + fold + 0.15  # legs arranged (each foot moves once the body sits on the floor)
    t_lie = t_fold + recline
    t_hold = t_lie + hold
    t_sit = t_hold + recline
    t_unfold = t_sit + fold + 0.15
    t_end = t_unfold + up
    track, t = ctx.hold(t_end + EDGE_SECONDS)

    seat_y = HIP_SEATED - HIP_OFFSETS[0, 1]
    seat_root = np.array([*(center - back * forward(h))])
    seat_root3 = np.array([seat_root[0], seat_y, seat_root[1]])
    sit_tilt = -0.12
    # Key poses: standing, half-way down (leaning forward), seated with the knees up, legs arranged, lying.
    keys = [0.0, t0, t0 + 0.5 * down, t_seat, t_fold]
    ahead = [0.0, 0.0, -0.15, -back, -back]
    height = [y0, y0, 0.52, seat_y, seat_y]
    tilt = [0.0, 0.0, 0.75, sit_tilt, sit_tilt]
    spine = [0.0, 0.0, 0.25, 0.15, 0.08]
    reach = [0.0, 0.0, 1.1, 0.8, 0.55]  # arms forward for balance, then hands on the knees or thighs
    if lie:
        keys += [t_lie, t_hold]
        ahead += [-back - 0.08, -back - 0.08]  # tilting back brings the hips towards the feet: keep them
        height += [PELVIS_LYING, PELVIS_LYING]
        tilt += [-1.5, -1.5]
        spine += [0.0, 0.0]
        reach += [0.0, 0.0]
    keys += [t_sit, t_unfold, t_unfold + 0.5 * up, t_end, t_end + EDGE_SECONDS]
    ahead += [-back, -back, -0.15, 0.0, 0.0]
    height += [seat_y, seat_y, 0.52, y0, y0]
    tilt += [sit_tilt, sit_tilt, 0.8, 0.0, 0.0]
    spine += [0.08, 0.15, 0.25, 0.0, 0.0]
    reach += [0.55, 0.8, 1.2, 0.0, 0.0]
    forward_offset = keyed(t, keys, ahead)
    track.root_xz = center + forward_offset[:, None] * forward(h)
    track.root_y = keyed(t, keys, height)
    track.pelvis[:, 0] = keyed(t, keys, tilt)
    track.body[:, SPINE[1], 0] += keyed(t, keys, spine)
    track.body[:, SPINE[2], 0] += 0.5 * keyed(t, keys, spine)
    arms = keyed(t, keys, reach) * style.energy
    track.body[:, list(SHOULDERS), 0] += arms[:, None]
    track.body[:, list(ELBOWS), 1] += 0.4 * arms[:, None]
    down_level = np.clip((y0 - track.root_y) / (y0 - seat_y), 0.0, 1.0)
    track.body[:, NECK, 0] -= 0.25 * down_level * (1 - np.clip(-track.pelvis[:, 0] / 1.5, 0, 1))
    track.knee_out += (0.3 * down_level)[:, None]

    home = ctx.stance.toe.copy()
    yaws = ctx.stance.yaw.copy()
    if legs == "out" or lie:
        toes, pitch = _legs_out(ctx, seat_root3, sit_tilt)
        for foot in (LEFT, RIGHT):
            start = t_seat + 0.15 * (foot == RIGHT)
            move_foot(track, t, foot, start, start + fold, toes[foot], h + 0.5 * SIDE[foot] * style.splay, pitch)
    else:
        # Cross-legged: each foot under the other knee, turned in, the knees falling outward.
        for foot in (LEFT, RIGHT):
            toe = _ground(seat_root, h, -SIDE[foot] * 0.1, 0.26 + 0.05 * (foot == LEFT), 0.035)
            start = t_seat + 0.15 * (foot == RIGHT)
            move_foot(track, t, foot, start, start + fold, toe, h - SIDE[foot] * 1.4, 0.0, knee_out=2.2)
    for foot in (LEFT, RIGHT):
        start = t_sit + 0.15 * (foot == RIGHT)
        move_foot(track, t, foot, start, start + fold, home[foot], yaws[foot], 0.0, knee_out=style.knee_out)
    params = {"hold": round(hold, 1)}
    return track, params


def sit_floor(ctx: ActionContext) -> Segment:
    """Sit down on the floor, cross-legged or with the legs stretched out, stay a while, and stand up."""
    legs = str(ctx.rng.choice(["crossed", "out"]))
    track, params = _sitting(ctx, legs, lie=False)
    return Segment("sit_floor", track, {"legs": legs, **params})


def lie_down(ctx: ActionContext) -> Segment:
    """Sit down on the floor, lie back flat on the back, stay a moment, sit up and stand up again."""
    track, params = _sitting(ctx, "out", lie=True)
    return Segment("lie_down", track, params)


# ------------------------------------------------------------------------------------- hands on the floor
def _frames(track: Track, index: np.ndarray) -> Track:
    return replace(track, **{f.name: getattr(track, f.name)[index] for f in fields(track)})


def reach_wrists(track: Track, targets: np.ndarray, weight: np.ndarray, iterations: int = 10) -> None:
    """Arm angles (shoulder forward and side raise, elbow bend) that put each wrist on its target (T, 2, 3)
    where weight (T,) is 1, blending back to the track's own arms where it falls to 0: damped least squares
    on finite differences of keytween's forward kinematics (both arms at once, they are independent)."""
    index = np.flatnonzero(weight > 0)
    if not len(index):
        return
    part = _frames(track, index)
    shoulder, elbow = [SHOULDERS[LEFT], SHOULDERS[RIGHT]], [ELBOWS[LEFT], ELBOWS[RIGHT]]
    own = track_joints(part)[:, list(WRISTS)]
    goal = own + (targets[index] - own) * weight[index, None, None]
    channels = [(shoulder, 0), (shoulder, 2), (elbow, 1)]
    step, previous = 1e-4, np.full(len(index), np.inf)
    for _ in range(iterations):
        wrists = track_joints(part)[:, list(WRISTS)]
        error = goal - wrists  # (frames, 2, 3)
        # Done when every frame is on target or no longer gets closer (a hand still on its way down).
        miss = np.abs(error).max((1, 2))
        if ((miss < 1e-3) | (previous - miss < 2e-4)).all():
            break
        previous = miss
        jacobian = np.zeros((len(index), 2, 3, 3))
        for column, (rows, axis) in enumerate(channels):
            part.body[:, rows, axis] += step
            jacobian[..., column] = (track_joints(part)[:, list(WRISTS)] - wrists) / step
            part.body[:, rows, axis] -= step
        jt = np.swapaxes(jacobian, -1, -2)
        delta = np.linalg.solve(jt @ jacobian + 1e-3 * np.eye(3), (jt @ error[..., None]))[..., 0]
        delta = np.clip(delta, -0.3, 0.3)
        for column, (rows, axis) in enumerate(channels):
            part.body[:, rows, axis] += delta[..., column]
        part.body[:, elbow, 1] = np.maximum(part.body[:, elbow, 1], 0.0)  # elbows do not bend backwards
    track.body[index] = part.body


def crawl(ctx: ActionContext) -> Segment:
    """Get down on hands and knees, crawl forward (a hand and the opposite knee together), and stand up."""
    # One piece: getting down, the crawl cycle and getting up share one clock and the arm IK's targets.
    rng, style = ctx.rng, ctx.style
    h, center, y0 = ctx.stance.heading, ctx.stance.center(), style.height
    fwd = forward(h)
    period = rng.uniform(0.45, 0.6) / style.tempo
    stride = rng.uniform(0.22, 0.32)
    down, up = rng.uniform(1.4, 1.7) / style.tempo, rng.uniform(1.4, 1.7) / style.tempo
    cycles = int(rng.integers(2, 5))
    cycles = max(1, min(cycles, int((ctx.max_seconds - 2 * EDGE_SECONDS - down - up - 0.4) / (2 * period))))
    t0 = EDGE_SECONDS
    t_squat, t_fours = t0 + 0.5 * down, t0 + down
    swings = [t_fours + 0.15 + k * period for k in range(2 * cycles)]
    t_done = swings[-1] + 0.9 * period + 0.15
    t_rise, t_end = t_done + 0.5 * up, t_done + up
    track, t = ctx.hold(t_end + EDGE_SECONDS)

    # All fours: toes tucked under, knees on the floor a shin ahead of them, thighs leaning back a little.
    tuck, lean = 1.05, 0.3
    home = ctx.stance.toe.copy()
    feet = yaw_matrices(ctx.stance.yaw) @ rot_x(np.full(2, tuck)) @ TOE_OFFSET
    ankles = home - feet
    knees = ankles.copy()
    knees[:, [0, 2]] += np.sqrt(SHIN**2 - (ankles[:, 1:2] - KNEE_ON_FLOOR) ** 2) * fwd
    knees[:, 1] = KNEE_ON_FLOOR
    hip = knees.mean(0)
    hip[[0, 2]] -= THIGH * math.sin(lean) * fwd
    hip[1] += THIGH * math.cos(lean)
    tilt = 1.35
    root = hip - (hips_of(np.zeros(3), h, tilt)).mean(0)
    a_fours = float(np.dot(root[[0, 2]] - center, fwd))
    keys = [0.0, t0, t_squat, t_fours, t_done, t_rise, t_end, t_end + EDGE_SECONDS]
    ahead = keyed(t, keys, [0.0, 0.0, -0.1, a_fours, a_fours, -0.1, 0.0, 0.0])
    # Each limb's progress; the pelvis moves with their mean.
    limb = np.zeros((len(t), 4))  # left hand, right hand, left knee, right knee
    for k, start in enumerate(swings):
        hand, knee = (RIGHT, 2 + LEFT) if k % 2 == 0 else (LEFT, 2 + RIGHT)
        for column in (hand, knee):
            limb[:, column] += stride * smoothstep((t - start) / (0.9 * period))
    body = limb.mean(1)
    track.root_xz = center + (ahead + body)[:, None] * fwd
    track.root_y = keyed(t, keys, [y0, y0, 0.5, root[1], root[1], 0.5, y0, y0])
    track.pelvis[:, 0] = keyed(t, keys, [0.0, 0.0, 0.8, tilt, tilt, 0.8, 0.0, 0.0])
    track.body[:, NECK, 0] -= keyed(t, keys, [0.0, 0.0, 0.3, 0.9, 0.9, 0.3, 0.0, 0.0])  # looking ahead
    track.knee_out[:] = style.knee_out * keyed(t, keys, [1.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0, 1.0])[:, None]
    reach = keyed(t, keys, [0.0, 0.0, 0.9, 1.5, 1.5, 0.9, 0.0, 0.0])
    track.body[:, list(SHOULDERS), 0] += reach[:, None]
    # Feet: heels rise and the toes tuck under on the way down, each foot follows its knee, and back.
    for k, start in enumerate(swings):
        foot = LEFT if k % 2 == 0 else RIGHT
        previous = track.toe[np.flatnonzero(t < start)[-1], foot].copy()
        target = previous.copy()
        target[[0, 2]] += stride * fwd
        move_foot(track, t, foot, start, start + 0.9 * period, target, ctx.stance.yaw[foot], tuck)
    track.foot_pitch[:] = keyed(t, keys, [0.0, 0.0, 0.7, tuck, tuck, 0.7, 0.0, 0.0])[:, None]
    # The knees rest on the floor (the IK's knee need not be where the key pose put it): move the pelvis,
    # by a few centimetres at most (a pelvis much lower folds the knees up instead of down).
    weight = keyed(t, keys, [0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0])
    moved = 0.0
    for _ in range(3):
        low = float(track_joints(track)[weight > 0.99][:, list(KNEES), 1].min())
        shift = float(np.clip(KNEE_ON_FLOOR - low, -0.04 - moved, 0.06 - moved))
        if abs(shift) < 0.005:
            break
        track.root_y += shift * weight
        moved += shift
    # Hands: on the floor under the shoulders from all fours on, each stepping with the opposite knee.
    shoulders = track_joints(track)[:, list(SHOULDERS)]
    at_fours = int(np.searchsorted(t, t_fours))
    hands = np.zeros((len(t), 2, 3))
    for side in (LEFT, RIGHT):
        place = shoulders[at_fours, side].copy()
        place[[0, 2]] += 0.05 * fwd
        place[1] = WRIST_ON_FLOOR
        hands[:, side] = place
        hands[:, side, [0, 2]] += limb[:, side, None] * fwd
        lifting = np.zeros(len(t))
        for k, start in enumerate(swings):
            if (RIGHT if k % 2 == 0 else LEFT) == side:
                lifting += np.sin(math.pi * np.clip((t - start) / (0.9 * period), 0.0, 1.0))
        hands[:, side, 1] += 0.08 * lifting
    reach_wrists(track, hands, weight)
    return Segment("crawl", track, {"cycles": cycles, "distance": round(stride * cycles, 1)})
