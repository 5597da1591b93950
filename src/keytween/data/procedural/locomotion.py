"""Locomotion: gaits, step plans and the stepping track, and the actions walk, jog, run, walk backward,
side step and turn."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from keytween.data.procedural.body import EDGE_SECONDS, ELBOWS, SHOULDERS, SIDE, SIDE_NAMES, SPINE, TOE_AHEAD
from keytween.data.procedural.pieces import arm_swing, root_from_feet, root_over_stance, swing_foot
from keytween.data.procedural.rotations import forward, in_world
from keytween.data.procedural.timing import ease
from keytween.data.procedural.tracks import ActionContext, Segment, Track


@dataclass(frozen=True)
class Gait:
    step_time: float  # seconds between lift-offs of successive steps
    swing: float  # swing duration as a fraction of step_time (> 1 gives flight phases)
    lift: float  # toe clearance (m)
    push: float  # heel raise before lift-off (rad)
    lower: float  # pelvis lower than neutral (m)
    lean: float  # forward pelvis tilt (rad)
    arm_gain: float  # arm swing per metre of foot lead (rad/m)
    elbow: float  # extra elbow bend (rad)
    bounce: float  # pelvis rise in flight (m)
    peak: float = 0.5  # when in its swing the toe is highest
    start: tuple[float, ...] = (0.5,)  # step-length factors of the first steps (speeding up)
    stop: tuple[float, ...] = (0.0,)  # ... of the last steps, the last first (0: the closing step)


def gait_for(kind: str, speed: float, tempo: float) -> Gait:
    if kind == "walk":
        # Cadence rises with speed; steps longer than about 0.7 m would outreach this body's legs.
        step = min(float(np.clip(0.6 - 0.15 * (speed - 1.0), 0.48, 0.7)), 0.7 / speed) / tempo
        push = 0.35 + 0.4 * max(speed - 1.1, 0.0)  # a longer stride rolls further onto the toes
        return Gait(step, 0.85, 0.1, push, 0.0, 0.02, 0.55, 0.1, 0.0, peak=0.4, stop=(0.0, 0.6))
    if kind == "jog":
        return Gait(0.36 / tempo, 1.3, 0.24, 0.5, 0.04, 0.12, 0.8, 1.2, 0.025, 0.4, (0.45, 0.8), (0.0, 0.5, 0.8))
    if kind == "run":
        return Gait(
            0.32 / tempo, 1.4, 0.34, 0.6, 0.06, 0.2, 0.9, 1.4, 0.035, 0.35, (0.4, 0.7, 0.9), (0.0, 0.45, 0.7, 0.9)
        )
    if kind == "backward":
        return Gait(0.62 / tempo, 0.8, 0.1, 0.15, 0.01, -0.04, 0.4, 0.1, 0.0, stop=(0.0, 0.6))
    return Gait(0.48 / tempo, 0.8, 0.09, 0.1, 0.01, 0.0, 0.0, 0.0, 0.0)  # side steps and turns


def length_factors(steps: int, gait: Gait, pattern: str) -> np.ndarray:
    """Per step, how far (in step lengths) the stepping foot lands beyond the previous footfall."""
    if pattern == "together":  # the lead foot steps out, the other one closes beside it
        return np.tile([1.0, 0.0], steps // 2)
    factors = np.ones(steps)
    for k, factor in enumerate(gait.start):
        factors[k] = min(factors[k], factor)
    for k, factor in enumerate(gait.stop):
        factors[steps - 1 - k] = min(factors[steps - 1 - k], factor)
    return factors


def _step_plan(
    ctx: ActionContext, *, travel: float, turn: float, step_length: float, factors: np.ndarray, pattern: str, lead: int
) -> list[tuple[int, np.ndarray, float]]:
    """(foot, toe target, yaw target) of each step along a path that leaves the start heading at angle
    `travel` and bends by `turn` overall; the body's heading turns by `turn` too."""
    style, start = ctx.style, ctx.stance
    h0, c0 = start.heading, start.center()
    distances = np.cumsum(factors) * step_length
    total = float(distances[-1])
    count = len(factors)
    feet = [lead if k % 2 == 0 else 1 - lead for k in range(count)]
    if pattern == "together" or total <= 1e-9:
        progress = [(k // 2 + 1) / (count // 2) if pattern == "together" else (k + 1) / count for k in range(count)]
    else:
        progress = list(distances / total)
    curvature = turn / total if total > 1e-9 else 0.0
    plan = []
    for foot, distance, fraction in zip(feet, distances, progress, strict=True):
        angle0 = h0 + travel
        if abs(curvature) > 1e-6:
            a1 = angle0 + curvature * distance
            path = np.array([np.cos(angle0) - np.cos(a1), np.sin(a1) - np.sin(angle0)]) / curvature
        else:
            path = distance * forward(angle0)
        heading = h0 + turn * fraction
        toe = np.zeros(3)
        toe[[0, 2]] = c0 + path + in_world(heading, SIDE[foot] * style.width, TOE_AHEAD)
        plan.append((foot, toe, heading + SIDE[foot] * style.splay))
    return plan


def locomotion_track(
    ctx: ActionContext,
    kind: str,
    *,
    speed: float,
    travel: float = 0.0,
    turn: float = 0.0,
    steps: int,
    pattern: str = "alternate",
    lead: int | None = None,
    step_length: float | None = None,
) -> Track:
    """Steps along a straight or curving path (or in place, for turns), the pelvis following the feet."""
    rng, style = ctx.rng, ctx.style
    gait = gait_for(kind, speed, style.tempo)
    length = speed * gait.step_time if step_length is None else step_length
    lead = int(rng.integers(2)) if lead is None else lead
    factors = length_factors(steps, gait, pattern)
    plan = _step_plan(ctx, travel=travel, turn=turn, step_length=length, factors=factors, pattern=pattern, lead=lead)
    return stepping_track(ctx, gait, plan, factors, pattern)


def step_times(gait: Gait, factors: np.ndarray, pattern: str) -> tuple[np.ndarray, np.ndarray, float]:
    """When each step lifts off (s), how long it swings (s), and when the stepping track ends."""
    period = gait.step_time
    # Steps that speed up or slow down take longer and never fly; so does the closing step.
    ramp = factors if pattern == "alternate" else np.ones(len(factors))
    durations = period * (1.0 + 0.5 * (1.0 - ramp))
    durations[-1] = 1.35 * period if pattern == "alternate" else durations[-1]
    swings = durations * np.minimum(gait.swing, 0.85 + (gait.swing - 0.85) * ramp)
    lifts = np.cumsum(np.concatenate([[EDGE_SECONDS + 0.05], durations[:-1]]))
    return lifts, swings, float((lifts + swings).max()) + EDGE_SECONDS + 0.05


def stepping_track(
    ctx: ActionContext, gait: Gait, plan: list[tuple[int, np.ndarray, float]], factors: np.ndarray, pattern: str
) -> Track:
    """The track of a step plan ((foot, toe target, yaw target) per step) walked with a gait; factors are
    the steps' length factors (below 1 while speeding up or slowing down), pattern "alternate" or "together"."""
    rng, style = ctx.rng, ctx.style
    period = gait.step_time
    ramp = factors if pattern == "alternate" else np.ones(len(factors))
    lifts, swings, end = step_times(gait, factors, pattern)
    track, t = ctx.hold(end)
    for k, ((foot, toe, yaw), lift_at, swing) in enumerate(zip(plan, lifts, swings, strict=True)):
        moved = np.linalg.norm(toe[[0, 2]] - track.toe[-1, foot, [0, 2]])
        full = ramp[k] >= 1.0
        clearance = gait.lift * rng.uniform(0.9, 1.15) if moved > 0.2 else max(0.09, 0.7 * gait.lift)
        clearance = clearance if full else min(clearance, 0.14)
        swing_foot(track, t, foot, lift_at, swing, toe, yaw, clearance, gait.push, gait.peak if full else 0.4)
    airborne = (track.toe[..., 1] > 1e-6).all(-1)
    if pattern == "alternate":
        # Walkers land with the pelvis midway between the feet; runners land nearer under it.
        root_over_stance(track, ctx, plan, lifts, lifts + swings, 0.43 if gait.swing < 1 else 0.5)
    else:
        root_from_feet(track, style, 0.35 * period)
    flight = gaussian_filter1d(airborne.astype(np.float64), 1.0)
    # Ease into and out of the gait's posture so the first and last frames stand neutral.
    moving = ease(t, lifts[0] - 0.3, lifts[0] + 0.2) * (1 - ease(t, end - EDGE_SECONDS - 0.3, end - EDGE_SECONDS + 0.1))
    track.root_y = style.height + (gait.bounce * flight - gait.lower) * moving
    track.pelvis[:, 0] += gait.lean * moving
    track.body[:, SPINE[0], 0] += 0.5 * gait.lean * moving
    arm_swing(track, gait.arm_gain * style.energy, 0.0)
    track.body[:, list(ELBOWS), 1] += gait.elbow * moving[:, None]
    return track


def steps_within(ctx: ActionContext, period: float, low: int, high: int) -> int:
    """A step count in [low, high] that fits the time this action may take."""
    fit = int((ctx.max_seconds - 2 * EDGE_SECONDS - 0.8 * period) / period)
    return int(ctx.rng.integers(low, max(low, min(high, fit)) + 1))


def turn_sample(rng: np.random.Generator, chance: float, low: float, high: float) -> float:
    """A path turn (radians, + is left): none with probability 1 - chance, else low..high degrees."""
    if rng.random() >= chance:
        return float(np.radians(rng.uniform(-4.0, 4.0)))
    return float(np.radians(rng.uniform(low, high)) * rng.choice([-1.0, 1.0]))


# ------------------------------------------------------------------------------------- locomotion
def _forward(
    ctx: ActionContext, kind: str, speed: float, steps: tuple[int, int], turn: tuple[float, float, float]
) -> tuple[Track, int, float]:
    """Steps forward at a speed: a step count within `steps` that fits the clip, a path turn drawn with
    turn_sample(chance, low, high); returns the track, the step count and the turn."""
    count = steps_within(ctx, gait_for(kind, speed, ctx.style.tempo).step_time, *steps)
    angle = turn_sample(ctx.rng, *turn)
    return locomotion_track(ctx, kind, speed=speed, turn=angle, steps=count), count, angle


def walk(ctx: ActionContext) -> Segment:
    """Walk forward: slow, normal or fast, straight or curving left or right."""
    rng = ctx.rng
    pace = str(rng.choice(["slow", "normal", "fast"], p=[0.3, 0.45, 0.25]))
    speed = {"slow": rng.uniform(0.55, 0.85), "normal": rng.uniform(0.95, 1.3), "fast": rng.uniform(1.35, 1.6)}[pace]
    track, steps, turn = _forward(ctx, "walk", speed, (3, 10), (0.4, 25.0, 110.0))
    return Segment("walk", track, {"pace": pace, "steps": steps, "turn": round(math.degrees(turn))})


def jog(ctx: ActionContext) -> Segment:
    """Jog forward, straight or curving."""
    speed = ctx.rng.uniform(1.8, 2.6)
    track, steps, turn = _forward(ctx, "jog", speed, (6, 14), (0.3, 20.0, 90.0))
    return Segment("jog", track, {"steps": steps, "turn": round(math.degrees(turn))})


def run(ctx: ActionContext) -> Segment:
    """Run forward, straight or curving."""
    speed = ctx.rng.uniform(2.8, 3.8)
    track, steps, turn = _forward(ctx, "run", speed, (8, 16), (0.25, 20.0, 60.0))
    return Segment(
        "run", track, {"steps": steps, "turn": round(math.degrees(turn)), "pace": "fast" if speed > 3.4 else "normal"}
    )


def walk_backward(ctx: ActionContext) -> Segment:
    """Walk backwards a few steps."""
    rng = ctx.rng
    pace = str(rng.choice(["slow", "normal"], p=[0.5, 0.5]))
    speed = rng.uniform(0.4, 0.6) if pace == "slow" else rng.uniform(0.65, 0.9)
    steps = steps_within(ctx, gait_for("backward", speed, ctx.style.tempo).step_time, 3, 8)
    turn = turn_sample(rng, 0.0, 0.0, 0.0)
    track = locomotion_track(ctx, "backward", speed=speed, travel=math.pi, turn=turn, steps=steps)
    return Segment("walk_backward", track, {"pace": pace, "steps": steps})


def side_step(ctx: ActionContext) -> Segment:
    """Step sideways to the left or right, closing the feet after each step."""
    rng = ctx.rng
    side = int(rng.integers(2))
    pairs = int(rng.integers(2, 6))
    period = gait_for("side", 1.0, ctx.style.tempo).step_time
    pairs = max(2, min(pairs, int((ctx.max_seconds - 2 * EDGE_SECONDS - 1.0) / (2 * period))))
    width = rng.uniform(0.22, 0.42)
    track = locomotion_track(
        ctx,
        "side",
        speed=1.0,
        travel=SIDE[side] * math.pi / 2,
        steps=2 * pairs,
        pattern="together",
        lead=side,
        step_length=width,
    )
    track.body[:, list(SHOULDERS), 2] += 0.08 * ctx.style.energy
    return Segment("side_step", track, {"side": SIDE_NAMES[side], "steps": pairs})


def turn(ctx: ActionContext) -> Segment:
    """Turn in place to the left or right by 45 to 180 degrees, stepping round."""
    rng = ctx.rng
    side = int(rng.integers(2))
    angle = float(rng.choice([45.0, 90.0, 90.0, 135.0, 180.0])) + rng.uniform(-8.0, 8.0)
    pairs = int(math.ceil(angle / 70.0))
    track = locomotion_track(
        ctx,
        "turn",
        speed=1.0,
        turn=SIDE[side] * math.radians(angle),
        steps=2 * pairs,
        pattern="together",
        lead=side,
        step_length=0.0,
    )
    return Segment("turn", track, {"side": SIDE_NAMES[side], "angle": round(angle)})
