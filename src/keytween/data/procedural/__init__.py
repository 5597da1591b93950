"""Procedural actions for the built-in corpus: animation channels, a foot-planting leg rig, and one
generator per action family.

An action is authored as *channels*, one row per frame (a Track): the pelvis path, height, heading and
tilt; world targets for both toes with each foot's yaw and pitch; and anatomical angles for the spine,
head and arms. The rig turns channels into local rotations: each leg is solved by analytic two-bone IK
so that its toe lands exactly on its target (a planted toe cannot slide), the rest are Euler angles;
keytween's forward kinematics then gives world joints, so bone lengths never change.

Every generator keeps both toes where they are during its first and last EDGE_SECONDS (poses may move),
so consecutive actions can be cross-faded there without moving a planted foot.

The package: `body` (the skeleton's joint groups and shared constants), `rotations`, `timing`, `tracks`
(the channels and records), `rig`, `pieces` (what families share), and one module per family of
actions: `locomotion`, `jumps`, `lowering`, `gestures`, `arms` (hands placed by `armik`'s inverse kinematics),
`idles`, `dance`.
"""

from __future__ import annotations

from collections.abc import Callable

from keytween.data.procedural import arms, dance, idles
from keytween.data.procedural.arms import kick, punch
from keytween.data.procedural.body import FPS
from keytween.data.procedural.gestures import bow, idle, pick_up, raise_arms, stretch, wave
from keytween.data.procedural.jumps import hop, jump_forward, jump_in_place
from keytween.data.procedural.locomotion import jog, run, side_step, turn, walk, walk_backward
from keytween.data.procedural.lowering import kneel, sit, squat
from keytween.data.procedural.rig import track_joints
from keytween.data.procedural.tracks import ActionContext, Segment, crossfade, neutral_stance, sample_style

Generator = Callable[[ActionContext], Segment]

ACTION_GENERATORS: dict[str, Generator] = {
    "walk": walk, "jog": jog, "run": run, "walk_backward": walk_backward, "side_step": side_step, "turn": turn,
    "jump_forward": jump_forward, "jump_in_place": jump_in_place, "hop": hop, "squat": squat, "sit": sit,
    "kneel": kneel, "wave": wave, "raise_arms": raise_arms, "punch": punch, "kick": kick, "bow": bow,
    "stretch": stretch, "pick_up": pick_up, "idle": idle,
    # Arms, idles and dance (modules arms, idles, dance; punch and kick above are arms' too).
    "clap": arms.clap,
    "point": arms.point,
    "throw": arms.throw,
    "catch": arms.catch,
    "reach": arms.reach,
    "push": arms.push,
    "pull": arms.pull,
    "carry": arms.carry,
    "arm_circles": arms.arm_circles,
    "walk_while": arms.walk_while,
    "shrug": idles.shrug,
    "scratch_head": idles.scratch_head,
    "hands_on_hips": idles.hands_on_hips,
    "cross_arms": idles.cross_arms,
    "check_watch": idles.check_watch,
    "salute": idles.salute,
    "head_gesture": idles.head_gesture,
    "dance": dance.dance,
}  # fmt: skip
ACTION_FAMILIES: tuple[str, ...] = tuple(ACTION_GENERATORS)

__all__ = [
    "ACTION_FAMILIES",
    "ACTION_GENERATORS",
    "FPS",
    "ActionContext",
    "Generator",
    "Segment",
    "crossfade",
    "neutral_stance",
    "sample_style",
    "track_joints",
]
