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


@pytest.mark.slow
@pytest.mark.parametrize("spacing", ["leading", "trailing"])
@pytest.mark.parametrize("steps", [1, 3, 7, 25, 50, 333, 1000])
def test_ddim_is_bit_identical_to_diffusers(steps, spacing):
    from diffusers import DDIMScheduler

    config = DiffusionConfig()
    theirs = DDIMScheduler(
        num_train_timesteps=config.num_train_timesteps,
        beta_schedule=config.beta_schedule,
        prediction_type=config.prediction_type,
        clip_sample=False,
        set_alpha_to_one=True,
        timestep_spacing=spacing,
    )
    theirs.set_timesteps(steps)
    schedule = NoiseSchedule(config)
    ours = schedule.sampler(steps, spacing)
    assert torch.equal(schedule.alphas_cumprod, theirs.alphas_cumprod)
    assert torch.equal(ours.timesteps, theirs.timesteps)
    generator = torch.Generator().manual_seed(steps)
    sample = torch.randn(3, 40, 263, generator=generator)
    expected = sample.clone()
    for index, t in enumerate(ours.timesteps):
        clean = torch.randn(3, 40, 263, generator=generator)
        timestep = t if index % 2 else int(t)  # the pipeline passes tensors, the edit's inversion ints
        sample = ours.step(clean, timestep, sample).prev_sample
        expected = theirs.step(clean, timestep, expected).prev_sample
        assert torch.equal(sample, expected)


@pytest.mark.slow
@pytest.mark.parametrize("schedule_name", ["linear", "scaled_linear"])
def test_linear_schedules_match_diffusers(schedule_name):
    from diffusers import DDIMScheduler

    theirs = DDIMScheduler(beta_schedule=schedule_name, prediction_type="sample", clip_sample=False)
    ours = NoiseSchedule(DiffusionConfig(beta_schedule=schedule_name))
    assert torch.equal(ours.alphas_cumprod, theirs.alphas_cumprod)


def test_unknown_schedules_are_refused():
    with pytest.raises(InputError, match="beta schedule"):
        NoiseSchedule(DiffusionConfig(beta_schedule="sigmoid"))
    with pytest.raises(InputError, match="prediction type"):
        NoiseSchedule(DiffusionConfig(prediction_type="epsilon"))
