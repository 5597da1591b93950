"""Checkpoint formats: the current one, format 1 read when it uses no retired setting, others refused."""

import json
import re
import shutil
from importlib import resources
from pathlib import Path

import pytest
import torch

from keytween.checkpoint import FORMAT_VERSION, RETIRED_SETTINGS, load_model, read_config, resolve
from keytween.cli import main
from keytween.errors import CheckpointError

ASSETS = Path(str(resources.files("keytween"))) / "assets"


def _as_format_1(folder: Path, model: dict | None = None, diffusion: dict | None = None, train: dict | None = None):
    """Rewrite a checkpoint's config.json as format 1 wrote it (the retired settings stated with their kept
    values), with some settings changed (None as a value: left out)."""
    file = folder / "config.json"
    config = json.loads(file.read_text())
    config["format"] = 1
    for section, key, kept, _, _ in RETIRED_SETTINGS:
        config[section][key] = kept
    for section, changes in (("model", model), ("diffusion", diffusion), ("train", train)):
        for key, value in (changes or {}).items():
            if value is None:
                config[section].pop(key, None)
            else:
                config[section][key] = value
    file.write_text(json.dumps(config))


@pytest.fixture
def old(tiny_model, tmp_path) -> Path:
    """A copy of the tiny model's checkpoint, to rewrite."""
    copy = tmp_path / "old"
    shutil.copytree(resolve(tiny_model), copy)
    return copy


def test_the_shipped_models_and_evaluators_use_no_retired_setting():
    retired = {key for _, key, _, _, _ in RETIRED_SETTINGS}
    from keytween.checkpoint import SHIPPED_MODELS

    for name in (Path(folder).name for folder in SHIPPED_MODELS.values()):
        saved = json.loads((ASSETS / name / "config.json").read_text())
        assert (ASSETS / name / "LICENSE.md").is_file()
        assert saved["format"] == FORMAT_VERSION
        assert not retired & (set(saved["model"]) | set(saved["diffusion"]))
        assert read_config(ASSETS / name) == saved
    for folder in ASSETS.glob("evaluator*"):
        assert not retired & set(json.loads((folder / "config.json").read_text()))


@pytest.mark.slow
def test_a_format_1_checkpoint_with_the_kept_values_loads_as_it_did(tiny_model, old):
    _as_format_1(old, train={"ema_warmup": None, "velocity_weight": None})
    current, upgraded = load_model(tiny_model), load_model(old)
    assert upgraded.model_config == current.model_config and upgraded.diffusion_config == current.diffusion_config
    for key, value in current.model.state_dict().items():
        assert torch.equal(upgraded.model.state_dict()[key], value)
    # A run saved before a training term existed trained without it, and resumes so.
    train = read_config(old)["train"]
    assert train["ema_warmup"] is False and train["velocity_weight"] == 0.0
    assert read_config(resolve(tiny_model))["train"]["ema_warmup"] is True


@pytest.mark.parametrize(
    "changes,named",
    [
        ({"model": {"norm": "group"}}, "model setting norm='group'"),
        ({"model": {"norm": None}}, "norm='group' (by leaving it out)"),  # saved before norm was a setting
        ({"model": {"output_norm": True}}, "output_norm=True"),
        ({"model": {"input_skip": True}}, "input_skip=True"),
        ({"diffusion": {"parametrization": "x0-skip"}}, "parametrization='x0-skip'"),
        ({"diffusion": {"parametrization": "x0-root-skip"}}, "parametrization='x0-root-skip'"),
    ],
)
def test_a_checkpoint_using_a_retired_setting_is_refused_naming_it(old, changes, named):
    _as_format_1(old, **changes)
    with pytest.raises(CheckpointError, match="format 1") as error:
        load_model(old)
    assert named in str(error.value) and "config.json" in str(error.value)


@pytest.mark.parametrize("version", [0, 3, "1", None])
def test_another_format_is_refused_naming_its_version(old, version):
    config = json.loads((old / "config.json").read_text())
    config["format"] = version
    (old / "config.json").write_text(json.dumps(config))
    stated = "?" if version is None else repr(version)
    with pytest.raises(CheckpointError, match=re.escape(f"checkpoint format {stated} is not")):
        load_model(old)


def test_a_retired_setting_in_the_current_format_is_an_unknown_setting(old):
    config = json.loads((old / "config.json").read_text())
    config["model"]["input_skip"] = False
    (old / "config.json").write_text(json.dumps(config))
    with pytest.raises(CheckpointError, match=r"unknown model settings \['input_skip'\]"):
        load_model(old)


def test_the_cli_says_it_in_one_line_with_exit_2(old, tmp_path, capsys):
    _as_format_1(old, model={"input_skip": True})
    out = tmp_path / "out"
    code = main(
        [
            "generate",
            "--model",
            str(old),
            "--text",
            "a person walks",
            "--length",
            "20",
            "--out",
            str(out),
            "--video",
            "none",
            "--quiet",
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert "format 1" in err and "input_skip=True" in err
    assert not out.exists() or not any(out.iterdir())


def test_save_pretrained_and_from_pretrained_round_trip(tiny_model, tmp_path):
    """A generator saved with save_pretrained loads back with from_pretrained and samples the same motion."""
    from keytween.errors import InputError
    from keytween.pipeline import MotionGenerator
    from keytween.sampling import SamplingConfig

    first = MotionGenerator.from_pretrained(tiny_model)
    saved = first.save_pretrained(tmp_path / "mine")
    assert sorted(p.name for p in saved.iterdir()) == ["config.json", "model.safetensors"]
    again = MotionGenerator.from_pretrained(saved)
    sampling = SamplingConfig(steps=3)
    one = first.generate("a person walks", None, 40, seed=4, sampling=sampling).motions[0].joints
    other = again.generate("a person walks", None, 40, seed=4, sampling=sampling).motions[0].joints
    assert (one == other).all()
    with pytest.raises(InputError, match="already exists"):
        first.save_pretrained(saved)
    assert MotionGenerator.from_pretrained("procedural").loaded.path.name == "model-procedural"
