"""The sampler's refinement as step hooks: for every refinement mode, the pipeline's loop gives bitwise what
the modes define at each DDIM step, written out here as one plain loop (network x̂0, then trajectory
refinement in the last steps, gradient guidance, the falloff's spread and imputation, then the scheduler
step; imputation once more at the end)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import walking_clip
from keytween.motion import Keyframes
from keytween.pipeline import MotionGenerator
from keytween.refinement import Constraints, Placement, gradient_guidance, refine_trajectory, spread_corrections
from keytween.sampling import REFINEMENT_MODES, SamplingConfig

LENGTH = 40


@pytest.fixture(scope="module")
def generator(tiny_model):
    return MotionGenerator(tiny_model)


def keys() -> Keyframes:
    """A full pose, root keys moved off the source, a wrist with a stated facing: every refinement acts."""
    joints = walking_clip(frames=LENGTH, seed=4, turn=1.0)
    frames = np.array([0, 18, 30, LENGTH - 1])
    positions = joints[frames].copy()
    positions[1:, 0, 0] += 0.7
    positions[2, 20] += [0.3, 0.4, 0.1]
    mask = np.zeros((len(frames), 22), bool)
    mask[0], mask[1:, 0], mask[2, 20] = True, True, True
    return Keyframes(frames, positions, mask, np.array([0.0, 0.0, 1.2, 0.0]), np.array([False, False, True, False]))


def reference(generator, texts, constraints, length, start, sampling, estimate=None, corrections=None):
    """Each mode's definition as one loop: what the pipeline's hooks must give (unnormalized x0 and the last
    trajectory refinement's path before, after and weights)."""
    mode, scale = sampling.refinement, sampling.guidance()
    refine_steps, falloff = sampling.refine_steps(), sampling.falloff * generator.fps
    scheduler = generator.schedule.sampler(sampling.steps, sampling.timestep_spacing)
    timesteps, sample = scheduler.timesteps, start
    exact = mode.imputation and not constraints.empty
    refined = None
    estimate = generator.normalizer.denormalize(torch.zeros_like(start)) if estimate is None else estimate
    run = generator._conditions(texts, constraints, sample.shape[1], length)
    for index, t in enumerate(timesteps):
        predicted = generator._predict(sample, t, generator._encode(run, estimate), scale)
        if corrections is not None:
            predicted = predicted + corrections[index]
        predicted = generator.normalizer.denormalize(predicted)
        late = index >= len(timesteps) - refine_steps
        if mode.trajectory is not None and late and constraints.root_frames:
            before = predicted[..., [1, 3, 2]].clone()
            predicted, weights = refine_trajectory(predicted, constraints, mode.trajectory)
            refined = (before, predicted[..., [1, 3, 2]].clone(), weights)
        if mode.gradient and not constraints.empty:
            with torch.inference_mode(False), torch.enable_grad():
                predicted = gradient_guidance(predicted.clone(), constraints, iterations=10 if late else 3)
        if exact and falloff > 0:
            predicted = spread_corrections(predicted, constraints, falloff)
        if exact:
            predicted = constraints.impute(predicted)
        estimate = predicted
        sample = scheduler.step(generator.normalizer.normalize(predicted), t, sample).prev_sample
    result = generator.normalizer.denormalize(sample)
    return (constraints.impute(result) if exact else result), refined


@pytest.mark.parametrize("falloff", [0.5, 0.0])
@pytest.mark.parametrize("mode", REFINEMENT_MODES)
def test_every_refinement_mode_samples_bitwise_as_defined(generator, mode, falloff):
    keyframes = keys()
    placement = Placement.for_keyframes(keyframes)
    constraints = Constraints(keyframes, LENGTH, placement)
    frames = generator.network_frames(LENGTH)
    start = torch.randn(2, frames, 263, generator=torch.Generator().manual_seed(7))
    sampling = SamplingConfig(steps=6, refinement=mode, falloff=falloff, refine_fraction=0.4)
    texts = ["a person walks", "a person waves"]
    with torch.inference_mode():
        expected, expected_refined = reference(generator, texts, constraints, LENGTH, start, sampling)
    features, refined = generator._sample(texts, constraints, LENGTH, start, sampling)
    assert torch.equal(features, expected)
    assert (refined is None) == (expected_refined is None) == (sampling.refinement.trajectory is None)
    if refined is not None:
        assert all(torch.equal(a, b) for a, b in zip(refined, expected_refined, strict=True))


def test_an_edit_s_corrections_and_source_estimate_pass_through_the_hooks_as_defined(generator):
    keyframes = keys()
    constraints = Constraints(keyframes, LENGTH, Placement.for_keyframes(keyframes))
    frames = generator.network_frames(LENGTH)
    noise = torch.Generator().manual_seed(3)
    start = torch.randn(1, frames, 263, generator=noise)
    sampling = SamplingConfig(steps=4)
    corrections = [0.05 * torch.randn(1, frames, 263, generator=noise) for _ in range(sampling.steps)]
    estimate = generator.normalizer.denormalize(torch.randn(1, frames, 263, generator=noise))
    with torch.inference_mode():
        expected, _ = reference(generator, ["a person walks"], constraints, LENGTH, start, sampling, estimate,
                                corrections)  # fmt: skip
    features, _ = generator._sample(["a person walks"], constraints, LENGTH, start, sampling, estimate,
                                    corrections=corrections)  # fmt: skip
    assert torch.equal(features, expected)


@pytest.mark.parametrize(
    ("mode", "falloff", "expected"),
    [
        ("none", 0.5, []),
        ("imputation", 0.5, ["SpreadHook", "ImputationHook"]),
        ("imputation", 0.0, ["ImputationHook"]),
        ("velocity-ratio", 0.5, ["TrajectoryHook", "SpreadHook", "ImputationHook"]),
        ("uniform", 0.0, ["TrajectoryHook", "ImputationHook"]),
        ("trajectory-uniform", 0.5, ["TrajectoryHook"]),
        ("gradient", 0.5, ["GradientGuidanceHook"]),
    ],
)
def test_a_mode_composes_the_hooks_it_names_in_order(mode, falloff, expected):
    from keytween.sampling import RefinementMode
    from keytween.step_hooks import refinement_hooks

    keyframes = keys()
    constraints = Constraints(keyframes, LENGTH, Placement.for_keyframes(keyframes))
    hooks = refinement_hooks(RefinementMode.parse(mode), constraints, falloff * 20)
    assert [type(hook).__name__ for hook in hooks] == expected
    assert refinement_hooks(RefinementMode.parse(mode), Constraints(Keyframes.empty(), LENGTH, Placement()), 10) == []
    # A trajectory mode without root keys has nothing to refine: its hook is left out.
    wrist = Keyframes(np.array([5]), keyframes.positions[[2]], np.eye(22, dtype=bool)[[20]])
    without_root = refinement_hooks(RefinementMode.parse(mode), Constraints(wrist, LENGTH, Placement()), 0.0)
    assert "TrajectoryHook" not in [type(hook).__name__ for hook in without_root]
