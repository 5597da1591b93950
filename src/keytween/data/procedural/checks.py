"""Physical checks of the whole-body, leg and locomotion families: does a motion (world joints) do what
its parameters (and so its captions) say? A turn "left" turns counter-clockwise seen from above, a
"left" sidestep moves to the body's left (+X at heading 0), "balances on the left leg" keeps the left
toe planted while the right one is up, a crawl puts both hands and knees on the floor.

CHECKS maps a family to a function (joints (T, 22, 3), params, fps) -> None when the motion passes, else
a short reason. The thresholds are loose on purpose (a generated motion that plainly does the action
passes), and each check fails on the mirrored motion where the action has a side, and on standing still.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy.ndimage import uniform_filter1d

from keytween.geometry import body_headings

LEFT_HIP, RIGHT_HIP, LEFT_KNEE, RIGHT_KNEE, HEAD = 1, 2, 4, 5, 15
TOES, WRISTS, KNEES = (10, 11), (20, 21), (4, 5)
# Joint index pairs swapped by a left-right mirror.
MIRROR = np.arange(22)
for _a, _b in ((1, 2), (4, 5), (7, 8), (10, 11), (13, 14), (16, 17), (18, 19), (20, 21)):
    MIRROR[_a], MIRROR[_b] = _b, _a
ON_FLOOR = 0.05  # a toe lower than this is on the floor
STILL_SPEED = 0.08  # m/s of the pelvis counted as standing still
SIDES = {"left": 1.0, "right": -1.0}

Check = Callable[[np.ndarray, dict, float], "str | None"]


def mirrored(joints: np.ndarray) -> np.ndarray:
    """The motion mirrored left for right (x -> -x, left and right joints swapped)."""
    out = joints[:, MIRROR].copy()
    out[..., 0] *= -1.0
    return out


def headings(joints: np.ndarray) -> np.ndarray:
    """Unwrapped body heading (T,) from the hips: 0 faces +Z, +pi/2 faces +X (a left turn is positive)."""
    return np.unwrap(body_headings(np.asarray(joints), "hips"))


def turned(joints: np.ndarray) -> float:
    """Net turn (degrees, + is left) from the first frames to the last."""
    h = headings(joints)
    return math.degrees(float(h[-3:].mean() - h[:3].mean()))


def displacement(joints: np.ndarray) -> tuple[float, float]:
    """Pelvis travel (m) from the first frame to the last, (ahead, to the left) of the start heading."""
    h0 = float(headings(joints)[:3].mean())
    d = joints[-1, 0, [0, 2]] - joints[0, 0, [0, 2]]
    return float(d @ [math.sin(h0), math.cos(h0)]), float(d @ [math.cos(h0), -math.sin(h0)])


def speeds(joints: np.ndarray, fps: float) -> np.ndarray:
    """Pelvis ground speed (T,) averaged over 0.25 s."""
    v = np.linalg.norm(np.diff(joints[:, 0, [0, 2]], axis=0), axis=-1) * fps
    return uniform_filter1d(np.concatenate([v[:1], v]), max(1, int(0.25 * fps)))


def flight_frames(joints: np.ndarray) -> int:
    """Frames with both toes off the floor."""
    return int((joints[:, list(TOES), 1] > 0.02).all(-1).sum())


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) of each run of True."""
    edges = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def _lifts(toe_y: np.ndarray, height: float) -> int:
    return len(_runs(toe_y > height))


def _sign_ok(value: float, side: str) -> bool:
    return value * SIDES[side] > 0


# ------------------------------------------------------------------------------------- paths
def _circle(j, p, fps):
    want = {"full": 360.0, "half": 180.0, "three quarters": 270.0}[p["portion"]]
    turn = turned(j)
    if not _sign_ok(turn, p["side"]):
        return f"turned {turn:.0f} degrees, not to the {p['side']}"
    if abs(turn) < 0.75 * want:
        return f"turned {turn:.0f} of {want:.0f} degrees"
    path = np.linalg.norm(np.diff(j[:, 0, [0, 2]], axis=0), axis=-1).sum()
    return None if path > 0.6 * math.radians(want) else f"walked {path:.1f} m: a turn on the spot, not a circle"


def _curve(j, p, fps):
    turn = turned(j)
    if not _sign_ok(turn, p["side"]) or not 0.6 * p["angle"] <= abs(turn) <= 1.4 * p["angle"] + 10:
        return f"turned {turn:.0f} degrees for a {p['angle']} degree curve to the {p['side']}"
    return None if np.hypot(*displacement(j)) > 1.0 else "did not walk"


def _zigzag(j, p, fps):
    h = np.degrees(headings(j) - headings(j)[:3].mean())
    signs = [np.sign(h[a:b].mean()) for a, b in _runs(np.abs(h) > 12.0) if b - a >= 4]
    changes = sum(1 for a, b in zip(signs[:-1], signs[1:], strict=False) if a != b)
    if not signs or signs[0] != SIDES[p["first"]]:
        return f"the first leg is not to the {p['first']}"
    if changes < p["legs"] - 2:
        return f"{changes} changes of direction for {p['legs']} legs"
    return None if np.hypot(*displacement(j)) > 1.5 else "did not travel"


def _diagonal(j, p, fps):
    ahead, left = displacement(j)
    angle = math.degrees(math.atan2(left, ahead))
    if np.hypot(ahead, left) < 1.0 or not _sign_ok(angle, p["side"]):
        return f"travelled at {angle:.0f} degrees, not diagonally to the {p['side']}"
    return None if 0.5 * p["angle"] <= abs(angle) <= 1.3 * p["angle"] + 10 else f"travelled at {angle:.0f} degrees"


def backward_share(joints: np.ndarray, fps: float) -> float:
    """Of the frames where the pelvis moves, the share where it moves towards the body's back."""
    h = headings(joints)[:-1]
    v = np.diff(joints[:, 0, [0, 2]], axis=0) * fps
    along = (v * np.stack([np.sin(h), np.cos(h)], -1)).sum(-1)
    moving = np.linalg.norm(v, axis=-1) > 0.15
    return float((along[moving] < 0).mean()) if moving.any() else 0.0


def _backward_curve(j, p, fps):
    _, left = displacement(j)
    turn = turned(j)
    if backward_share(j, fps) < 0.8:
        return "did not walk backwards"
    if not _sign_ok(turn, p["side"]) or abs(turn) < 20:
        return f"turned {turn:.0f} degrees, not to the {p['side']}"
    return None if _sign_ok(left, p["drift"]) else f"drifted {left:+.2f} m, not to the {p['drift']}"


def _still_spans(j, fps) -> list[tuple[int, int]]:
    return [(a, b) for a, b in _runs(speeds(j, fps) < STILL_SPEED) if b - a >= int(0.6 * fps)]


def _walked(j, a, b) -> float:
    return float(np.linalg.norm(np.diff(j[a:b, 0, [0, 2]], axis=0), axis=-1).sum()) if b > a + 1 else 0.0


def _stop_and_go(j, p, fps):
    inside = [(a, b) for a, b in _still_spans(j, fps) if _walked(j, 0, a) > 0.5 and _walked(j, b, len(j)) > 0.5]
    return None if inside else "no stop between two walks"


def _walk_stop(j, p, fps):
    spans = _still_spans(j, fps)
    last = spans[-1] if spans else None
    if last is None or last[1] < len(j) - 2 or last[1] - last[0] < 0.9 * fps:
        return "does not end standing still"
    return None if _walked(j, 0, last[0]) > 0.8 else "did not walk before stopping"


def _start_walking(j, p, fps):
    spans = _still_spans(j, fps)
    first = spans[0] if spans else None
    if first is None or first[0] > 1 or first[1] - first[0] < 0.9 * fps:
        return "does not start standing still"
    return None if _walked(j, first[1], len(j)) > 0.8 else "did not walk after standing"


def _sideways(j, p, fps):
    ahead, left = displacement(j)
    if not _sign_ok(left, p["side"]) or abs(left) < 0.3:
        return f"moved {left:+.2f} m to the left, not to the {p['side']}"
    if abs(ahead) > 0.5 * abs(left) or abs(turned(j)) > 25:
        return "did not keep facing forward"
    return None


def _spin(j, p, fps):
    turn = turned(j)
    if not _sign_ok(turn, p["side"]) or abs(abs(turn) - p["angle"]) > 30:
        return f"turned {turn:.0f} degrees for {p['angle']} to the {p['side']}"
    return None if np.hypot(*displacement(j)) < 0.5 else "travelled instead of turning on the spot"


# ------------------------------------------------------------------------------------- legwork
def _in_place(j, fps, height: float, flights: bool) -> str | None:
    if np.hypot(*displacement(j)) > 0.25:
        return "travelled instead of staying in place"
    toes = j[:, list(TOES), 1]
    if min(_lifts(toes[:, 0], height), _lifts(toes[:, 1], height)) < 2:
        return f"the feet do not take turns lifting {height:.2f} m"
    if flights != (flight_frames(j) > 0):
        return "flies" if not flights else "never leaves the floor"
    return None


def _jog_in_place(j, p, fps):
    return _in_place(j, fps, 0.1, flights=True)


def _march(j, p, fps):
    return _in_place(j, fps, 0.25 if p["knees"] == "high" else 0.13, flights=False)


def _stairs(j, p, fps):
    return _in_place(j, fps, 0.18, flights=False)


def _skip(j, p, fps):
    ahead, _ = displacement(j)
    if ahead < 1.0:
        return "did not travel forward"
    return None if len(_runs((j[:, list(TOES), 1] > 0.02).all(-1))) >= 2 else "no hops"


def _jumping_jacks(j, p, fps):
    gap = np.linalg.norm(j[:, TOES[0], [0, 2]] - j[:, TOES[1], [0, 2]], axis=-1)
    wide = _runs(gap > gap[:3].mean() + 0.25)
    if len(wide) != p["count"]:
        return f"{len(wide)} jumps apart for {p['count']} jumping jacks"
    overhead = all((j[a:b, list(WRISTS), 1] > j[a:b, HEAD, 1][:, None]).all(-1).any() for a, b in wide)
    return None if overhead and flight_frames(j) > 0 else "arms not overhead or feet never leave the floor"


def _jump_side(j, p, fps):
    if flight_frames(j) == 0:
        return "never leaves the floor"
    return _sideways(j, p, fps)


def _jump_turn(j, p, fps):
    turn = turned(j)
    want = p["angle"] * p.get("count", 1)
    if flight_frames(j) == 0:
        return "never leaves the floor"
    if not _sign_ok(turn, p["side"]) or abs(abs(turn) - want) > 35:
        return f"turned {turn:.0f} degrees for {want} to the {p['side']}"
    return None


def _hop(j, p, fps):
    leg = 0 if p["leg"] == "left" else 1
    toes = j[:, list(TOES), 1]
    up = (toes[:, 1 - leg] > 0.12).sum()
    if up < 0.5 * fps or (toes[:, leg] > 0.12).sum() > 0.5 * up:
        return f"the {p['leg']} foot is not the one hopping"
    return None if flight_frames(j) > 0 else "never leaves the floor"


def _lunge(j, p, fps):
    leg = 0 if p["leg"] == "left" else 1
    h0 = headings(j)[:3].mean()
    toe_ahead = (j[:, TOES[leg], [0, 2]] - j[0, TOES[leg], [0, 2]]) @ [math.sin(h0), math.cos(h0)]
    if toe_ahead.max() < 0.5:
        return f"the {p['leg']} foot does not step forward"
    bottom = int(np.argmin(j[:, 0, 1]))
    if j[0, 0, 1] - j[bottom, 0, 1] < 0.2:
        return "the body does not go down"
    knees = j[bottom, list(KNEES), 1]
    return None if knees[1 - leg] < 0.2 and knees[leg] > knees[1 - leg] + 0.1 else "the back knee is not the low one"


def _balance(j, p, fps):
    leg = 0 if p["leg"] == "left" else 1
    toes = j[:, list(TOES), 1]
    if toes[:, leg].max() > 0.01:
        return f"the {p['leg']} foot leaves the floor"
    return None if (toes[:, 1 - leg] > 0.15).sum() >= 1.0 * fps else "the other foot is not held up"


def _stumble(j, p, fps):
    ahead, _ = displacement(j)
    sign = 1.0 if p["direction"] == "forward" else -1.0
    return None if sign * ahead > 0.3 else f"did not stumble {p['direction']}"


def _crouch_walk(j, p, fps):
    ahead, _ = displacement(j)
    moving = speeds(j, fps) > 0.15
    if ahead < 0.8 or not moving.any():
        return "did not walk forward"
    return None if np.median(j[moving, 0, 1]) < 0.8 * j[0, 0, 1] else "walked upright"


# ------------------------------------------------------------------------------------- floor work
def _ends_standing(j) -> bool:
    return j[-1, 0, 1] > 0.9 * j[0, 0, 1]


def _sit_floor(j, p, fps):
    seated = j[:, 0, 1] < 0.3
    if not seated.any():
        return "does not sit on the floor"
    if p["legs"] == "out":
        h = headings(j)[:, None]
        reach = ((j[:, list(TOES)][..., [0, 2]] - j[:, None, 0, [0, 2]]) * np.stack([np.sin(h), np.cos(h)], -1)).sum(-1)
        if not (seated & (reach.min(-1) > 0.6)).any():
            return "the legs are not stretched out"
    return None if _ends_standing(j) else "does not stand up again"


def _lie_down(j, p, fps):
    flat = (j[:, HEAD, 1] < 0.3) & (j[:, 0, 1] < 0.25)
    if flat.sum() < 0.5 * fps:
        return "does not lie flat"
    return None if _ends_standing(j) else "does not get up again"


def _crawl(j, p, fps):
    # Hands and knees near the floor (one of each lifts as it steps).
    fours = (j[:, list(WRISTS), 1] < 0.16).all(-1) & (j[:, list(KNEES), 1] < 0.16).all(-1)
    if fours.sum() < 1.0 * fps:
        return "not on hands and knees"
    ahead, _ = displacement(j)
    return None if ahead > 0.3 and _ends_standing(j) else "did not crawl forward and stand up"


def _kneel(j, p, fps):
    knee = 0 if p["knee"] == "left" else 1
    low = j[:, list(KNEES), 1].min(0)
    return None if low[knee] < 0.15 and low[knee] < low[1 - knee] - 0.1 else f"not kneeling on the {p['knee']} knee"


CHECKS: dict[str, Check] = {
    "walk_circle": _circle, "walk_curve": _curve, "zigzag": _zigzag, "walk_diagonal": _diagonal,
    "walk_backward_curve": _backward_curve, "stop_and_go": _stop_and_go, "walk_stop": _walk_stop,
    "start_walking": _start_walking, "walk_sideways": _sideways, "side_step": _sideways, "spin": _spin,
    "jog_in_place": _jog_in_place, "march_in_place": _march, "stairs_in_place": _stairs, "skip": _skip,
    "jumping_jacks": _jumping_jacks, "jump_side": _jump_side, "jump_turn": _jump_turn, "hop": _hop,
    "lunge": _lunge, "balance": _balance, "stumble": _stumble, "crouch_walk": _crouch_walk,
    "sit_floor": _sit_floor, "lie_down": _lie_down, "crawl": _crawl, "kneel": _kneel,
}  # fmt: skip
