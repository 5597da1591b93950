"""Idles and small gestures of a standing body: shrug, scratch the head, hands on hips, cross the arms,
check a wristwatch, salute, nod or shake the head. The feet stay planted and the pelvis all but still."""

from __future__ import annotations

import math

import numpy as np

from keytween.data.procedural.armik import Reach, body_points, reach_all, reach_to
from keytween.data.procedural.arms import _bob, shoulder_height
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
from keytween.data.procedural.pieces import fit_seconds
from keytween.data.procedural.timing import ease
from keytween.data.procedural.tracks import ActionContext, Segment, Track

# The top of the head above the pelvis in a neutral stance (m).
HEAD_TOP_ABOVE_PELVIS = 0.78


def _held(ctx: ActionContext, into: float, hold: float, out: float) -> tuple[Track, np.ndarray, np.ndarray]:
    """A standing track whose 0..1 level rises over `into` seconds, holds, and comes back over `out`."""
    t0 = EDGE_SECONDS
    track, t = ctx.hold(t0 + into + hold + out + EDGE_SECONDS)
    level = envelope(t, [(t0, 0.0), (t0 + into, 1.0), (t0 + into + hold, 1.0), (t0 + into + hold + out, 0.0)])
    return track, t, level


def _breathe(track: Track, t: np.ndarray, rng: np.random.Generator) -> None:
    breathing = np.sin(2 * math.pi * t / rng.uniform(3.0, 4.5) + rng.uniform(0, 2 * math.pi))
    track.body[:, SPINE[2], 0] += 0.02 * breathing


def shrug(ctx: ActionContext) -> Segment:
    """Shrug the shoulders, palms turned up and out, once or twice."""
    rng, style = ctx.rng, ctx.style
    count = int(rng.choice([1, 1, 2]))
    up, hold, down = rng.uniform(0.3, 0.45) / style.tempo, rng.uniform(0.3, 0.7), rng.uniform(0.4, 0.55)
    t0 = EDGE_SECONDS
    phases, time = [(t0, 0.0)], t0
    for _ in range(count):
        phases += [(time + up, 1.0), (time + up + hold, 1.0), (time + up + hold + down, 0.25)]
        time += up + hold + down
    phases[-1] = (time, 0.0)
    track, t = ctx.hold(time + 0.3 + EDGE_SECONDS)
    level = envelope(t, phases)
    arms = envelope(t, [(t0, 0.0), (t0 + up, 1.0), (time - down, 1.0), (time + 0.3, 0.0)])
    for side in (LEFT, RIGHT):
        track.body[:, COLLARS[side], 2] += 0.5 * level  # the shoulders come up
        track.body[:, SHOULDERS[side], 2] += 0.25 * arms
        track.body[:, SHOULDERS[side], 0] += 0.25 * arms
        track.body[:, SHOULDERS[side], 1] -= 0.5 * arms  # the upper arm turns out: the palms face up
        track.body[:, ELBOWS[side], 1] += 1.2 * arms
    track.body[:, HEAD, 2] += 0.12 * level * rng.choice([-1.0, 1.0])
    track.body[:, NECK, 0] -= 0.05 * level
    _breathe(track, t, rng)
    return Segment("shrug", track, {"count": count})


def scratch_head(ctx: ActionContext) -> Segment:
    """Raise one hand to the side of the head and scratch it a few times."""
    rng, style = ctx.rng, ctx.style
    side = int(rng.integers(2))
    scratches = int(rng.integers(3, 8))
    period = rng.uniform(0.18, 0.26)
    track, t, level = _held(ctx, rng.uniform(0.5, 0.7) / style.tempo, scratches * period + 0.2, rng.uniform(0.5, 0.7))
    start = EDGE_SECONDS + 0.6
    rub = np.sin(2 * math.pi * (t - start) / period) * ease(t, start - 0.1, start + 0.1)
    top = ctx.style.height + HEAD_TOP_ABOVE_PELVIS - 0.12 + _bob(track, ctx) + 0.025 * rub
    elbow = body_points(track, SIDE[side] * 0.4, shoulder_height(ctx) + 0.1 + _bob(track, ctx), 0.08)
    reach_to(track, side, body_points(track, SIDE[side] * 0.14, top, 0.02 + 0.02 * rub), level,
             prefer=np.array([0.6, 0.2, 1.6, 2.3]), elbow=elbow)  # fmt: skip
    track.body[:, HEAD, 2] += SIDE[side] * 0.12 * level  # the head tilts towards the hand
    track.body[:, NECK, 0] += 0.08 * level
    return Segment("scratch_head", track, {"hand": SIDE_NAMES[side], "count": scratches})


def hands_on_hips(ctx: ActionContext) -> Segment:
    """Put both hands on the hips, elbows out, and stand so for a while."""
    rng, style = ctx.rng, ctx.style
    hold = fit_seconds(rng.uniform(1.0, 3.0), 0.8, ctx.max_seconds - 2.5)
    track, t, level = _held(ctx, rng.uniform(0.5, 0.7) / style.tempo, hold, rng.uniform(0.5, 0.7))
    y = ctx.style.height + 0.06
    goals = []
    for side in (LEFT, RIGHT):
        elbow = body_points(track, SIDE[side] * 0.42, y + 0.22 + _bob(track, ctx), -0.08)
        hip = body_points(track, SIDE[side] * 0.21, y + _bob(track, ctx), 0.0)
        goals.append(Reach(side, hip, level, np.array([-0.2, 0.6, 0.75, 1.7]), elbow))
        track.body[:, WRISTS[side], 2] -= 0.3 * level
    reach_all(track, goals)
    track.body[:, SPINE[2], 0] -= 0.04 * level
    _breathe(track, t, rng)
    return Segment("hands_on_hips", track, {"hold": round(hold, 1)})


def cross_arms(ctx: ActionContext) -> Segment:
    """Fold the arms across the chest, one forearm over the other, and hold them so."""
    rng, style = ctx.rng, ctx.style
    hold = fit_seconds(rng.uniform(1.0, 3.0), 0.8, ctx.max_seconds - 2.5)
    on_top = int(rng.integers(2))
    track, t, level = _held(ctx, rng.uniform(0.6, 0.8) / style.tempo, hold, rng.uniform(0.6, 0.8))
    y = shoulder_height(ctx) - 0.3
    goals = []
    for side in (LEFT, RIGHT):
        # Each hand tucks by the other arm's elbow; the forearm on top lies a little higher and further out.
        over = side == on_top
        target = body_points(track, -SIDE[side] * 0.14, y + (0.035 if over else 0.0) + _bob(track, ctx),
                             0.2 if over else 0.16)  # fmt: skip
        elbow = body_points(track, SIDE[side] * 0.22, y - 0.06 + _bob(track, ctx), 0.14)
        goals.append(Reach(side, target, level, np.array([0.5, -0.6, 0.3, 2.2]), elbow))
    reach_all(track, goals)
    track.body[:, NECK, 0] -= 0.03 * level
    _breathe(track, t, rng)
    return Segment("cross_arms", track, {"on_top": SIDE_NAMES[on_top], "hold": round(hold, 1)})


def check_watch(ctx: ActionContext) -> Segment:
    """Raise the forearm in front of the chest and look down at the wristwatch on it (mostly the left)."""
    rng, style = ctx.rng, ctx.style
    side = LEFT if rng.random() < 0.8 else RIGHT
    hold = rng.uniform(0.8, 1.8)
    track, t, level = _held(ctx, rng.uniform(0.5, 0.7) / style.tempo, hold, rng.uniform(0.5, 0.7))
    y = shoulder_height(ctx) - 0.2 + _bob(track, ctx)
    elbow = body_points(track, SIDE[side] * 0.25, y - 0.04, 0.16)
    reach_to(track, side, body_points(track, SIDE[side] * 0.02, y, 0.3), level, prefer=np.array([0.7, -0.5, 0.4, 1.8]),
             elbow=elbow)  # fmt: skip
    track.body[:, WRISTS[side], 0] += 0.3 * level  # the back of the wrist turns up
    look = ease(t, EDGE_SECONDS + 0.3, EDGE_SECONDS + 0.7) * level
    track.body[:, NECK, 0] += 0.3 * look
    track.body[:, HEAD, 0] += 0.25 * look
    track.body[:, HEAD, 1] += SIDE[side] * 0.15 * look
    return Segment("check_watch", track, {"hand": SIDE_NAMES[side]})


def salute(ctx: ActionContext) -> Segment:
    """Stand straight and salute: the right hand (rarely the left) to the brow, elbow out, then down."""
    rng, style = ctx.rng, ctx.style
    side = RIGHT if rng.random() < 0.85 else LEFT
    hold = rng.uniform(0.8, 2.0)
    track, t, level = _held(ctx, rng.uniform(0.45, 0.6) / style.tempo, hold, rng.uniform(0.45, 0.6))
    brow = ctx.style.height + HEAD_TOP_ABOVE_PELVIS - 0.14 + _bob(track, ctx)
    elbow = body_points(track, SIDE[side] * 0.42, shoulder_height(ctx) - 0.02 + _bob(track, ctx), 0.12)
    reach_to(track, side, body_points(track, SIDE[side] * 0.1, brow, 0.12), level,
             prefer=np.array([0.3, 0.5, 1.5, 2.3]), elbow=elbow)  # fmt: skip
    track.body[:, WRISTS[side], 2] -= 0.2 * level
    track.body[:, list(SPINE), 0] -= (0.03 * level)[:, None]  # standing up straight
    track.body[:, NECK, 0] -= 0.05 * level
    return Segment("salute", track, {"hand": SIDE_NAMES[side]})


def head_gesture(ctx: ActionContext) -> Segment:
    """Nod (yes) or shake the head (no), a few times."""
    rng, style = ctx.rng, ctx.style
    kind = str(rng.choice(["nod", "shake"]))
    count = int(rng.integers(2, 5))
    period = rng.uniform(0.45, 0.65) / style.tempo
    t0 = EDGE_SECONDS + 0.2
    track, t = ctx.hold(t0 + count * period + 0.4 + EDGE_SECONDS)
    phase = 2 * math.pi * np.clip(t - t0, 0.0, count * period) / period
    envelope_ = ease(t, t0 - 0.1, t0 + 0.15) * (1 - ease(t, t0 + count * period - 0.15, t0 + count * period + 0.1))
    if kind == "nod":
        wave = (1 - np.cos(phase)) / 2 * envelope_  # down and back up, count times
        track.body[:, NECK, 0] += 0.3 * wave * style.energy
        track.body[:, HEAD, 0] += 0.12 * wave * style.energy
    else:
        wave = np.sin(phase) * envelope_
        track.body[:, NECK, 1] += 0.4 * wave * style.energy
        track.body[:, HEAD, 1] += 0.2 * wave * style.energy
    _breathe(track, t, rng)
    return Segment("head_gesture", track, {"kind": kind, "count": count})


__all__ = ["check_watch", "cross_arms", "hands_on_hips", "head_gesture", "salute", "scratch_head", "shrug"]
