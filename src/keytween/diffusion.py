"""The noise schedule and DDIM step, apart from any network (diffusers' schedulers do the maths).

The model predicts the clean motion x0 (prediction_type "sample"); the schedule is cosine
(squaredcos_cap_v2) over T = 1000 training steps. Sampling loops live with the pipeline, where
refinement and imputation happen between the network call and the scheduler step.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch

from keytween.errors import InputError

PARAMETRIZATIONS: tuple[str, ...] = ("x0", "x0-skip", "x0-root-skip")
# Where a run of n sampling steps puts its timesteps (diffusers' timestep_spacing): "leading" is
# 0, T/n, ... (T - T/n), so the first step is at t = T - T/n; "trailing" is T - 1, T - 1 - T/n, ..., so the
# first step is from pure noise, as the sampler assumes (with few steps "leading" starts from noise at
# a t that still carries signal: at 10 steps t = 900, sqrt(alpha_bar) = 0.15).
TIMESTEP_SPACINGS: tuple[str, ...] = ("leading", "trailing")
# The absolute-layout channels that hold world quantities with a per-clip offset: the cumulative yaw
# (channel 0) and the root's world x, z (channels 1, 2). "x0-root-skip" routes only these through the skip.
ROOT_SKIP_CHANNELS = slice(0, 3)


@dataclass(frozen=True)
class DiffusionConfig:
    """What defines the forward process; saved beside every checkpoint."""

    num_train_timesteps: int = 1000
    beta_schedule: str = "squaredcos_cap_v2"
    prediction_type: str = "sample"  # what the scheduler is handed: always x0
    # How the network's output becomes x0: "x0" (the output is x0), "x0-skip" (x0 = sqrt(a_t) x_t +
    # sqrt(1 - a_t) output on every channel, as v-prediction's x0) or "x0-root-skip" (that skip on the
    # root's world channels only). Measured on the built-in corpus at 1000 steps: with either skip the
    # network left its output near 0 on the skipped channels, so DDIM kept the initial noise there
    # (final root path correlated 1.0 with it, jitter ~70,000 m/s^3); plain x0 does not have that
    # failure (docs/model-card.md).
    parametrization: str = "x0"

    def __post_init__(self) -> None:
        if self.parametrization not in PARAMETRIZATIONS:
            raise InputError(f"unknown parametrization '{self.parametrization}'; use {', '.join(PARAMETRIZATIONS)}")

    def to_dict(self) -> dict:
        """Plain dict for JSON."""
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> DiffusionConfig:
        """Inverse of to_dict(); configs saved before the parametrization was a setting predicted x0."""
        return cls(**{"parametrization": "x0", **values})


class NoiseSchedule:
    """Forward noising for training and DDIM schedulers for sampling."""

    def __init__(self, config: DiffusionConfig = DiffusionConfig()):
        from diffusers import DDIMScheduler

        self.config = config
        self._train = DDIMScheduler(
            num_train_timesteps=config.num_train_timesteps,
            beta_schedule=config.beta_schedule,
            prediction_type=config.prediction_type,
            clip_sample=False,
            set_alpha_to_one=True,
        )
        self.alphas_cumprod = self._train.alphas_cumprod.to(torch.float32)

    @property
    def num_train_timesteps(self) -> int:
        """T."""
        return self.config.num_train_timesteps

    def add_noise(self, clean: torch.Tensor, noise: torch.Tensor, timesteps: torch.Tensor) -> torch.Tensor:
        """x_t = sqrt(a_t) x0 + sqrt(1 - a_t) noise, per batch element; x0 is (batch, ...)."""
        alpha = self.alphas_cumprod.to(clean.device)[timesteps].view(-1, *([1] * (clean.dim() - 1)))
        return alpha.sqrt() * clean + (1 - alpha).sqrt() * noise

    def predict_clean(self, output: torch.Tensor, noisy: torch.Tensor, timesteps: torch.Tensor) -> torch.Tensor:
        """x0 from the network's output for x_t (batch, ...) at timesteps (batch,)."""
        if self.config.parametrization == "x0":
            return output
        alpha = self.alphas_cumprod.to(output.device)[timesteps].view(-1, *([1] * (output.dim() - 1)))
        skipped = alpha.sqrt().to(output.dtype) * noisy + (1 - alpha).sqrt().to(output.dtype) * output
        if self.config.parametrization == "x0-skip":
            return skipped
        return torch.cat([skipped[..., ROOT_SKIP_CHANNELS], output[..., ROOT_SKIP_CHANNELS.stop :]], dim=-1)

    def sample_timesteps(self, batch: int, generator: torch.Generator | None = None, device="cpu") -> torch.Tensor:
        """Uniform training timesteps in [0, T)."""
        return torch.randint(0, self.num_train_timesteps, (batch,), generator=generator).to(device)

    def sampler(self, steps: int, spacing: str = "leading"):
        """A DDIM scheduler set to `steps` sampling steps (1..T), spaced as TIMESTEP_SPACINGS says."""
        from diffusers import DDIMScheduler

        if not 1 <= steps <= self.num_train_timesteps:
            raise InputError(f"the number of sampling steps must be in 1..{self.num_train_timesteps}, got {steps}")
        if spacing not in TIMESTEP_SPACINGS:
            raise InputError(f"unknown timestep spacing '{spacing}'; use {', '.join(TIMESTEP_SPACINGS)}")
        scheduler = DDIMScheduler.from_config(self._train.config, timestep_spacing=spacing)
        scheduler.set_timesteps(steps)
        return scheduler
