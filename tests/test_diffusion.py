import pytest
import torch

from keytween.diffusion import DiffusionConfig, NoiseSchedule
from keytween.errors import InputError


def test_cosine_schedule_and_noising():
    schedule = NoiseSchedule()
    alphas = schedule.alphas_cumprod
    assert len(alphas) == 1000 and (alphas[1:] < alphas[:-1]).all()
    assert alphas[0] > 0.999 and alphas[-1] < 1e-3
    clean, noise = torch.randn(4, 10, 263), torch.randn(4, 10, 263)
    noisy = schedule.add_noise(clean, noise, torch.tensor([0, 0, 999, 999]))
    assert (noisy[:2] - clean[:2]).abs().max() < 0.05
    assert (noisy[2:] - noise[2:]).abs().max() < 0.05
    t = schedule.sample_timesteps(1000, torch.Generator().manual_seed(0))
    assert t.min() >= 0 and t.max() < 1000 and len(t.unique()) > 500


@pytest.mark.parametrize("steps", [1, 10, 50, 1000])
def test_ddim_with_a_perfect_x0_predictor_lands_on_x0(steps):
    schedule = NoiseSchedule(DiffusionConfig())
    target = torch.randn(2, 16, 8)
    sampler = schedule.sampler(steps)
    sample = torch.randn_like(target)
    for t in sampler.timesteps:
        sample = sampler.step(target, t, sample).prev_sample
    assert (sample - target).abs().max() < 1e-4
    assert len(sampler.timesteps) == steps


def test_bad_step_counts():
    schedule = NoiseSchedule()
    with pytest.raises(InputError, match="1..1000"):
        schedule.sampler(0)
    with pytest.raises(InputError, match="1..1000"):
        schedule.sampler(1001)
