# Long: one entry (plausible_keys) and its small rules (height, floor, reach, speed) that share the keys they move.
"""The keys stage (plan_keys), the policy for implausible keys: which key is missed, where it is moved, and
why (one entry point, plausible_keys). Its guarantee: a key set with nothing implausible is left exactly as
it is, and the same keys are moved for every sample (a function of the keys alone;
tests/test_solve_stages.py).

keytween.plausibility.check_keyframes finds the keys no human body performs: out of reach of another
key at its frame or the frames around, above a standing body's reach, under the floor, faster than a
human moves. The solve does not meet those by floating the body up, stretching it or teleporting it:
before it poses anything, each implausible key is moved to the nearest place a grounded body moving at
human speed can meet (a little inside the limit, so the solve meets the moved key exactly), and every
other key is left exactly as it is. The solve then meets the moved keys exactly and reports each moved
key as missed, by how much and because of which key (KeyframeMiss.reason).

Which of two conflicting keys is missed (the same in every sample, a function of the keys alone):

1. at one frame, the key in conflict with the most other keys there (a wrist keyed metres from the
   rest of a keyed body, not the body); of keys in as many conflicts, the key of the lower-ranked
   joint: the pelvis first, then the feet (ankles and toes), then the hands (wrists), then every other
   joint (the order in PRIORITY); between joints of one rank, the one later in keytween's joint order;
   across two frames, the lower-ranked key;
2. between two keys of one joint (too fast from one to the next) or of one rank at two frames, the
   later key: the body meets the keys in time order and misses the one it cannot get to in time.

What each kind of key is moved to:

- reach (two keys at one frame farther apart than the bones between them): into the ball of the
  bones' reach (KeysConfig.reach_share inside it) around the key kept; a rigid pair (a bone's two ends, the
  hips) onto its exact distance; across two frames, within the bones' reach plus the way human speed
  covers in the time between;
- height (a joint more than KeysConfig.tiptoe above a standing body's reach with its feet flat, at a frame that
  keys no leg joint): straight down to tiptoe above that reach; kept where the prompt asks for a jump
  (asks_for_jump) or a leg joint is keyed at that frame (the keys say where the feet are);
- floor (under the floor): straight up onto it (an ankle to its height over a flat foot);
- speed (one joint's keys farther apart than human speed covers): the later key, towards the earlier
  one, to KeysConfig.speed_margin under the distance human speed covers; where several keys of one frame
  are too fast (a pose sent metres away), all that frame's keys by one shift, so the pose stays whole.

Pairs of keys within reach do not make a pose: for each frame whose keys it moved, the policy solves one
pose from the rest pose (a function of the keys alone) that meets them all, moving to that pose any key
it cannot meet (the lowest-ranked first), and hands the poses on (KeyPlan.poses): the reach stage starts a
sample's pose again from it where the sample's own start misses. So every sample meets every key the
policy leaves as it is, and misses the same moved keys by the same amount.

A facing keyed at a frame with joint keys is decided the same way (_facing_witnesses): one pose from the
rest pose turned to that facing meets the frame's joint keys and the facing, and joins KeyPlan.poses; or
no pose does (the keyed hips and shoulders face elsewhere), and the joint keys are kept and the facing
left out (KeyPlan.facings), missed with its reason in every sample.

Acceleration warnings move nothing: keys a human could reach in time are met, the warning says
the motion is faster-changing than capture.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from keytween.motion import Keyframes
from keytween.plausibility import (
    ANKLES,
    BONE_SLACK,
    FLOOR,
    FLOOR_SLACK,
    GROUP_OF,
    HEIGHT_SLACK,
    HUMAN_LIMITS,
    KINDS,
    LEG_JOINTS,
    REACH_SLACK,
    KeyWarning,
    chain_lengths,
    check_keyframes,
    height_bounds,
    rigid_pairs,
)
from keytween.skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS, Skeleton, forward_kinematics

# Rank of each joint's keys (lower: kept): pelvis, feet, hands, the rest.
PRIORITY: tuple[int, ...] = tuple(
    0 if j == 0 else 1 if j in (7, 8, 10, 11) else 2 if j in (20, 21) else 3 for j in range(NUM_JOINTS)
)
RANK_NAMES = ("the pelvis", "a foot", "a hand", "another joint")
MOVED = 1e-9  # m: a key moved by less is unchanged (float noise of the rules' arithmetic)
# Words of a prompt that ask for the body in the air.
JUMP_WORDS = re.compile(r"\b(jump\w*|hop\w*|leap\w*|vault\w*|flip\w*|somersault\w*|skip\w*)\b", re.I)


@dataclass(frozen=True)
class KeysConfig:
    """Settings of the keys stage (the policy for implausible keys)."""

    reach_margin: float = 0.01  # m inside the bones' and human speed's reach a key moved across frames is put
    # Share of the bones' reach (stretched in line) inside which a key moved at its frame is put: the solve
    # meets it exactly there, and keys of a chain moved in turn (a collar, then its shoulder) keep room
    # between them.
    reach_share: float = 0.02
    # m over a standing body's reach with its feet flat a key may lie (on the balls of the feet): the solve
    # meets a pelvis keyed this far over straight legs with the toes 1-3 cm up, a wrist this far over an arm
    # straight up on a straight body with one toe under 5 cm (8 cm over straight legs floats both feet 4-6 cm
    # up; the wrist_3m samples of benchmarks/hard_keys.py's network output).
    tiptoe: float = 0.03
    speed_margin: float = 0.02  # fraction under the way human speed covers
    passes: int = 4  # rounds of the rules (a key moved for one rule may break another's)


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
    asked: float = math.nan  # what the keys asked for: the distance (m) of two keys, a height (m), a speed (m/s)
    limit: float = math.nan  # what a grounded body at human speed does at most (same unit)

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
        if self.kind == "speed" and self.other_joint not in (None, self.joint):
            return (
                f"it moves with the key of {other} at its frame, which lies farther from its key at frame "
                f"{self.other_frame} than human speed covers; the frame's keys are moved together"
            )
        if self.kind == "speed":
            return (
                f"it lies farther from its key at frame {self.other_frame} than human speed covers; "
                "the later key of a joint is missed"
            )
        when = "" if self.other_frame == self.frame else f" at frame {self.other_frame}"
        return f"it conflicts with the key of {other}{when} (out of reach); {rule(self.joint, self.other_joint)}"


@dataclass(frozen=True)
class FacingMove:
    """A facing key no pose meets together with the joint keys of its frame: the heading asked for and
    the one the frame's keyed joints give (radians), and those joints."""

    frame: int
    keyed: float
    met: float
    joints: tuple[int, ...]

    @property
    def distance(self) -> float:
        """By how much the facing is missed (radians, at most pi)."""
        return abs(math.remainder(self.met - self.keyed, math.tau))

    def reason(self) -> str:
        """Why the facing is missed, in words (KeyframeMiss.reason, report.json, the warnings)."""
        names = ", ".join(JOINT_NAMES[j] for j in self.joints[:4]) + (", ..." if len(self.joints) > 4 else "")
        return (
            f"the joints keyed at its frame ({names}) turn the body to {math.degrees(self.met) % 360:.1f} degrees; "
            "a frame's joint keys are kept over its facing"
        )


def rule(missed: int, kept: int | None) -> str:
    """The priority rule that chose `missed` over `kept`, in words."""
    if kept is not None and PRIORITY[missed] < PRIORITY[kept]:
        return "the key in conflict with the most keys at its frame is missed"
    if kept is None or PRIORITY[missed] == PRIORITY[kept]:
        return "of two keys of one rank, the one in conflict with more keys, else the later joint or frame, is missed"
    return f"{RANK_NAMES[PRIORITY[kept]]}'s key is kept over {RANK_NAMES[PRIORITY[missed]]}'s"


@dataclass(frozen=True)
class KeyPlan:
    """The keys the solve meets (the given ones where nothing is implausible) and the keys it moved."""

    keyframes: Keyframes
    moves: tuple[KeyMove, ...] = field(default_factory=tuple)
    # (frame, local rotations (22, 3, 3), root (3,)) of one pose per frame with a moved key that meets every key
    # of the plan at that frame (_witnesses): the reach stage starts a sample's pose again from it where it
    # misses, so every sample meets the plan's keys, whatever pose the network gave it.
    poses: tuple[tuple[int, np.ndarray, np.ndarray], ...] = field(default_factory=tuple, compare=False)
    # The facing keys no pose meets together with the joints keyed at their frames (_facing_witnesses): the
    # solve leaves them out, the same in every sample.
    facings: tuple[FacingMove, ...] = field(default_factory=tuple)

    def move_at(self, joint: int, frame: int) -> KeyMove | None:
        """The move of the key of `joint` at `frame`, if it was moved."""
        return next((m for m in self.moves if m.joint == joint and m.frame == frame), None)

    def facing_at(self, frame: int) -> FacingMove | None:
        """The facing key left out at `frame`, if it was."""
        return next((m for m in self.facings if m.frame == frame), None)


def check_keys(
    keyframes: Keyframes | None,
    skeleton: Skeleton,
    fps: float,
    length: int | None = None,
    text: str | list[str] | None = None,
    policy: bool | None = None,
) -> list[KeyWarning]:
    """keytween.plausibility.check_keyframes' warnings (the same in the CLI, report.json, the studio's API
    and its page), each saying which key generation's solve misses and by how much, one more for each key
    it moves that no warning names. text: the prompt(s); keys above a standing body's reach are kept when
    every prompt asks for a jump. policy False: the warnings alone (an edit's solve meets the keys as
    closely as the bones allow); None: as generation's solve does (SolveConfig.for_generation)."""
    if policy is None:
        from keytween.solve.config import SolveConfig

        policy = SolveConfig.for_generation().plausible_keys
    warnings = check_keyframes(keyframes, skeleton, fps, length)
    faced = keyframes is not None and bool((keyframes.facing_mask & keyframes.joint_mask.any(-1)).any())
    if not policy or not (warnings or faced):
        return warnings
    texts = [text] if isinstance(text, str) or text is None else list(text)
    jump = bool(texts) and all(asks_for_jump(t) for t in texts)
    return annotate(warnings, plausible_keys(keyframes, skeleton, fps, jump), jump)


def asks_for_jump(text: str | None) -> bool:
    """Whether a prompt asks for the body in the air (jump, hop, leap, ...): then keys above a standing
    body's reach are kept."""
    return bool(text) and JUMP_WORDS.search(text) is not None


def plan_keys(state, config: KeysConfig):
    """The state (keytween.solve.stages.SolveState) with its key plan (plausible_keys) and that plan's dense
    targets: the keys the later stages meet."""
    from keytween.solve.stages import dense_targets

    plan = plausible_keys(state.keyframes, state.skeleton, state.fps, state.jump, config)
    targets, pinned, facing, facing_keyed = dense_targets(plan.keyframes, state.joints.shape[1])
    return replace(state, plan=plan, targets=targets, pinned=pinned, facing=facing, facing_keyed=facing_keyed)


def plausible_keys(
    keyframes: Keyframes | None, skeleton: Skeleton, fps: float, jump: bool = False, config: KeysConfig = KeysConfig()
) -> KeyPlan:
    """The key set a grounded body at human speed meets: each implausible key (check_keyframes) moved
    to the nearest place it can meet, by the rules of this module's docstring; the others exactly as
    given. jump: the prompt asks for a jump (keys above a standing body's reach are kept)."""
    if keyframes is None or not len(keyframes):
        return KeyPlan(keyframes if keyframes is not None else Keyframes.empty())
    movable = _movable(check_keyframes(keyframes, skeleton, fps), jump)
    faced = keyframes.facing_mask & keyframes.joint_mask.any(-1)
    if not movable and not faced.any():
        return KeyPlan(keyframes)
    positions = keyframes.positions.copy()
    mask = keyframes.joint_mask
    why: dict[tuple[int, int], tuple[str, int | None, int | None]] = {}
    geometry = _Geometry(skeleton, fps, config)
    for _ in range(config.passes if movable else 0):
        for row in range(len(keyframes)):
            _bounds(positions, mask, row, geometry, jump, why, keyframes.frames)
            _reach_at_frame(positions, mask, row, geometry, why, keyframes.frames)
        _speed(positions, mask, keyframes.frames, geometry, why)
        _reach_across(positions, mask, keyframes.frames, geometry, why)
        adjusted = _with_positions(keyframes, positions)
        if not _movable(check_keyframes(adjusted, skeleton, fps), jump):
            break
    poses = _witnesses(positions, mask, keyframes, skeleton, geometry, why)
    poses, facings = _facing_witnesses(positions, keyframes, skeleton, geometry, dict((p[0], p) for p in poses))
    moves = []
    for row, joint in zip(*np.nonzero(mask), strict=True):
        if np.linalg.norm(positions[row, joint] - keyframes.positions[row, joint]) <= MOVED:
            continue
        frame = int(keyframes.frames[row])
        kind, other, other_frame, asked, limit = why[(frame, int(joint))]
        moves.append(
            KeyMove(
                int(joint),
                frame,
                tuple(float(v) for v in keyframes.positions[row, joint]),
                tuple(float(v) for v in positions[row, joint]),
                kind,
                other,
                other_frame,
                asked,
                limit,
            )
        )
    planned = _with_positions(keyframes, positions)
    if facings:
        left_out = np.isin(keyframes.frames, [m.frame for m in facings])
        kept = planned.facing_mask & ~left_out
        planned = Keyframes(planned.frames, planned.positions, planned.joint_mask, planned.facing, kept)
    return KeyPlan(planned, tuple(sorted(moves, key=lambda m: (m.frame, m.joint))), poses, facings)


def _witnesses(positions, mask, keyframes: Keyframes, skeleton: Skeleton, geometry: _Geometry, why: dict) -> tuple:
    """One pose per frame whose keys the rules moved that meets every key of that frame (positions, changed
    in place), solved from the rest pose alone, so it is a function of the keys: the rules keep pairs of keys
    within their bones' reach, and a chain of three or more keyed joints (or a pose torn apart by keys moved
    one by one) may still be out of reach of any pose. Where no pose meets them all, the lowest-ranked key
    the pose misses (PRIORITY; of one rank the later joint) is left out and the pose solved again, until it
    meets the rest; each key left out is moved to where that pose puts it. Without this, each sample's solve
    left out the key its own pose missed most: a different key in different samples."""
    from keytween.solve.reach import ReachConfig, reach_pose  # lazy: reach imports the stages, as this does

    rows = [row for row in range(len(keyframes)) if (positions[row] != keyframes.positions[row])[mask[row]].any()]
    if not rows:
        return ()
    config = ReachConfig(max_dropped=0)
    offsets = skeleton.tensor()
    n = len(rows)
    targets = torch.as_tensor(positions[rows], dtype=torch.float64)
    weight = torch.as_tensor(mask[rows], dtype=torch.float64)
    start = torch.eye(3, dtype=torch.float64).repeat(n, NUM_JOINTS, 1, 1)
    root = _rest_roots(positions[rows], mask[rows], geometry)
    left_out = np.zeros((n, NUM_JOINTS), bool)
    for _ in range(NUM_JOINTS):
        rotations, pelvis = reach_pose(start, root, offsets, targets, weight, config.iterations, config=config)
        joints = forward_kinematics(rotations, pelvis, offsets).numpy()
        distance = np.linalg.norm(joints - positions[rows], axis=-1)
        missing = (distance > config.tolerance) & (weight.numpy() > 0)
        if not missing.any():
            break
        for i in np.flatnonzero(missing.any(-1)):
            worst = max(np.flatnonzero(missing[i]), key=lambda j: (PRIORITY[j], j))
            weight[i, worst] = 0.0
            left_out[i, worst] = True
    for i, row in enumerate(rows):
        frame = int(keyframes.frames[row])
        for joint in np.flatnonzero(left_out[i] | (distance[i] > config.tolerance) & mask[row]):
            kept = [j for j in _order(np.flatnonzero(mask[row])) if j != joint and not left_out[i, j]]
            other = kept[0] if kept else joint
            apart = float(np.linalg.norm(positions[row, joint] - positions[row, other]))
            _note(why, frame, joint, "reach", (apart, geometry.chains[joint, other]), other, frame)
            positions[row, joint] = joints[i, joint]
    return tuple((int(keyframes.frames[row]), rotations[i].numpy(), pelvis[i].numpy()) for i, row in enumerate(rows))


def _rest_roots(positions: np.ndarray, mask: np.ndarray, geometry: _Geometry) -> torch.Tensor:
    """Where a rest pose solved to meet each frame's keys (positions (n, 22, 3) where mask (n, 22)) starts:
    its pelvis at the pelvis key, else standing over the middle of the keys (n, 3)."""
    root = torch.zeros(len(positions), 3, dtype=torch.float64)
    for i, (keyed, at) in enumerate(zip(mask, positions, strict=True)):
        middle = at[keyed].mean(0)
        root[i] = torch.as_tensor(at[0] if keyed[0] else [middle[0], geometry.stand, middle[2]])
    return root


def _facing_witnesses(positions, keyframes: Keyframes, skeleton: Skeleton, geometry: _Geometry, poses: dict):
    """For each frame keyed with a facing and joints: one pose, solved from the rest pose turned to that
    facing (a function of the keys alone), that meets the frame's joint keys (positions, as the rules left
    them) and its facing. Where one does, it joins the poses (KeyPlan.poses) in place of the frame's own, so
    a sample whose start meets the facing from none restarts from it; where the frame's joint keys leave no
    pose that faces the way asked, the facing is left out (FacingMove) and every sample misses it. A frame
    whose joint keys this pose misses (and no witness of the rules meets) is left to each sample's solve.
    Returns the poses (by frame order) and the facings left out."""
    from keytween.geometry import body_headings, heading_change  # lazy: as _witnesses' import
    from keytween.solve.reach import ReachConfig, reach_pose

    rows = np.flatnonzero(keyframes.facing_mask & keyframes.joint_mask.any(-1))
    if not len(rows):
        return tuple(poses.values()), ()
    config = ReachConfig(max_dropped=0)
    offsets = skeleton.tensor()
    mask = keyframes.joint_mask[rows]
    targets = torch.as_tensor(positions[rows], dtype=torch.float64)
    heading = torch.as_tensor(keyframes.facing[rows], dtype=torch.float64)
    start = torch.eye(3, dtype=torch.float64).repeat(len(rows), NUM_JOINTS, 1, 1)
    cos, sin = torch.cos(heading), torch.sin(heading)  # a turn about +y by the heading: +z to the facing
    start[:, 0, 0, 0], start[:, 0, 0, 2], start[:, 0, 2, 0], start[:, 0, 2, 2] = cos, sin, -sin, cos
    root = _rest_roots(positions[rows], mask, geometry)
    forward = torch.stack([sin, torch.zeros_like(sin), cos], dim=-1)
    weight = torch.as_tensor(mask, dtype=torch.float64)
    rotations, pelvis = reach_pose(
        start,
        root,
        offsets,
        targets,
        weight,
        config.iterations,
        forward,
        torch.ones(len(rows), dtype=torch.float64),
        config=config,
    )
    joints = forward_kinematics(rotations, pelvis, offsets)
    body = ((joints - targets).norm(dim=-1) <= config.tolerance) | ~torch.as_tensor(mask)
    turned = body_headings(joints)
    faces = heading_change(heading, turned).abs() <= 1e-4  # CheckConfig.facing_tolerance
    facings = []
    for i, row in enumerate(rows):
        frame = int(keyframes.frames[row])
        if bool(body[i].all()) and bool(faces[i]):
            poses[frame] = (frame, rotations[i].numpy(), pelvis[i].numpy())
            continue
        if not bool(body[i].all()):
            if frame not in poses:
                continue  # no pose of the keys alone: each sample's solve decides, as without a policy
            _, pose, at = poses[frame]
            witness = forward_kinematics(torch.as_tensor(pose)[None], torch.as_tensor(at)[None], offsets)
            met = float(body_headings(witness)[0])
        else:
            poses[frame] = (frame, rotations[i].numpy(), pelvis[i].numpy())
            met = float(turned[i])
        facings.append(FacingMove(frame, float(keyframes.facing[row]), met, tuple(np.flatnonzero(mask[i]).tolist())))
    return tuple(poses[f] for f in sorted(poses)), tuple(facings)


def annotate(warnings: list[KeyWarning], plan: KeyPlan, jump: bool) -> list[KeyWarning]:
    """The warnings, each saying which of its keys the policy misses and by how much (or that the keys are
    met as keyed), and one more for each moved key no warning names (a second conflict of a joint the
    check names once), sorted by frame."""
    index = {name: j for j, name in enumerate(JOINT_NAMES)}
    out = []
    told = set()
    for warning in warnings:
        keys = [(index[name], frame) for name, frame in ((warning.joint, warning.frame),
                (warning.other_joint, warning.other_frame)) if name is not None and frame is not None]  # fmt: skip
        moved = [plan.move_at(joint, frame) for joint, frame in keys if plan.move_at(joint, frame) is not None]
        # The key moved because of this very conflict first; else one moved for another reason.
        move = next((m for m in moved if (m.other_joint, m.other_frame) in keys), moved[0] if moved else None)
        if move is not None:
            told.add((move.joint, move.frame))
            out.append(_missed(warning, move, _kept(warning, move)))
        elif warning.kind == "height" and jump:
            kept = warning.message + "; kept: the prompt asks for a jump"
            out.append(KeyWarning(**{**_fields(warning), "message": kept}))
        elif warning.kind == "acceleration":
            out.append(KeyWarning(**{**_fields(warning), "message": warning.message + "; the keys are met as keyed"}))
        else:
            out.append(warning)
    for move in plan.moves:
        if (move.joint, move.frame) not in told:
            out.append(_missed(_warning_of(move), move, _kept_of(move)))
    for facing in plan.facings:
        # The heading asked for in [0, 360) and the one the joints give within half a turn of it: excess is the miss.
        keyed = math.degrees(facing.keyed) % 360
        met = keyed + math.degrees(math.remainder(facing.met - facing.keyed, math.tau))
        message = (
            f"keyframe at frame {facing.frame}: the facing {keyed:.1f} degrees is missed by "
            f"{math.degrees(facing.distance):.1f} degrees because {facing.reason()}"
        )
        out.append(KeyWarning("facing", "facing", facing.frame, keyed, met, "degrees", message, None, None,
                              "facing", facing.frame, facing.distance))  # fmt: skip
    return sorted(out, key=lambda w: (w.frame, KINDS.index(w.kind), w.joint))


def _missed(warning: KeyWarning, move: KeyMove, kept: str) -> KeyWarning:
    """The warning with the policy's note: which key is missed, by how much, and by which rule."""
    rule_text = "the later key is missed" if move.kind == "speed" else _rule_of(warning, move)
    note = (
        f"; {JOINT_NAMES[move.joint]} at frame {move.frame} is missed by {100 * move.distance:.1f} cm "
        f"({'the key kept: ' + kept + '; ' if kept else ''}{rule_text})"
    )
    return KeyWarning(
        **{**_fields(warning), "message": warning.message + note},
        missed_joint=JOINT_NAMES[move.joint],
        missed_frame=move.frame,
        missed_by=move.distance,
    )


def _warning_of(move: KeyMove) -> KeyWarning:
    """A warning for a key the policy moved that the check named no warning for."""
    name = JOINT_NAMES[move.joint]
    unit = "m/s" if move.kind == "speed" else "m"
    if move.other_joint is None:  # a key moved with a neighbour of its bone (floor, height)
        message = (
            f"keyframe at frame {move.frame}: {name} is keyed at y = {move.keyed[1]:.3f} m, which its bones do not "
            "hold once the other implausible keys are moved"
        )
        return KeyWarning(move.kind, name, move.frame, move.asked, move.limit, unit, message)
    other = JOINT_NAMES[move.other_joint]
    message = (
        f"keyframe at frame {move.frame}: {name} is keyed {move.asked:.2f} m from {other}'s key at frame "
        f"{move.other_frame} where its bones (and human speed between the frames) allow {move.limit:.2f} m, once "
        "the other implausible keys are moved: the keys conflict"
    )
    return KeyWarning(move.kind, name, move.frame, move.asked, move.limit, unit, message, other, move.other_frame)


def _kept_of(move: KeyMove) -> str:
    if move.other_joint is None:
        return ""
    return f"{JOINT_NAMES[move.other_joint]} at frame {move.other_frame}"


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

    def __init__(self, skeleton: Skeleton, fps: float, config: KeysConfig) -> None:
        self.fps = float(fps)
        self.config = config
        self.chains = chain_lengths(skeleton)
        self.rigid = {(a, b): width for a, b, width in rigid_pairs(skeleton)}
        self.rigid.update({(b, a): width for (a, b), width in list(self.rigid.items())})
        flat, _ = height_bounds(skeleton)
        self.ceiling = flat + config.tiptoe
        rest = skeleton.rest_pose()
        self.lowest = np.full(NUM_JOINTS, FLOOR)
        for ankle in ANKLES:
            self.lowest[ankle] = FLOOR + float(rest[ankle, 1] - rest[:, 1].min())
        self.speeds = np.array([HUMAN_LIMITS[GROUP_OF[j]].speed for j in range(NUM_JOINTS)])
        self.bones = np.linalg.norm(np.asarray(skeleton.offsets, np.float64), axis=-1)  # joint to its parent
        self.nearest = _nearest_reach(self.bones)
        self.stand = float(rest[0, 1] - rest[:, 1].min())  # the rest pose's pelvis height over its lowest joint


def _nearest_reach(bones: np.ndarray) -> np.ndarray:
    """(22, 22) the nearest two joints of a skeleton with these bone lengths (joint to its parent) come: the
    chain between them folded, its longest bone less the others (0 where they reach back past it)."""

    def path(joint: int) -> list[int]:
        out = [joint]
        while PARENTS[out[-1]] >= 0:
            out.append(PARENTS[out[-1]])
        return out

    nearest = np.zeros((NUM_JOINTS, NUM_JOINTS))
    for a in range(NUM_JOINTS):
        for b in range(NUM_JOINTS):
            up_a, up_b = path(a), path(b)
            common = next(j for j in up_a if j in up_b)
            lengths = [bones[j] for j in up_a[: up_a.index(common)] + up_b[: up_b.index(common)]]
            if lengths:
                nearest[a, b] = max(0.0, 2 * max(lengths) - sum(lengths))
    return nearest


def _keep_bone(positions, mask, row, joint: int, geometry: _Geometry) -> bool:
    """A key moved to a new height whose bone neighbours (its parent, its children) are keyed too: put it back
    at its bones' lengths from them at the new height (a toe lifted onto the floor turns about its keyed
    ankle, and the ankle stays where it is keyed), its direction across kept where one neighbour holds it,
    else as near to them as the bones allow. Moving it alone would leave a bone no skeleton has, and the
    solve would miss the neighbour instead. Returns whether a neighbour is keyed."""
    parent = PARENTS[joint]
    anchors = [(positions[row, parent], geometry.bones[joint])] if parent >= 0 and mask[row, parent] else []
    anchors += [
        (positions[row, c], geometry.bones[c]) for c in range(NUM_JOINTS) if PARENTS[c] == joint and mask[row, c]
    ]
    if not anchors:
        return False
    point = positions[row, joint]
    if len(anchors) > 1:
        met = _on_both_bones(point, anchors[0], anchors[1])
        if met is not None:
            positions[row, joint] = met
            return True
    anchor, length = anchors[0]
    rise = point[1] - anchor[1]
    across = np.array([point[0] - anchor[0], 0.0, point[2] - anchor[2]])
    if abs(rise) <= length:
        norm = np.linalg.norm(across)
        direction = across / norm if norm > 1e-9 else np.array([0.0, 0.0, 1.0])
        positions[row, joint] = anchor + direction * math.sqrt(length**2 - rise**2) + np.array([0.0, rise, 0.0])
    else:
        offset = point - anchor
        positions[row, joint] = anchor + offset / max(np.linalg.norm(offset), 1e-9) * length
    return True


def _in_reach_at_height(positions, mask, row, joint: int, geometry: _Geometry) -> None:
    """A key lifted to a new height with no keyed bone neighbour, moved across (its height kept) into the
    reach of every other key at its frame, reach_share inside it, where it left it: a toe lifted onto the
    floor straight up from under a keyed knee may end nearer it than shin and foot fold (or farther than they
    reach), and the solve would miss the knee instead. Where no place at that height is in reach of them all,
    it stays."""
    others = [o for o in np.flatnonzero(mask[row]) if o != joint]
    point = positions[row, joint]
    height = point[1]
    share = geometry.config.reach_share
    rings = []  # (centre (2,), nearest, farthest): where the key may lie at this height around each other key
    for other in others:
        farthest = geometry.chains[joint, other] * (1 - share)
        nearest = geometry.nearest[joint, other] + share * geometry.chains[joint, other]
        rise = height - positions[row, other, 1]
        if abs(rise) > farthest:
            return
        inner = math.sqrt(max(nearest**2 - rise**2, 0.0))
        rings.append((positions[row, other, [0, 2]], inner, math.sqrt(farthest**2 - rise**2)))
    current = point[[0, 2]].copy()
    for _ in range(200):
        before = current.copy()
        for centre, inner, outer in rings:
            offset = current - centre
            distance = float(np.linalg.norm(offset))
            direction = offset / distance if distance > 1e-12 else np.array([0.0, 1.0])
            current = centre + direction * min(max(distance, inner), outer)
        if np.linalg.norm(current - before) < 1e-12:
            break
    if all(inner - 1e-9 <= np.linalg.norm(current - centre) <= outer + 1e-9 for centre, inner, outer in rings):
        positions[row, joint] = [current[0], height, current[1]]


def _on_both_bones(point: np.ndarray, first: tuple, second: tuple) -> np.ndarray | None:
    """The place at point's height (point (3,)) that lies a bone's length from both anchors ((position (3,),
    length) each), nearest point horizontally; None where no place at that height does."""
    height = point[1]
    centres, radii = [], []
    for anchor, length in (first, second):
        rise = height - anchor[1]
        if abs(rise) > length:
            return None
        centres.append(anchor[[0, 2]])
        radii.append(math.sqrt(length**2 - rise**2))
    between = centres[1] - centres[0]
    apart = float(np.linalg.norm(between))
    if apart < 1e-9 or apart > radii[0] + radii[1] or apart < abs(radii[0] - radii[1]):
        return None
    along = (radii[0] ** 2 - radii[1] ** 2 + apart**2) / (2 * apart)
    side = math.sqrt(max(radii[0] ** 2 - along**2, 0.0))
    base = centres[0] + along * between / apart
    normal = np.array([-between[1], between[0]]) / apart
    options = [base + side * normal, base - side * normal]
    best = min(options, key=lambda option: float(np.linalg.norm(option - point[[0, 2]])))
    return np.array([best[0], height, best[1]])


def _note(why: dict, frame, joint, kind: str, figures: tuple[float, float], other=None, other_frame=None) -> None:
    """Record why a key moved (the first rule that moved it): its kind, what the keys asked for and the
    limit (m, or m/s for speed), and the key it conflicts with."""
    other = None if other is None else int(other)
    other_frame = None if other_frame is None else int(other_frame)
    why.setdefault((int(frame), int(joint)), (kind, other, other_frame, float(figures[0]), float(figures[1])))


def _bounds(positions, mask, row, geometry: _Geometry, jump: bool, why: dict, frames) -> None:
    """Height and floor: one key at a time."""
    frame = int(frames[row])
    keyed = np.flatnonzero(mask[row])  # in joint order: a parent before its children
    legs_keyed = mask[row, list(LEG_JOINTS)].any()
    for joint in keyed:
        y = positions[row, joint, 1]
        if not jump and not legs_keyed and y - geometry.ceiling[joint] > HEIGHT_SLACK:
            positions[row, joint, 1] = geometry.ceiling[joint]
            _note(why, frame, joint, "height", (y, geometry.ceiling[joint]))
        if y < FLOOR - FLOOR_SLACK:
            # Lifted to the lowest it stands, turned about its keyed bone neighbours: a full pose whose toe is
            # under the floor keeps every other key; one whose ankle is too bends at the knee.
            positions[row, joint, 1] = geometry.lowest[joint]
            if not _keep_bone(positions, mask, row, joint, geometry):
                _in_reach_at_height(positions, mask, row, joint, geometry)
            _note(why, frame, joint, "floor", (y, FLOOR))


def _order(joints) -> list[int]:
    return sorted((int(j) for j in joints), key=lambda j: (PRIORITY[j], j))


def _conflicts(positions, row: int, a: int, b: int, geometry: _Geometry) -> bool:
    """Whether two keys at one frame are out of each other's reach (as check_keyframes finds them)."""
    distance = np.linalg.norm(positions[row, a] - positions[row, b])
    width = geometry.rigid.get((a, b))
    return distance - geometry.chains[a, b] > REACH_SLACK or (width is not None and width - distance > BONE_SLACK)


# 26 directions: the cube's faces, edges and corners.
_DIRECTIONS = [
    np.array(d) / np.linalg.norm(d)
    for d in ((x, y, z) for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1))
    if any(d)
]


def _violation(point: np.ndarray, centres: np.ndarray, radii: np.ndarray, exact: np.ndarray) -> np.ndarray:
    """How far (m) a point lies outside each ball (or, where exact, off each sphere) around the centres."""
    distance = np.linalg.norm(point - centres, axis=-1)
    return np.where(exact, distance - radii, np.maximum(distance - radii, 0.0))


def _into_reach(point: np.ndarray, centres: np.ndarray, radii: np.ndarray, exact: np.ndarray) -> np.ndarray:
    """A point in every ball (radii around centres; on the sphere where exact: a rigid pair) near `point`:
    cyclic projection from it, then Gauss-Newton on the violations from there and from the nearest point of
    each sphere, the feasible result nearest the given point (else the least violating one)."""
    if not len(centres):
        return point

    def project(start: np.ndarray) -> np.ndarray:
        current = start.copy()
        for _ in range(200):
            before = current.copy()
            for centre, radius, rigid in zip(centres, radii, exact, strict=True):
                offset = current - centre
                distance = np.linalg.norm(offset)
                if rigid or distance > radius:
                    current = centre + (offset / distance if distance > 1e-12 else np.array([0.0, 0.0, 1.0])) * radius
            if np.linalg.norm(current - before) < 1e-12:
                break
        return current

    def worst(candidate: np.ndarray) -> float:
        return float(np.abs(_violation(candidate, centres, radii, exact)).max())

    def refine(start: np.ndarray) -> np.ndarray:
        current = start.copy()
        for _ in range(200):
            residual = _violation(current, centres, radii, exact)
            active = exact | (residual > 0)
            if not active.any() or np.abs(residual).max() < 1e-12:
                break
            offset = current - centres[active]
            jacobian = offset / np.maximum(np.linalg.norm(offset, axis=-1, keepdims=True), 1e-12)
            normal = jacobian.T @ jacobian + 1e-6 * np.eye(3)  # damped: a rank-deficient set stays put
            step = np.linalg.solve(normal, -jacobian.T @ residual[active])
            size = np.linalg.norm(step)
            current = current + step * min(1.0, 0.05 / max(size, 1e-12))  # at most 5 cm a step
        return current if worst(current) <= worst(start) else start

    # From the point itself, then from the nearest point of each rigid sphere, then from points all round
    # them (three rigid pairs leave one or two points: a far key may lead the iterations to the other).
    rigid = [(c, r) for c, r, on in zip(centres, radii, exact, strict=True) if on]
    starts = [point] + [c + (point - c) / max(np.linalg.norm(point - c), 1e-12) * r for c, r in rigid]
    starts += [c + d * r for c, r in rigid for d in _DIRECTIONS]
    found = []
    for start in starts:
        candidate = refine(project(start))
        found.append((np.abs(_violation(candidate, centres, radii, exact)).max() > 1e-7,
                      np.linalg.norm(candidate - point), candidate))  # fmt: skip
        if not found[-1][0] and (start is point or len(found) > len(rigid)):
            break  # the nearest start that works; beyond the nearest points, the first that does
    bad, _, best = min(found, key=lambda f: (f[0], f[1] if not f[0] else np.inf))
    if bad:  # none feasible: the least violating
        best = min(found, key=lambda f: np.abs(_violation(f[2], centres, radii, exact)).max())[2]
    return best


def _reach_at_frame(positions, mask, row, geometry: _Geometry, why: dict, frames) -> None:
    """Keys at one frame out of each other's reach: the key in conflict with the most others is missed (of
    as many, the lower-ranked, then the later joint), until no conflict is left; each missed key is moved
    into the reach of every key kept (and of those moved before it)."""
    frame = int(frames[row])
    keyed = _order(np.flatnonzero(mask[row]))
    live = {a: {b for b in keyed if b != a and _conflicts(positions, row, a, b, geometry)} for a in keyed}
    clashes = {a: set(others) for a, others in live.items()}
    missed = []
    while any(live.values()):
        worst = max(keyed, key=lambda j: (len(live[j]), PRIORITY[j], j))
        missed.append((worst, _order(live[worst])))
        for other in live[worst]:
            live[other].discard(worst)
        live[worst] = set()
    kept = [j for j in keyed if j not in {m for m, _ in missed}]
    for joint, conflicts in missed:
        keyed_at = positions[row, joint].copy()
        centres = positions[row, kept]
        widths = [geometry.rigid.get((joint, other)) for other in kept]
        exact = np.array([w is not None for w in widths])
        # Inside the reach of the keys it conflicts with by reach_share (so the solve meets it exactly), of the
        # others within it; where the rigid pairs leave no room for that, within the reach of all.
        point = None
        for share in (geometry.config.reach_share, 0.0):
            radii = np.array([w if w is not None else geometry.chains[joint, o] * (1 - share * (o in clashes[joint]))
                              for w, o in zip(widths, kept, strict=True)])  # fmt: skip
            point = _into_reach(keyed_at, centres, radii, exact)
            if np.abs(_violation(point, centres, radii, exact)).max() <= 1e-7:
                break
        positions[row, joint] = point
        kept.append(joint)
        first = conflicts[0]
        apart = np.linalg.norm(positions[row, first] - keyed_at)
        _note(why, frame, joint, "reach", (apart, geometry.chains[joint, first]), first, frame)


def _speed(positions, mask, frames, geometry: _Geometry, why: dict) -> None:
    """A joint's keys farther from its key before than human speed covers: the later one moved towards the
    earlier. Where several keys of one frame are (a pose sent metres away in a frame), the frame's keys move
    together, by the one shift nearest nothing that brings each within human speed of its key before (a pose
    moved key by key, each by its own joint's speed, is torn apart and no body meets it); where no one shift
    does, each key alone."""
    margin = 1 - geometry.config.speed_margin
    for row in range(1, len(frames)):
        keyed = np.flatnonzero(mask[row])
        before = {}
        for joint in keyed:
            earlier = np.flatnonzero(mask[:row, joint])
            if len(earlier):
                before[int(joint)] = int(earlier[-1])
        seconds = {j: (frames[row] - frames[previous]) / geometry.fps for j, previous in before.items()}
        speeds = {j: np.linalg.norm(positions[row, j] - positions[previous, j]) / seconds[j]
                  for j, previous in before.items()}  # fmt: skip
        fast = [j for j in before if speeds[j] > geometry.speeds[j]]
        if not fast:
            continue
        if len(fast) > 1:
            joints = list(before)
            centres = np.array([positions[before[j], j] - positions[row, j] for j in joints])
            radii = np.array([geometry.speeds[j] * seconds[j] * margin for j in joints])
            exact = np.zeros(len(joints), bool)
            shift = _into_reach(np.zeros(3), centres, radii, exact)
            if np.abs(_violation(shift, centres, radii, exact)).max() <= 1e-9:
                positions[row, keyed] += shift
                for joint in keyed:
                    j = int(joint)
                    other = j if j in fast else fast[0]
                    _note(why, frames[row], j, "speed", (speeds[other], geometry.speeds[other]), other,
                          frames[before[other]])  # fmt: skip
                continue
        for joint in fast:
            previous = before[joint]
            step = positions[row, joint] - positions[previous, joint]
            distance = np.linalg.norm(step)
            positions[row, joint] = positions[previous, joint] + step / distance * (
                geometry.speeds[joint] * seconds[joint] * margin
            )
            _note(why, frames[row], joint, "speed", (speeds[joint], geometry.speeds[joint]), joint, frames[previous])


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
                positions[moved_row, moved] = positions[kept_row, kept] + direction * (
                    limit - geometry.config.reach_margin
                )
                _note(why, frames[moved_row], moved, "reach", (distance, limit), kept, frames[kept_row])
