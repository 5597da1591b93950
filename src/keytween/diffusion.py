"""The noise schedule and DDIM step, apart from any network.

The model predicts the clean motion x0 (prediction_type "sample"); the schedule is cosine
(squaredcos_cap_v2) over T = 1000 training steps. Sampling loops live with the pipeline, where
refinement and imputation happen between the network call and the scheduler step.

The arithmetic is diffusers' DDIMScheduler's (betas_for_alpha_bar, set_timesteps, step with eta = 0),
operation for operation, so results are bit-identical to it (tests/test_diffusion.py compares the two);
it is written out here because building that scheduler object, with diffusers' import, costs more
than half a second of a command's start, for a few dozen numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np
import torch

from keytween.config import JsonConfig
from keytween.defaults import DEFAULT_SPACING
from keytween.errors import InputError
from keytween.limits import MAX_STEPS
from keytween.sampling import TIMESTEP_SPACINGS
from keytween.settings import setting

BETA_SCHEDULES: tuple[str, ...] = ("squaredcos_cap_v2", "linear", "scaled_linear")


@dataclass(frozen=True)
class DiffusionConfig(JsonConfig):
    """What defines the forward process; saved beside every checkpoint."""

    KIND: ClassVar[str] = "diffusion"

    num_train_timesteps: int = setting(1000, "T, the training timesteps of the noise schedule", low=1, high=MAX_STEPS)
    beta_schedule: str = setting("squaredcos_cap_v2", f"the noise schedule's betas: {', '.join(BETA_SCHEDULES)}")
    prediction_type: str = setting("sample", "what the network predicts: sample (x0, the clean motion) is the one kind")


# diffusers' defaults for the linear schedules and for the cosine schedule's largest beta.
LINEAR_BETAS = (0.0001, 0.02)
MAX_COSINE_BETA = 0.999


def betas(schedule: str, num_train_timesteps: int) -> torch.Tensor:
    """The (T,) float32 betas of a beta schedule (BETA_SCHEDULES), as diffusers computes them."""
    if schedule == "squaredcos_cap_v2":  # GLIDE's cosine schedule, in float64 then rounded once

        def alpha_bar(t: float) -> float:
            return math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2

        values = [
            min(1 - alpha_bar((i + 1) / num_train_timesteps) / alpha_bar(i / num_train_timesteps), MAX_COSINE_BETA)
            for i in range(num_train_timesteps)
        ]
        return torch.tensor(values, dtype=torch.float32)
    start, end = LINEAR_BETAS
    if schedule == "linear":
        return torch.linspace(start, end, num_train_timesteps, dtype=torch.float32)
    if schedule == "scaled_linear":
        return torch.linspace(start**0.5, end**0.5, num_train_timesteps, dtype=torch.float32) ** 2
    raise InputError(f"unknown beta schedule '{schedule}'; use {', '.join(BETA_SCHEDULES)}")


def timestep_run(steps: int, num_train_timesteps: int, spacing: str) -> torch.Tensor:
    """The (steps,) int64 timesteps of a sampling run, from the noisiest down, spaced as TIMESTEP_SPACINGS says."""
    if spacing == "leading":
        ratio = num_train_timesteps // steps
        timesteps = (np.arange(0, steps) * ratio).round()[::-1].copy().astype(np.int64)
    else:
        timesteps = np.round(np.arange(num_train_timesteps, 0, -num_train_timesteps / steps)).astype(np.int64) - 1
    return torch.from_numpy(timesteps)


class DDIMStep(NamedTuple):
    """One DDIM step's result: x_{t-1} (prev_sample) and the x0 it moved towards."""

    prev_sample: torch.Tensor
    pred_original_sample: torch.Tensor


@dataclass(frozen=True)
class SamplerSettings:
    """What a DDIMSampler was made with (read as `sampler.config`, the name diffusers' schedulers use)."""

    num_train_timesteps: int
    timestep_spacing: str


class DDIMSampler:
    """Deterministic DDIM (eta = 0) over one run of sampling steps, for a model that predicts x0.

    `timesteps` (steps,) from the noisiest down; step() takes x̂0 and x_t and returns x_{t-1}:
    x_{t-1} = sqrt(a_prev) x̂0 + sqrt(1 - a_prev) (x_t - sqrt(a_t) x̂0) / sqrt(1 - a_t), with a = alpha_bar and
    a_prev = 1 past the last step (set_alpha_to_one)."""

    def __init__(self, alphas_cumprod: torch.Tensor, steps: int, spacing: str):
        num_train_timesteps = len(alphas_cumprod)
        self.config = SamplerSettings(num_train_timesteps, spacing)
        self.alphas_cumprod = alphas_cumprod
        self.final_alpha_cumprod = torch.tensor(1.0)
        self.num_inference_steps = steps
        self.timesteps = timestep_run(steps, num_train_timesteps, spacing)

    def step(self, model_output: torch.Tensor, timestep: int | torch.Tensor, sample: torch.Tensor) -> DDIMStep:
        """x_{t-1} from the model's x̂0 (model_output) and x_t (sample), both (batch, ...)."""
        previous = timestep - self.config.num_train_timesteps // self.num_inference_steps
        alpha = self.alphas_cumprod[timestep]
        alpha_prev = self.alphas_cumprod[previous] if previous >= 0 else self.final_alpha_cumprod
        epsilon = (sample - alpha ** (0.5) * model_output) / (1 - alpha) ** (0.5)
        direction = (1 - alpha_prev) ** (0.5) * epsilon
        return DDIMStep(alpha_prev ** (0.5) * model_output + direction, model_output)


class NoiseSchedule:
    """Forward noising for training and DDIM samplers for sampling."""

    def __init__(self, config: DiffusionConfig = DiffusionConfig()):
        if config.prediction_type != "sample":
            raise InputError(
                f"prediction type '{config.prediction_type}' is not supported; keytween's models predict x0"
            )
        self.config = config
        self.alphas_cumprod = torch.cumprod(1.0 - betas(config.beta_schedule, config.num_train_timesteps), dim=0)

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

    def sampler(self, steps: int, spacing: str = DEFAULT_SPACING) -> DDIMSampler:
        """A DDIM sampler set to `steps` sampling steps (1..T), spaced as TIMESTEP_SPACINGS says."""
        if not 1 <= steps <= self.num_train_timesteps:
            raise InputError(f"the number of sampling steps must be in 1..{self.num_train_timesteps}, got {steps}")
        if spacing not in TIMESTEP_SPACINGS:
            raise InputError(f"unknown timestep spacing '{spacing}'; use {', '.join(TIMESTEP_SPACINGS)}")
        return DDIMSampler(self.alphas_cumprod, steps, spacing)
