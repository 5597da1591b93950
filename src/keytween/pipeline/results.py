"""What a generation or an edit returns: the motions and how they were made (GenerationResult, GenerationInfo)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from keytween.motion import Motion
from keytween.pipeline.edit_plan import EditPlan
from keytween.pipeline.floor import FloorCheck, WristCheck
from keytween.refinement import Placement
from keytween.sampling import SamplingConfig
from keytween.solve import KeyframeMiss, SolveConfig

# A progress callback: (steps done, steps in all).
Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class TrajectoryRefinement:
    """The last trajectory refinement of a run, in world metres: the root path (samples, frames, 3) before
    and after it, and the per-frame weights (samples, frames, 3) it spread the end-point errors with."""

    before: np.ndarray
    after: np.ndarray
    weights: np.ndarray


@dataclass(frozen=True)
class GenerationInfo:
    """How a batch of motions was made (for reports). sampling: the settings used, its guidance_scale the
    one applied; solve None: the raw network output; misses, per sample: keyframe joints not met; edit: an
    edit's plan (pipeline.edit_plan)."""

    seconds: float
    sampling: SamplingConfig
    seed: int
    placement: Placement
    trajectory: TrajectoryRefinement | None = None  # None: no trajectory refinement ran
    solve: SolveConfig | None = None
    solve_seconds: float = 0.0
    misses: tuple[tuple[KeyframeMiss, ...], ...] = ()
    edit: EditPlan | None = None  # an edit's keys and windows
    floor: tuple[FloorCheck | WristCheck, ...] = ()  # per sample, the interpolation floor's check (pipeline.floor)

    @property
    def refine_steps(self) -> int:
        """How many of the last steps refined the trajectory."""
        return self.sampling.refine_steps()

    def floor_report(self) -> list[dict]:
        """report.json's "interpolation_floor" (and the studio's): per sample, the floor's check as a dict;
        empty where it did not run."""
        return [check.to_dict() for check in self.floor]


@dataclass(frozen=True)
class GenerationResult:
    """What generate() and edit() return: the motions (one per sample; an edit's one) and how they were made."""

    motions: tuple[Motion, ...]
    info: GenerationInfo

    @property
    def motion(self) -> Motion:
        """The only motion (an edit's, or a one-sample generation's)."""
        if len(self.motions) != 1:
            raise ValueError(f"this result holds {len(self.motions)} motions; take one of .motions")
        return self.motions[0]
