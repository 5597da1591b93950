from pathlib import Path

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


def test_retired_settings_name_themselves_and_kept_values_still_load():
    import json
    from importlib import resources

    from keytween.model import ModelConfig

    for name in ("model", "model-procedural"):
        saved = json.loads((Path(str(resources.files("keytween"))) / "assets" / name / "config.json").read_text())
        assert saved["diffusion"]["parametrization"] == "x0" and saved["model"]["norm"] == "layer"
        assert DiffusionConfig.from_dict(saved["diffusion"]) == DiffusionConfig()
        ModelConfig.from_dict(saved["model"])
    with pytest.raises(InputError, match="parametrization='x0-skip' was retired"):
        DiffusionConfig.from_dict({"parametrization": "x0-skip"})
    with pytest.raises(InputError, match="norm='group' was retired"):
        ModelConfig.from_dict({"norm": "group", "output_norm": False})
    with pytest.raises(InputError, match="input_skip=True was retired"):
        ModelConfig.from_dict({"input_skip": True, "norm": "layer", "output_norm": False})
    with pytest.raises(InputError, match="output_norm=True was retired"):
        ModelConfig.from_dict({"channels": 16})  # saved before the settings existed: GroupNorm at the output


def test_an_old_checkpoint_is_a_checkpoint_error_naming_the_setting(tmp_path):
    import json
    import shutil

    from keytween.checkpoint import CheckpointError, load_model
    from keytween.pipeline import default_model_path

    old = tmp_path / "old"
    shutil.copytree(default_model_path(), old)
    config = json.loads((old / "config.json").read_text())
    config["model"]["input_skip"] = True
    (old / "config.json").write_text(json.dumps(config))
    with pytest.raises(CheckpointError, match="input_skip=True was retired"):
        load_model(old)
