# Long: one short check per thing a prompt can ask, all reading one Body, and the battery that uses them.
"""Does the body do what the text says? Physical checks of generated motions, and a battery of prompts.

A learned evaluator knows only the captions it was trained on; a physical check asks the body itself:
a kick lifts that ankle, "turns left" turns counter-clockwise seen from above, "stands still" stays
within 10 cm. Each check takes world joints (frames, 22, 3) in metres (Y up, the floor where the feet
stand) and returns whether the motion passes and the figure it was judged by. Sided checks ("left",
"right") can be asked for the other side too, so a motion that waves the wrong hand counts as a swap.

The battery (PROMPTS) pairs everyday prompts with checks; a third of them are worded unlike any template
of the built-in corpus. `benchmarks/text_following.py` runs it; tests calibrate every check on corpus
clips (which must pass) and on other or mirrored motions (which must fail).

Conventions: keytween faces +Z at frame 0, the body's left is +X, a left turn raises the heading
(counter-clockwise seen from above).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from keytween.errors import InputError
from keytween.geometry import body_headings
from keytween.skeleton import JOINT_INDEX

PELVIS, HEAD, NECK = JOINT_INDEX["pelvis"], JOINT_INDEX["head"], JOINT_INDEX["neck"]
SIDES = ("left", "right")
WRIST = {"left": JOINT_INDEX["left_wrist"], "right": JOINT_INDEX["right_wrist"]}
SHOULDER = {"left": JOINT_INDEX["left_shoulder"], "right": JOINT_INDEX["right_shoulder"]}
ANKLE = {"left": JOINT_INDEX["left_ankle"], "right": JOINT_INDEX["right_ankle"]}
TOE = {"left": JOINT_INDEX["left_foot"], "right": JOINT_INDEX["right_foot"]}
KNEE = {"left": JOINT_INDEX["left_knee"], "right": JOINT_INDEX["right_knee"]}
HIP = {"left": JOINT_INDEX["left_hip"], "right": JOINT_INDEX["right_hip"]}
# A foot is off the floor when its toe is this high; a body is in the air when both are.
OFF_FLOOR = 0.05
# An end snap: the heading's turn over the last three frames differs from the three before by this much.
SNAP_DEGREES = 20.0


def other(side: str) -> str:
    """The other side."""
    return "right" if side == "left" else "left"


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) of each run of True."""
    padded = np.concatenate([[False], flags.astype(bool), [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def _episodes(flags: np.ndarray, min_frames: int = 1) -> int:
    """How many separate runs of True last at least min_frames."""
    return sum(1 for start, end in _runs(flags) if end - start >= min_frames)


@dataclass
class Body:
    """What the checks read off a motion: joints (frames, 22, 3) in metres at fps."""

    joints: np.ndarray
    fps: float

    def __post_init__(self) -> None:
        self.joints = np.asarray(self.joints, dtype=np.float64)
        if self.joints.ndim != 3 or self.joints.shape[1:] != (22, 3) or len(self.joints) < 8:
            raise InputError(f"a physical check needs joints (frames >= 8, 22, 3), got {self.joints.shape}")

    @property
    def frames(self) -> int:
        return len(self.joints)

    @property
    def seconds(self) -> float:
        return (self.frames - 1) / self.fps

    @cached_property
    def floor(self) -> float:
        """The floor: the height the lower toe keeps most (its 5th percentile)."""
        return float(np.percentile(self.joints[:, [TOE["left"], TOE["right"]], 1].min(axis=1), 5))

    def height(self, joint: int) -> np.ndarray:
        """(frames,) height of a joint above the floor."""
        return self.joints[:, joint, 1] - self.floor

    @cached_property
    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        """The body's forward and left directions (unit, horizontal) at the start (its first 3 frames)."""
        hips = (self.joints[:3, HIP["left"]] - self.joints[:3, HIP["right"]]).mean(axis=0)
        left = np.array([hips[0], 0.0, hips[2]]) / max(1e-9, math.hypot(hips[0], hips[2]))
        forward = np.cross(left, [0.0, 1.0, 0.0])
        return forward, left

    @cached_property
    def heading(self) -> np.ndarray:
        """(frames,) the hips' heading in degrees, unwrapped; a left turn raises it."""
        return np.degrees(np.unwrap(body_headings(self.joints, "hips")))

    @property
    def turn(self) -> float:
        """Signed heading change from the first to the last frame (degrees; left positive)."""
        return float(self.heading[-1] - self.heading[0])

    @cached_property
    def travel(self) -> tuple[float, float]:
        """Pelvis displacement (forward, left) in the start's body frame, metres."""
        forward, left = self.axes
        moved = self.joints[-1, PELVIS] - self.joints[0, PELVIS]
        return float(moved @ forward), float(moved @ left)

    @cached_property
    def speed(self) -> np.ndarray:
        """(frames - 1,) horizontal pelvis speed, m/s."""
        return np.linalg.norm(np.diff(self.joints[:, PELVIS, [0, 2]], axis=0), axis=-1) * self.fps

    @property
    def path(self) -> float:
        """Horizontal pelvis path length, metres."""
        return float(self.speed.sum() / self.fps)

    @property
    def standing_pelvis(self) -> float:
        """The pelvis height over the first 0.3 s."""
        return float(self.height(PELVIS)[: max(1, int(0.3 * self.fps))].mean())

    def wander(self, joint: int) -> float:
        """The farthest (horizontally, metres) a joint gets from where it starts."""
        offsets = self.joints[:, joint, [0, 2]] - self.joints[0, joint, [0, 2]]
        return float(np.linalg.norm(offsets, axis=-1).max())

    def longest(self, flags: np.ndarray) -> float:
        """The longest run of True, in seconds."""
        return max((end - start for start, end in _runs(flags)), default=0) / self.fps

    def joint_speed(self, joint: int) -> np.ndarray:
        """(frames - 1,) speed of a joint, m/s."""
        return np.linalg.norm(np.diff(self.joints[:, joint], axis=0), axis=-1) * self.fps

    def off_floor(self, side: str, height: float = OFF_FLOOR) -> np.ndarray:
        """(frames,) True where that toe is more than `height` up."""
        return self.height(TOE[side]) > height

    @property
    def airborne(self) -> np.ndarray:
        """(frames,) True where both toes are off the floor."""
        return self.off_floor("left") & self.off_floor("right")

    @property
    def flight(self) -> int:
        """The longest time both feet are off the floor, in frames."""
        return max((end - start for start, end in _runs(self.airborne)), default=0)

    def frames_of(self, seconds: float) -> int:
        return max(1, int(round(seconds * self.fps)))

    @property
    def end_snap(self) -> float:
        """How much more (degrees) the heading turns over the last three frames than over the three before."""
        h = self.heading
        return float(abs((h[-1] - h[-4]) - (h[-4] - h[-7])))


@dataclass(frozen=True)
class Verdict:
    """A check's result: passed, and the figure it was judged by (with its unit)."""

    passed: bool
    figure: str


Check = Callable[..., Verdict]
CHECKS: dict[str, Check] = {}


def check(name: str):
    """Register a check under a name."""

    def register(function: Check) -> Check:
        CHECKS[name] = function
        return function

    return register


def _verdict(passed: bool, figure: str) -> Verdict:
    return Verdict(bool(passed), figure)


# -------------------------------------------------------------------------------------- locomotion
_DIRECTIONS = {"forward": (1.0, 0.0), "backward": (-1.0, 0.0), "left": (0.0, 1.0), "right": (0.0, -1.0)}


@check("travel")
def travel(
    body: Body,
    direction: str = "forward",
    min_m: float = 1.5,
    speed: tuple[float, float] | None = None,
    max_turn: float | None = None,
    diagonal: str | None = None,
    grounded: bool = False,
) -> Verdict:
    """The pelvis ends at least min_m in `direction` of the body's start (mostly that way: the sideways part
    at most 0.6 of it), at a mean speed in `speed` (m/s) while moving, the heading kept within max_turn
    degrees; `diagonal` ("left"/"right"): forward and at least 0.4 of it that way; `grounded`: never both
    feet off the floor for 3 frames (a walk, not jumps)."""
    forward, left = body.travel
    along_f, along_l = _DIRECTIONS[direction]
    along = forward * along_f + left * along_l
    across = abs(forward * along_l + left * along_f)
    passed = along >= min_m
    figure = f"{along:.2f} m {direction}, {across:.2f} m across"
    if diagonal is not None:
        lateral = left if diagonal == "left" else -left
        passed = passed and lateral >= 0.4 * along
        figure += f", {lateral:.2f} m to the {diagonal}"
    else:
        passed = passed and across <= 0.6 * max(along, 1e-9)
    moving = body.speed[body.speed > 0.2]
    if speed is not None:
        mean = float(moving.mean()) if len(moving) else 0.0
        passed = passed and speed[0] <= mean <= speed[1]
        figure += f", {mean:.2f} m/s"
    if max_turn is not None:
        passed = passed and abs(body.turn) <= max_turn
        figure += f", turned {body.turn:+.0f} deg"
    if grounded:
        flight = body.flight
        passed = passed and flight < 3
        figure += f", {flight} frames in the air"
    return _verdict(passed, figure)


@check("turn")
def turn(body: Body, low: float = 45.0, high: float = 180.0, side: str | None = None) -> Verdict:
    """The heading changes by low..high degrees, to `side` (None: either way)."""
    signed = body.turn
    amount = signed if side == "left" else -signed if side == "right" else abs(signed)
    return _verdict(low <= amount <= high, f"turned {signed:+.0f} deg")


@check("spin")
def spin(body: Body, min_degrees: float = 300.0, max_travel: float = 1.0) -> Verdict:
    """A turn of at least min_degrees in place (pelvis ends within max_travel m)."""
    moved = math.hypot(*body.travel)
    return _verdict(
        abs(body.turn) >= min_degrees and moved <= max_travel, f"turned {body.turn:+.0f} deg, {moved:.2f} m"
    )


@check("circle")
def circle(body: Body, min_degrees: float = 270.0, min_path: float = 2.5, side: str | None = None) -> Verdict:
    """Walks round: the heading turns at least min_degrees (to `side` if given) along a path of at least
    min_path metres that ends nearer its start than half its length."""
    signed = body.turn
    amount = signed if side == "left" else -signed if side == "right" else abs(signed)
    moved = math.hypot(*body.travel)
    passed = amount >= min_degrees and body.path >= min_path and moved <= 0.5 * body.path
    return _verdict(passed, f"turned {signed:+.0f} deg over {body.path:.1f} m, ends {moved:.2f} m away")


@check("still")
def still(body: Body, max_m: float = 0.10, max_limbs: float = 0.25) -> Verdict:
    """Stays: the pelvis and both toes stay within max_m (horizontally) of where they started, and the
    wrists and head within max_limbs (in 3D: no gesture either)."""
    drift = max(body.wander(joint) for joint in (PELVIS, TOE["left"], TOE["right"]))
    limbs = max(float(np.linalg.norm(body.joints[:, j] - body.joints[0, j], axis=-1).max())
                for j in (WRIST["left"], WRIST["right"], HEAD))  # fmt: skip
    return _verdict(drift <= max_m and limbs <= max_limbs, f"drifts {100 * drift:.0f} cm, limbs {100 * limbs:.0f} cm")


@check("walk_then_stop")
def walk_then_stop(body: Body, min_m: float = 1.0, rest_s: float = 1.5) -> Verdict:
    """Walks at least min_m, then stands: the last rest_s the pelvis moves slower than 0.25 m/s."""
    rest = body.frames_of(rest_s)
    end_speed = float(body.speed[-rest:].mean())
    moved = float(np.linalg.norm(body.joints[-rest, PELVIS, [0, 2]] - body.joints[0, PELVIS, [0, 2]]))
    return _verdict(moved >= min_m and end_speed <= 0.25, f"{moved:.2f} m, then {end_speed:.2f} m/s")


@check("stand_then_walk")
def stand_then_walk(body: Body, min_m: float = 1.0, rest_s: float = 1.0) -> Verdict:
    """Stands for rest_s (the pelvis slower than 0.25 m/s), then walks at least min_m."""
    rest = body.frames_of(rest_s)
    start_speed = float(body.speed[:rest].mean())
    moved = float(np.linalg.norm(body.joints[-1, PELVIS, [0, 2]] - body.joints[rest, PELVIS, [0, 2]]))
    return _verdict(start_speed <= 0.25 and moved >= min_m, f"{start_speed:.2f} m/s, then {moved:.2f} m")


@check("crouch_walk")
def crouch_walk(body: Body, min_m: float = 1.0, drop: float = 0.2) -> Verdict:
    """Moves at least min_m with the pelvis at least `drop` below standing (0.72 m and lower on
    keytween's body) for half the motion."""
    low = body.height(PELVIS) <= 0.92 - drop
    moved = math.hypot(*body.travel)
    return _verdict(moved >= min_m and low.mean() >= 0.5, f"{moved:.2f} m, {100 * low.mean():.0f} % low")


@check("jog_in_place")
def jog_in_place(body: Body, lifts: int = 3, max_travel: float = 0.6) -> Verdict:
    """Each toe leaves the floor (by 6 cm) at least `lifts` separate times while the pelvis stays
    within max_travel m."""
    counts = [_episodes(body.off_floor(side, 0.06), 2) for side in SIDES]
    moved = math.hypot(*body.travel)
    return _verdict(min(counts) >= lifts and moved <= max_travel, f"lifts {counts}, {moved:.2f} m")


@check("knees_up")
def knees_up(body: Body, lifts: int = 2, rise: float = 0.15, max_travel: float = 1.0) -> Verdict:
    """Each knee rises `rise` m above where it started at least `lifts` separate times (stairs, marching)
    while the pelvis stays within max_travel m."""
    counts = [_episodes(body.height(KNEE[s]) - body.height(KNEE[s])[0] > rise, 2) for s in SIDES]
    moved = math.hypot(*body.travel)
    return _verdict(min(counts) >= lifts and moved <= max_travel, f"knee lifts {counts}, {moved:.2f} m")


# ------------------------------------------------------------------------------------------- jumps
@check("jump")
def jump(body: Body, min_frames: int = 4, forward: float | None = None, max_travel: float = 0.5) -> Verdict:
    """A two-footed jump: both toes off the floor for at least min_frames in a row (a run's flight lasts 1-2
    frames at 20 fps, a jump's 5-9), taking off from and landing on both feet; in place (the pelvis ends
    within max_travel m) or, with `forward`, at least that far forward."""
    down = ~body.off_floor("left") & ~body.off_floor("right")
    jumps = [
        (start, end)
        for start, end in _runs(body.airborne)
        if end - start >= min_frames and down[max(0, start - 2) : start].any() and down[end : end + 2].any()
    ]
    longest = max((end - start for start, end in jumps), default=0)
    ahead = body.travel[0]
    figure = f"{len(jumps)} jumps, {longest} frames in the air, {ahead:+.2f} m forward"
    if forward is None:
        return _verdict(bool(jumps) and math.hypot(*body.travel) <= max_travel, figure)
    return _verdict(bool(jumps) and ahead >= forward, figure)


@check("hop")
def hop(body: Body, side: str = "left", hops: int = 2) -> Verdict:
    """Hops on `side`: that toe leaves the floor at least `hops` separate times while the other foot stays
    up (toe over 5 cm) through 60 % of the frames from the first hop to the last."""
    stance = _runs(body.off_floor(side, 0.03))
    if len(stance) < hops:
        return _verdict(False, f"{len(stance)} hops")
    start, end = stance[0][0], stance[-1][1]
    raised = float(body.off_floor(other(side))[start:end].mean())
    return _verdict(raised >= 0.6, f"{len(stance)} hops, the {other(side)} foot up {100 * raised:.0f} %")


@check("jumping_jacks")
def jumping_jacks(body: Body, count: int = 2) -> Verdict:
    """At least `count` jumps with both wrists above the head at least `count` times."""
    jumps = _episodes(body.airborne, 1)
    above = _episodes(
        (body.height(WRIST["left"]) > body.height(HEAD)) & (body.height(WRIST["right"]) > body.height(HEAD))
    )
    return _verdict(jumps >= count and above >= count, f"{jumps} jumps, hands up {above} times")


# ------------------------------------------------------------------------------------ lower the body
@check("sit")
def sit(body: Body, drop: float = 0.3, hold_s: float = 0.8) -> Verdict:
    """The pelvis drops at least `drop` m below standing and stays that low for hold_s."""
    low = body.height(PELVIS) <= body.standing_pelvis - drop
    longest = body.longest(low)
    return _verdict(longest >= hold_s, f"low for {longest:.1f} s (pelvis min {body.height(PELVIS).min():.2f} m)")


@check("squat")
def squat(body: Body, drop: float = 0.15, max_feet: float = 0.15) -> Verdict:
    """The pelvis drops at least `drop` m below standing while both toes stay within max_feet m and on the
    floor (a jump's crouch is no squat)."""
    lowest = body.standing_pelvis - float(body.height(PELVIS).min())
    feet = max(body.wander(TOE[side]) for side in SIDES)
    flight = body.flight
    passed = lowest >= drop and feet <= max_feet and flight < 3
    return _verdict(passed, f"pelvis down {lowest:.2f} m, feet move {feet:.2f} m")


@check("kneel")
def kneel(body: Body, height: float = 0.15, hold_s: float = 0.4, side: str | None = None) -> Verdict:
    """A knee (`side`'s, if given) comes within `height` m of the floor for hold_s."""
    sides = SIDES if side is None else (side,)
    best = max(body.longest(body.height(KNEE[k]) <= height) for k in sides)
    lowest = min(float(body.height(KNEE[k]).min()) for k in sides)
    return _verdict(best >= hold_s, f"knee down {best:.1f} s (lowest {lowest:.2f} m)")


@check("lie_down")
def lie_down(body: Body, hold_s: float = 0.5) -> Verdict:
    """Pelvis under 0.3 m and head under 0.45 m above the floor together for hold_s."""
    down = (body.height(PELVIS) < 0.3) & (body.height(HEAD) < 0.45)
    longest = body.longest(down)
    return _verdict(longest >= hold_s, f"lying {longest:.1f} s (head min {body.height(HEAD).min():.2f} m)")


@check("crawl")
def crawl(body: Body, min_m: float = 0.5) -> Verdict:
    """On hands and knees: the pelvis under 0.75 m, a wrist within 0.2 m of the floor on 30 % of the
    frames, moving at least min_m."""
    low = float((body.height(PELVIS) < 0.75).mean())
    hands = float((np.minimum(body.height(WRIST["left"]), body.height(WRIST["right"])) <= 0.2).mean())
    moved = math.hypot(*body.travel)
    return _verdict(
        low >= 0.5 and hands >= 0.3 and moved >= min_m,
        f"low {100 * low:.0f} %, hands down {100 * hands:.0f} %, {moved:.2f} m",
    )


@check("lunge")
def lunge(body: Body, stride: float = 0.6, drop: float = 0.15) -> Verdict:
    """The feet at least `stride` m apart along the body's forward direction while the pelvis is at least
    `drop` m below standing."""
    forward, _ = body.axes
    apart = np.abs((body.joints[:, ANKLE["left"]] - body.joints[:, ANKLE["right"]]) @ forward)
    low = body.height(PELVIS) <= body.standing_pelvis - drop
    widest = float(apart[low].max()) if low.any() else 0.0
    return _verdict(widest >= stride, f"feet {widest:.2f} m apart while low")


@check("balance")
def balance(body: Body, side: str = "left", hold_s: float = 1.5) -> Verdict:
    """Stands on `side`: the other foot's toe at least 12 cm up for hold_s while `side`'s toe stays put."""
    longest, planted = body.longest(body.off_floor(other(side), 0.12)), body.wander(TOE[side])
    figure = f"{other(side)} foot up {longest:.1f} s, stance moves {planted:.2f} m"
    return _verdict(longest >= hold_s and planted <= 0.15, figure)


# ------------------------------------------------------------------------------------------ arms
def _raised(body: Body, side: str, above: int = HEAD, margin: float = 0.0) -> np.ndarray:
    return body.height(WRIST[side]) > body.height(above) + margin


@check("raise_hand")
def raise_hand(body: Body, side: str = "both", hold_s: float = 0.4) -> Verdict:
    """The wrist(s) above the head for hold_s; a single raised hand with the other below the shoulder."""
    sides = SIDES if side == "both" else (side,)
    up = np.logical_and.reduce([_raised(body, s) for s in sides])
    longest = body.longest(up)
    passed = longest >= hold_s
    if side != "both":
        passed = passed and not _raised(body, other(side), SHOULDER[other(side)]).mean() > 0.3
    return _verdict(passed, f"{side} up {longest:.1f} s")


@check("wave")
def wave(body: Body, side: str = "right", hold_s: float = 0.8, swings: int = 2) -> Verdict:
    """The wrist(s) above the shoulder for hold_s, swinging sideways (its sideways velocity changes sign
    at least `swings` times while raised); a single waving hand with the other below its shoulder."""
    sides = SIDES if side == "both" else (side,)
    _, left = body.axes
    figures, passed = [], True
    for s in sides:
        raised = _raised(body, s, SHOULDER[s])
        lateral = np.convolve(np.diff(body.joints[:, WRIST[s]] @ left), np.ones(3) / 3, mode="same")
        moving = lateral[raised[1:]]
        moving = moving[np.abs(moving) * body.fps > 0.1]
        reversals = int(np.sum(np.diff(np.sign(moving)) != 0)) if len(moving) > 1 else 0
        up = raised.mean() * body.seconds
        passed = passed and up >= hold_s and reversals >= swings
        figures.append(f"{s} up {up:.1f} s, {reversals} swings")
    if side != "both":
        passed = passed and _raised(body, other(side), SHOULDER[other(side)]).mean() <= 0.3
    return _verdict(passed, "; ".join(figures))


def _reach(body: Body, side: str) -> np.ndarray:
    """(frames,) how far the wrist is ahead of its shoulder along the body's forward direction."""
    forward, _ = body.axes
    return (body.joints[:, WRIST[side]] - body.joints[:, SHOULDER[side]]) @ forward


@check("punch")
def punch(body: Body, side: str = "right", reach: float = 0.45, speed: float = 2.5) -> Verdict:
    """The fist(s) strike forward at chest height from the ground: the wrist at least `reach` m ahead of its
    shoulder, no more than 0.3 m below it, at some frame, at least `speed` m/s at its fastest (real punches:
    about 5 m/s), with no jump."""
    sides = SIDES if side == "both" else (side,)
    figures, passed = [], True
    for s in sides:
        ahead = _reach(body, s)
        level = body.height(WRIST[s]) >= body.height(SHOULDER[s]) - 0.3
        farthest = float(ahead[level].max()) if level.any() else 0.0
        fastest = float(body.joint_speed(WRIST[s]).max())
        passed = passed and farthest >= reach and fastest >= speed
        figures.append(f"{s} {100 * farthest:.0f} cm at {fastest:.1f} m/s")
    flight = body.flight
    return _verdict(passed and flight < 3, "; ".join(figures))


@check("throw")
def throw(body: Body, side: str = "right", speed: float = 4.0) -> Verdict:
    """The wrist moves forward faster than `speed` m/s at or above shoulder height, ahead of the body."""
    forward, _ = body.axes
    velocity = np.diff(body.joints[:, WRIST[side]], axis=0) * body.fps
    ahead = velocity @ forward
    high = (body.height(WRIST[side]) >= body.height(SHOULDER[side]) - 0.15)[1:]
    fastest = float(ahead[high].max()) if high.any() else 0.0
    return _verdict(fastest >= speed, f"{side} wrist {fastest:.1f} m/s forward, high")


@check("point")
def point(body: Body, side: str = "right", reach: float = 0.5, hold_s: float = 0.5) -> Verdict:
    """The arm stretched out: the wrist at least `reach` m from its shoulder for hold_s."""
    distance = np.linalg.norm(body.joints[:, WRIST[side]] - body.joints[:, SHOULDER[side]], axis=-1)
    longest = body.longest(distance >= reach)
    return _verdict(longest >= hold_s, f"{side} arm out {longest:.1f} s")


@check("clap")
def clap(body: Body, count: int = 2, close: float = 0.12, apart: float = 0.25) -> Verdict:
    """The wrists meet (within `close` m) at least `count` times, parting by `apart` m in between."""
    gap = np.linalg.norm(body.joints[:, WRIST["left"]] - body.joints[:, WRIST["right"]], axis=-1)
    claps, opened = 0, True
    for distance in gap:
        if opened and distance <= close:
            claps, opened = claps + 1, False
        elif distance >= apart:
            opened = True
    return _verdict(claps >= count, f"{claps} claps")


@check("bow")
def bow(body: Body, drop: float = 0.08, max_pelvis: float = 0.15) -> Verdict:
    """The head comes down at least `drop` m while the pelvis drops at most max_pelvis m (a bend, not a
    squat), the feet staying where they are (within 15 cm) and on the floor."""
    head = float(body.height(HEAD)[0] - body.height(HEAD).min())
    pelvis = body.standing_pelvis - float(body.height(PELVIS).min())
    feet = max(body.wander(TOE[side]) for side in SIDES)
    passed = head >= drop and pelvis <= max_pelvis and feet <= 0.15 and not body.airborne.any()
    return _verdict(passed, f"head down {100 * head:.0f} cm, pelvis {100 * pelvis:.0f} cm, feet move {feet:.2f} m")


@check("pick_up")
def pick_up(body: Body, low: float = 0.4) -> Verdict:
    """A wrist comes within `low` m of the floor and the body stands up again (pelvis back within 10 cm)."""
    lowest = min(float(body.height(WRIST[s]).min()) for s in SIDES)
    back = abs(float(body.height(PELVIS)[-1]) - body.standing_pelvis) <= 0.1
    return _verdict(lowest <= low and back, f"wrist down to {lowest:.2f} m, stands again {back}")


@check("arm_circles")
def arm_circles(body: Body, count: int = 2) -> Verdict:
    """A wrist winds round its shoulder at least `count` times in the body's forward-up plane (arm circles
    forward or backward; a punch or a clap goes there and back and winds none)."""
    forward, _ = body.axes
    best = 0.0
    for side in SIDES:
        arm = body.joints[:, WRIST[side]] - body.joints[:, SHOULDER[side]]
        winding = np.unwrap(np.arctan2(arm[:, 1], arm @ forward))
        best = max(best, float(abs(winding[-1] - winding[0]) / (2 * math.pi)))
    return _verdict(best >= count - 0.5, f"{best:.1f} circles")


@check("shrug")
def shrug(body: Body, rise: float = 0.03) -> Verdict:
    """Both shoulders rise at least `rise` m relative to the pelvis and come down again."""
    lifts = []
    for s in SIDES:
        relative = body.joints[:, SHOULDER[s], 1] - body.joints[:, PELVIS, 1]
        lifts.append(_episodes(relative - relative[0] > rise, 2))
    return _verdict(min(lifts) >= 1, f"shoulders up {lifts} times")


@check("dance")
def dance(body: Body, pelvis_speed: float = 0.08, limb_speed: float = 0.3, max_away: float = 2.5) -> Verdict:
    """Lively with the whole body, in place: the pelvis moving at least pelvis_speed m/s on average (a sway,
    a bounce, a step), the wrists and ankles at least limb_speed m/s, the pelvis never farther than
    max_away m from its start (a dance, not a run). It tells lively from still, not a dance from a throw
    or jogging on the spot, which pass it too."""
    limbs = float(np.mean([body.joint_speed(j).mean() for j in (WRIST["left"], WRIST["right"], ANKLE["left"],
                                                               ANKLE["right"])]))  # fmt: skip
    pelvis, away = float(body.joint_speed(PELVIS).mean()), body.wander(PELVIS)
    passed = pelvis >= pelvis_speed and limbs >= limb_speed and away <= max_away
    return _verdict(passed, f"pelvis {pelvis:.2f} m/s, limbs {limbs:.2f} m/s, up to {away:.1f} m away")


@check("kick")
def kick(body: Body, side: str = "right", height: float = 0.4, other_max: float = 0.25) -> Verdict:
    """That ankle rises at least `height` m above the floor; the other ankle stays under other_max m."""
    high, low = float(body.height(ANKLE[side]).max()), float(body.height(ANKLE[other(side)]).max())
    return _verdict(high >= height and low <= other_max, f"{side} ankle {high:.2f} m, {other(side)} {low:.2f} m")


def judge(joints: np.ndarray, fps: float, name: str, **params) -> Verdict:
    """Run one check by name on joints (frames, 22, 3) at fps."""
    if name not in CHECKS:
        raise InputError(f"unknown check '{name}'; known: {', '.join(sorted(CHECKS))}")
    return CHECKS[name](Body(joints, fps), **params)


def mirrored(params: dict) -> dict | None:
    """The same check asked for the other side; None when it has no side."""
    side = params.get("side") or params.get("diagonal")
    if side not in SIDES:
        return None
    key = "side" if params.get("side") in SIDES else "diagonal"
    return {**params, key: other(side)}


def mirror_joints(joints: np.ndarray) -> np.ndarray:
    """A motion mirrored left to right (x -> -x, left and right joints swapped)."""
    from keytween.skeleton import JOINT_NAMES

    swapped = [JOINT_INDEX[n.replace("left", "@").replace("right", "left").replace("@", "right")] for n in JOINT_NAMES]
    flipped = np.asarray(joints, dtype=np.float64)[:, swapped].copy()
    flipped[..., 0] *= -1
    return flipped


# ------------------------------------------------------------------------------------------ battery
@dataclass(frozen=True)
class Prompt:
    """A prompt, its family, whether it is worded like a corpus template, and the check it must pass."""

    text: str
    family: str
    check: str
    params: dict = field(default_factory=dict)
    template: bool = True
    seconds: float = 6.0


def _p(text, family, name, template=True, seconds=6.0, **params) -> Prompt:
    return Prompt(text, family, name, params, template, seconds)


# Mean pelvis speeds while moving (m/s): a walk, a jog and a run; real runs reach about 4 m/s.
WALK_SPEED, JOG_SPEED, RUN_SPEED = (0.3, 1.7), (1.1, 3.2), (1.8, 4.5)
WALK = {"direction": "forward", "min_m": 2.0, "speed": WALK_SPEED, "grounded": True}
RUN = {"direction": "forward", "min_m": 6.0, "speed": RUN_SPEED}
JOG = {"direction": "forward", "min_m": 4.0, "speed": JOG_SPEED}
PROMPTS: tuple[Prompt, ...] = (
    # locomotion
    _p("a person walks forward", "walk", "travel", **WALK),
    _p("someone walks straight ahead", "walk", "travel", **WALK),
    _p("a man strolls ahead at a relaxed pace", "walk", "travel", False, **WALK),
    _p("the guy goes for a walk, heading straight on", "walk", "travel", False, **WALK),
    _p("a person walks slowly forward", "walk", "travel", **{**WALK, "min_m": 1.2, "speed": (0.3, 1.2)}),
    _p("a person runs forward", "run", "travel", **RUN),
    _p("someone sprints ahead as fast as they can", "run", "travel", False, **RUN),
    _p("a person jogs forward", "jog", "travel", **JOG),
    _p("a woman goes for a light jog", "jog", "travel", False, **JOG),
    _p("a person walks backward", "walk_backward", "travel", direction="backward", min_m=1.0, max_turn=45),
    _p("the person backs up a few steps", "walk_backward", "travel", False, direction="backward", min_m=0.6,
       max_turn=45),
    _p("a person steps sideways to the left", "side_step", "travel", direction="left", min_m=0.8, max_turn=45),
    _p("a person steps sideways to the right", "side_step", "travel", direction="right", min_m=0.8, max_turn=45),
    _p("someone shuffles over to their right", "side_step", "travel", False, direction="right", min_m=0.6,
       max_turn=45),
    _p("a man slides sideways to his left, still facing forward", "side_step", "travel", False, direction="left",
       min_m=0.6, max_turn=45),
    _p("a person walks diagonally forward to the left", "walk_diagonal", "travel", direction="forward", min_m=1.0,
       diagonal="left"),
    _p("someone heads off forward and to the right", "walk_diagonal", "travel", False, direction="forward",
       min_m=1.0, diagonal="right"),
    _p("a person walks in a circle", "walk_circle", "circle", seconds=9.0),
    _p("someone walks around in a big circle to the left", "walk_circle", "circle", False, seconds=9.0,
       side="left"),
    _p("a person walks in a circle clockwise", "walk_circle", "circle", False, seconds=9.0, side="right"),
    _p("a person walks forward, then stops", "walk_stop", "walk_then_stop", seconds=8.0),
    _p("a man walks a few steps and comes to a halt", "walk_stop", "walk_then_stop", False, seconds=8.0),
    _p("a person stands still, then walks forward", "stand_walk", "stand_then_walk", seconds=8.0),
    _p("after waiting for a moment, someone starts walking", "stand_walk", "stand_then_walk", False, seconds=8.0),
    _p("a person walks forward while crouching", "crouch_walk", "crouch_walk"),
    _p("someone sneaks forward in a low crouch", "crouch_walk", "crouch_walk", False),
    _p("a person jogs in place", "jog_in_place", "jog_in_place"),
    _p("someone runs on the spot", "jog_in_place", "jog_in_place", False),
    _p("a person marches in place, lifting the knees high", "march", "knees_up"),
    _p("a person climbs up imaginary stairs", "stairs", "knees_up", False),
    # turns
    _p("a person turns left", "turn", "turn", side="left", low=45, high=180),
    _p("a person turns right", "turn", "turn", side="right", low=45, high=180),
    _p("someone rotates to face their left", "turn", "turn", False, side="left", low=45, high=180),
    _p("a person turns around", "turn_around", "turn", low=135, high=225),
    _p("the man turns to face the opposite direction", "turn_around", "turn", False, low=135, high=225),
    _p("a person spins around in a full circle", "spin", "spin"),
    _p("someone twirls all the way round", "spin", "spin", False),
    _p("a person walks forward and turns left", "walk_turn", "turn", side="left", low=45, high=180),
    _p("a person walks forward and turns right", "walk_turn", "turn", side="right", low=45, high=180),
    # jumps
    _p("a person jumps up and down in place", "jump_in_place", "jump"),
    _p("a person jumps in place", "jump_in_place", "jump"),
    _p("someone bounces up off the ground a few times", "jump_in_place", "jump", False),
    _p("a person jumps forward", "jump_forward", "jump", forward=0.4),
    _p("someone leaps ahead with both feet", "jump_forward", "jump", False, forward=0.4),
    _p("a person hops on the left leg", "hop", "hop", side="left"),
    _p("a person hops on the right leg", "hop", "hop", side="right"),
    _p("someone hops on one foot, the right one", "hop", "hop", False, side="right"),
    _p("a person does jumping jacks", "jumping_jacks", "jumping_jacks"),
    _p("someone does star jumps", "jumping_jacks", "jumping_jacks", False),
    # lower the body
    _p("a person sits down", "sit", "sit"),
    _p("someone takes a seat", "sit", "sit", False),
    _p("a person squats down", "squat", "squat"),
    _p("someone bends the knees into a deep squat", "squat", "squat", False),
    _p("a person kneels down", "kneel", "kneel"),
    _p("someone goes down on one knee", "kneel", "kneel", False),
    _p("a person lies down on the floor", "lie_down", "lie_down", seconds=8.0),
    _p("someone lies down flat on their back", "lie_down", "lie_down", False, seconds=8.0),
    _p("a person crawls forward on hands and knees", "crawl", "crawl", seconds=8.0),
    _p("a baby-like crawl across the floor", "crawl", "crawl", False, seconds=8.0),
    _p("a person lunges forward", "lunge", "lunge"),
    _p("someone steps into a deep lunge", "lunge", "lunge", False),
    _p("a person stands on the left leg", "balance", "balance", side="left"),
    _p("a person balances on the right leg", "balance", "balance", side="right"),
    _p("someone keeps their balance on one foot, the left", "balance", "balance", False, side="left"),
    # arms
    _p("a person waves the right hand", "wave", "wave", side="right"),
    _p("a person waves the left hand", "wave", "wave", side="left"),
    _p("a person waves with both hands", "wave", "wave", side="both"),
    _p("someone says hello with a wave of the right hand", "wave", "wave", False, side="right"),
    _p("the woman greets a friend, waving her left hand", "wave", "wave", False, side="left"),
    _p("a person raises the right hand", "raise_arms", "raise_hand", side="right"),
    _p("a person raises the left hand", "raise_arms", "raise_hand", side="left"),
    _p("a person raises both arms", "raise_arms", "raise_hand", side="both"),
    _p("someone puts their hands up in the air", "raise_arms", "raise_hand", False, side="both"),
    _p("a person punches with the right hand", "punch", "punch", side="right"),
    _p("a person punches with the left hand", "punch", "punch", side="left"),
    _p("a person throws punches with both fists", "punch", "punch", side="both"),
    _p("a boxer jabs with the left fist", "punch", "punch", False, side="left"),
    _p("someone throws a hard right hook", "punch", "punch", False, side="right"),
    _p("a person throws a ball with the right hand", "throw", "throw", side="right"),
    _p("someone tosses something overhand with the left arm", "throw", "throw", False, side="left"),
    _p("a person points forward with the right hand", "point", "point", side="right"),
    _p("someone points at something with the left arm", "point", "point", False, side="left"),
    _p("a person claps", "clap", "clap"),
    _p("someone applauds enthusiastically", "clap", "clap", False),
    _p("a person picks something up from the floor", "pick_up", "pick_up"),
    _p("someone bends down to grab an object off the ground", "pick_up", "pick_up", False),
    _p("a person does arm circles", "arm_circles", "arm_circles"),
    _p("someone swings the arms around in big circles", "arm_circles", "arm_circles", False),
    _p("a person shrugs", "shrug", "shrug"),
    _p("someone shrugs their shoulders", "shrug", "shrug", False),
    # legs
    _p("a person kicks with the right leg", "kick", "kick", side="right"),
    _p("a person kicks with the left leg", "kick", "kick", side="left"),
    _p("someone does a high kick with the right foot", "kick", "kick", False, side="right", height=0.6),
    _p("a soccer player kicks with the left foot", "kick", "kick", False, side="left"),
    # bows
    _p("a person bows", "bow", "bow"),
    _p("a person bows deeply", "bow", "bow", drop=0.25),
    _p("someone bends forward politely to greet", "bow", "bow", False),
    # dance
    _p("a person dances", "dance", "dance"),
    _p("someone dances energetically", "dance", "dance", False),
    _p("a person grooves to the music in place", "dance", "dance", False),
    # idles
    _p("a person stands still", "idle", "still"),
    _p("a man waits without moving", "idle", "still", False),
    _p("someone stays in place, not moving at all", "idle", "still", False),
    _p("a person stands and looks around", "idle", "still", max_m=0.2),
    _p("a person waits", "idle", "still", max_m=0.2),
)  # fmt: skip


def _turn_of(degrees: float) -> tuple[str, dict] | None:
    """A turn check for a corpus action that turns by `degrees` (left positive); None under 30 degrees."""
    if abs(degrees) < 30:
        return None
    side = "left" if degrees > 0 else "right"
    return "turn", {"side": side, "low": 0.6 * abs(degrees), "high": 1.3 * abs(degrees) + 20}


# Each family of the built-in corpus as a check: (check, parameters) from a clip's action parameters and
# its length in seconds (distances scale with it), or None where the family has no check of its own.
# The tests calibrate the checks on these: a family's own clips pass, others and mirrored ones fail.
CORPUS_CHECKS: dict[str, Callable[[dict, float], tuple[str, dict] | None]] = {
    "walk": lambda p, s: (
        _turn_of(p["turn"])
        or ("travel", {"direction": "forward", "min_m": 0.15 * s, "speed": WALK_SPEED, "grounded": True})
    ),
    "jog": lambda p, s: ("travel", {"direction": "forward", "min_m": 0.5 * s, "speed": JOG_SPEED}),
    "run": lambda p, s: ("travel", {"direction": "forward", "min_m": 0.9 * s, "speed": RUN_SPEED}),
    "walk_backward": lambda p, s: ("travel", {"direction": "backward", "min_m": 0.15 * s, "max_turn": 45}),
    "side_step": lambda p, s: ("travel", {"direction": p["side"], "min_m": 0.12 * s, "max_turn": 45}),
    "turn": lambda p, s: _turn_of(p["angle"] if p["side"] == "left" else -p["angle"]),
    "jump_forward": lambda p, s: ("jump", {"forward": 0.4}),
    "jump_in_place": lambda p, s: ("jump", {}),
    "hop": lambda p, s: ("hop", {"side": p["leg"]}),
    "squat": lambda p, s: ("squat", {}),
    "sit": lambda p, s: ("sit", {}),
    "kneel": lambda p, s: ("kneel", {"side": p["knee"]}),
    "wave": lambda p, s: ("wave", {"side": p["hand"]}),
    "raise_arms": lambda p, s: ("raise_hand", {"side": p["arms"]}) if p["direction"] == "up" else None,
    "punch": lambda p, s: (
        None if p.get("kind") == "uppercut" else ("punch", {"side": {"alternating": "both"}.get(p["hand"], p["hand"])})
    ),
    "kick": lambda p, s: ("kick", {"side": p["leg"]}),
    "bow": lambda p, s: ("bow", {"drop": 0.25} if p["depth"] == "deep" else {}),
    "pick_up": lambda p, s: ("pick_up", {}),
    "idle": lambda p, s: ("still", {"max_m": 0.2}),
}


def check_prompts() -> None:
    """Refuse a battery whose prompts name unknown checks or parameters (a test calls it)."""
    import inspect

    for prompt in PROMPTS:
        if prompt.check not in CHECKS:
            raise InputError(f"{prompt.text!r}: unknown check {prompt.check!r}")
        inspect.signature(CHECKS[prompt.check]).bind(None, **prompt.params)
