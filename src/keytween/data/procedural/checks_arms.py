"""Physical checks of the arm, idle and dance families: does a motion (world joints) do what an action's
parameters (its captions' words) say? Each check measures the joints only, so it applies to generated
motions as well as to corpus clips: `check(family, joints, params, fps)` gives (passed, measurements).

Positions are measured in the body's frame at the first frame (to its left, up, ahead of the pelvis),
or at every frame for actions that walk; sides follow the skeleton (left_wrist is joint 20, the body's
left is +X at heading 0).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

PELVIS, NECK, HEAD = 0, 12, 15
SHOULDERS, ELBOWS, WRISTS, ANKLES, TOES = (16, 17), (18, 19), (20, 21), (7, 8), (10, 11)
SIDES = {"left": 0, "right": 1}
SIGN = (1.0, -1.0)

Measured = dict[str, float]
Check = Callable[[np.ndarray, dict, float], tuple[bool, Measured]]


def body_frame(joints: np.ndarray, per_frame: bool = False) -> np.ndarray:
    """Joints (T, 22, 3) as (left, up, ahead) of the pelvis's ground point, facing as at the first frame
    (or as at each frame)."""
    across = joints[:, 1] - joints[:, 2]
    across = across if per_frame else np.repeat(across[:1], len(joints), 0)
    left = across[:, [0, 2]] / np.linalg.norm(across[:, [0, 2]], axis=-1, keepdims=True)
    ahead = np.stack([-left[:, 1], left[:, 0]], -1)  # the left direction turned a quarter to the right
    offset = joints[..., [0, 2]] - joints[:, :1, [0, 2]]
    return np.stack([(offset * left[:, None]).sum(-1), joints[..., 1], (offset * ahead[:, None]).sum(-1)], -1)


def _pelvis_travel(joints: np.ndarray) -> np.ndarray:
    """The pelvis's ground displacement (T, 2) from the first frame: (to the left, ahead) as it faced then."""
    across = joints[0, 1, [0, 2]] - joints[0, 2, [0, 2]]
    left = across / np.linalg.norm(across)
    ahead = np.array([-left[1], left[0]])
    offset = joints[:, 0, [0, 2]] - joints[0, 0, [0, 2]]
    return np.stack([offset @ left, offset @ ahead], -1)


def _speed(points: np.ndarray, fps: float) -> np.ndarray:
    return np.linalg.norm(np.diff(points, axis=0), axis=-1) * fps


def _strokes(signal: np.ndarray, low: float, high: float) -> int:
    """How many times a signal rises from below `low` to above `high`."""
    count, armed = 0, signal[0] < low
    for value in signal:
        if armed and value > high:
            count, armed = count + 1, False
        elif value < low:
            armed = True
    return count


def _held_for(mask: np.ndarray, fps: float) -> float:
    """The longest run of True (seconds)."""
    best = run = 0
    for value in mask:
        run = run + 1 if value else 0
        best = max(best, run)
    return best / fps


def _clap(j, p, fps):
    b = body_frame(j)
    gap = np.linalg.norm(j[:, 20] - j[:, 21], axis=-1)
    claps = _strokes(-gap, -0.15, -0.1)
    ahead = b[gap < 0.1, 20, 2]
    return claps == p["count"] and (ahead.min() if len(ahead) else 0.0) > 0.15, {"claps": claps}


def _point(j, p, fps):
    b, side = body_frame(j), SIDES[p["hand"]]
    wrist, other = b[:, WRISTS[side]], b[:, WRISTS[1 - side]]
    direction = p["direction"]
    if direction == "forward":
        value, ok = wrist[:, 2].max(), wrist[:, 2].max() > 0.45
    elif direction == "up":
        value = (wrist[:, 1] - b[:, HEAD, 1]).max()
        ok = value > 0.25
    else:
        value = (SIGN[SIDES[direction]] * wrist[:, 0]).max()
        ok = value > 0.55
    still = other[:, 2].max() < 0.3 and other[:, 1].max() < b[0, SHOULDERS[0], 1] - 0.2
    return bool(ok and still), {"reach": float(value)}


def _throw(j, p, fps):
    b, side = body_frame(j), SIDES[p["hand"]]
    wrist = b[:, WRISTS[side]]
    forward_speed = np.diff(wrist[:, 2]) * fps
    other_speed = np.diff(b[:, WRISTS[1 - side], 2]) * fps
    toes = np.linalg.norm(b[:, TOES, :] - b[:1, TOES, :], axis=-1)
    moved = [int(np.argmax(toes[:, k] > 0.05)) if (toes[:, k] > 0.05).any() else len(j) for k in (0, 1)]
    cocked = wrist[:, 1].max() - b[0, SHOULDERS[side], 1]
    ok = forward_speed.max() > 4.0 and forward_speed.max() > other_speed.max() and cocked > 0.05
    ok = ok and moved[1 - side] < moved[side]  # the opposite foot steps first
    return bool(ok), {"wrist_forward_speed": float(forward_speed.max()), "cocked": float(cocked)}


def _catch(j, p, fps):
    b = body_frame(j)
    gap = np.linalg.norm(j[:, 20] - j[:, 21], axis=-1)
    out = np.minimum(b[:, 20, 2], b[:, 21, 2])
    ready = (out > 0.33) & (gap < 0.3)
    return bool(ready.any()), {"hands_ahead": float(out.max())}


def _reach(j, p, fps):
    b = body_frame(j)
    sides = [0, 1] if p["hand"] == "both" else [SIDES[p["hand"]]]
    values = []
    for side in sides:
        wrist = b[:, WRISTS[side]]
        if p["direction"] == "forward":
            values.append(wrist[:, 2].max() - 0.55)
        elif p["direction"] == "up":
            values.append((wrist[:, 1] - b[0, HEAD, 1]).max() - 0.3)
        else:
            values.append((SIGN[SIDES[p["direction"]]] * wrist[:, 0]).max() - 0.6)
    return min(values) > 0.0, {"margin": float(min(values))}


def _push_pull(j, p, fps, family):
    b = body_frame(j)
    ahead = b[:, WRISTS, 2].mean(-1)
    strokes = _strokes(ahead, 0.32, 0.45) if family == "push" else _strokes(-ahead, -0.45, -0.32)
    return strokes == p["count"], {"strokes": strokes, "reach": float(ahead.max())}


def _carry(j, p, fps):
    walking = p["kind"] != "lift"
    b = body_frame(j, per_frame=walking)
    held = slice(int(0.75 * len(j)), None)
    gap = np.linalg.norm(j[held, 20] - j[held, 21], axis=-1)
    ahead = b[held][:, WRISTS, 2].min()
    height_ok = (b[held][:, WRISTS, 1] > b[held][:, PELVIS, 1][:, None] - 0.1).all()
    ok = gap.std() < 0.01 and ahead > 0.15 and bool(height_ok)
    measured = {"gap_std": float(gap.std()), "lowest_wrist": float(j[:, WRISTS, 1].min())}
    if p["kind"] != "walk":
        ok = ok and measured["lowest_wrist"] < 0.25
    if walking:
        travel = float(np.linalg.norm(j[-1, 0, [0, 2]] - j[0, 0, [0, 2]]))
        measured["travel"] = travel
        ok = ok and travel > 0.8
    return bool(ok), measured


def _arm_circles(j, p, fps):
    b = body_frame(j)
    turns = []
    for side in (0, 1):
        rel = b[:, WRISTS[side], 1:] - b[:, SHOULDERS[side], 1:]  # (up, ahead)
        out = np.abs(b[:, WRISTS[side], 0]) > 0.45
        if out.sum() < 2:
            turns.append(0.0)
            continue
        centre = rel[out].mean(0)
        angle = np.unwrap(np.arctan2(rel[out, 0] - centre[0], rel[out, 1] - centre[1]))
        turns.append((angle[-1] - angle[0]) / (2 * math.pi))
    # Forward circles: over the top the hand moves forward, the angle (from ahead towards up) falls.
    sign = -1.0 if p["direction"] == "forward" else 1.0
    ok = all(sign * t > p["count"] - 0.6 for t in turns)
    return ok, {"turns_left": float(turns[0]), "turns_right": float(turns[1])}


def _punch(j, p, fps):
    b = body_frame(j)
    measured: Measured = {}
    ok = True
    for side in (0, 1):
        name = ("left", "right")[side]
        wrist = b[:, WRISTS[side]]
        expected = p["sides"].count(name)
        speed = _speed(j[:, WRISTS[side]], fps).max()
        if p["kind"] == "straight":
            hits = _strokes(wrist[:, 2], 0.3, 0.48)
            reach = float(wrist[:, 2].max())
            extended = float(np.linalg.norm(j[:, WRISTS[side]] - j[:, SHOULDERS[side]], axis=-1).max())
            measured.update({f"{name}_reach": reach, f"{name}_arm": extended})
            if expected:
                ok = ok and reach > 0.5 and extended > 0.47
        else:
            hits = _strokes(np.diff(wrist[:, 1]) * fps, 0.5, 2.0)  # each uppercut drives the fist up fast
        measured.update({f"{name}_punches": hits, f"{name}_speed": float(speed)})
        ok = ok and hits == expected and (speed > 3.5 or not expected)
    return bool(ok), measured


def _kick(j, p, fps):
    b = body_frame(j)
    leg = SIDES[p["leg"]]
    ankle = b[:, ANKLES[leg]]
    height = float(ankle[:, 1].max())
    other = float(b[:, ANKLES[1 - leg], 1].max())
    ok = height > (0.8 if p["height"] == "high" else 0.4) and other < 0.12
    up = ankle[:, 1] > 0.3
    out = ankle[:, 2] if p.get("kind", "front") == "front" else SIGN[leg] * ankle[:, 0]
    ok = ok and out[up].max() > 0.35
    return bool(ok), {"ankle_height": height, "other_ankle": other}


def _shrug(j, p, fps):
    rise = j[:, SHOULDERS, 1].mean(-1) - j[:, NECK, 1] + (j[0, NECK, 1] - j[0, SHOULDERS, 1].mean())
    shrugs = _strokes(rise, 0.015, 0.035)
    return shrugs == p["count"], {"shrugs": shrugs, "rise": float(rise.max())}


def _near_head(j, side, fps, within):
    near = np.linalg.norm(j[:, WRISTS[side]] - j[:, HEAD], axis=-1) < within
    return _held_for(near, fps)


def _scratch_head(j, p, fps):
    side = SIDES[p["hand"]]
    held = _near_head(j, side, fps, 0.22)
    other_low = j[:, WRISTS[1 - side], 1].max() < j[0, SHOULDERS[0], 1] - 0.2
    return held > 0.5 and bool(other_low), {"at_head_seconds": held}


def _hands_on_hips(j, p, fps):
    b = body_frame(j)
    on = np.ones(len(j), dtype=bool)
    for side in (0, 1):
        wrist = b[:, WRISTS[side]]
        lateral = SIGN[side] * wrist[:, 0]
        on &= (lateral > 0.14) & (lateral < 0.3) & (np.abs(wrist[:, 1] - b[:, PELVIS, 1]) < 0.12)
        on &= SIGN[side] * b[:, ELBOWS[side], 0] > 0.28
    held = _held_for(on, fps)
    return held > 0.6, {"seconds": held}


def _cross_arms(j, p, fps):
    b = body_frame(j)
    on = np.ones(len(j), dtype=bool)
    for side in (0, 1):
        wrist = b[:, WRISTS[side]]
        on &= (SIGN[side] * wrist[:, 0] < -0.04) & (wrist[:, 2] > 0.08)
        on &= (wrist[:, 1] > b[:, PELVIS, 1] + 0.15) & (wrist[:, 1] < b[:, SHOULDERS[side], 1])
    held = _held_for(on, fps)
    return held > 0.6, {"seconds": held}


def _check_watch(j, p, fps):
    b = body_frame(j)
    side = SIDES[p["hand"]]
    wrist = b[:, WRISTS[side]]
    up = (wrist[:, 2] > 0.2) & (wrist[:, 1] > b[:, PELVIS, 1] + 0.2)
    # Looking down at it: the head bows forward (the head joint moves ahead of where it stood).
    head_down = (b[:, HEAD, 2] - b[0, HEAD, 2])[up].max() if up.any() else 0.0
    return _held_for(up, fps) > 0.5 and head_down > 0.015, {"seconds": _held_for(up, fps), "head": float(head_down)}


def _salute(j, p, fps):
    b = body_frame(j)
    side = SIDES[p["hand"]]
    at = (np.linalg.norm(j[:, WRISTS[side]] - j[:, HEAD], axis=-1) < 0.25) & (SIGN[side] * b[:, ELBOWS[side], 0] > 0.28)
    other_low = b[:, WRISTS[1 - side], 1].max() < b[0, SHOULDERS[0], 1] - 0.2
    return _held_for(at, fps) > 0.5 and bool(other_low), {"seconds": _held_for(at, fps)}


def _head_gesture(j, p, fps):
    b = body_frame(j)
    head = b[:, HEAD] - b[:, NECK]
    if p["kind"] == "nod":
        moves = _strokes(head[:, 2] - head[0, 2], 0.005, 0.015)  # the head swings forward and back
    else:
        lateral = head[:, 0] - head[0, 0]
        moves = max(_strokes(lateral, 0.004, 0.012), _strokes(-lateral, 0.004, 0.012))
    return moves == p["count"], {"moves": moves}


def _dance(j, p, fps):
    b = body_frame(j)
    drift = float(np.linalg.norm(_pelvis_travel(j), axis=-1).max())
    bounce = _strokes(-np.diff(b[:, PELVIS, 1]) * fps, 0.02, 0.06)  # the knees give on every beat
    hands = float(sum(np.linalg.norm(np.diff(j[:, w], axis=0), axis=-1).sum() for w in WRISTS))
    ok = drift < 0.5 and bounce >= p["beats"] - 2 and hands > 1.0
    if p["style"] == "step_touch":
        ok = ok and _strokes(j[:, TOES, 1].max(-1), 0.02, 0.05) >= p["beats"] - 1
    return bool(ok), {"drift": drift, "bounces": bounce, "hand_path": hands}


def _walk_while(j, p, fps):
    b = body_frame(j, per_frame=True)
    travel = float(np.linalg.norm(j[-1, 0, [0, 2]] - j[0, 0, [0, 2]]))
    if p["activity"] == "wave":
        side = SIDES[p["hand"]]
        high = _held_for(j[:, WRISTS[side], 1] > j[:, HEAD, 1], fps)
        return travel > 1.0 and high > 0.5 * len(j) / fps, {"travel": travel, "hand_up_seconds": high}
    gap = np.linalg.norm(j[:, 20] - j[:, 21], axis=-1)
    claps = _strokes(-gap, -0.15, -0.1)
    ahead = b[gap < 0.1, 20, 2]
    ok = travel > 1.0 and claps == p["count"] and (ahead.min() if len(ahead) else 0.0) > 0.15
    return bool(ok), {"travel": travel, "claps": claps}


def _bow(j, p, fps):
    drop = float(j[0, HEAD, 1] - j[:, HEAD, 1].min())
    # Corpus bows drop the head 5-9 cm (slight) and 37-52 cm (deep: the trunk bends 65-85 degrees).
    return (drop > 0.3) if p["depth"] == "deep" else (0.03 < drop < 0.25), {"head_drop": drop}


def _idle(j, p, fps):
    """Standing: still (the pelvis within 10 cm, the hands at rest), looking around (the head turns both
    ways) or shifting the weight (the pelvis sways sideways both ways), the feet never leaving the floor."""
    b = body_frame(j)
    travel = _pelvis_travel(j)
    drift = float(np.linalg.norm(travel, axis=-1).max())
    hands = float(np.linalg.norm(j[:, WRISTS] - j[:1, WRISTS], axis=-1).max())
    grounded = bool(j[:, TOES, 1].max() < 0.05)
    look = b[:, HEAD, 0] - b[:, NECK, 0] - (b[0, HEAD, 0] - b[0, NECK, 0])
    sway = travel[:, 0]
    measured = {"drift": drift, "hands": hands, "look": float(np.abs(look).max()), "sway": float(np.abs(sway).max())}
    if p["kind"] == "still":
        ok = drift < 0.1 and hands < 0.1 and measured["look"] < 0.01
    elif p["kind"] == "look":
        ok = drift < 0.1 and look.max() > 0.01 and look.min() < -0.01
    else:
        ok = drift < 0.15 and sway.max() > 0.02 and sway.min() < -0.02
    return bool(ok and grounded), measured


CHECKS: dict[str, Check] = {
    "clap": _clap, "point": _point, "throw": _throw, "catch": _catch, "reach": _reach,
    "push": lambda j, p, fps: _push_pull(j, p, fps, "push"), "pull": lambda j, p, fps: _push_pull(j, p, fps, "pull"),
    "carry": _carry, "arm_circles": _arm_circles, "punch": _punch, "kick": _kick, "shrug": _shrug,
    "scratch_head": _scratch_head, "hands_on_hips": _hands_on_hips, "cross_arms": _cross_arms,
    "check_watch": _check_watch, "salute": _salute, "head_gesture": _head_gesture, "dance": _dance,
    "walk_while": _walk_while, "bow": _bow, "idle": _idle,
}  # fmt: skip


def check(family: str, joints: np.ndarray, params: dict, fps: float = 20.0) -> tuple[bool, Measured]:
    """Whether world joints (T, 22, 3) of one action do what its parameters say, and what was measured."""
    return CHECKS[family](np.asarray(joints, dtype=np.float64), params, fps)
