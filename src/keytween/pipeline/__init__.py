"""MotionGenerator: text + world keyframes → motions that meet every keyframe exactly; and editing.

The denoising loop is written out here (as diffusers' pipelines do): at each DDIM step the network
predicts x̂0 (both classifier-free branches in one batch), the refinement mode's step hooks
(keytween.step_hooks) refine it (trajectory refinement of the root path in the last steps, imputation of
every constrained entry...), and the scheduler steps from the result. Imputation's hook pins the
constrained entries of the final x0 too, so the decoded world joints equal the keyframes at every
constrained (frame, joint).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from keytween.checkpoint import LoadedModel, load_model
from keytween.defaults import PRECISIONS
from keytween.diffusion import NoiseSchedule
from keytween.errors import InputError
from keytween.features import CONTACT, FEATURE_DIM, features_to_joints
from keytween.limits import MAX_SAMPLES
from keytween.metrics import foot_glide
from keytween.model import ConditionEncoding, Conditions, pad_length
from keytween.motion import Keyframes, Motion
from keytween.pipeline.batch import leave_network, shared_call
from keytween.pipeline.editing import EditingMixin, merge_keyframes, source_values
from keytween.pipeline.floor import (
    FloorCheck,
    WristCheck,
    floor_plan,
    interpolation_fallback,
    pose_error_cm,
    reach_wrists,
    wrist_error_cm,
    wrist_paths,
    wrists_of,
)
from keytween.pipeline.results import GenerationInfo, GenerationResult, Progress, TrajectoryRefinement
from keytween.prepack import prepack_convolutions
from keytween.refinement import Constraints, Placement
from keytween.sampling import RefinementMode, SamplingConfig
from keytween.skeleton import Skeleton
from keytween.solve import KeyframeMiss, SolveConfig, choose_skeleton, solve
from keytween.solve.plausible import asks_for_jump
from keytween.step_hooks import Step, refinement_hooks, trajectory_refined
from keytween.text import CachedTextEncoder, load_text_encoder

__all__ = [
    "MAX_SAMPLES",
    "PRECISIONS",
    "GenerationInfo",
    "GenerationResult",
    "Generator",
    "MotionGenerator",
    "Progress",
    "TrajectoryRefinement",
    "default_model_path",
    "merge_keyframes",
    "source_values",
]

logger = logging.getLogger(__name__)
# Masked frames the network samples after a motion (MotionGenerator.network_frames).
TAIL_FRAMES = 8


def default_model_path() -> Path:
    """The model shipped inside the package that is used when none is named."""
    from keytween.checkpoint import shipped_model_path

    return shipped_model_path("default")


@dataclass
class _RunConditions:
    """One sampling run's conditions for [text branch ; null-text branch] and the encoding last made of
    them: constant over the run except the keyframe targets, which _encode refreshes each step."""

    conditions: Conditions
    constraints: Constraints
    mask: torch.Tensor  # (batch, frames, 263), one branch
    targets: torch.Tensor | None = None  # (batch, frames, 263) normalized, one branch
    encoding: ConditionEncoding | None = None


class MotionGenerator(EditingMixin):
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
        if self.device.type == "cpu":
            prepack_convolutions(self.model)  # oneDNN's weights reordered once (keytween.prepack)
        self.normalizer = model.normalizer
        self.schedule = NoiseSchedule(model.diffusion_config)
        self.text = CachedTextEncoder(load_text_encoder(model.text_encoder))
        self.fps = model.fps

    @classmethod
    def from_pretrained(
        cls, name_or_path: str | Path = "default", device: str | torch.device = "cpu", precision: str = "float32"
    ) -> MotionGenerator:
        """As in diffusers: a generator of a shipped model by name ("default", "procedural", "vocabulary"),
        or of a model folder, checkpoint or training run (its latest checkpoint)."""
        return cls(name_or_path, device, precision)

    def save_pretrained(self, folder: str | Path, force: bool = False) -> Path:
        """Write this generator's model (config.json, model.safetensors: EMA weights and normalizer) into a
        model folder that from_pretrained and `--model` read (keytween.checkpoint.export_model; force
        replaces an earlier model there, keeping its other files)."""
        from keytween.checkpoint import export_model

        return export_model(self.loaded.path, folder, force)

    @property
    def max_frames(self) -> int:
        """The longest motion this model makes."""
        config = self.loaded.model_config
        return config.max_frames - config.max_frames % config.length_multiple

    def network_frames(self, length: int) -> int:
        """How many frames the network samples for a motion of `length`: a multiple of the U-Net's, with at
        least TAIL_FRAMES masked frames after the motion where the model's maximum allows. Training batches
        end most clips before masked padding; a motion that ends at the tensor's edge turned its last three
        frames by up to 45 degrees."""
        multiple = self.loaded.model_config.length_multiple
        return max(pad_length(length, multiple), min(pad_length(length + TAIL_FRAMES, multiple), self.max_frames))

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
        output = shared_call(self._network, sample, timesteps, encoding)  # with other requests' (pipeline.batch)
        return self.schedule.predict_clean(output.float(), sample, timesteps)

    def _network(self, sample: torch.Tensor, timesteps: torch.Tensor, encoding: ConditionEncoding) -> torch.Tensor:
        """The network's output for a batch of rows, at this generator's precision."""
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.precision == "bfloat16"):
            return self.model.denoise(sample, timesteps, encoding)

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
        guidance_scale is the one applied (resolved by the caller). At each step the network's x̂0 passes
        through the refinement mode's step hooks (keytween.step_hooks: trajectory refinement in the last
        steps, gradient guidance, the falloff's spread and imputation in the modes that impute) before the
        scheduler steps from it. `corrections` (one per step, normalized, from invert()) are added to the
        network's x̂0 at each step, before the hooks."""
        guidance_scale, refine_steps = sampling.guidance(), sampling.refine_steps()
        hooks = refinement_hooks(sampling.refinement, constraints, sampling.falloff * self.fps)
        scheduler = self.schedule.sampler(sampling.steps, sampling.timestep_spacing)
        timesteps = scheduler.timesteps
        sample = start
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
            step = Step(index, len(timesteps), int(t), index >= len(timesteps) - refine_steps)
            for hook in hooks:
                predicted = hook.on_step(predicted, step)
            estimate = predicted
            sample = scheduler.step(self.normalizer.normalize(predicted), t, sample).prev_sample
            if progress is not None:
                progress(index + 1, len(timesteps))
        result = self.normalizer.denormalize(sample)
        for hook in hooks:
            result = hook.on_end(result)
        return result, trajectory_refined(hooks)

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
        interpolation_floor: bool = True,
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
        of jumping to them for a frame (halves the peak joint speed of the examples); 0: imputation alone.

        interpolation_floor: check the take on keys held out of a second pass, fall back to the keys'
        interpolation (full poses) or a keyed wrist's line between keys (keytween.pipeline.floor; info.floor)."""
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
        frames = self.network_frames(length)
        noise = torch.Generator().manual_seed(int(seed))
        start = torch.randn(len(texts), frames, FEATURE_DIM, generator=noise).to(self.device)
        features, refined = self._sample(texts, constraints, length, start, sampling, progress=progress)
        solving = skeleton_solve is not None and sampling.refinement.imputation
        plan = floor_plan(keyframes) if interpolation_floor and solving else None
        check = None if plan is None else self._check_pass(texts, plan[0], length, start, sampling)
        leave_network()  # the solve needs no network: other requests sharing its calls stop waiting for this one
        features = features[:, :length]
        joints = placement.to_world(features_to_joints(features.double(), "absolute").cpu().numpy())
        kept = keyframes if len(keyframes) else None
        motions, solve_seconds, misses = self._finish(
            joints, features, texts, kept, sampling.refinement, skeleton, skeleton_solve
        )
        motions, misses, floor, seconds = self._floor(motions, misses, check, texts, keyframes, plan, sampling,
                                                      skeleton_solve)  # fmt: skip
        solve_seconds += seconds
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
            floor=floor,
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
        # One key set for the batch: keys above a standing body's reach are kept when every prompt asks for a jump.
        jump = all(asks_for_jump(text) for text in texts)
        result = solve(joints, self.fps, skeleton, solved_keys, contacts, config, jump=jump)
        motions = [
            Motion.from_pose(
                result.rotations[i], result.root[i], skeleton, self.fps, texts[i], keyframes, result.contacts[i]
            )
            for i in range(len(texts))
        ]
        return motions, time.perf_counter() - started, tuple(tuple(missed) for missed in result.misses)

    def _check_pass(
        self, texts: list[str], kept: Keyframes, length: int, start: torch.Tensor, sampling: SamplingConfig
    ) -> tuple[np.ndarray, torch.Tensor]:
        """The interpolation floor's second pass (keytween.pipeline.floor): the same texts and noise with the
        kept keys only; its world joints and features."""
        placement = Placement.for_keyframes(kept)
        features, _ = self._sample(texts, Constraints(kept, length, placement, self.device), length, start, sampling)
        features = features[:, :length]
        return placement.to_world(features_to_joints(features.double(), "absolute").cpu().numpy()), features

    def _floor(
        self,
        motions: list[Motion],
        misses: tuple[tuple[KeyframeMiss, ...], ...],
        check: tuple[np.ndarray, torch.Tensor] | None,
        texts: list[str],
        keyframes: Keyframes,
        plan: tuple[Keyframes, np.ndarray] | tuple[Keyframes, np.ndarray, tuple[str, ...]] | None,
        sampling: SamplingConfig,
        config: SolveConfig | None,
    ) -> tuple[list[Motion], tuple[tuple[KeyframeMiss, ...], ...], tuple[FloorCheck | WristCheck, ...], float]:
        """The motions with each sample whose check pass (`check`: its world joints and features) missed the
        held-out keys by more than interpolation replaced by the interpolation of all the keys, made skeletal
        (floor.interpolation_fallback), or with keyed wrists (plan from floor.wrist_plan) each wrist led as
        _wrist_floor says; their misses; each sample's check; the seconds it took. No check: as they are."""
        if check is None or plan is None:
            return motions, misses, (), 0.0
        started = time.perf_counter()
        skeleton = motions[0].skeleton
        checked, _, _ = self._finish(*check, texts, plan[0], sampling.refinement, skeleton, config)
        if len(plan) == 3:  # keys that are not full poses: the keyed wrists (floor.wrist_plan)
            motions, checks = self._wrist_floor(motions, checked, keyframes, plan)
            return motions, misses, checks, time.perf_counter() - started
        motions, misses, checks = self._interpolation_floor(motions, misses, checked, keyframes, plan)
        return motions, misses, checks, time.perf_counter() - started

    def _wrist_floor(
        self,
        motions: list[Motion],
        checked: list[Motion],
        keyframes: Keyframes,
        plan: tuple[Keyframes, np.ndarray, tuple[str, ...]],
    ) -> tuple[list[Motion], tuple[WristCheck, ...]]:
        """The motions with each wrist whose check pass missed its held-out keys by more than the straight
        line between its kept keys led along the line between all its keys (floor.reach_wrists); each
        sample's check."""
        kept, held, wrists = plan
        model_cm = wrist_error_cm(
            wrists_of(np.stack([motion.joints for motion in checked]), wrists), keyframes, held, wrists
        )
        length = motions[0].num_frames
        line_cm = wrist_error_cm(wrist_paths(kept, length, wrists)[None], keyframes, held, wrists)[0]
        paths = wrist_paths(keyframes, length, wrists)
        checks, led = [], list(motions)
        for i, motion in enumerate(motions):
            figures = tuple(float(c) for c in model_cm[i]), tuple(float(c) for c in line_cm)
            check = WristCheck(tuple(int(f) for f in held), wrists, *figures)
            checks.append(check)
            if check.led:
                chosen = [wrists.index(name) for name in check.led]
                rotations = reach_wrists(
                    motion.rotations, motion.joints[:, 0], motion.skeleton, paths[chosen], check.led
                )
                led[i] = Motion.from_pose(
                    rotations, motion.joints[:, 0], motion.skeleton, self.fps, motion.text, motion.keyframes,
                    motion.contacts,
                )  # fmt: skip
        return led, tuple(checks)

    def _interpolation_floor(
        self,
        motions: list[Motion],
        misses: tuple[tuple[KeyframeMiss, ...], ...],
        checked: list[Motion],
        keyframes: Keyframes,
        plan: tuple[Keyframes, np.ndarray],
    ) -> tuple[list[Motion], tuple[tuple[KeyframeMiss, ...], ...], tuple[FloorCheck, ...]]:
        """The choice of _floor, given each sample's solved check pass."""
        kept, held = plan
        model_cm = pose_error_cm(np.stack([motion.joints for motion in checked]), keyframes, held)
        length, skeleton = motions[0].num_frames, motions[0].skeleton
        # Interpolation from the kept keys as the fallback would make it (planted where the check pass stood
        # its feet): its own cost counts.
        fallback = interpolation_fallback(kept, length, self.fps, skeleton, _contacts(checked, length))
        interpolation_cm = pose_error_cm(fallback.joints, keyframes, held)
        result = interpolation_fallback(keyframes, length, self.fps, skeleton, _contacts(motions, length))
        glides = [100 * float(foot_glide(joints, self.fps)) for joints in result.joints]
        checks = tuple(
            FloorCheck(tuple(int(f) for f in held), float(model), float(interpolated), glide)
            for model, interpolated, glide in zip(model_cm, interpolation_cm, glides, strict=True)
        )
        if all(check.chosen == "model" for check in checks):
            return motions, misses, checks
        motions, missed = list(motions), list(misses) if misses else [()] * len(motions)
        for i, check in enumerate(checks):
            if check.chosen == "interpolation":
                motions[i] = Motion.from_pose(
                    result.rotations[i], result.root[i], skeleton, self.fps, motions[i].text, keyframes,
                    result.contacts[i],
                )  # fmt: skip
                missed[i] = tuple(result.misses[i])
        return motions, tuple(missed), checks


def _contacts(motions: list[Motion], length: int) -> np.ndarray:
    """The foot contacts (batch, frames, 4) the motions hold (none where a motion has none)."""
    none = np.zeros((length, 4), bool)
    return np.stack([none if motion.contacts is None else np.asarray(motion.contacts, bool) for motion in motions])


# The name this class had until issue #18, kept because scripts written from the README import it.
Generator = MotionGenerator
