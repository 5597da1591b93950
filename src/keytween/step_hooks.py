"""The sampler's refinement as step hooks: what a sampling run does to each DDIM step's x̂0 between the
network and the scheduler, as a list of small objects with one protocol (StepHook).

At every step the sampling loop (MotionGenerator._sample, keytween.pipeline) hands the network's x̂0
(unnormalized absolute features, (batch, frames, 263)) to each hook in order, `on_step(estimate, step)`,
and steps the scheduler from what the last one returns; after the last step each hook sees the run's x0
once more, `on_end(result)`. A hook holds what it needs (the run's Constraints, its settings) and what it
found (TrajectoryHook.refined). refinement_hooks composes the list a RefinementMode names:

- TrajectoryHook: in the last steps, the root path corrected through the root keyframes (velocity ratio or
  uniform weights: keytween.refinement.refine_trajectory);
- GradientGuidanceHook: OmniControl-style soft guidance, more iterations in the last steps;
- SpreadHook: each keyframe's correction spread to the frames within the falloff (modes that impute);
- ImputationHook: every constrained entry pinned, at each step and at the end (keyframes met exactly).

The hooks' arithmetic is keytween.refinement's; this module says when each runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from keytween.refinement import Constraints, gradient_guidance, refine_trajectory, spread_corrections
from keytween.sampling import RefinementMode


@dataclass(frozen=True)
class Step:
    """Where a sampling step lies: its index (0 first) of `count` steps, its timestep, and whether it is one
    of the last steps in which trajectory refinement runs (SamplingConfig.refine_steps)."""

    index: int
    count: int
    timestep: int
    late: bool


class StepHook:
    """One refinement of the sampler's x̂0 at each step; the base class leaves everything as it is."""

    def on_step(self, estimate: torch.Tensor, step: Step) -> torch.Tensor:
        """The step's x̂0 (batch, frames, 263), unnormalized, after this hook."""
        return estimate

    def on_end(self, result: torch.Tensor) -> torch.Tensor:
        """The run's x0 (batch, frames, 263), unnormalized, after this hook."""
        return result


class TrajectoryHook(StepHook):
    """In the late steps, the root path corrected to pass through every root keyframe with `weighting`
    (keytween.sampling.TRAJECTORY_WEIGHTINGS); `refined` keeps the last correction (root path before, after:
    (batch, frames, 3) x, y, z; weights), None until one ran."""

    def __init__(self, constraints: Constraints, weighting: str):
        self.constraints, self.weighting = constraints, weighting
        self.refined: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None

    def on_step(self, estimate: torch.Tensor, step: Step) -> torch.Tensor:
        if not step.late:
            return estimate
        before = estimate[..., [1, 3, 2]].clone()
        refined, weights = refine_trajectory(estimate, self.constraints, self.weighting)
        self.refined = (before, refined[..., [1, 3, 2]].clone(), weights)
        return refined


class GradientGuidanceHook(StepHook):
    """Soft guidance towards the keyframes (keytween.refinement.gradient_guidance): `late_iterations` Adam
    steps in the late steps, `early_iterations` before them."""

    def __init__(self, constraints: Constraints, early_iterations: int = 3, late_iterations: int = 10):
        self.constraints = constraints
        self.early_iterations, self.late_iterations = early_iterations, late_iterations

    def on_step(self, estimate: torch.Tensor, step: Step) -> torch.Tensor:
        iterations = self.late_iterations if step.late else self.early_iterations
        with torch.inference_mode(False), torch.enable_grad():  # the loop runs under inference mode
            return gradient_guidance(estimate.clone(), self.constraints, iterations=iterations)


class SpreadHook(StepHook):
    """Each keyframe's correction spread to the frames within `radius` frames of it
    (keytween.refinement.spread_corrections), so the motion bends towards a key instead of jumping to it."""

    def __init__(self, constraints: Constraints, radius: float):
        self.constraints, self.radius = constraints, radius

    def on_step(self, estimate: torch.Tensor, step: Step) -> torch.Tensor:
        return spread_corrections(estimate, self.constraints, self.radius)


class ImputationHook(StepHook):
    """Every constrained entry pinned to its target, x̄0 = m ⊙ K + (1 − m) ⊙ x̂0, at each step; and at the end,
    where it is idempotent but undoes the float rounding of (de)normalization, so keyframes are exact."""

    def __init__(self, constraints: Constraints):
        self.constraints = constraints

    def on_step(self, estimate: torch.Tensor, step: Step) -> torch.Tensor:
        return self.constraints.impute(estimate)

    def on_end(self, result: torch.Tensor) -> torch.Tensor:
        return self.constraints.impute(result)


def refinement_hooks(mode: RefinementMode, constraints: Constraints, falloff_frames: float) -> list[StepHook]:
    """The hooks of a refinement mode, in the order they run: trajectory refinement (where root keys are),
    gradient guidance, then, in the modes that impute, the falloff's spread (falloff_frames > 0) and
    imputation. Nothing pinned: no hooks."""
    if constraints.empty:
        return []
    hooks: list[StepHook] = []
    if mode.trajectory is not None and constraints.root_frames:
        hooks.append(TrajectoryHook(constraints, mode.trajectory))
    if mode.gradient:
        hooks.append(GradientGuidanceHook(constraints))
    if mode.imputation:
        if falloff_frames > 0:  # part of pose refinement: only the modes that impute
            hooks.append(SpreadHook(constraints, falloff_frames))
        hooks.append(ImputationHook(constraints))
    return hooks


def trajectory_refined(hooks: list[StepHook]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None:
    """The last trajectory refinement of a run's hooks (root path before, after, weights), None if none ran."""
    return next((hook.refined for hook in hooks if isinstance(hook, TrajectoryHook)), None)
