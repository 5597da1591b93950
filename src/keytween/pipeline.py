"""MotionGenerator: text + world keyframes → motions that meet every keyframe exactly; and editing.

The denoising loop is written out here (as diffusers' pipelines do) because refinement lives in it:
at each DDIM step the network predicts x̂0 (both classifier-free branches in one batch), trajectory
refinement corrects the root path in the last steps, imputation pins every constrained entry, and the
scheduler steps from the imputed x̄0. The last step returns x̄0 itself, so the decoded world joints
equal the keyframes at every constrained (frame, joint).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from keytween.checkpoint import LoadedModel, load_model
from keytween.data.batching import pad_length
from keytween.diffusion import NoiseSchedule
from keytween.errors import InputError
from keytween.features import CONTACT, FEATURE_DIM, features_to_joints, joints_to_features
from keytween.model import ConditionEncoding, Conditions
from keytween.motion import Keyframes, Motion
from keytween.refinement import Constraints, Placement, gradient_guidance, refine_trajectory, spread_corrections
from keytween.sampling import RefinementMode, SamplingConfig
from keytween.skeleton import Skeleton
from keytween.solve import KeyframeMiss, SolveConfig, choose_skeleton, solve
from keytween.text import CachedTextEncoder, load_text_encoder

logger = logging.getLogger(__name__)
MAX_SAMPLES = 64
Progress = Callable[[int, int], None]
PRECISIONS: tuple[str, ...] = ("float32", "bfloat16")  # of the network's arithmetic (MotionGenerator's precision)


def default_model_path() -> Path:
    """The model shipped inside the package that is used when none is named."""
    from keytween.checkpoint import shipped_model_path

    return shipped_model_path("default")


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
    one applied; solve None: the raw network output; misses, per sample: keyframe joints not met."""

    seconds: float
    sampling: SamplingConfig
    seed: int
    placement: Placement
    trajectory: TrajectoryRefinement | None = None  # None: no trajectory refinement ran
    solve: SolveConfig | None = None
    solve_seconds: float = 0.0
    misses: tuple[tuple[KeyframeMiss, ...], ...] = ()

    @property
    def refine_steps(self) -> int:
        """How many of the last steps refined the trajectory."""
        return self.sampling.refine_steps()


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


@dataclass
class _RunConditions:
    """One sampling run's conditions for [text branch ; null-text branch] and the encoding last made of
    them: constant over the run except the keyframe targets, which _encode refreshes each step."""

    conditions: Conditions
    constraints: Constraints
    mask: torch.Tensor  # (batch, frames, 263), one branch
    targets: torch.Tensor | None = None  # (batch, frames, 263) normalized, one branch
    encoding: ConditionEncoding | None = None


class MotionGenerator:
    """Generates and edits motions with a trained keytween model (named so as not to be confused with
    torch.Generator, which it uses for its noise).

    precision "bfloat16" runs the network under bfloat16 autocast (opt-in): on CPUs with AMX it makes
    batches of 32 about 2.3x faster and single motions about 1.3x slower, and moves joints by about 3 cm
    (docs/performance.md); refinement and imputation stay in float32, so keyframes are still met exactly."""

    def __init__(
        self,
        model: LoadedModel | str | Path | None = None,
        device: str | torch.device = "cpu",
        precision: str = "float32",
    ):
        if precision not in PRECISIONS:
            raise InputError(f"unknown precision '{precision}'; use {', '.join(PRECISIONS)}")
        self.precision = precision
        self.device = torch.device(device)
        if model is None or not isinstance(model, LoadedModel):
            model = load_model(default_model_path() if model is None else model, self.device)
        self.loaded = model
        self.model = model.model.to(self.device).eval()
        self.normalizer = model.normalizer
        self.schedule = NoiseSchedule(model.diffusion_config)
        self.text = CachedTextEncoder(load_text_encoder(model.text_encoder))
        self.fps = model.fps

    @property
    def max_frames(self) -> int:
        """The longest motion this model makes."""
        config = self.loaded.model_config
        return config.max_frames - config.max_frames % config.length_multiple

    # ------------------------------------------------------------------------------------ inputs
    def _check_request(self, length: int, num_samples: int, steps: int) -> None:
        if not isinstance(length, int | np.integer) or length < 2:
            raise InputError(f"the length must be a whole number of frames, at least 2; got {length}")
        if length > self.max_frames:
            raise InputError(
                f"a length of {length} frames exceeds this model's maximum of {self.max_frames} "
                f"({self.max_frames / self.fps:.1f} s at {self.fps:g} fps)"
            )
        if not 1 <= num_samples <= MAX_SAMPLES:
            raise InputError(f"the number of samples must be in 1..{MAX_SAMPLES}, got {num_samples}")
        if not 1 <= steps <= self.schedule.num_train_timesteps:
            raise InputError(f"the number of steps must be in 1..{self.schedule.num_train_timesteps}, got {steps}")

    def _conditions(self, texts: list[str], constraints: Constraints, frames: int, length: int) -> _RunConditions:
        """The conditions of a sampling run for [text branch ; null-text branch], keyframes kept in both;
        their keyframe targets are set at each step by _encode."""
        batch = len(texts)
        embedding = self.text.encode(texts).to(self.device)
        mask = constraints.mask(batch, frames)
        frame_mask = torch.zeros(batch, frames, dtype=torch.bool, device=self.device)
        frame_mask[:, :length] = True
        double = lambda x: torch.cat([x, x])  # noqa: E731 - both branches see the same keyframes
        conditions = Conditions(
            torch.zeros(2 * batch, frames, FEATURE_DIM, device=self.device),
            double(mask),
            double(embedding.tokens),
            double(embedding.token_mask),
            double(frame_mask),
            torch.cat([torch.zeros(batch, dtype=torch.bool), torch.ones(batch, dtype=torch.bool)]).to(self.device),
            double((mask > 0).any(-1)),
        )
        return _RunConditions(conditions, constraints, mask)

    def _encode(self, run: _RunConditions, estimate: torch.Tensor) -> ConditionEncoding:
        """The network's encoding of the run's conditions with keyframe targets measured against `estimate`
        (the current unnormalized x0 estimate: the facing and root that pinned joints' ric targets are
        measured from). Encoded again only when the targets change: with the root and facing pinned
        wherever joints are, or with no keyframes, they never do."""
        targets = self.normalizer.normalize(run.constraints.targets(estimate)) * run.mask
        if run.encoding is None or not torch.equal(targets, run.targets):
            run.targets = targets
            run.conditions.keyframes = torch.cat([targets, targets])
            run.encoding = self.model.encode(run.conditions, None if run.encoding is None else run.encoding.text)
        return run.encoding

    def _predict(self, sample: torch.Tensor, t: torch.Tensor, encoding: ConditionEncoding, guidance_scale: float):
        """x̂0 with classifier-free guidance, both branches in one batch; one branch alone where the scale
        needs only that one (1: the conditional, 0: the unconditional)."""
        batch = sample.shape[0]
        if guidance_scale in (0.0, 1.0):
            rows = slice(0, batch) if guidance_scale == 1.0 else slice(batch, 2 * batch)
            return self._clean(sample, t, encoding.rows(rows))
        both = self._clean(torch.cat([sample, sample]), t, encoding)
        conditional, unconditional = both[:batch], both[batch:]
        return unconditional + guidance_scale * (conditional - unconditional)

    def _clean(self, sample: torch.Tensor, t: torch.Tensor, encoding: ConditionEncoding) -> torch.Tensor:
        """The network's x̂0 for x_t (batch, frames, 263) at step t."""
        timesteps = torch.full((sample.shape[0],), int(t), device=self.device, dtype=torch.long)
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.precision == "bfloat16"):
            output = self.model.denoise(sample, timesteps, encoding)
        return self.schedule.predict_clean(output.float(), sample, timesteps)

    # ------------------------------------------------------------------------------------ sampling
    @torch.inference_mode()
    def _sample(
        self,
        texts: list[str],
        constraints: Constraints,
        length: int,
        start: torch.Tensor,
        sampling: SamplingConfig,
        initial_estimate: torch.Tensor | None = None,
        progress: Progress | None = None,
        corrections: list[torch.Tensor] | None = None,
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None]:
        """The denoising loop from `start` (normalized, (batch, frames, 263)); returns unnormalized x0 and the
        last trajectory refinement (root path before, after, weights; None when none ran). sampling's
        guidance_scale is the one applied (resolved by the caller). `corrections` (one per step, normalized,
        from invert()) are added to the network's x̂0 at each step, before refinement and imputation. A
        falloff > 0 spreads each keyframe's correction to the frames around it (refinement.spread_corrections)
        before imputation, in the modes that impute (RefinementMode.imputation): the others ("none",
        "gradient", trajectory only) show what they do without it."""
        mode, guidance_scale = sampling.refinement, sampling.guidance()
        refine_steps, falloff_frames = sampling.refine_steps(), sampling.falloff * self.fps
        scheduler = self.schedule.sampler(sampling.steps, sampling.timestep_spacing)
        timesteps = scheduler.timesteps
        sample = start
        exact = mode.imputation and not constraints.empty
        before = after = weights = None
        estimate = (
            self.normalizer.denormalize(torch.zeros_like(start)) if initial_estimate is None else initial_estimate
        )
        run = self._conditions(texts, constraints, sample.shape[1], length)
        for index, t in enumerate(timesteps):
            encoding = self._encode(run, estimate)
            predicted = self._predict(sample, t, encoding, guidance_scale)
            if corrections is not None:
                predicted = predicted + corrections[index]
            predicted = self.normalizer.denormalize(predicted)
            late = index >= len(timesteps) - refine_steps
            if mode.trajectory is not None and late and constraints.root_frames:
                before = predicted[..., [1, 3, 2]].clone()
                predicted, weights = refine_trajectory(predicted, constraints, mode.trajectory)
                after = predicted[..., [1, 3, 2]].clone()
            if mode.gradient and not constraints.empty:
                with torch.inference_mode(False), torch.enable_grad():
                    predicted = gradient_guidance(predicted.clone(), constraints, iterations=10 if late else 3)
            if exact and falloff_frames > 0:  # part of pose refinement: only the modes that impute
                predicted = spread_corrections(predicted, constraints, falloff_frames)
            if exact:
                predicted = constraints.impute(predicted)
            estimate = predicted
            sample = scheduler.step(self.normalizer.normalize(predicted), t, sample).prev_sample
            if progress is not None:
                progress(index + 1, len(timesteps))
        result = self.normalizer.denormalize(sample)
        if exact:
            result = constraints.impute(result)  # idempotent: undo float rounding of (de)normalization
        return result, (None if before is None else (before, after, weights))

    def generate(
        self,
        text: str | list[str],
        keyframes: Keyframes | None = None,
        length: int | None = None,
        num_samples: int = 1,
        seed: int = 0,
        sampling: SamplingConfig | None = None,
        progress: Progress | None = None,
        skeleton: Skeleton | None = None,
        skeleton_solve: SolveConfig | None = SolveConfig.for_generation(),
    ) -> GenerationResult:
        """Motions following the text and meeting every keyframe, one per sample (or per text given), and
        how they were made. sampling: steps, guidance, refinement mode, falloff... (default SamplingConfig();
        keytween.sampling.PRESETS holds named ones, SamplingConfig.preset("fast")).

        The motions are skeletal animations on `skeleton` (default: measured from full-pose keyframes,
        else keytween's), made by the skeleton solve (keytween.solve) from the network's joints; every
        keyframe joint is met exactly where that skeleton can meet it (info.misses lists the others).
        skeleton_solve=None returns the network's decoded joints as they are (bones stretch); the default
        joins root keyframes up to 3 s apart by a smooth curve (SolveConfig.route_gap). With a
        refinement mode that does not impute (an ablation: "none", "gradient", "trajectory-*") the solve
        makes the motion skeletal without meeting the keyframes, so the mode's own errors show.

        sampling.falloff (seconds, as in edit()): at every step each keyframe's correction is spread to the
        frames within this time of it, so the network sees the motion bend towards its keyframes instead
        of jumping to them for a frame (halves the peak joint speed of the examples); 0: imputation alone."""
        sampling = SamplingConfig() if sampling is None else sampling
        sampling = replace(sampling, guidance_scale=sampling.guidance(editing=False))
        if isinstance(text, str) and not 1 <= num_samples <= MAX_SAMPLES:
            raise InputError(f"the number of samples must be in 1..{MAX_SAMPLES}, got {num_samples}")
        texts = [text] * num_samples if isinstance(text, str) else list(text)
        if not texts or any(not isinstance(t, str) for t in texts):
            raise InputError("give a prompt (a string) or a list of prompts")
        if length is None:
            if keyframes is None or len(keyframes) == 0:
                raise InputError("give a length (frames) or keyframes to take it from")
            length = int(keyframes.frames.max()) + 1
        keyframes = keyframes if keyframes is not None else Keyframes.empty()
        self._check_request(length, len(texts), sampling.steps)
        started = time.perf_counter()
        placement = Placement.for_keyframes(keyframes)
        constraints = Constraints(keyframes, length, placement, self.device)
        frames = pad_length(length, self.loaded.model_config.length_multiple)
        noise = torch.Generator().manual_seed(int(seed))
        start = torch.randn(len(texts), frames, FEATURE_DIM, generator=noise).to(self.device)
        features, refined = self._sample(texts, constraints, length, start, sampling, progress=progress)
        features = features[:, :length]
        joints = features_to_joints(features.double(), "absolute").cpu().numpy()
        joints = placement.to_world(joints)
        kept = keyframes if len(keyframes) else None
        motions, solve_seconds, misses = self._finish(
            joints, features, texts, kept, sampling.refinement, skeleton, skeleton_solve
        )
        trajectory = None
        if refined is not None:
            before, after, weights = (value[:, :length].double().cpu().numpy() for value in refined)
            trajectory = TrajectoryRefinement(placement.to_world(before), placement.to_world(after), weights)
        info = GenerationInfo(
            time.perf_counter() - started,
            sampling,
            int(seed),
            placement,
            trajectory,
            skeleton_solve,
            solve_seconds,
            misses,
        )
        return GenerationResult(tuple(motions), info)

    def _finish(
        self,
        joints: np.ndarray,
        features: torch.Tensor,
        texts: list[str],
        keyframes: Keyframes | None,
        refinement: RefinementMode,
        skeleton: Skeleton | Callable[[], Skeleton] | None,
        config: SolveConfig | None,
    ) -> tuple[list[Motion], float, tuple[tuple[KeyframeMiss, ...], ...]]:
        """The motions of a batch of world joints (batch, frames, 22, 3), each carrying the keyframes:
        skeletal animations made by the skeleton solve, or (config None) the joints as decoded; the solve's
        seconds and misses. The modes that do not impute (the ablations) are solved without their
        keyframes, so their own errors show. skeleton may be a callable, called only when solving."""
        if config is None:
            return [Motion(joints[i], self.fps, texts[i], keyframes) for i in range(len(texts))], 0.0, ()
        started = time.perf_counter()
        solved_keys = keyframes if refinement.imputation else None
        skeleton = choose_skeleton(solved_keys, skeleton() if callable(skeleton) else skeleton)
        contacts = features[..., CONTACT].double().cpu().numpy()
        result = solve(joints, self.fps, skeleton, solved_keys, contacts, config)
        motions = [
            Motion.from_pose(
                result.rotations[i], result.root[i], skeleton, self.fps, texts[i], keyframes, result.contacts[i]
            )
            for i in range(len(texts))
        ]
        return motions, time.perf_counter() - started, tuple(tuple(missed) for missed in result.misses)

    # ------------------------------------------------------------------------------------ editing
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
    ) -> GenerationResult:
        """The motion changed to meet new keyframes (and keep locked frame ranges exactly), keeping its
        character: DDIM-invert it to noise with fixed-point iterations, then sample from that noise. The
        result holds the one edited motion (.motion) and how it was made. sampling (default SamplingConfig()):
        its steps are the inversion's and the sampling's; guidance_scale None is EDIT_GUIDANCE.

        correction: add to each sampling step the residual by which the plain DDIM step from the inverted
        latent misses the next inverted latent (invert(..., corrections=True)). Without new keyframes the
        sampling then retraces the inversion and gives the source back to float rounding, whatever the
        model; with them, the motion departs from the source by what the model does differently under the
        new keyframes. False: plain DDIM inversion, whose reproduction error is the model's (report.json
        of `keytween edit` and docs/model-card.md give it).

        sampling.falloff (seconds): each new keyframe's change is spread to the frames within this time of it
        with a raised-cosine falloff (never past another keyframe or a locked frame), so that the motion bends
        towards a moved pose instead of jumping to it for one frame. 0: only the keyframes' own frames.
        Applies with the refinement modes that impute (the default "velocity-ratio", "uniform",
        "imputation"), as part of pose refinement.

        The edited motion is a skeletal animation on `skeleton` (default: the source's own, or measured from
        its joints), made by the skeleton solve; locked ranges are keyframes of the solve like any other,
        so they stay exactly as they were. skeleton_solve=None returns the decoded joints."""
        sampling = SamplingConfig() if sampling is None else sampling
        sampling = replace(sampling, guidance_scale=sampling.guidance(editing=True))
        length = motion.num_frames
        self._check_request(length, 1, sampling.steps)
        if abs(motion.fps - self.fps) > 1e-6:
            raise InputError(f"the motion is at {motion.fps:g} fps and the model at {self.fps:g}; resample it first")
        prompt = text if text is not None else (motion.text or "")
        if keyframes is not None:
            keyframes.check_length(length)
        # Inversion is conditioned on the source's own values at the new keyframes' entries, sampling on
        # the new ones: with corrections, the edit is the model's response to that change.
        source_keys = merge_keyframes(
            motion, None if keyframes is None else source_values(motion, keyframes), locked or []
        )
        keyframes = merge_keyframes(motion, keyframes, locked or [])
        started = time.perf_counter()
        placement = Placement.for_keyframes(Keyframes.from_joints(motion.joints, [0], with_facing=True))
        constraints = Constraints(keyframes, length, placement, self.device)
        source_constraints = Constraints(source_keys, length, placement, self.device)
        source = self._source_features(motion, placement)
        frames = pad_length(length, self.loaded.model_config.length_multiple)
        padded = torch.zeros(1, frames, FEATURE_DIM, dtype=torch.float32, device=self.device)
        padded[:, :length] = self.normalizer.normalize(source)
        padded[:, length:] = padded[:, length - 1 : length]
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
            time.perf_counter() - started, sampling, 0, placement, None, skeleton_solve, solve_seconds, misses
        )
        return GenerationResult((edited,), info)

    def _source_features(self, motion: Motion, placement: Placement) -> torch.Tensor:
        """Absolute features (1, T, 263) of a motion in the model's frame; T frames give T rows (the last
        frame is extended by one step, since features of T frames have T-1 rows)."""
        joints = placement.to_canonical(motion.joints.astype(np.float64))
        extended = np.concatenate([joints, 2 * joints[-1:] - joints[-2:-1]], axis=0)
        return torch.from_numpy(joints_to_features(extended, "absolute"))[None].to(self.device)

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
        timestep_spacing: str = "leading",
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
                residuals.append((x.float() - step) / _x0_coefficient(scheduler, t))
                estimate = predicted
            x, current_alpha = guess, next_alpha
        return x.float(), (residuals[::-1] if corrections else None)


def _x0_coefficient(scheduler, t: int) -> float:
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


# The name this class had until issue #18, kept because scripts written from the README import it.
Generator = MotionGenerator
