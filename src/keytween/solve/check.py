"""The check stage: the animation's own joints (forward kinematics) and the keys they miss.

Every keyframe joint the bones meet lies within key_tolerance of its target; the others are reported
(KeyframeMiss) with how far they are and, where the key policy moved the key (keytween.solve.plausible),
why. A facing keyframe farther off than facing_tolerance is reported too."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch

from keytween.geometry import body_headings, heading_change
from keytween.skeleton import JOINT_NAMES, forward_kinematics
from keytween.solve.stages import SolveState, dense_targets

# The joint name of a missed facing keyframe (its distance is an angle).
FACING = "facing"


@dataclass(frozen=True)
class CheckConfig:
    """Settings of the check stage."""

    key_tolerance: float = 1e-4  # m: a keyframe joint farther than this from its target is missed
    facing_tolerance: float = 1e-4  # radians (0.006 degrees): a facing keyframe farther round is missed


@dataclass(frozen=True)
class KeyframeMiss:
    """A keyframe joint the skeleton cannot meet: where, and by how much (metres; radians for FACING)."""

    frame: int
    joint: str
    distance: float
    reason: str = ""  # why the solve moved this key (keytween.solve.plausible); "": the bones cannot meet it

    def describe(self) -> str:
        """One line for the CLI and reports."""
        if self.joint == FACING and self.reason:
            return (
                f"keyframe at frame {self.frame}: the facing missed by {math.degrees(self.distance):.1f} degrees "
                f"because {self.reason}"
            )
        if self.joint == FACING:
            return (
                f"keyframe at frame {self.frame}: the facing cannot be met with this skeleton and the "
                f"keyframe's joints; missed by {math.degrees(self.distance):.1f} degrees"
            )
        if self.reason:
            missed = f"missed by {100 * self.distance:.1f} cm because {self.reason}"
            return f"keyframe at frame {self.frame}: {self.joint} {missed}"
        return (
            f"keyframe at frame {self.frame}: {self.joint} cannot be reached with this skeleton "
            f"(and the other keyframes); missed by {100 * self.distance:.1f} cm"
        )


def check(state: SolveState, config: CheckConfig) -> SolveState:
    """The state with its final joints (FK of its rotations and root) and, per sample, the keys they miss
    (the keys as given: a key the policy moved is reported against where it was asked for)."""
    final = forward_kinematics(state.rotations, state.root, state.offsets)
    keyed, facing, facing_keyed = state.targets, state.facing, state.facing_keyed
    if state.plan.moves or state.plan.facings:  # the keys as given, where the policy moved or left out some
        keyed, _, facing, facing_keyed = dense_targets(state.keyframes, final.shape[1])
    misses = [_misses(final[b], keyed, facing, facing_keyed, state, config) for b in range(final.shape[0])]
    return replace(state, final=final, misses=misses)


def _misses(joints, targets, facing, facing_keyed, state: SolveState, config: CheckConfig) -> list[KeyframeMiss]:
    distance = (joints - targets).norm(dim=-1)
    bad = state.pinned & (distance > config.key_tolerance)
    misses = []
    for f, j in torch.nonzero(bad).tolist():
        move = state.plan.move_at(int(j), int(f))
        misses.append(KeyframeMiss(int(f), JOINT_NAMES[int(j)], float(distance[f, j]), move.reason() if move else ""))
    turn = facing_error(joints, facing)
    for f in torch.nonzero(facing_keyed & (turn > config.facing_tolerance)).flatten().tolist():
        left_out = state.plan.facing_at(int(f))
        misses.append(KeyframeMiss(int(f), FACING, float(turn[f]), left_out.reason() if left_out else ""))
    return sorted(misses, key=lambda miss: miss.frame)


def facing_error(joints: torch.Tensor, facing: torch.Tensor) -> torch.Tensor:
    """The angle (radians, (frames,)) between the heading of poses (frames, 22, 3) and headings (frames,)."""
    return heading_change(facing, body_headings(joints)).abs()
