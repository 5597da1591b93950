"""SamplingConfig and RefinementMode: the names users type, the parts they stand for, the defaults."""

import itertools

import pytest

from keytween.defaults import DEFAULT_SPACING, DEFAULT_STEPS, EDIT_GUIDANCE, GENERATE_GUIDANCE
from keytween.errors import InputError
from keytween.sampling import PRESETS, REFINEMENT_MODES, TRAJECTORY_WEIGHTINGS, RefinementMode, SamplingConfig


def test_every_name_parses_to_its_own_mode_and_back():
    modes = [RefinementMode.parse(name) for name in REFINEMENT_MODES]
    assert [mode.name for mode in modes] == list(REFINEMENT_MODES)
    assert len(set(modes)) == len(REFINEMENT_MODES)
    assert all(RefinementMode.parse(mode) is mode for mode in modes)


def test_the_names_say_what_runs():
    assert RefinementMode.parse("velocity-ratio") == RefinementMode("velocity-ratio", imputation=True)
    assert RefinementMode.parse("uniform") == RefinementMode("uniform", imputation=True)
    assert RefinementMode.parse("trajectory-uniform") == RefinementMode("uniform", imputation=False)
    assert RefinementMode.parse("trajectory-velocity-ratio") == RefinementMode("velocity-ratio")
    assert RefinementMode.parse("imputation") == RefinementMode(imputation=True)
    assert RefinementMode.parse("gradient") == RefinementMode(gradient=True)
    assert RefinementMode.parse("none") == RefinementMode()
    assert {name for name in REFINEMENT_MODES if RefinementMode.parse(name).exact} == {
        "imputation",
        "uniform",
        "velocity-ratio",
    }


def test_every_allowed_combination_has_a_name_and_the_others_are_refused():
    named = 0
    for trajectory, imputation, gradient in itertools.product(
        (None, *TRAJECTORY_WEIGHTINGS), (False, True), (False, True)
    ):
        if gradient and (imputation or trajectory is not None):
            with pytest.raises(InputError, match="gradient guidance runs alone"):
                RefinementMode(trajectory, imputation, gradient)
            continue
        mode = RefinementMode(trajectory, imputation, gradient)
        assert mode.name in REFINEMENT_MODES and RefinementMode.parse(mode.name) == mode
        named += 1
    assert named == len(REFINEMENT_MODES)
    with pytest.raises(InputError, match="weighting 'cubic'"):
        RefinementMode("cubic")
    for bad in ("magic", "trajectory-", "trajectory-none", "trajectory-trajectory-uniform", "", None, 3):
        with pytest.raises(InputError, match="unknown refinement"):
            RefinementMode.parse(bad)


def test_sampling_config_defaults_are_the_shared_ones():
    config = SamplingConfig()
    assert config.steps == DEFAULT_STEPS == 25 and DEFAULT_SPACING == "trailing"
    assert config.refinement.name == "velocity-ratio"
    assert config.guidance() == GENERATE_GUIDANCE and config.guidance(editing=True) == EDIT_GUIDANCE
    assert SamplingConfig(guidance_scale=3).guidance(editing=True) == 3.0
    assert SamplingConfig(refinement="uniform") == SamplingConfig(refinement=RefinementMode("uniform", True))
    assert config.to_dict() == {
        "steps": DEFAULT_STEPS,
        "guidance_scale": None,
        "refinement": "velocity-ratio",
        "refine_fraction": 0.2,
        "timestep_spacing": DEFAULT_SPACING,
        "falloff": 0.5,
    }
    assert SamplingConfig.preset("fast") == PRESETS["fast"] and PRESETS["fast"].timestep_spacing == "trailing"
    assert SamplingConfig.preset("fast", steps=4).steps == 4
    assert [SamplingConfig(steps=s, refine_fraction=0.2).refine_steps() for s in (1, 5, 6, 50)] == [1, 1, 2, 10]


@pytest.mark.parametrize(
    "changes,words",
    [
        ({"steps": 0}, "steps"),
        ({"steps": 2.5}, "steps"),
        ({"steps": True}, "steps"),
        ({"guidance_scale": -1.0}, "guidance"),
        ({"guidance_scale": float("nan")}, "guidance"),
        ({"guidance_scale": "2"}, "guidance"),
        ({"refinement": "magic"}, "unknown refinement"),
        ({"refine_fraction": 1.5}, "refine fraction"),
        ({"timestep_spacing": "linspace"}, "spacing"),
        ({"falloff": -0.1}, "falloff"),
        ({"falloff": float("inf")}, "falloff"),
        ({"falloff": "0.5"}, "falloff"),
        ({"refine_fraction": None}, "refine fraction"),
        ({"guidance_scale": False}, "guidance"),
    ],
)
def test_bad_settings_are_input_errors_naming_the_setting(changes, words):
    with pytest.raises(InputError, match=words):
        SamplingConfig(**changes)
    with pytest.raises(InputError, match="unknown sampling preset"):
        SamplingConfig.preset("slow")
