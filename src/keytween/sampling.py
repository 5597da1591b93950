"""How to sample: one SamplingConfig that the library, the CLI and the studio read, and its named presets.

Importing this needs no torch (the CLI builds its options from it before anything heavy loads).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

from keytween.defaults import DEFAULT_SPACING, DEFAULT_STEPS, EDIT_GUIDANCE, GENERATE_GUIDANCE
from keytween.errors import InputError
from keytween.limits import MAX_STEPS
from keytween.settings import check_fields, setting

# The weightings trajectory refinement spreads a root keyframe's end-point error with: by each frame's root
# speed (the paper's velocity ratio: still frames stay still) or evenly (the ablation).
TRAJECTORY_WEIGHTINGS: tuple[str, ...] = ("velocity-ratio", "uniform")


@dataclass(frozen=True)
class RefinementMode:
    """How a sampling run enforces keyframes, in three parts (named on the command line by one string:
    REFINEMENT_MODES, parse() and .name).

    trajectory: in the last steps the root path is corrected between root keyframes with this weighting
    (TRAJECTORY_WEIGHTINGS; None: not corrected). imputation: every constrained entry is pinned at every
    step, which makes keyframes exact. gradient: OmniControl-style soft guidance instead of both.
    Named: "velocity-ratio" and "uniform" are trajectory + imputation, "trajectory-velocity-ratio" and
    "trajectory-uniform" the trajectory alone (the paper's TraR ablation row), "imputation" imputation
    alone (CondMDI-style), "gradient" the guidance alone, "none" nothing (the model alone)."""

    trajectory: str | None = None
    imputation: bool = False
    gradient: bool = False

    def __post_init__(self) -> None:
        if self.trajectory is not None and self.trajectory not in TRAJECTORY_WEIGHTINGS:
            raise InputError(
                f"unknown trajectory weighting '{self.trajectory}'; use {', '.join(TRAJECTORY_WEIGHTINGS)}"
            )
        if self.gradient and (self.imputation or self.trajectory is not None):
            raise InputError("gradient guidance runs alone, without imputation or trajectory refinement")

    @property
    def name(self) -> str:
        """The mode's name on the command line, in the studio and in report.json."""
        if self.gradient:
            return "gradient"
        if self.trajectory is not None:
            return self.trajectory if self.imputation else f"trajectory-{self.trajectory}"
        return "imputation" if self.imputation else "none"

    @property
    def exact(self) -> bool:
        """Whether keyframes are met exactly (every constrained entry imputed)."""
        return self.imputation

    @classmethod
    def parse(cls, mode: str | RefinementMode) -> RefinementMode:
        """The mode of a name (REFINEMENT_MODES); a RefinementMode is returned as it is."""
        if isinstance(mode, RefinementMode):
            return mode
        if isinstance(mode, str):
            weighting = mode.removeprefix("trajectory-")  # "trajectory-..." is the trajectory alone
            if weighting in TRAJECTORY_WEIGHTINGS:
                return cls(trajectory=weighting, imputation=weighting == mode)
            if mode in ("none", "imputation", "gradient"):
                return cls(imputation=mode == "imputation", gradient=mode == "gradient")
        raise InputError(f"unknown refinement '{mode}'; choose one of {', '.join(REFINEMENT_MODES)}")

    def __str__(self) -> str:
        return self.name


REFINEMENT_MODES: tuple[str, ...] = (
    "none", "imputation", "uniform", "velocity-ratio", "gradient", "trajectory-uniform", "trajectory-velocity-ratio",
)  # fmt: skip
# Where a run of n sampling steps puts its timesteps (diffusers' timestep_spacing): "leading" is
# 0, T/n, ... (T - T/n), so the first step is at t = T - T/n; "trailing" is T - 1, T - 1 - T/n, ..., so the
# first step is from pure noise, as the sampler assumes (with few steps "leading" starts from noise at
# a t that still carries signal: at 10 steps t = 900, sqrt(alpha_bar) = 0.15).
TIMESTEP_SPACINGS: tuple[str, ...] = ("leading", "trailing")


@dataclass(frozen=True)
class SamplingConfig:
    """The settings of one sampling run (generation, or an edit's inversion and sampling); each field's help
    and bound is its Setting (keytween.settings), which the CLI's options and the studio's requests read.

    guidance_scale None takes the job's default (GENERATE_GUIDANCE to generate, EDIT_GUIDANCE to edit: 1.0 is
    the conditional model alone, so inversion and sampling agree). refinement is a RefinementMode, or its name."""

    steps: int = setting(
        DEFAULT_STEPS, "DDIM steps (an edit inverts and samples with as many)", low=1, high=MAX_STEPS, unit="steps"
    )
    guidance_scale: float | None = setting(
        None,
        "classifier-free guidance weight",
        low=0,
        high=100,
        absent=f"{GENERATE_GUIDANCE:g} to generate, {EDIT_GUIDANCE:g} to edit (the conditional model alone)",
    )
    refinement: RefinementMode = setting(
        RefinementMode.parse("velocity-ratio"),
        "keyframe enforcement: velocity-ratio trajectory refinement + imputation; uniform: the same with uniform "
        "weights; imputation: imputation alone; trajectory-*: the trajectory refinement alone; gradient: "
        "OmniControl-style soft guidance; none: the model alone",
        choices=REFINEMENT_MODES,
    )
    refine_fraction: float = setting(
        0.2, "the last part of the steps in which trajectory refinement runs (at least one step)", low=0, high=1
    )
    timestep_spacing: str = setting(
        DEFAULT_SPACING,
        "where the steps lie: trailing starts from pure noise; leading at T - T/steps",
        choices=TIMESTEP_SPACINGS,
    )
    falloff: float = setting(
        0.5,
        "seconds around each keyframe over which its correction is spread, in the modes that impute (0: the "
        "keyframe's frame alone)",
        low=0,
        high=60,
        unit="s",
    )

    def __post_init__(self) -> None:
        object.__setattr__(self, "refinement", RefinementMode.parse(self.refinement))
        check_fields(self)

    @classmethod
    def preset(cls, name: str, **changes) -> SamplingConfig:
        """A named preset (PRESETS), with some settings changed."""
        if name not in PRESETS:
            raise InputError(f"unknown sampling preset '{name}'; choose one of {', '.join(PRESETS)}")
        return replace(PRESETS[name], **changes)

    def guidance(self, editing: bool = False) -> float:
        """The guidance scale this run uses: the stated one, else the job's default."""
        if self.guidance_scale is not None:
            return float(self.guidance_scale)
        return EDIT_GUIDANCE if editing else GENERATE_GUIDANCE

    def refine_steps(self) -> int:
        """How many of the last steps refine the root's trajectory."""
        return max(1, math.ceil(self.refine_fraction * self.steps))

    def to_dict(self) -> dict:
        """Plain dict for JSON (report.json, the studio's results): the refinement by its name."""
        return {**asdict(self), "refinement": self.refinement.name}


# Named sampling settings (keytween generate --preset). "fast" takes 10 DDIM steps from t = 999 (trailing
# spacing): measured on built-in test clips, its motions lie 26 cm (mean joint distance) from the 100-step
# result from the same noise, against 40 cm for 10 leading-spaced steps and 24 cm for 20
# (docs/performance.md). Keyframes are met exactly at any step count.
PRESETS: dict[str, SamplingConfig] = {"default": SamplingConfig(), "fast": SamplingConfig(steps=10)}
