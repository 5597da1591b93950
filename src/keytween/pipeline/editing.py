"""Editing by DDIM inversion (the paper's training-free editing): a motion inverted to noise under its own
values at the new keyframes, then sampled under the new ones; locked frame ranges are keyframes too.

EditingMixin holds MotionGenerator's edit() and invert(); they use its sampling loop (_sample), its
conditions and its skeleton solve (_finish), so the mixin is only for MotionGenerator.

edit(correction=True) adds to each sampling step the residual by which the plain DDIM step from the
inverted latent misses the next inverted latent (invert(..., corrections=True)). Without new keyframes
the sampling then retraces the inversion and gives the source back to float rounding, whatever the
model; with them, the motion departs from the source by what the model does differently under the new
keyframes. correction=False: plain DDIM inversion, whose reproduction error is the model's (report.json
of `keytween edit` and docs/model-card.md give it).

sampling.falloff (seconds): each new keyframe's change is spread to the frames within this time of it
with a raised-cosine falloff (never past another keyframe or a locked frame), so that the motion bends
towards a moved pose instead of jumping to it for one frame; 0: only the keyframes' own frames. It
applies with the refinement modes that impute (the default "velocity-ratio", "uniform", "imputation"),
as part of pose refinement.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
import torch

from keytween.defaults import DEFAULT_EDIT_MODE, DEFAULT_SPACING, DEFAULT_WINDOW, EDIT_MODES
from keytween.errors import InputError
from keytween.features import FEATURE_DIM, features_to_joints, joints_to_features
from keytween.motion import Keyframes, Motion
from keytween.pipeline.edit_plan import EditPlan, plan_edit
from keytween.pipeline.results import GenerationInfo, GenerationResult, Progress
from keytween.refinement import Constraints, Placement
from keytween.sampling import SamplingConfig
from keytween.skeleton import Skeleton
from keytween.solve import SolveConfig


class EditingMixin:
    """edit() and invert() of MotionGenerator."""

    def edit(
        self,
        motion: Motion,
        keyframes: Keyframes | None = None,
        text: str | None = None,
        locked: list[tuple[int, int]] | None = None,
        sampling: SamplingConfig | None = None,
        fixed_point_iters: int = 3,
        progress: Progress | None = None,
        correction: bool = True,
        skeleton: Skeleton | None = None,
        skeleton_solve: SolveConfig | None = SolveConfig(),
        mode: str = DEFAULT_EDIT_MODE,
        window: float = DEFAULT_WINDOW,
        text_range: tuple[int, int] | None = None,
        drop_keys: list[int] | str | None = None,
    ) -> GenerationResult:
        """The motion changed to meet new keyframes or a new text, keeping what they do not touch: the
        source's own keyframes (motion.keyframes) unless dropped (drop_keys: frames, or "all"), its locked
        ranges [a, b) exactly, and (modes "local" and "pose") every frame farther than `window` seconds
        from a changed key and outside text_range (the whole clip by default; used only when the text
        changes) as it was. pipeline.edit_plan says what changes; the result's info.edit holds that plan.

        mode "local" (default): the skeleton solve bends the source to the changed keys over their windows,
        on the source's skeleton and with its foot contacts; where a new text applies, the network first
        re-samples the frames from the source's DDIM inversion (pipeline.local_edit); "resample": the
        network re-samples every window, key changes too (its redraw reaches farther); "inversion": the
        paper's editing, the whole clip inverted and re-sampled, then solved on `skeleton` (default: the
        source's own) — every frame may change (the module's docstring: correction, sampling.falloff).
        sampling (default SamplingConfig()): its steps are the inversion's and the sampling's;
        guidance_scale None is EDIT_GUIDANCE. skeleton_solve=None returns the decoded joints (a local edit
        then re-samples its windows with the network and blends its joints into the source's there)."""
        from keytween.pipeline.local_edit import check_local_skeleton, edit_locally

        if mode not in EDIT_MODES:
            raise InputError(f"unknown edit mode '{mode}'; use {', '.join(EDIT_MODES)}")
        sampling = SamplingConfig() if sampling is None else sampling
        sampling = replace(sampling, guidance_scale=sampling.guidance(editing=True))
        length = motion.num_frames
        self._check_request(length, 1, sampling.steps)
        if abs(motion.fps - self.fps) > 1e-6:
            raise InputError(f"the motion is at {motion.fps:g} fps and the model at {self.fps:g}; resample it first")
        prompt = text if text is not None else (motion.text or "")
        plan = plan_edit(motion, keyframes, locked or [], prompt != (motion.text or ""), text_range, window, drop_keys)
        if mode != "inversion":
            check_local_skeleton(motion, skeleton)
            # Without the skeleton solve only the network can make the change: it re-samples the windows.
            resample = mode == "resample" or plan.text_range is not None or skeleton_solve is None
            return edit_locally(
                self, motion, plan, prompt, sampling, fixed_point_iters, progress, correction, resample, skeleton_solve
            )
        return self._edit_by_inversion(
            motion, plan, prompt, sampling, fixed_point_iters, progress, correction, skeleton, skeleton_solve
        )

    def _edit_by_inversion(
        self,
        motion: Motion,
        plan: EditPlan,
        prompt: str,
        sampling: SamplingConfig,
        fixed_point_iters: int,
        progress: Progress | None,
        correction: bool,
        skeleton: Skeleton | None,
        skeleton_solve: SolveConfig | None,
    ) -> GenerationResult:
        """The paper's editing: DDIM-invert the whole motion to noise with fixed-point iterations, then
        sample from that noise under the plan's keys and locked ranges (dense keyframes), and solve."""
        length = motion.num_frames
        locked = list(plan.locked)
        in_lock = np.zeros(len(plan.keyframes), bool)
        for start, end in locked:
            in_lock |= (plan.keyframes.frames >= start) & (plan.keyframes.frames < end)
        keys = plan.keyframes
        keyframes = Keyframes(
            keys.frames[~in_lock], keys.positions[~in_lock], keys.joint_mask[~in_lock], keys.facing[~in_lock],
            keys.facing_mask[~in_lock],
        )  # fmt: skip
        # Inversion is conditioned on the source's own values at the new keyframes' entries, sampling on
        # the new ones: with corrections, the edit is the model's response to that change.
        source_keys = merge_keyframes(motion, source_values(motion, keyframes), locked)
        keyframes = merge_keyframes(motion, keyframes, locked)
        started = time.perf_counter()
        placement = Placement.for_keyframes(Keyframes.from_joints(motion.joints, [0], with_facing=True))
        constraints = Constraints(keyframes, length, placement, self.device)
        source_constraints = Constraints(source_keys, length, placement, self.device)
        padded = self._source_features(motion, placement)
        latent, corrections = self.invert(
            padded,
            [prompt],
            source_constraints,
            length,
            sampling.steps,
            fixed_point_iters,
            sampling.guidance(),
            correction,
            sampling.timestep_spacing,
        )
        features, _ = self._sample(
            [prompt],
            constraints,
            length,
            latent,
            sampling,
            self.normalizer.denormalize(padded),
            progress,
            corrections=corrections,
        )
        features = features[:, :length]
        joints = placement.to_world(features_to_joints(features.double(), "absolute").cpu().numpy())
        kept = keyframes if len(keyframes) else None
        source_skeleton = skeleton or (lambda: motion.skeletal().skeleton)  # measured only when solving
        (edited,), solve_seconds, misses = self._finish(
            joints, features, [prompt], kept, sampling.refinement, source_skeleton, skeleton_solve
        )
        edited.text = prompt or None
        info = GenerationInfo(
            time.perf_counter() - started, sampling, 0, placement, None, skeleton_solve, solve_seconds, misses, plan
        )
        return GenerationResult((edited,), info)

    def _source_features(self, motion: Motion, placement: Placement) -> torch.Tensor:
        """Normalized absolute features (1, frames, 263) of a motion of T frames in the model's frame, padded
        to network_frames(T) with its last row: T frames give T rows (the last frame is extended by one step,
        since features of T frames have T-1 rows)."""
        joints = placement.to_canonical(motion.joints.astype(np.float64))
        extended = np.concatenate([joints, 2 * joints[-1:] - joints[-2:-1]], axis=0)
        source = torch.from_numpy(joints_to_features(extended, "absolute"))[None].to(self.device)
        length = motion.num_frames
        padded = torch.zeros(1, self.network_frames(length), FEATURE_DIM, dtype=torch.float32, device=self.device)
        padded[:, :length] = self.normalizer.normalize(source)
        padded[:, length:] = padded[:, length - 1 : length]
        return padded

    @torch.inference_mode()
    def invert(
        self,
        clean: torch.Tensor,
        texts: list[str],
        constraints: Constraints,
        length: int,
        steps: int,
        fixed_point_iters: int,
        guidance_scale: float,
        corrections: bool = False,
        timestep_spacing: str = DEFAULT_SPACING,
    ) -> tuple[torch.Tensor, list[torch.Tensor] | None]:
        """DDIM inversion of normalized clean motion (batch, frames, 263) to the start of a `steps` sampling
        run, and the corrections (None unless asked for). Each step solves
        x_next = sqrt(a_next/a_cur) x_cur + c·ε(x_next) by fixed-point iteration, with ε read from the
        x0-predicting model at the point being solved for.

        corrections=True: the second value lists, in sampling order, what to add to the network's x̂0 (normalized) at
        each sampling step so that the plain DDIM step (no keyframes imputed, no refinement) from one
        inverted latent lands on the next: the step's miss divided by the step's coefficient of x̂0. Added
        to x̂0 rather than to the step's result, it passes through refinement and imputation, which then
        see the source's path and correct only what the new keyframes change. Costs one more network
        call per step."""
        scheduler = self.schedule.sampler(steps, timestep_spacing)
        timesteps = list(reversed(scheduler.timesteps.tolist()))  # ascending noise
        alphas = self.schedule.alphas_cumprod.to(self.device).double()
        x = clean.double()
        estimate = self.normalizer.denormalize(clean)
        current_alpha = torch.tensor(1.0, dtype=torch.float64, device=self.device)
        run = self._conditions(texts, constraints, x.shape[1], length)
        residuals = []
        for t in timesteps:
            next_alpha = alphas[t]
            ratio = (next_alpha / current_alpha).sqrt()
            coefficient = (1 - next_alpha).sqrt() - (next_alpha * (1 - current_alpha) / current_alpha).sqrt()
            guess = ratio * x
            for _ in range(max(1, fixed_point_iters)):
                encoding = self._encode(run, estimate)
                predicted = self._predict(guess.float(), torch.tensor(t), encoding, guidance_scale).double()
                epsilon = (guess - next_alpha.sqrt() * predicted) / (1 - next_alpha).sqrt()
                guess = ratio * x + coefficient * epsilon
            if corrections:
                # The sampling step from this latent, computed as _sample computes it.
                latent = guess.float()
                predicted = self.normalizer.denormalize(
                    self._predict(latent, t, self._encode(run, estimate), guidance_scale)
                )
                step = scheduler.step(self.normalizer.normalize(predicted), t, latent).prev_sample
                residuals.append((x.float() - step) / x0_coefficient(scheduler, t))
                estimate = predicted
            x, current_alpha = guess, next_alpha
        return x.float(), (residuals[::-1] if corrections else None)


def x0_coefficient(scheduler, t: int) -> float:
    """The factor of x̂0 in a deterministic DDIM step from t (diffusers' DDIMScheduler.step, eta = 0):
    x_prev = sqrt(a_prev) x̂0 + sqrt(1 - a_prev) (x_t - sqrt(a_t) x̂0) / sqrt(1 - a_t)."""
    previous = t - scheduler.config.num_train_timesteps // scheduler.num_inference_steps
    alpha = float(scheduler.alphas_cumprod[t])
    alpha_prev = float(scheduler.alphas_cumprod[previous]) if previous >= 0 else float(scheduler.final_alpha_cumprod)
    return math.sqrt(alpha_prev) - math.sqrt(1 - alpha_prev) * math.sqrt(alpha / (1 - alpha))


def source_values(motion: Motion, keyframes: Keyframes) -> Keyframes:
    """The keyframes' entries (frames, pinned joints, stated facings) with the motion's own values."""
    own = Keyframes.from_joints(motion.joints, keyframes.frames, with_facing=True)
    return Keyframes(keyframes.frames, own.positions, keyframes.joint_mask, own.facing, keyframes.facing_mask)


def merge_keyframes(motion: Motion, keyframes: Keyframes | None, locked: list[tuple[int, int]]) -> Keyframes:
    """New keyframes plus every frame of the locked ranges [a, b) pinned (full body) to the source."""
    length = motion.num_frames
    frames: dict[int, tuple[np.ndarray, np.ndarray, float, bool]] = {}
    for start, end in locked:
        if not (0 <= start < end <= length):
            raise InputError(f"locked range {start}:{end} is outside the motion's {length} frames")
        for frame in range(start, end):
            frames[frame] = (motion.joints[frame].astype(np.float64), np.ones(22, bool), 0.0, False)
    if keyframes is not None:
        keyframes.check_length(length)
        for row, frame in enumerate(keyframes.frames):
            if int(frame) in frames:
                raise InputError(f"frame {int(frame)} is both locked and given a new keyframe; unlock it or drop one")
            frames[int(frame)] = (
                keyframes.positions[row],
                keyframes.joint_mask[row],
                float(keyframes.facing[row]),
                bool(keyframes.facing_mask[row]),
            )
    if not frames:
        return Keyframes.empty()
    order = sorted(frames)
    return Keyframes(
        np.array(order),
        np.stack([frames[f][0] for f in order]),
        np.stack([frames[f][1] for f in order]),
        np.array([frames[f][2] for f in order]),
        np.array([frames[f][3] for f in order]),
    )
