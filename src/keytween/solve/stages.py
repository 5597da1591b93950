"""The skeleton solve as named stages: what passes between them (SolveState), the stages by name (STAGES) and a
stage list with each stage's settings (StagePlan), run in order by run_plan.

The stages, in the order every preset runs them (SolveConfig.plan builds the list; keytween.solve.config's
PRESETS name the settings of generation and cleanup):

- keys (keytween.solve.plausible.plan_keys, KeysConfig): implausible keys moved to where a grounded body at
  human speed meets them; only where SolveConfig.plausible_keys is set.
- smooth (keytween.solve.smoothing.smooth, SmoothConfig): the joints smoothed, short bones steadied and
  fitted to the skeleton's bones (rotations and a root path).
- route (keytween.solve.route.route, RouteConfig): the root path meets the root keys and, between close
  ones, follows a smooth curve through them.
- reach (keytween.solve.reach.reach, ReachConfig): every keyed frame posed to meet its keys, the change spread
  over the frames around.
- plant (keytween.solve.plant.plant, PlantConfig): feet held at their contacts, steps between them, legs by
  two-bone IK, feet above the floor.
- check (keytween.solve.check.check, CheckConfig): the final joints and the keys they miss.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from keytween.motion import Keyframes
from keytween.skeleton import Skeleton


@dataclass
class SolveState:
    """What the stages pass on: the input and, as stages fill them in, the skeletal animation so far.

    joints (batch, frames, 22, 3) world joints as given (float64); offsets (22, 3) the skeleton's; keyframes as
    given, plan the key set the solve meets (keytween.solve.plausible.KeyPlan); targets (frames, 22, 3),
    pinned (frames, 22), facing (frames,) and facing_keyed (frames,) its dense form; probabilities and
    given_contacts (batch, frames, 4) or None; smoothed (batch, frames, 22, 3) the joints the fit used;
    rotations (batch, frames, 22, 3, 3) and root (batch, frames, 3) the animation; contacts
    (batch, frames, 4) the held contacts; final (batch, frames, 22, 3) its joints; misses per sample."""

    joints: torch.Tensor
    fps: float
    skeleton: Skeleton
    offsets: torch.Tensor
    keyframes: Keyframes
    plan: Any
    targets: torch.Tensor
    pinned: torch.Tensor
    facing: torch.Tensor
    facing_keyed: torch.Tensor
    probabilities: np.ndarray | None = None
    given_contacts: np.ndarray | None = None
    jump: bool = False
    smoothed: torch.Tensor | None = None
    rotations: torch.Tensor | None = None
    root: torch.Tensor | None = None
    contacts: torch.Tensor | None = None
    final: torch.Tensor | None = None
    misses: list = field(default_factory=list)

    @property
    def root_keys(self) -> list[int]:
        """The frames that key the root, sorted."""
        return torch.nonzero(self.pinned[:, 0]).flatten().tolist()


def dense_targets(keyframes: Keyframes, frames: int) -> tuple[torch.Tensor, ...]:
    """Targets (frames, 22, 3), the pinned mask (frames, 22), facing headings (frames,) and their mask."""
    positions, mask, facing, facing_mask = keyframes.dense(frames)
    return (
        torch.as_tensor(positions, dtype=torch.float64),
        torch.as_tensor(mask),
        torch.as_tensor(facing, dtype=torch.float64),
        torch.as_tensor(facing_mask),
    )


@dataclass(frozen=True)
class Stage:
    """One step of a stage list: the stage's name (a key of STAGES) and its settings."""

    name: str
    config: Any


# A stage list, run in order.
StagePlan = tuple[Stage, ...]


def _stages() -> dict[str, tuple[Callable[[SolveState, Any], SolveState], type]]:
    from keytween.solve.check import CheckConfig, check  # lazy: each stage module imports SolveState from here
    from keytween.solve.plant import PlantConfig, plant  # lazy: each stage module imports SolveState from here
    from keytween.solve.plausible import KeysConfig, plan_keys  # lazy: each stage module imports SolveState from here
    from keytween.solve.reach import ReachConfig, reach  # lazy: each stage module imports SolveState from here
    from keytween.solve.route import RouteConfig, route  # lazy: each stage module imports SolveState from here
    from keytween.solve.smoothing import SmoothConfig, smooth  # lazy: each stage module imports SolveState from here

    return {
        "keys": (plan_keys, KeysConfig),
        "smooth": (smooth, SmoothConfig),
        "route": (route, RouteConfig),
        "reach": (reach, ReachConfig),
        "plant": (plant, PlantConfig),
        "check": (check, CheckConfig),
    }


# The order the stages run in; a plan may leave some out (keys, when the policy is off) but never reorders.
ORDER = ("keys", "smooth", "route", "reach", "plant", "check")


def stage_entry(name: str) -> tuple[Callable[[SolveState, Any], SolveState], type]:
    """The entry function and the config type of the stage called name."""
    stages = _stages()
    if name not in stages:
        raise ValueError(f"no solve stage {name!r}; the stages are {', '.join(ORDER)}")
    return stages[name]


def run_plan(state: SolveState, plan: StagePlan) -> SolveState:
    """The state after each stage of plan, in order (every stage's config checked against its type)."""
    names = [stage.name for stage in plan]
    if names != [name for name in ORDER if name in names]:
        raise ValueError(f"solve stages must run in the order {', '.join(ORDER)}, got {', '.join(names)}")
    for stage in plan:
        entry, config_type = stage_entry(stage.name)
        if not isinstance(stage.config, config_type):
            raise ValueError(
                f"solve stage {stage.name} takes a {config_type.__name__}, got {type(stage.config).__name__}"
            )
        state = entry(state, stage.config)
    return state
