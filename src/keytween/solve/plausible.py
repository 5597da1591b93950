"""The policy for implausible keys: which key is missed, where it is moved, and why (one entry point,
plausible_keys).

keytween.plausibility.check_keyframes finds the keys no human body performs: out of reach of another
key at its frame or the frames around, above a standing body's reach, under the floor, faster than a
human moves. The solve does not meet those by floating the body up, stretching it or teleporting it:
before it poses anything, each implausible key is moved to the nearest place a grounded body moving at
human speed can meet (a little inside the limit, so the solve meets the moved key exactly), and every
other key is left exactly as it is. The solve then meets the moved keys exactly and reports each moved
key as missed, by how much and because of which key (KeyframeMiss.reason).

Which of two conflicting keys is missed (the same in every sample, a function of the keys alone):

1. the key of the lower-ranked joint: the pelvis first, then the feet (ankles and toes), then the
   hands (wrists), then every other joint (the order in PRIORITY); between joints of one rank, the
   one later in keytween's joint order;
2. between two keys of one joint (too fast from one to the next) or of one rank at two frames, the
   later key: the body meets the keys in time order and misses the one it cannot get to in time.

What each kind of key is moved to:

- reach (two keys at one frame farther apart than the bones between them): onto the sphere of the
  bones' reach, REACH_MARGIN inside it, around the key kept; a rigid pair (a bone's two ends, the
  hips) onto its exact distance; across two frames, within the bones' reach plus the way human speed
  covers in the time between;
- height (a joint more than TIPTOE above a standing body's reach with its feet flat, at a frame that
  keys no leg joint): straight down to TIPTOE above that reach; kept where the prompt asks for a jump
  (asks_for_jump) or a leg joint is keyed at that frame (the keys say where the feet are);
- floor (under the floor): straight up onto it (an ankle to its height over a flat foot);
- speed (one joint's keys farther apart than human speed covers): the later key, towards the earlier
  one, to SPEED_MARGIN under the distance human speed covers.

Acceleration warnings move nothing: keys a human could reach in time are met, the warning says
the motion is faster-changing than capture.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from keytween.motion import Keyframes
from keytween.plausibility import (
    ANKLES,
    BONE_SLACK,
    FLOOR,
    FLOOR_SLACK,
    GROUP_OF,
    HEIGHT_SLACK,
    HUMAN_LIMITS,
    LEG_JOINTS,
    REACH_SLACK,
    KeyWarning,
    chain_lengths,
    height_bounds,
    raw_warnings,
    rigid_pairs,
)
from keytween.skeleton import JOINT_NAMES, NUM_JOINTS, Skeleton

# Rank of each joint's keys (lower: kept): pelvis, feet, hands, the rest.
PRIORITY: tuple[int, ...] = tuple(
    0 if j == 0 else 1 if j in (7, 8, 10, 11) else 2 if j in (20, 21) else 3 for j in range(NUM_JOINTS)
)
RANK_NAMES = ("the pelvis", "a foot", "a hand", "another joint")
REACH_MARGIN = 0.01  # m inside the bones' reach a moved key is put (the solve meets it exactly there)
# m over a standing body's reach with its feet flat a key may lie (on the balls of the feet): the solve meets
# a pelvis keyed this far over straight legs with the toes 1-3 cm up, a wrist this far over an arm straight
# up on a straight body with one toe under 5 cm (8 cm over straight legs floats both feet 4-6 cm up; the
# wrist_3m samples of benchmarks/hard_keys.py's network output).
TIPTOE = 0.03
SPEED_MARGIN = 0.02  # fraction under the way human speed covers
MOVED = 1e-9  # m: a key moved by less is unchanged
PASSES = 4  # rounds of the rules (a key moved for one rule may break another's)
# Words of a prompt that ask for the body in the air.
JUMP_WORDS = re.compile(r"\b(jump\w*|hop\w*|leap\w*|bound\w*|vault\w*|flip\w*|somersault\w*|skip\w*)\b", re.I)


@dataclass(frozen=True)
class KeyMove:
    """One implausible key moved: its joint and frame, where it was keyed and where it is met, why (the
    warning's kind), and the key it conflicts with (None for height and floor)."""

    joint: int
    frame: int
    keyed: tuple[float, float, float]
    met: tuple[float, float, float]
    kind: str
    other_joint: int | None = None
    other_frame: int | None = None

    @property
    def distance(self) -> float:
        """By how much the key is missed (m)."""
        return float(np.linalg.norm(np.subtract(self.met, self.keyed)))

    def reason(self) -> str:
        """Why this key is missed, in words (KeyframeMiss.reason, report.json, the warnings)."""
        name = JOINT_NAMES[self.joint]
        if self.kind == "height":
            return "it lies above what the body reaches with its feet on the floor (the prompt asks for no jump)"
        if self.kind == "floor":
            return "it lies under the floor"
        other = JOINT_NAMES[self.other_joint] if self.other_joint is not None else name
        if self.kind == "speed":
            return (
                f"it lies farther from its key at frame {self.other_frame} than human speed covers; "
                "the later key of a joint is missed"
            )
        when = "" if self.other_frame == self.frame else f" at frame {self.other_frame}"
        return f"it conflicts with the key of {other}{when} (out of reach); {rule(self.joint, self.other_joint)}"


def rule(missed: int, kept: int | None) -> str:
    """The priority rule that chose `missed` over `kept`, in words."""
    if kept is None or PRIORITY[missed] == PRIORITY[kept]:
        return "of two keys of one rank, the later joint or the later frame is missed"
    return f"{RANK_NAMES[PRIORITY[kept]]}'s key is kept over {RANK_NAMES[PRIORITY[missed]]}'s"


@dataclass(frozen=True)
class KeyPlan:
    """The keys the solve meets (the given ones where nothing is implausible) and the keys it moved."""

    keyframes: Keyframes
    moves: tuple[KeyMove, ...] = field(default_factory=tuple)

    def move_at(self, joint: int, frame: int) -> KeyMove | None:
        """The move of the key of `joint` at `frame`, if it was moved."""
        return next((m for m in self.moves if m.joint == joint and m.frame == frame), None)


def asks_for_jump(text: str | None) -> bool:
    """Whether a prompt asks for the body in the air (jump, hop, leap, ...): then keys above a standing
    body's reach are kept."""
    return bool(text) and JUMP_WORDS.search(text) is not None


def plausible_keys(keyframes: Keyframes | None, skeleton: Skeleton, fps: float, jump: bool = False) -> KeyPlan:
    """The key set a grounded body at human speed meets: each implausible key (check_keyframes) moved
    to the nearest place it can meet, by the rules of this module's docstring; the others exactly as
    given. jump: the prompt asks for a jump (keys above a standing body's reach are kept)."""
    if keyframes is None or not len(keyframes):
        return KeyPlan(keyframes if keyframes is not None else Keyframes.empty())
    movable = _movable(raw_warnings(keyframes, skeleton, fps), jump)
    if not movable:
        return KeyPlan(keyframes)
    positions = keyframes.positions.copy()
    mask = keyframes.joint_mask
    why: dict[tuple[int, int], tuple[str, int | None, int | None]] = {}
    geometry = _Geometry(skeleton, fps)
    for _ in range(PASSES):
        for row in range(len(keyframes)):
            _bounds(positions, mask, row, geometry, jump, why, keyframes.frames)
            _reach_at_frame(positions, mask, row, geometry, why, keyframes.frames)
        _speed(positions, mask, keyframes.frames, geometry, why)
        _reach_across(positions, mask, keyframes.frames, geometry, why)
        adjusted = _with_positions(keyframes, positions)
        if not _movable(raw_warnings(adjusted, skeleton, fps), jump):
            break
    moves = []
    for row, joint in zip(*np.nonzero(mask), strict=True):
        if np.linalg.norm(positions[row, joint] - keyframes.positions[row, joint]) <= MOVED:
            continue
        frame = int(keyframes.frames[row])
        kind, other, other_frame = why[(frame, int(joint))]
        moves.append(
            KeyMove(
                int(joint),
                frame,
                tuple(float(v) for v in keyframes.positions[row, joint]),
                tuple(float(v) for v in positions[row, joint]),
                kind,
                other,
                other_frame,
            )
        )
    return KeyPlan(_with_positions(keyframes, positions), tuple(sorted(moves, key=lambda m: (m.frame, m.joint))))


def annotate(warnings: list[KeyWarning], plan: KeyPlan, jump: bool) -> list[KeyWarning]:
    """The warnings, each saying which of its keys the policy misses and by how much (or that the key is
    met as keyed)."""
    index = {name: j for j, name in enumerate(JOINT_NAMES)}
    out = []
    for warning in warnings:
        candidates = [(warning.joint, warning.frame), (warning.other_joint, warning.other_frame)]
        move = next(
            (
                plan.move_at(index[name], frame)
                for name, frame in candidates
                if name is not None and frame is not None and plan.move_at(index[name], frame) is not None
            ),
            None,
        )
        if move is not None:
            note = (
                f"; {JOINT_NAMES[move.joint]} at frame {move.frame} is missed by {100 * move.distance:.1f} cm "
                f"({'the key kept: ' + _kept(warning, move) + '; ' if _kept(warning, move) else ''}"
                f"{'the later key is missed' if move.kind == 'speed' else _rule_of(warning, move)})"
            )
            out.append(
                KeyWarning(
                    **{**_fields(warning), "message": warning.message + note},
                    missed_joint=JOINT_NAMES[move.joint],
                    missed_frame=move.frame,
                    missed_by=move.distance,
                )
            )
        elif warning.kind == "height" and jump:
            out.append(
                KeyWarning(**{**_fields(warning), "message": warning.message + "; kept: the prompt asks for a jump"})
            )
        elif warning.kind == "acceleration":
            out.append(KeyWarning(**{**_fields(warning), "message": warning.message + "; the keys are met as keyed"}))
        else:
            out.append(warning)
    return out


def _fields(warning: KeyWarning) -> dict:
    return {
        name: getattr(warning, name)
        for name in ("kind", "joint", "frame", "value", "limit", "unit", "message", "other_joint", "other_frame")
    }


def _kept(warning: KeyWarning, move: KeyMove) -> str:
    """The other key of a two-key warning, the one kept ('' for one-key warnings)."""
    if warning.other_joint is None:
        return ""
    if (warning.joint, warning.frame) == (JOINT_NAMES[move.joint], move.frame):
        return f"{warning.other_joint} at frame {warning.other_frame}"
    return f"{warning.joint} at frame {warning.frame}"


def _rule_of(warning: KeyWarning, move: KeyMove) -> str:
    if warning.kind == "height":
        return "no jump is asked for: the body stays on the floor"
    if warning.kind == "floor":
        return "the feet stay on the floor"
    names = {warning.joint, warning.other_joint} - {JOINT_NAMES[move.joint]}
    kept = JOINT_NAMES.index(names.pop()) if names else move.joint
    return rule(move.joint, kept)


def _movable(warnings: list[KeyWarning], jump: bool) -> list[KeyWarning]:
    return [w for w in warnings if w.kind in ("reach", "floor", "speed") or (w.kind == "height" and not jump)]


def _with_positions(keyframes: Keyframes, positions: np.ndarray) -> Keyframes:
    return Keyframes(keyframes.frames, positions, keyframes.joint_mask, keyframes.facing, keyframes.facing_mask)


class _Geometry:
    """The skeleton's figures the rules use."""

    def __init__(self, skeleton: Skeleton, fps: float) -> None:
        self.fps = float(fps)
        self.chains = chain_lengths(skeleton)
        self.rigid = {(a, b): width for a, b, width in rigid_pairs(skeleton)}
        self.rigid.update({(b, a): width for (a, b), width in list(self.rigid.items())})
        flat, _ = height_bounds(skeleton)
        self.ceiling = flat + TIPTOE
        rest = skeleton.rest_pose()
        self.lowest = np.full(NUM_JOINTS, FLOOR)
        for ankle in ANKLES:
            self.lowest[ankle] = FLOOR + float(rest[ankle, 1] - rest[:, 1].min())
        self.speeds = np.array([HUMAN_LIMITS[GROUP_OF[j]].speed for j in range(NUM_JOINTS)])


def _note(why: dict, frame: int, joint: int, kind: str, other: int | None = None, other_frame: int | None = None):
    why.setdefault((int(frame), int(joint)), (kind, other, other_frame))


def _bounds(positions, mask, row, geometry: _Geometry, jump: bool, why: dict, frames) -> None:
    """Height and floor: one key at a time."""
    frame = int(frames[row])
    keyed = np.flatnonzero(mask[row])
    legs_keyed = mask[row, list(LEG_JOINTS)].any()
    for joint in keyed:
        y = positions[row, joint, 1]
        if not jump and not legs_keyed and y - geometry.ceiling[joint] > HEIGHT_SLACK:
            positions[row, joint, 1] = geometry.ceiling[joint]
            _note(why, frame, joint, "height")
        if y < FLOOR - FLOOR_SLACK:
            positions[row, joint, 1] = geometry.lowest[joint]
            _note(why, frame, joint, "floor")


def _order(joints) -> list[int]:
    return sorted((int(j) for j in joints), key=lambda j: (PRIORITY[j], j))


def _reach_at_frame(positions, mask, row, geometry: _Geometry, why: dict, frames) -> None:
    """Keys at one frame out of each other's reach: each key, in priority order, moved into the reach of
    every key ranked before it that it conflicts with."""
    frame = int(frames[row])
    order = _order(np.flatnonzero(mask[row]))
    for i, joint in enumerate(order):
        kept = order[:i]
        conflicts = []
        for other in kept:
            distance = np.linalg.norm(positions[row, joint] - positions[row, other])
            width = geometry.rigid.get((joint, other))
            if distance - geometry.chains[joint, other] > REACH_SLACK or (
                width is not None and width - distance > BONE_SLACK
            ):
                conflicts.append(other)
        if not conflicts:
            continue
        point = positions[row, joint].copy()
        for _ in range(200):  # cyclic projection onto the balls (and rigid spheres) of the kept keys
            before = point.copy()
            for other in kept:
                centre = positions[row, other]
                width = geometry.rigid.get((joint, other))
                radius = width if width is not None else max(geometry.chains[joint, other] - REACH_MARGIN, 0.0)
                offset = point - centre
                distance = np.linalg.norm(offset)
                if width is not None or distance > radius:
                    direction = offset / distance if distance > 1e-12 else np.array([0.0, 0.0, 1.0])
                    point = centre + direction * radius
            if np.linalg.norm(point - before) < 1e-10:
                break
        positions[row, joint] = point
        _note(why, frame, joint, "reach", conflicts[0], frame)


def _speed(positions, mask, frames, geometry: _Geometry, why: dict) -> None:
    """One joint's consecutive keys farther apart than human speed covers: the later one moved towards the
    earlier."""
    for joint in range(NUM_JOINTS):
        rows = np.flatnonzero(mask[:, joint])
        for previous, row in zip(rows[:-1], rows[1:], strict=True):
            seconds = (frames[row] - frames[previous]) / geometry.fps
            step = positions[row, joint] - positions[previous, joint]
            distance = np.linalg.norm(step)
            if distance / seconds > geometry.speeds[joint]:
                positions[row, joint] = positions[previous, joint] + step / distance * (
                    geometry.speeds[joint] * seconds * (1 - SPEED_MARGIN)
                )
                _note(why, frames[row], joint, "speed", joint, int(frames[previous]))


def _reach_across(positions, mask, frames, geometry: _Geometry, why: dict) -> None:
    """Two joints keyed at consecutive keyed frames farther apart than their bones and human speed allow:
    the lower-ranked key (of one rank: the later) moved towards the other."""
    for row in range(1, len(frames)):
        seconds = (frames[row] - frames[row - 1]) / geometry.fps
        for a in _order(np.flatnonzero(mask[row - 1])):
            for b in _order(np.flatnonzero(mask[row])):
                if a == b:
                    continue
                travel = min(geometry.speeds[a], geometry.speeds[b]) * seconds
                limit = geometry.chains[a, b] + travel
                offset = positions[row, b] - positions[row - 1, a]
                distance = np.linalg.norm(offset)
                if distance - limit <= REACH_SLACK:
                    continue
                if (PRIORITY[a], a) < (PRIORITY[b], b) or PRIORITY[a] == PRIORITY[b]:
                    moved, kept, moved_row, kept_row = b, a, row, row - 1
                else:
                    moved, kept, moved_row, kept_row = a, b, row - 1, row
                direction = (positions[moved_row, moved] - positions[kept_row, kept]) / distance
                positions[moved_row, moved] = positions[kept_row, kept] + direction * (limit - REACH_MARGIN)
                _note(why, frames[moved_row], moved, "reach", kept, int(frames[kept_row]))
