"""keytween: text- and keyframe-guided human motion generation that meets every keyframe exactly.

    import keytween

    generator = keytween.MotionGenerator()  # the shipped model
    stated = keytween.load_keyframes("my_keyframes.json")
    result = generator.generate(stated.text, stated.keyframes, length=stated.length, num_samples=3)
    result.motions[0].save("walk.npz")

The names below are imported when first used, so `import keytween` loads neither torch nor the model.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from keytween.errors import CheckpointError, InputError

# Public name -> the module that defines it.
_EXPORTS: dict[str, str] = {
    "MotionGenerator": "keytween.pipeline",
    "GenerationResult": "keytween.pipeline",
    "GenerationInfo": "keytween.pipeline",
    "SamplingConfig": "keytween.sampling",
    "Motion": "keytween.motion",
    "Keyframes": "keytween.motion",
    "KeyframeFile": "keytween.keyframe_file",
    "load_keyframes": "keytween.keyframe_file",
    "save_keyframes": "keytween.keyframe_file",
    "load_motion": "keytween.io",
    "save_motion": "keytween.io",
    "render_motion": "keytween.render",
    "Skeleton": "keytween.skeleton",
    "SolveConfig": "keytween.solve",
}

__all__ = [
    "CheckpointError", "GenerationInfo", "GenerationResult", "InputError", "KeyframeFile", "Keyframes", "Motion",
    "MotionGenerator", "SamplingConfig", "Skeleton", "SolveConfig", "__version__", "load_keyframes", "load_motion",
    "render_motion", "save_keyframes", "save_motion",
]  # fmt: skip

if TYPE_CHECKING:
    from keytween.io import load_motion, save_motion
    from keytween.keyframe_file import KeyframeFile, load_keyframes, save_keyframes
    from keytween.motion import Keyframes, Motion
    from keytween.pipeline import GenerationInfo, GenerationResult, MotionGenerator
    from keytween.render import render_motion
    from keytween.sampling import SamplingConfig
    from keytween.skeleton import Skeleton
    from keytween.solve import SolveConfig

    __version__: str


def __getattr__(name: str):
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            value = version("keytween")
        except PackageNotFoundError:  # running from a source tree that is not installed
            value = "0.0.0+unknown"
    elif name in _EXPORTS:
        if name == "render_motion":
            from keytween.extras import require

            require("video", "keytween.render_motion")
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
    else:
        raise AttributeError(f"module 'keytween' has no attribute '{name}'")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
