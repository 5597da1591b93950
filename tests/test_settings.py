"""One definition per setting (keytween.settings): the command line and the studio enforce each field's bound
from it (exit code 2 and one line; HTTP 422), values around every bound are accepted exactly when inside it,
the two share the defaults, configs read from disk are checked by it, and the generated files
(docs/settings.md, the keyframe file's JSON Schema) are what the definitions make now."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from keytween.checkpoint import CONFIG_FILE, shipped_model_path
from keytween.cli import build_parser, main
from keytween.errors import InputError
from keytween.sampling import SamplingConfig
from keytween.settings import Spec, spec, specs
from keytween.settings.keyframes import file_schema_text
from keytween.settings.options import check_options
from keytween.settings.run import STUDIO, CleanupSettings, EditSettings, GenerateSettings, ServeSettings
from keytween.settings.table import options_of_settings, settings_markdown
from keytween.training import TrainConfig

ROOT = Path(__file__).parents[1]
CONFIGS = {config.__name__: config for config in (SamplingConfig, GenerateSettings, EditSettings, ServeSettings,
                                                  TrainConfig, CleanupSettings)}  # fmt: skip
# Each command's words before the option under test: everything else it needs, good; checks run before any work.
COMMANDS = {
    "generate": ["generate", "--text", "a person walks", "--out", "{out}"],
    "edit": ["edit", "--motion", "missing.npz", "--out", "{out}"],
    "train": ["train", "--out", "{out}"],
    "serve": ["serve", "--results", "{out}"],
    "demo": ["demo", "--out", "{out}"],  # runs generate, which checks
    "cleanup": ["cleanup", "missing.npz", "{out}.npz"],
}


def numeric_options() -> list[tuple[str, Spec]]:
    """(command, Spec) of every command-line option made from a numeric field with a bound."""
    commands = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    found = []
    for command, parser in commands.choices.items():
        for action in parser._actions:
            tag = getattr(action, "setting", None)
            if tag is None:
                continue
            field = spec(CONFIGS[tag[0]], tag[1])
            if field.kind in (int, float) and (field.setting.low is not None or field.setting.high is not None):
                found.append((command, field))
    return found


OPTIONS = numeric_options()


def inside(field: Spec, value: float, profile=None) -> bool:
    """Whether value lies in the field's bound (a profile's where it caps the field), by the bound's own terms."""
    s = (field if profile is None else spec(field.config, field.name, profile)).setting
    if s.low is not None and (value <= s.low if s.low_open else value < s.low):
        return False
    return not (s.high is not None and (value >= s.high if s.high_open else value > s.high))


def near_bounds(field: Spec, profile=None) -> st.SearchStrategy:
    """Values at, just inside and just outside each bound of the field."""
    s = (field if profile is None else spec(field.config, field.name, profile)).setting
    bounds = [bound for bound in (s.low, s.high) if bound is not None]
    if field.kind is int:
        return st.sampled_from(bounds).flatmap(lambda b: st.integers(int(b) - 3, int(b) + 3))
    nudged = st.sampled_from(bounds).flatmap(
        lambda b: st.sampled_from([b, math.nextafter(b, math.inf), math.nextafter(b, -math.inf)])
    )
    return nudged | st.sampled_from(bounds).flatmap(lambda b: st.floats(b - 1, b + 1, allow_nan=False))


def test_every_command_line_bound_is_an_option_of_the_schema():
    # The options the commands take for these fields are the ones made from the settings (none left by hand).
    assert {(command, field.name) for command, field in OPTIONS} >= {
        ("generate", "steps"), ("generate", "samples"), ("generate", "seed"), ("generate", "length"),
        ("generate", "guidance_scale"), ("edit", "steps"), ("edit", "window"), ("edit", "falloff"),
        ("edit", "fixed_point_iters"), ("train", "learning_rate"), ("train", "batch_size"), ("train", "ema_decay"),
        ("train", "velocity_weight"), ("serve", "port"), ("serve", "quota_mb"), ("serve", "keep_days"),
        ("cleanup", "smoothing"), ("cleanup", "max_jerk"), ("cleanup", "floor"),
    }  # fmt: skip


@pytest.mark.parametrize("command,field", OPTIONS, ids=[f"{c}-{f.name}" for c, f in OPTIONS])
def test_each_bound_is_enforced_on_the_command_line(command, field, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    s = field.setting
    outside = []
    if s.low is not None:
        outside.append(s.low if s.low_open else (s.low - 1 if field.kind is int else math.nextafter(s.low, -math.inf)))
    if s.high is not None:
        outside.append(s.high if s.high_open else (s.high + 1 if field.kind is int else s.high * (1 + 1e-9) + 1e-9))
    for value in outside:
        words = [word.format(out=str(tmp_path / "out")) for word in COMMANDS[command]]
        code = main([*words, f"{field.option}={value!r}"])
        err = capsys.readouterr().err
        assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
        assert field.option in err and field.bounds() in err, err


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_values_around_each_bound_are_accepted_exactly_inside_it(data):
    command, field = data.draw(st.sampled_from(OPTIONS))
    value = data.draw(near_bounds(field))
    args = argparse.Namespace(**{field.name: value})
    if inside(field, value):
        check_options(args, field.config, (field.name,))
        assert getattr(args, field.name) == value
    else:
        with pytest.raises(InputError, match=field.option):
            check_options(args, field.config, (field.name,))


# The studio's request fields made from settings: (request model, field, config, setting).
STUDIO_FIELDS = [
    ("GenerateRequest", "steps", SamplingConfig, "steps"),
    ("GenerateRequest", "samples", GenerateSettings, "samples"),
    ("GenerateRequest", "seed", GenerateSettings, "seed"),
    ("GenerateRequest", "guidance_scale", SamplingConfig, "guidance_scale"),
    ("GenerateRequest", "length", GenerateSettings, "length"),
    ("EditRequest", "steps", SamplingConfig, "steps"),
    ("EditRequest", "fixed_point_iters", EditSettings, "fixed_point_iters"),
    ("EditRequest", "window", EditSettings, "window"),
    ("EditRequest", "guidance_scale", SamplingConfig, "guidance_scale"),
]


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_the_studio_reads_the_same_bounds_with_its_profile(data):
    pydantic = pytest.importorskip("pydantic")
    from keytween.studio import schemas

    request, name, config, setting_name = data.draw(st.sampled_from(STUDIO_FIELDS))
    field = spec(config, setting_name)
    value = data.draw(near_bounds(field, STUDIO))
    model = getattr(schemas, request)
    body = {name: value} | ({"result_id": "r"} if request == "EditRequest" else {})
    if inside(field, value, STUDIO):
        assert getattr(model.model_validate(body), name) == value
    else:
        with pytest.raises(pydantic.ValidationError):
            model.model_validate(body)


@pytest.fixture(scope="module")
def studio(tmp_path_factory):
    pytest.importorskip("fastapi")
    from fastapi.testclient import TestClient

    from keytween.studio.app import create_app

    def no_model():
        raise AssertionError("a request refused for its settings must not load the model")

    app = create_app(no_model, tmp_path_factory.mktemp("studio"), library=list)
    with TestClient(app, base_url="http://127.0.0.1:8000") as client:
        yield client


@pytest.mark.parametrize("request_name,name,config,setting_name", STUDIO_FIELDS)
def test_each_bound_is_enforced_by_the_studio(studio, request_name, name, config, setting_name):
    field = spec(config, setting_name, STUDIO)
    path = "/api/generate" if request_name == "GenerateRequest" else "/api/edit"
    s = field.setting
    outside = [s.high + 1 if field.kind is int else s.high * 1.01 + 0.01]
    if s.low is not None:
        outside.append(s.low - 1 if field.kind is int else s.low - 0.01)
    for value in outside:
        body = {name: value} | ({"result_id": "r"} if request_name == "EditRequest" else {})
        answer = studio.post(path, json=body)
        assert answer.status_code == 422 and name in answer.json()["detail"], answer.text


def test_studio_and_command_line_defaults_are_the_same():
    pytest.importorskip("pydantic")
    from keytween.studio.schemas import EditRequest, GenerateRequest

    generate = build_parser("generate").parse_args(["generate", "--out", "o"])
    edit = build_parser("edit").parse_args(["edit", "--motion", "m.npz", "--out", "o"])
    studio_generate, studio_edit = GenerateRequest(), EditRequest(result_id="r")
    sampling = SamplingConfig()
    assert studio_generate.steps == studio_edit.steps == sampling.steps == 25  # the CLI's --steps default
    assert studio_generate.samples == generate.samples == GenerateSettings().samples
    assert studio_generate.seed == generate.seed == GenerateSettings().seed
    assert studio_generate.refinement == generate.refinement == sampling.refinement.name
    assert studio_generate.guidance_scale == sampling.guidance()
    assert studio_edit.guidance_scale == sampling.guidance(editing=True)
    for name in ("mode", "window", "fixed_point_iters"):
        assert getattr(studio_edit, name) == getattr(edit, name) == getattr(EditSettings(), name)
    # The studio's caps are the STUDIO profile's, and tighter than the command line's.
    caps = [limit.le for limit in GenerateRequest.model_fields["steps"].metadata if hasattr(limit, "le")]
    assert caps == [STUDIO.caps[("SamplingConfig", "steps")]] == [200]
    assert spec(SamplingConfig, "steps").setting.high == 1000


def test_profiles_only_tighten_bounds():
    for (config_name, name), cap in STUDIO.caps.items():
        high = specs(CONFIGS[config_name])[name].setting.high
        assert high is None or cap <= high
    with pytest.raises(ValueError, match="only tighten"):
        spec(SamplingConfig, "steps").setting.capped(5000)


# ------------------------------------------------------------------------- configs read from disk
BAD_MODEL_CONFIGS = [
    ({"model": {"heads": 0}}, "heads"),
    ({"model": {"heads": 3}}, "heads"),
    ({"model": {"channels": "abc"}}, "channels"),
    ({"model": {"channels": 0}}, "channels"),
    ({"model": {"channels": 200000}}, "channels"),
    ({"model": {"channel_mults": []}}, "level"),
    ({"model": {"kernel_size": 4}}, "odd"),
    ({"model": {"local_guidance": "yes"}}, "local_guidance"),
    ({"diffusion": {"num_train_timesteps": -5}}, "num_train_timesteps"),
    ({"fps": "abc"}, "fps"),
    ({"fps": 0}, "fps"),
    ({"fps": 1e308}, "fps"),
    ({"step": -1}, "step"),
]


def bad_model(tmp_path: Path, change: dict) -> Path:
    """The shipped model's config.json with a change (the weights are never read: the config is refused first)."""
    folder = tmp_path / "model"
    folder.mkdir()
    config = json.loads((shipped_model_path() / CONFIG_FILE).read_text())
    for key, value in change.items():
        config[key] = {**config[key], **value} if isinstance(value, dict) else value
    (folder / CONFIG_FILE).write_text(json.dumps(config))
    return folder


@pytest.mark.parametrize("change,words", BAD_MODEL_CONFIGS, ids=[words for _, words in BAD_MODEL_CONFIGS])
def test_model_configs_are_checked_by_the_schema(tmp_path, capsys, change, words):
    folder = bad_model(tmp_path, change)
    code = main(["generate", "--text", "walk", "--length", "40", "--model", str(folder), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert words in err and CONFIG_FILE in err, err


def test_training_configs_read_from_disk_are_checked(tmp_path):
    good = TrainConfig().to_dict()
    for key, value in (("learning_rate", 1e308), ("batch_size", 0), ("ema_decay", 1.0), ("data", "builtin"),
                       ("seed", -1), ("text_drop", 2.0), ("fps", "20")):  # fmt: skip
        if key == "data":  # one source as a string is read as a list of one
            assert TrainConfig.from_dict({**good, key: value}).data == ("builtin",)
            continue
        with pytest.raises(InputError, match=key):
            TrainConfig.from_dict({**good, key: value})


# ------------------------------------------------------------------------------ generated files
def test_the_settings_table_is_current():
    assert (ROOT / "docs" / "settings.md").read_text() == settings_markdown(), "run python tools/settings_table.py"


def test_the_keyframe_json_schema_is_made_from_the_model():
    shipped = ROOT / "src" / "keytween" / "schemas" / "keyframes.schema.json"
    assert shipped.read_text() == file_schema_text(), "run python tools/settings_table.py"


def test_the_table_names_every_option_made_from_a_setting():
    table = settings_markdown()
    for (config_name, name), option in options_of_settings().items():
        assert f"| `{name}` | {option} |" in table, (config_name, name)
    for found in specs(SamplingConfig).values():
        assert found.help in table
