"""Locomotion with a path shape: walk in a circle, along a curve, in a zig-zag, diagonally; stop and go,
walk then stop, stand then start walking; walk sideways at a stated pace, walk backward along a curve;
spin round in place.

A path is given by its heading along the way (radians relative to the start, a function of the distance
walked); the path itself is that heading integrated, and each step lands where the path is when the
walker has covered the step's distance, so feet and pelvis follow the same curve.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from keytween.data.procedural.body import EDGE_SECONDS, SHOULDERS, SIDE, SIDE_NAMES, SPINE, TOE_AHEAD
from keytween.data.procedural.locomotion import Gait, gait_for, length_factors, step_times, stepping_track
from keytween.data.procedural.rotations import forward, in_world
from keytween.data.procedural.timing import smoothstep
from keytween.data.procedural.tracks import ActionContext, Segment, Stance, Track, crossfade

Plan = list[tuple[int, np.ndarray, float]]
# Frames over which consecutive pieces of one action (walk, stand, walk) are blended while both feet stand.
_JOIN_FRAMES = 6
PACES = {"slow": (0.6, 0.85), "normal": (0.95, 1.25), "fast": (1.3, 1.55)}


def _pace(rng: np.random.Generator, paces: tuple[str, ...] = ("slow", "normal", "fast")) -> tuple[str, float]:
    pace = str(rng.choice(paces))
    return pace, float(rng.uniform(*PACES[pace]))


def gait_seconds(gait: Gait, factors: np.ndarray) -> float:
    """How long stepping_track takes for these step factors (an alternating gait)."""
    return step_times(gait, factors, "alternate")[2]


def steps_for(gait: Gait, distance: float, length: float, seconds: float, shortest: float) -> tuple[int, float]:
    """A step count and step length that cover `distance` with steps near `length`; where that takes
    longer than `seconds`, fewer steps of the same length, covering no less than `shortest` metres."""

    def reach(count: int) -> float:
        return float(sum(length_factors(count, gait, "alternate"))) * length

    count = 3
    while reach(count) < distance:
        count += 1
    while count > 3 and gait_seconds(gait, length_factors(count, gait, "alternate")) > seconds:
        if reach(count - 1) < shortest:
            break
        count -= 1
    return count, min(distance, reach(count)) / float(sum(length_factors(count, gait, "alternate")))


def path_plan(
    stance: Stance,
    width: float,
    splay: float,
    heading: Callable[[np.ndarray], np.ndarray],
    distances: np.ndarray,
    lead: int,
    travel: float = 0.0,
) -> Plan:
    """Steps along a path whose heading (relative to the start) is heading(s) after walking s metres; the
    body moves at angle `travel` to its heading (pi: backwards). distances (steps,) are cumulative."""
    h0, c0 = stance.heading, stance.center()
    total = float(max(distances[-1], 1e-9))
    s = np.linspace(0.0, total, 400)
    direction = forward(h0 + heading(s) + travel)
    ds = np.diff(s)[:, None]
    points = c0 + np.concatenate([np.zeros((1, 2)), np.cumsum(0.5 * (direction[1:] + direction[:-1]) * ds, 0)])
    plan = []
    for k, distance in enumerate(distances):
        foot = lead if k % 2 == 0 else 1 - lead
        at = np.array([np.interp(distance, s, points[:, 0]), np.interp(distance, s, points[:, 1])])
        h = h0 + float(heading(np.array([distance]))[0])
        toe = np.zeros(3)
        toe[[0, 2]] = at + in_world(h, SIDE[foot] * width, TOE_AHEAD)
        plan.append((foot, toe, h + SIDE[foot] * splay))
    return plan


def path_track(
    ctx: ActionContext,
    kind: str,
    speed: float,
    distance: float,
    heading: Callable[[np.ndarray], np.ndarray],
    travel: float = 0.0,
    shortest: float | None = None,
) -> tuple[Track, int, float]:
    """Walk (or another alternating gait) `distance` metres along a path of this heading profile (relative
    to the start, as a function of the fraction 0..1 of the path walked); returns the track, its step count
    and the distance covered: less (down to `shortest`, default 60 %) when the time left is short."""
    gait = gait_for(kind, speed, ctx.style.tempo)
    shortest = 0.6 * distance if shortest is None else shortest
    count, length = steps_for(gait, distance, speed * gait.step_time, ctx.max_seconds, shortest)
    factors = length_factors(count, gait, "alternate")
    distances = np.cumsum(factors) * length
    covered = float(distances[-1])
    plan = path_plan(
        ctx.stance,
        ctx.style.width,
        ctx.style.splay,
        lambda s: heading(s / max(covered, 1e-9)),
        distances,
        int(ctx.rng.integers(2)),
        travel,
    )
    return stepping_track(ctx, gait, plan, factors, "alternate"), count, covered


def _sign(side: int) -> float:
    return float(SIDE[side])


def walk_circle(ctx: ActionContext) -> Segment:
    """Walk round a circle (a full one, or half or three quarters of one), counter-clockwise (turning left)
    or clockwise (turning right)."""
    rng = ctx.rng
    side = int(rng.integers(2))
    portion = str(rng.choice(["full", "full", "half", "three quarters"]))
    angle = {"full": 2 * math.pi, "half": math.pi, "three quarters": 1.5 * math.pi}[portion]
    pace, speed = _pace(rng, ("slow", "normal", "normal"))
    radius = rng.uniform(0.9, 1.7)
    for _ in range(3):
        # A circle (of radius down to 0.6 m) that fits the time left; if none does at this pace, a faster pace.
        track, _, covered = path_track(
            ctx, "walk", speed, radius * angle, lambda u: _sign(side) * angle * u, shortest=0.6 * angle
        )
        if track.frames <= ctx.frames(ctx.max_seconds) or pace == "fast":
            break
        pace = "normal" if pace == "slow" else "fast"
        speed = float(rng.uniform(*PACES[pace]))
    return Segment(
        "walk_circle",
        track,
        {"side": SIDE_NAMES[side], "portion": portion, "pace": pace, "radius": round(covered / angle, 1)},
    )


def walk_curve(ctx: ActionContext) -> Segment:
    """Walk along a curve that bends to the left or right by 45 to 150 degrees."""
    rng = ctx.rng
    side = int(rng.integers(2))
    degrees = float(rng.uniform(45.0, 150.0))
    pace, speed = _pace(rng)
    bend = _sign(side) * math.radians(degrees)
    distance = rng.uniform(2.5, 5.5)
    track, steps, _ = path_track(ctx, "walk", speed, distance, lambda u: bend * u, shortest=min(distance, 2.0))
    return Segment("walk_curve", track, {"side": SIDE_NAMES[side], "angle": round(degrees), "pace": pace})


def _zigzag_heading(legs: int, angle: float, first: float) -> Callable[[np.ndarray], np.ndarray]:
    """Heading along a zig-zag of `legs` equal straight legs at +-angle (the first at first * angle),
    turning over a third of a leg at each corner."""
    headings = first * angle * (-1.0) ** np.arange(legs)
    changes = np.diff(np.concatenate([[0.0], headings]))

    def heading(u: np.ndarray) -> np.ndarray:
        x = np.asarray(u)[..., None] * legs - np.arange(legs)
        return (changes * smoothstep((x + np.where(np.arange(legs) > 0, 0.17, 0.0)) / 0.34)).sum(-1)

    return heading


def zigzag(ctx: ActionContext) -> Segment:
    """Walk forward in a zig-zag: three to five straight legs at 30-50 degrees to either side of ahead,
    the first to the left or right."""
    rng = ctx.rng
    first = int(rng.integers(2))
    legs = int(rng.integers(3, 6))
    angle = math.radians(rng.uniform(30.0, 50.0))
    pace, speed = _pace(rng, ("slow", "normal", "normal", "fast"))
    leg_length = rng.uniform(1.1, 1.8)
    heading = _zigzag_heading(legs, angle, _sign(first))
    track, _, _ = path_track(ctx, "walk", speed, legs * leg_length, heading, shortest=legs * 0.9)
    return Segment("zigzag", track, {"first": SIDE_NAMES[first], "legs": legs, "pace": pace})


def walk_diagonal(ctx: ActionContext) -> Segment:
    """Walk diagonally forward to the left or right: turn 30-55 degrees on the first step, then straight on."""
    rng = ctx.rng
    side = int(rng.integers(2))
    degrees = float(rng.uniform(30.0, 55.0))
    pace, speed = _pace(rng)
    distance = rng.uniform(2.0, 5.0)
    angle = _sign(side) * math.radians(degrees)
    track, steps, _ = path_track(ctx, "walk", speed, distance, lambda u: angle * smoothstep(u * distance / 0.7))
    return Segment("walk_diagonal", track, {"side": SIDE_NAMES[side], "angle": round(degrees), "pace": pace})


def walk_backward_curve(ctx: ActionContext) -> Segment:
    """Walk backwards along a curve: the body turns left or right by 40-120 degrees on the way, so the
    path bends towards the other side (the back leads)."""
    rng = ctx.rng
    side = int(rng.integers(2))
    degrees = float(rng.uniform(40.0, 120.0))
    pace = str(rng.choice(["slow", "normal"]))
    speed = rng.uniform(0.4, 0.6) if pace == "slow" else rng.uniform(0.65, 0.85)
    bend = _sign(side) * math.radians(degrees)
    track, steps, _ = path_track(ctx, "backward", speed, rng.uniform(1.8, 3.5), lambda u: bend * u, travel=math.pi)
    # The path drifts to the side opposite the turn: measure it rather than trust the sign convention.
    start, end = ctx.stance.center(), track.root_xz[-1]
    lateral = float(np.dot(end - start, in_world(ctx.stance.heading, 1.0, 0.0)))
    params = {"side": SIDE_NAMES[side], "drift": "left" if lateral > 0 else "right", "angle": round(degrees)}
    return Segment("walk_backward_curve", track, {**params, "pace": pace, "steps": steps})


def _walk_piece(ctx: ActionContext, stance: Stance, speed: float, low: int, high: int, seconds: float) -> Track:
    """A straight walk of low..high steps from a stance (down to low if the time is short)."""
    sub = ActionContext(ctx.rng, ctx.style, stance, max_seconds=seconds, fps=ctx.fps)
    gait = gait_for("walk", speed, ctx.style.tempo)
    count = int(ctx.rng.integers(low, high + 1))
    while count > low and gait_seconds(gait, length_factors(count, gait, "alternate")) > seconds:
        count -= 1
    length = speed * gait.step_time
    factors = length_factors(count, gait, "alternate")
    plan = path_plan(
        stance, ctx.style.width, ctx.style.splay, np.zeros_like, np.cumsum(factors) * length, int(ctx.rng.integers(2))
    )
    return stepping_track(sub, gait, plan, factors, "alternate")


def _stand(ctx: ActionContext, stance: Stance, seconds: float) -> Track:
    """Standing still, breathing, for this long."""
    track = Track.hold(stance, ctx.style, ctx.frames(seconds))
    t = ctx.times(track.frames)
    track.body[:, SPINE[2], 0] += 0.015 * np.sin(2 * math.pi * t / ctx.rng.uniform(3.0, 4.5))
    return track


def _sequence(tracks: list[Track]) -> Track:
    track, _ = crossfade(tracks, [_JOIN_FRAMES] * (len(tracks) - 1))
    return track


def stop_and_go(ctx: ActionContext) -> Segment:
    """Walk a few steps, stop and stand a moment, then walk on in the same direction."""
    rng = ctx.rng
    pace, speed = _pace(rng, ("slow", "normal", "normal", "fast"))
    pause = float(rng.uniform(0.8, 2.0))
    room = max(ctx.max_seconds - pause - 0.3, 5.0) / 2
    first = _walk_piece(ctx, ctx.stance, speed, 4, 6, room)
    stand = _stand(ctx, first.end_stance(), pause + 2 * _JOIN_FRAMES / ctx.fps)
    second = _walk_piece(ctx, first.end_stance(), speed, 4, 6, room)
    return Segment("stop_and_go", _sequence([first, stand, second]), {"pace": pace, "pause": round(pause, 1)})


def walk_stop(ctx: ActionContext) -> Segment:
    """Walk forward, come to a stop and stand there for one to two and a half seconds."""
    rng = ctx.rng
    pace, speed = _pace(rng)
    hold = float(rng.uniform(1.0, 2.5))
    walk = _walk_piece(ctx, ctx.stance, speed, 5, 9, max(ctx.max_seconds - hold, 3.0))
    track = _sequence([walk, _stand(ctx, walk.end_stance(), hold + _JOIN_FRAMES / ctx.fps)])
    return Segment("walk_stop", track, {"pace": pace, "hold": round(hold, 1)})


def start_walking(ctx: ActionContext) -> Segment:
    """Stand still for one to two and a half seconds, then start walking forward."""
    rng = ctx.rng
    pace, speed = _pace(rng)
    hold = float(rng.uniform(1.0, 2.5))
    stand = _stand(ctx, ctx.stance, hold + _JOIN_FRAMES / ctx.fps)
    walk = _walk_piece(ctx, ctx.stance, speed, 5, 9, max(ctx.max_seconds - hold, 3.0))
    return Segment("start_walking", _sequence([stand, walk]), {"pace": pace, "hold": round(hold, 1)})


_SIDE_PACES = {"slow": (0.62, (0.18, 0.26)), "normal": (0.48, (0.26, 0.36)), "fast": (0.34, (0.3, 0.4))}


def walk_sideways(ctx: ActionContext) -> Segment:
    """Walk sideways to the left or right, slowly, normally or fast, the trailing foot closing after each
    step of the leading one."""
    rng, style = ctx.rng, ctx.style
    side = int(rng.integers(2))
    pace = str(rng.choice(list(_SIDE_PACES)))
    step_time, widths = _SIDE_PACES[pace]
    width = rng.uniform(*widths)
    period = step_time / style.tempo
    pairs = int(rng.integers(3, 8))
    pairs = max(2, min(pairs, int((ctx.max_seconds - 2 * EDGE_SECONDS - 1.0) / (2 * period))))
    gait = Gait(period, 0.8, 0.08 if pace == "fast" else 0.09, 0.1, 0.02, 0.0, 0.0, 0.0, 0.0)
    factors = length_factors(2 * pairs, gait, "together")
    plan = path_plan(ctx.stance, style.width, style.splay, np.zeros_like, np.cumsum(factors) * width, side,
                     SIDE[side] * math.pi / 2)  # fmt: skip
    track = stepping_track(ctx, gait, plan, factors, "together")
    track.body[:, list(SHOULDERS), 2] += 0.08 * style.energy
    speed = pairs * width / (2 * pairs * period)
    return Segment("walk_sideways", track, {"side": SIDE_NAMES[side], "pace": pace, "speed": round(speed, 2)})


def spin(ctx: ActionContext) -> Segment:
    """Turn round in place on quick small steps: a full circle (or three quarters, or two full turns) to
    the left (counter-clockwise) or right."""
    rng = ctx.rng
    side = int(rng.integers(2))
    degrees = float(rng.choice([360.0, 360.0, 360.0, 270.0, 720.0]))
    pace = str(rng.choice(["quick", "quick", "slow"]))
    step_time = (0.3 if pace == "quick" else 0.45) / ctx.style.tempo
    pairs = int(math.ceil(degrees / (75.0 if pace == "quick" else 65.0)))
    while pairs * 2 * step_time + 2.2 > ctx.max_seconds and degrees > 360:
        degrees -= 360.0
        pairs = int(math.ceil(degrees / (75.0 if pace == "quick" else 65.0)))
    gait = Gait(step_time, 0.8, 0.08, 0.15, 0.02, 0.0, 0.0, 0.0, 0.0)
    factors = length_factors(2 * pairs, gait, "together")
    total = math.radians(degrees) * _sign(side)
    stance, style = ctx.stance, ctx.style
    plan = []
    for k in range(2 * pairs):
        foot = side if k % 2 == 0 else 1 - side
        h = stance.heading + total * (k // 2 + 1) / pairs
        toe = np.zeros(3)
        toe[[0, 2]] = stance.center() + in_world(h, SIDE[foot] * style.width, TOE_AHEAD)
        plan.append((foot, toe, h + SIDE[foot] * style.splay))
    track = stepping_track(ctx, gait, plan, factors, "together")
    track.body[:, list(SHOULDERS), 2] += 0.15 * style.energy
    return Segment("spin", track, {"side": SIDE_NAMES[side], "angle": round(degrees), "pace": pace})
