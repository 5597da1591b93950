"""Is a key set one a human body can perform? Checked before sampling, the same way by the CLI (generate,
edit), report.json, the studio's API and its page: keytween.plausibility.check_keyframes.

Five kinds of warning, each naming the joint, the frame, what is implausible and by how much:

- reach: two joints keyed at one frame farther apart than the bones between them allow (a wrist beyond
  the arm and spine from a keyed pelvis), or, for joints one rigid piece apart (a bone, the hips), nearer
  or farther than its length; and, across two keyed frames, a joint farther from another one's key than
  the bones between them plus the distance the nearer of them can travel in that time at human speed.
  Both keys are named: a reach warning is a conflict between keys.
- height: a joint keyed higher than this skeleton reaches with a foot on the floor (standing on one
  toe, every joint from it stretched in line) when no joint of the legs is keyed at that frame: the
  body must be in the air; and a joint keyed higher than it reaches with a foot flat (the pelvis on
  straight legs, a wrist with the arm straight up): it stands on tiptoe or in the air.
- floor: a joint keyed under the floor (y = 0) by more than a centimetre.
- speed: a joint keyed at two frames farther apart than human speed covers in the time between them.
- acceleration: three keys of one joint whose average velocities differ by more than human
  acceleration can change in the frames between (the smallest peak of a second difference, times
  fps^2, any path through the three keys must have).

The human limits (HUMAN_LIMITS) are the largest peak speed and acceleration of the pelvis, the head,
the hands and the feet over 225 Bandai-Namco capture clips at 20 fps (both datasets,
at most 12 of each content) (benchmarks/key_limits.py,
docs/assets/key-limits.json), with a margin of a quarter for faster motion than that corpus holds; a joint
of the arms takes the hands' limit, of the legs the feet's, of the spine the head's.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from keytween.errors import InputError
from keytween.limits import MAX_COORDINATE
from keytween.motion import Keyframes
from keytween.skeleton import BRANCHING_JOINTS, CHILDREN, JOINT_NAMES, NUM_JOINTS, PARENTS, Skeleton

# "facing": a facing key no pose meets with the joint keys of its frame (found by generation's key policy,
# keytween.solve.plausible, not by check_keyframes).
KINDS = ("reach", "height", "floor", "speed", "acceleration", "facing")
# The joints whose limits are measured (benchmarks/key_limits.py) and the joints each limit covers.
LIMB_GROUPS: dict[str, tuple[int, ...]] = {
    "pelvis": (0,),
    "head": (3, 6, 9, 12, 15),
    "hands": (13, 14, 16, 17, 18, 19, 20, 21),
    "feet": (1, 2, 4, 5, 7, 8, 10, 11),
}
GROUP_OF: tuple[str, ...] = tuple(
    next(g for g, members in LIMB_GROUPS.items() if j in members) for j in range(NUM_JOINTS)
)
LEG_JOINTS: tuple[int, ...] = (4, 5, 7, 8, 10, 11)  # knees, ankles, toes: a key of one says where a foot is
TOES = (10, 11)
ANKLES = (7, 8)


@dataclass(frozen=True)
class HumanLimit:
    """The fastest a group of joints moves (m/s) and the most it accelerates (m/s^2)."""

    speed: float
    acceleration: float


# Real capture's largest peaks (benchmarks/key_limits.py over 225 Bandai-Namco clips, 20 fps;
# docs/assets/key-limits.json: pelvis 4.7 m/s and 30.6 m/s^2, head 4.9 and 33.6, hands 10.0 and 115.1,
# feet 9.6 and 156.7) times 1.25, rounded up to a whole m/s and to 10 m/s^2.
HUMAN_LIMITS: dict[str, HumanLimit] = {
    "pelvis": HumanLimit(speed=6.0, acceleration=40.0),
    "head": HumanLimit(speed=7.0, acceleration=50.0),
    "hands": HumanLimit(speed=13.0, acceleration=150.0),
    "feet": HumanLimit(speed=12.0, acceleration=200.0),
}
FLOOR = 0.0
FLOOR_SLACK = 0.01  # m a keyed joint may lie under the floor (a toe resting on it sits at 0)
REACH_SLACK = 0.01  # m beyond the bones' reach (or off a rigid distance) that goes unwarned
BONE_SLACK = 0.03  # m a rigid distance may differ (keytween.keyframe_file.BONE_WARNING_METRES)
HEIGHT_SLACK = 0.005  # m above a height bound (the plant's soft knee leaves a toe under 1 cm up)


@dataclass(frozen=True)
class KeyWarning:
    """One implausible key: its joint and frame, the other key it conflicts with (reach, speed and
    acceleration), the kind of problem, the value the keys ask for, the limit and the unit."""

    kind: str
    joint: str
    frame: int
    value: float
    limit: float
    unit: str
    message: str
    other_joint: str | None = None
    other_frame: int | None = None
    # The key the policy for implausible keys misses (keytween.solve.plausible), and by how much (m).
    missed_joint: str | None = None
    missed_frame: int | None = None
    missed_by: float | None = None

    @property
    def excess(self) -> float:
        """By how much the keys pass the limit (in `unit`)."""
        return abs(self.value - self.limit)

    def describe(self) -> str:
        """One line for the CLI, report.json and the studio."""
        return self.message

    def to_dict(self) -> dict:
        """The warning as JSON (report.json, the studio's API)."""
        return {**asdict(self), "excess": round(self.excess, 6)}


def chain_lengths(skeleton: Skeleton) -> np.ndarray:
    """(22, 22) the farthest any pose of the skeleton holds two joints apart: the bones on the tree path
    between them stretched in line, a rigid piece (a branching joint's children) at its own width."""
    offsets = skeleton.offsets
    bones = np.linalg.norm(offsets, axis=-1)
    ancestors = []
    for j in range(NUM_JOINTS):
        path = [j]
        while PARENTS[path[-1]] >= 0:
            path.append(PARENTS[path[-1]])
        ancestors.append(path)
    lengths = np.zeros((NUM_JOINTS, NUM_JOINTS))
    for a in range(NUM_JOINTS):
        for b in range(a + 1, NUM_JOINTS):
            common = next(j for j in ancestors[a] if j in ancestors[b])
            up_a = ancestors[a][: ancestors[a].index(common)]
            up_b = ancestors[b][: ancestors[b].index(common)]
            total = float(bones[up_a].sum() + bones[up_b].sum())
            if up_a and up_b and common in BRANCHING_JOINTS:
                # Through a rigid piece: its two children lie a fixed width apart, not both bones in line.
                child_a, child_b = up_a[-1], up_b[-1]
                total += float(np.linalg.norm(offsets[child_a] - offsets[child_b]) - bones[child_a] - bones[child_b])
            lengths[a, b] = lengths[b, a] = total
    return lengths


def rigid_pairs(skeleton: Skeleton) -> list[tuple[int, int, float]]:
    """(a, b, distance) of the joint pairs every pose holds at one distance: a bone's two ends, and two
    children of a branching joint."""
    offsets = skeleton.offsets
    pairs = [(PARENTS[j], j, float(np.linalg.norm(offsets[j]))) for j in range(1, NUM_JOINTS)]
    for joint in BRANCHING_JOINTS:
        children = CHILDREN[joint]
        for i, a in enumerate(children):
            for b in children[i + 1 :]:
                pairs.append((a, b, float(np.linalg.norm(offsets[a] - offsets[b]))))
    return pairs


def height_bounds(skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    """(22,) each joint's greatest height (m) with a foot flat on the floor, and (22,) with a toe on the
    floor (on tiptoe, every joint from the toe stretched in line)."""
    rest = skeleton.rest_pose()
    rest = rest - [0.0, rest[:, 1].min(), 0.0]
    chains = chain_lengths(skeleton)
    on_toe = chains[list(TOES)].max(axis=0)
    flat = (rest[list(ANKLES), 1][:, None] + chains[list(ANKLES)]).max(axis=0)
    flat[0] = skeleton.pelvis_height()  # on straight legs, as the plant stands it
    return np.minimum(flat, on_toe), on_toe


def _name(joint: int) -> str:
    return JOINT_NAMES[joint]


def check_keyframes(
    keyframes: Keyframes | None, skeleton: Skeleton, fps: float, length: int | None = None
) -> list[KeyWarning]:
    """The implausible keys of a key set for `skeleton` at `fps`: reach, height, floor, speed and
    acceleration (see the module's docstring), sorted by frame. keytween.solve.plausible.check_keys adds
    which key the solve misses to each."""
    if keyframes is None or not len(keyframes):
        return []
    if not (isinstance(fps, int | float) and math.isfinite(fps) and fps > 0):
        raise InputError(f"fps must be a positive number, got {fps!r}")
    if length is not None:
        keyframes.check_length(length)
    keyed = keyframes.positions[keyframes.joint_mask]
    if keyed.size and np.abs(keyed).max() > MAX_COORDINATE:
        raise InputError(f"a keyframe position lies beyond {MAX_COORDINATE:,.0f} m from the origin (keytween.limits)")
    warnings = (
        _reach_at_frames(keyframes, skeleton)
        + _height(keyframes, skeleton)
        + _floor(keyframes)
        + _motion(keyframes, skeleton, float(fps))
    )
    return sorted(warnings, key=lambda w: (w.frame, KINDS.index(w.kind), w.joint))


def _reach_at_frames(keyframes: Keyframes, skeleton: Skeleton) -> list[KeyWarning]:
    """Pairs of joints keyed at one frame that no pose of the skeleton holds: the worst pair per joint."""
    chains = chain_lengths(skeleton)
    rigid = rigid_pairs(skeleton)
    found = []
    for row, frame in enumerate(keyframes.frames):
        keyed = np.flatnonzero(keyframes.joint_mask[row])
        if len(keyed) < 2:
            continue
        points = keyframes.positions[row, keyed]
        distance = np.linalg.norm(points[:, None] - points[None], axis=-1)
        problems = []  # (excess, a, b, distance, limit, too near)
        excess = distance - chains[np.ix_(keyed, keyed)]
        for i, k in zip(*np.nonzero(np.triu(excess > REACH_SLACK, 1)), strict=True):
            problems.append((excess[i, k], keyed[i], keyed[k], distance[i, k], chains[keyed[i], keyed[k]], False))
        index = {int(j): i for i, j in enumerate(keyed)}
        for a, b, width in rigid:
            if a in index and b in index:
                gap = width - distance[index[a], index[b]]
                if gap > BONE_SLACK:
                    problems.append((gap, a, b, distance[index[a], index[b]], width, True))
        named: set[int] = set()
        for _, a, b, apart, limit, near in sorted(problems, key=lambda p: -p[0]):
            if a in named or b in named:
                continue
            named |= {a, b}
            a, b = (b, a) if b == 0 else (a, b)  # the pelvis is named as the other key
            how = (
                f"{100 * (limit - apart):.1f} cm nearer than the {100 * limit:.1f} cm this skeleton holds them apart"
                if near
                else f"{100 * (apart - limit):.1f} cm farther than the {100 * limit:.1f} cm its bones between them "
                "reach stretched in line"
            )
            found.append(
                KeyWarning(
                    "reach",
                    _name(b),
                    int(frame),
                    float(apart),
                    float(limit),
                    "m",
                    f"keyframe at frame {int(frame)}: {_name(b)} is keyed {100 * apart:.1f} cm from the keyed "
                    f"{_name(a)}, {how}: the keys conflict (one of them is missed)",
                    _name(a),
                    int(frame),
                )
            )
    return found


def _height(keyframes: Keyframes, skeleton: Skeleton) -> list[KeyWarning]:
    """Joints keyed higher than the body reaches standing, at frames that key no joint of the legs."""
    flat, on_toe = height_bounds(skeleton)
    found = []
    for row, frame in enumerate(keyframes.frames):
        mask = keyframes.joint_mask[row]
        if mask[list(LEG_JOINTS)].any():
            continue
        heights = keyframes.positions[row, :, 1] - FLOOR
        worst = None
        for joint in np.flatnonzero(mask):
            over_toe, over_flat = heights[joint] - on_toe[joint], heights[joint] - flat[joint]
            if over_toe > HEIGHT_SLACK:
                score = (1, over_toe)
            elif over_flat > HEIGHT_SLACK:
                score = (0, over_flat)
            else:
                continue
            if worst is None or score > worst[0]:
                worst = (score, int(joint))
        if worst is None:
            continue
        (air, _), joint = worst
        height = float(heights[joint])
        if air:
            message = (
                f"keyframe at frame {int(frame)}: {_name(joint)} is keyed {height:.3f} m up, "
                f"{100 * (height - on_toe[joint]):.1f} cm above the {on_toe[joint]:.3f} m this skeleton reaches "
                "with a foot on the floor: the body is in the air there (a jump)"
            )
            limit = on_toe[joint]
        elif joint == 0:
            message = (
                f"keyframe at frame {int(frame)}: the pelvis is keyed {height:.3f} m up, above the {flat[0]:.3f} m at "
                "which this skeleton stands on straight legs: the feet are on tiptoe or in the air there (the key is "
                "met exactly; lower it for a stand or a walk)"
            )
            limit = flat[0]
        else:
            message = (
                f"keyframe at frame {int(frame)}: {_name(joint)} is keyed {height:.3f} m up, "
                f"{100 * (height - flat[joint]):.1f} cm above the {flat[joint]:.3f} m this skeleton reaches with its "
                "feet flat on the floor: it stands on tiptoe there, or leaves the floor"
            )
            limit = flat[joint]
        found.append(KeyWarning("height", _name(joint), int(frame), height, float(limit), "m", message))
    return found


def _floor(keyframes: Keyframes) -> list[KeyWarning]:
    """Joints keyed under the floor."""
    found = []
    for row, joint in zip(*np.nonzero(keyframes.joint_mask & (keyframes.positions[..., 1] < FLOOR - FLOOR_SLACK)),
                          strict=True):  # fmt: skip
        frame, height = int(keyframes.frames[row]), float(keyframes.positions[row, joint, 1])
        found.append(
            KeyWarning(
                "floor",
                _name(joint),
                frame,
                height,
                FLOOR,
                "m",
                f"keyframe at frame {frame}: {_name(joint)} is keyed {100 * (FLOOR - height):.1f} cm under the floor "
                f"(y = {height:.3f} m); the feet stay on or above it",
            )
        )
    return found


def _motion(keyframes: Keyframes, skeleton: Skeleton, fps: float) -> list[KeyWarning]:
    """Speed and acceleration between the keys of each joint, and reach across consecutive keyed frames."""
    found = []
    frames, mask, positions = keyframes.frames, keyframes.joint_mask, keyframes.positions
    for joint in range(NUM_JOINTS):
        rows = np.flatnonzero(mask[:, joint])
        if len(rows) < 2:
            continue
        limit = HUMAN_LIMITS[GROUP_OF[joint]]
        times = frames[rows] / fps
        steps = np.diff(positions[rows, joint], axis=0)
        velocity = steps / np.diff(times)[:, None]
        speed = np.linalg.norm(velocity, axis=-1)
        for i in np.flatnonzero(speed > limit.speed):
            a, b = int(frames[rows[i]]), int(frames[rows[i + 1]])
            found.append(
                KeyWarning(
                    "speed",
                    _name(joint),
                    b,
                    float(speed[i]),
                    limit.speed,
                    "m/s",
                    f"keyframes at frames {a} and {b}: {_name(joint)} is keyed {np.linalg.norm(steps[i]):.2f} m apart "
                    f"in {(b - a) / fps:.2f} s: {speed[i]:.1f} m/s, {speed[i] - limit.speed:.1f} m/s over the human "
                    f"limit for the {GROUP_OF[joint]} ({limit.speed:g} m/s)",
                    _name(joint),
                    a,
                )
            )
        for i in range(len(rows) - 2):
            first, last = int(frames[rows[i]]), int(frames[rows[i + 2]])
            needed = float(np.linalg.norm(velocity[i + 1] - velocity[i]) * fps / max(1, last - first - 1))
            if needed > limit.acceleration:
                middle = int(frames[rows[i + 1]])
                found.append(
                    KeyWarning(
                        "acceleration",
                        _name(joint),
                        middle,
                        needed,
                        limit.acceleration,
                        "m/s^2",
                        f"keyframes at frames {first}, {middle} and {last}: {_name(joint)} changes velocity by "
                        f"{np.linalg.norm(velocity[i + 1] - velocity[i]):.1f} m/s, which needs at least {needed:.0f} "
                        f"m/s^2, {needed - limit.acceleration:.0f} m/s^2 over the human limit for the "
                        f"{GROUP_OF[joint]} ({limit.acceleration:g} m/s^2)",
                        _name(joint),
                        first,
                    )
                )
    found += _reach_across_frames(keyframes, skeleton, fps)
    return found


def _reach_across_frames(keyframes: Keyframes, skeleton: Skeleton, fps: float) -> list[KeyWarning]:
    """Two different joints keyed at consecutive keyed frames farther apart than the bones between them
    plus the way the slower of them covers in that time: the worst pair per joint of the later frame."""
    chains = chain_lengths(skeleton)
    speeds = np.array([HUMAN_LIMITS[GROUP_OF[j]].speed for j in range(NUM_JOINTS)])
    found = []
    for row in range(1, len(keyframes)):
        before, after = np.flatnonzero(keyframes.joint_mask[row - 1]), np.flatnonzero(keyframes.joint_mask[row])
        if not len(before) or not len(after):
            continue
        a_frame, b_frame = int(keyframes.frames[row - 1]), int(keyframes.frames[row])
        seconds = (b_frame - a_frame) / fps
        distance = np.linalg.norm(
            keyframes.positions[row - 1, before][:, None] - keyframes.positions[row, after][None], axis=-1
        )
        travel = np.minimum(speeds[before][:, None], speeds[after][None]) * seconds
        limit = chains[np.ix_(before, after)] + travel
        excess = distance - limit
        excess[before[:, None] == after[None]] = -np.inf  # one joint's own keys: the speed check's
        named: set[int] = set()
        for i, k in sorted(zip(*np.nonzero(excess > REACH_SLACK), strict=True), key=lambda ik: -excess[ik]):
            a, b = int(before[i]), int(after[k])
            if b in named:
                continue
            named.add(b)
            found.append(
                KeyWarning(
                    "reach",
                    _name(b),
                    b_frame,
                    float(distance[i, k]),
                    float(limit[i, k]),
                    "m",
                    f"keyframes at frames {a_frame} and {b_frame}: {_name(b)} at frame {b_frame} is keyed "
                    f"{distance[i, k]:.2f} m from {_name(a)}'s key at frame {a_frame}, "
                    f"{100 * excess[i, k]:.1f} cm farther than its bones' reach ({chains[a, b]:.2f} m) and the "
                    f"{travel[i, k]:.2f} m human speed covers in {seconds:.2f} s: the keys conflict",
                    _name(a),
                    a_frame,
                )
            )
    return found


def describe_all(warnings: list[KeyWarning]) -> list[str]:
    """The warnings' lines."""
    return [warning.describe() for warning in warnings]
