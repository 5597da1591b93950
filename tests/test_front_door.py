"""The front door: `import keytween` is cheap, its names are the library's, and the README's example runs."""

import re
import shutil
import subprocess
import sys
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

import keytween

README = Path(__file__).resolve().parents[1] / "README.md"


def test_import_keytween_loads_neither_torch_nor_the_model():
    code = "import sys, keytween; print(sorted(m for m in ('torch', 'numpy', 'keytween.pipeline') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_every_exported_name_is_the_library_s_own():
    from keytween.keyframe_file import load_keyframes
    from keytween.motion import Keyframes, Motion
    from keytween.pipeline import Generator, MotionGenerator
    from keytween.sampling import SamplingConfig

    assert keytween.MotionGenerator is MotionGenerator is Generator
    assert keytween.load_keyframes is load_keyframes and keytween.SamplingConfig is SamplingConfig
    assert keytween.Motion is Motion and keytween.Keyframes is Keyframes
    for name in keytween.__all__:
        assert getattr(keytween, name) is not None and name in dir(keytween)
    try:
        keytween.Nothing  # noqa: B018
    except AttributeError as error:
        assert "Nothing" in str(error)
    else:
        raise AssertionError("an unknown name must be an AttributeError")


@pytest.mark.slow
def test_the_readme_python_example_runs_as_written(tmp_path, monkeypatch):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    assert len(blocks) == 1 and blocks[0].startswith("import keytween\n")
    example = resources.files("keytween").joinpath("examples/walk_pick_sit.json")
    shutil.copyfile(str(example), tmp_path / "my_keyframes.json")
    monkeypatch.chdir(tmp_path)
    names: dict = {}
    exec(compile(blocks[0], str(README), "exec"), names)  # noqa: S102 - the README's own code
    result, edited, walk, moved = names["result"], names["edited"], names["walk"], names["moved"]
    stated = keytween.load_keyframes("my_keyframes.json")
    assert len(result.motions) == 3 and result.info.sampling.steps == 10
    for motion in result.motions:  # the shipped model meets the example's keyframes exactly
        assert (
            np.abs(motion.joints[stated.keyframes.frames] - stated.keyframes.positions)[
                stated.keyframes.joint_mask
            ].max()
            < 1e-4
        )
    assert keytween.Motion.load("walk.npz").num_frames == stated.length
    assert keytween.load_motion("walk.bvh").num_frames == stated.length
    assert np.abs(edited.joints[:40] - walk.joints[:40]).max() < 1e-4  # the locked frames
    assert np.abs(edited.joints[100, 0] - moved.positions[0, 0]).max() < 1e-4  # the moved pelvis


def test_every_shipped_model_meets_an_examples_keys_exactly():
    """Each model the package ships (SHIPPED_MODELS: default, procedural, vocabulary) loads by its name and
    meets a keyed pelvis and wrist exactly, in every sample."""
    from keytween.checkpoint import SHIPPED_MODELS
    from keytween.metrics import max_keyframe_error
    from keytween.motion import Keyframes
    from keytween.pipeline import MotionGenerator
    from keytween.sampling import SamplingConfig

    positions = np.zeros((2, 22, 3))
    positions[:, 0] = [[0.0, 0.9, 0.0], [0.3, 0.88, 1.2]]
    positions[1, 21] = [0.1, 1.3, 1.5]
    mask = np.zeros((2, 22), bool)
    mask[:, 0] = True
    mask[1, 21] = True
    keys = Keyframes(np.array([0, 59]), positions, mask)
    for name in SHIPPED_MODELS:
        result = MotionGenerator(name).generate(
            "a person walks forward and waves", keys, 60, num_samples=2, sampling=SamplingConfig(steps=5)
        )
        assert all(max_keyframe_error(m.joints, keys) < 1e-4 for m in result.motions), name
