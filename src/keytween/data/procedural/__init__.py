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
from keytween.data.procedural.floorwork import crawl, lie_down, sit_floor
from keytween.data.procedural.gestures import bow, idle, pick_up, raise_arms, stretch, wave
from keytween.data.procedural.jumps import hop, jump_forward, jump_in_place
from keytween.data.procedural.legwork import (
    balance,
    crouch_walk,
    jog_in_place,
    jump_side,
    jump_turn,
    jumping_jacks,
    lunge,
    march_in_place,
    skip,
    stairs_in_place,
    stumble,
)
from keytween.data.procedural.locomotion import jog, run, side_step, turn, walk, walk_backward
from keytween.data.procedural.lowering import kneel, sit, squat
from keytween.data.procedural.paths import (
    spin,
    start_walking,
    stop_and_go,
    walk_backward_curve,
    walk_circle,
    walk_curve,
    walk_diagonal,
    walk_sideways,
    walk_stop,
    zigzag,
)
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
    # Whole body, legs and locomotion (paths, legwork, floorwork; captions in captions_body).
    "walk_circle": walk_circle, "walk_curve": walk_curve, "zigzag": zigzag, "walk_diagonal": walk_diagonal,
    "stop_and_go": stop_and_go, "walk_stop": walk_stop, "start_walking": start_walking,
    "walk_sideways": walk_sideways, "walk_backward_curve": walk_backward_curve, "spin": spin,
    "jog_in_place": jog_in_place, "march_in_place": march_in_place, "skip": skip, "jumping_jacks": jumping_jacks,
    "jump_side": jump_side, "jump_turn": jump_turn, "lunge": lunge, "balance": balance, "stumble": stumble,
    "stairs_in_place": stairs_in_place, "crouch_walk": crouch_walk, "sit_floor": sit_floor, "lie_down": lie_down,
    "crawl": crawl,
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
