"""Simple dances on the beat: swaying side to side with the arms, pumping the fists in the air, the twist
(swivelling on the balls of the feet), and a step-touch from side to side."""

from __future__ import annotations

import math

import numpy as np

from keytween.data.procedural.armik import Reach, body_points, reach_all
from keytween.data.procedural.arms import _bob, shoulder_height
from keytween.data.procedural.body import EDGE_SECONDS, ELBOWS, HEAD, LEFT, RIGHT, SHOULDERS, SIDE, SPINE
from keytween.data.procedural.pieces import root_from_feet, swing_foot
from keytween.data.procedural.rotations import leftward
from keytween.data.procedural.timing import ease
from keytween.data.procedural.tracks import ActionContext, Segment

STYLES = ("sway", "pump", "twist", "step_touch")


def dance(ctx: ActionContext) -> Segment:
    """Dance for a number of beats in one of STYLES, at a relaxed or an energetic tempo."""
    rng, style = ctx.rng, ctx.style
    kind = str(rng.choice(STYLES))
    manner = str(rng.choice(["relaxed", "energetic"]))
    beat = (rng.uniform(0.55, 0.7) if manner == "relaxed" else rng.uniform(0.4, 0.5)) / style.tempo
    room = max(ctx.max_seconds - 2 * EDGE_SECONDS - 0.8, 4 * beat)
    beats = int(rng.integers(4, 9)) * 2
    beats = max(4, min(beats, int(room / beat) // 4 * 4))
    t0 = EDGE_SECONDS + 0.3
    end = t0 + beats * beat
    track, t = ctx.hold(end + 0.4 + EDGE_SECONDS)
    amplitude = (1.0 if manner == "relaxed" else 1.35) * style.energy
    inside = ease(t, t0 - 0.25, t0 + 0.25) * (1 - ease(t, end - 0.25, end + 0.2))
    phase = 2 * math.pi * np.clip(t - t0, 0.0, beats * beat) / beat  # one cycle a beat
    h = ctx.stance.heading
    # Every dance bounces on the beat: the knees give at each beat.
    track.root_y -= (0.015 + 0.015 * amplitude) * (1 - np.cos(phase)) / 2 * inside
    level = ease(t, EDGE_SECONDS, t0) * (1 - ease(t, end, end + 0.4))
    if kind == "sway":
        side = np.sin(phase / 2) * inside  # one sway to a side every beat
        track.root_xz += (0.05 * amplitude * side)[:, None] * leftward(h)
        track.pelvis[:, 2] -= 0.06 * amplitude * side
        track.body[:, SPINE[1], 2] += 0.1 * amplitude * side
        track.body[:, HEAD, 2] -= 0.08 * side
        y = shoulder_height(ctx) - 0.05 + 0.1 * np.abs(side) + _bob(track, ctx)
        reach_all(track, [Reach(arm, body_points(track, SIDE[arm] * 0.28 + 0.3 * amplitude * side, y, 0.25), level)
                          for arm in (LEFT, RIGHT)])  # fmt: skip
    elif kind == "pump":
        both = bool(rng.random() < 0.5)
        goals = []
        for arm in (LEFT, RIGHT):
            lag = 0.0 if both or arm == LEFT else math.pi
            up = (1 - np.cos(phase + lag)) / 2 * inside
            y = shoulder_height(ctx) + 0.05 + 0.4 * amplitude * up + _bob(track, ctx)
            fist = body_points(track, SIDE[arm] * 0.22, y, 0.18 - 0.05 * up)
            goals.append(Reach(arm, fist, level, np.array([0.5, 0.0, 1.0, 1.8])))
        reach_all(track, goals)
        track.body[:, HEAD, 0] += 0.08 * (1 - np.cos(phase)) / 2 * inside
    elif kind == "twist":
        swivel = np.sin(phase / 2) * inside
        track.pelvis[:, 1] += 0.45 * amplitude * swivel
        track.body[:, SPINE[1], 1] -= 0.25 * amplitude * swivel
        track.body[:, SPINE[2], 1] -= 0.15 * amplitude * swivel
        track.foot_yaw += (0.35 * amplitude * swivel)[:, None]  # on the balls of the feet: the toes stay
        track.foot_pitch += (0.25 * inside)[:, None]
        track.root_y -= 0.06 * inside
        for arm in (LEFT, RIGHT):
            track.body[:, SHOULDERS[arm], 2] += 0.5 * level
            track.body[:, SHOULDERS[arm], 0] += (0.4 + 0.3 * SIDE[arm] * swivel) * level
            track.body[:, ELBOWS[arm], 1] += 1.3 * level
    else:
        track = _step_touch(ctx, track, t, t0, beat, beats, amplitude)
        level = ease(t, EDGE_SECONDS, t0) * (1 - ease(t, end, end + 0.4))
        side = np.sin(phase / 4) * inside
        for arm in (LEFT, RIGHT):
            track.body[:, SHOULDERS[arm], 2] += (0.35 + 0.5 * amplitude * np.clip(SIDE[arm] * side, 0, 1)) * level
            track.body[:, ELBOWS[arm], 1] += 0.9 * level
            track.body[:, SHOULDERS[arm], 0] += 0.4 * level
    return Segment("dance", track, {"style": kind, "manner": manner, "beats": beats})


def _step_touch(ctx, track, t, t0, beat, beats, amplitude):
    """Step to one side, bring the other foot beside it (the touch), then the same back the other way:
    every two beats the feet are back where they started."""
    style, h = ctx.style, ctx.stance.heading
    width = 0.22 + 0.08 * amplitude
    lead = int(ctx.rng.integers(2))
    start = ctx.stance.toe.copy()
    for k in range(beats // 2):
        out = lead if k % 2 == 0 else 1 - lead  # the foot on the side the body travels to
        direction = SIDE[out]
        shift = np.zeros(3)
        shift[[0, 2]] = direction * width * leftward(h)
        offset = 0.0 if k % 2 == 0 else 1.0
        for foot, when in ((out, 0.0), (1 - out, 1.0)):
            toe = start[foot] + shift * (1.0 - offset)
            lift = 0.06 + 0.03 * amplitude
            swing_foot(track, t, foot, t0 + (2 * k + when) * beat, 0.7 * beat, toe, ctx.stance.yaw[foot], lift, 0.2)
    root_from_feet(track, style, 0.3 * beat, ctx.fps)
    return track


__all__ = ["dance"]
