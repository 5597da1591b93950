"""The noise schedule and DDIM step, apart from any network (diffusers' schedulers do the maths).

The model predicts the clean motion x0 (prediction_type "sample"); the schedule is cosine
(squaredcos_cap_v2) over T = 1000 training steps. Sampling loops live with the pipeline, where
refinement and imputation happen between the network call and the scheduler step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch

from keytween.config import JsonConfig
from keytween.defaults import DEFAULT_SPACING
from keytween.errors import InputError
from keytween.sampling import TIMESTEP_SPACINGS


@dataclass(frozen=True)
class DiffusionConfig(JsonConfig):
    """What defines the forward process; saved beside every checkpoint."""

    KIND: ClassVar[str] = "diffusion"

    num_train_timesteps: int = 1000
    beta_schedule: str = "squaredcos_cap_v2"
    prediction_type: str = "sample"  # what the scheduler is handed: always x0, the network's output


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
        """x0 from the network's output for x_t (batch, ...) at timesteps (batch,): the output itself."""
        return output

    def sample_timesteps(self, batch: int, generator: torch.Generator | None = None, device="cpu") -> torch.Tensor:
        """Uniform training timesteps in [0, T)."""
        return torch.randint(0, self.num_train_timesteps, (batch,), generator=generator).to(device)

    def sampler(self, steps: int, spacing: str = DEFAULT_SPACING):
        """A DDIM scheduler set to `steps` sampling steps (1..T), spaced as TIMESTEP_SPACINGS says."""
        from diffusers import DDIMScheduler

        if not 1 <= steps <= self.num_train_timesteps:
            raise InputError(f"the number of sampling steps must be in 1..{self.num_train_timesteps}, got {steps}")
        if spacing not in TIMESTEP_SPACINGS:
            raise InputError(f"unknown timestep spacing '{spacing}'; use {', '.join(TIMESTEP_SPACINGS)}")
        scheduler = DDIMScheduler.from_config(self._train.config, timestep_spacing=spacing)
        scheduler.set_timesteps(steps)
        return scheduler
