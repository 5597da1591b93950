"""An evaluator's settings (`EvaluatorConfig`, saved as config.json beside its weights), the names of its
files, the input constants every part of it shares, and where the shipped evaluators lie."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from keytween.config import JsonConfig
from keytween.errors import InputError
from keytween.features import CONTACT, RIC, ROOT_XZ, ROOT_Y, ROOT_YAW, ROT, VEL

FORMAT_VERSION = 1
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "evaluator.safetensors"
NORMALIZER_FILE = "normalizer.safetensors"
METRICS_FILE = "metrics.jsonl"
# Feature channels the motion encoder reads: all but the foot contacts (see the package docstring).
INPUT_CHANNELS = CONTACT.start
# Two stride-2 convolutions: a clip of n feature rows becomes ceil(ceil(n / 2) / 2) tokens.
DOWNSAMPLE_STAGES = 2
# The shortest clip that embeds: 8 joint frames (0.4 s at 20 fps), 2 tokens after downsampling.
MIN_MOTION_FRAMES = 8
# SS Similarity widens shorter segments to this duration, and training crops are at least this long.
MIN_SEGMENT_SECONDS = 1.0
ENCODE_BATCH = 64
# HumanML3D's feature groups, each normalised with one std.
FEATURE_GROUPS = (slice(ROOT_YAW, ROOT_YAW + 1), ROOT_XZ, slice(ROOT_Y, ROOT_Y + 1), RIC, ROT, VEL, CONTACT)


@dataclass(frozen=True)
class EvaluatorConfig(JsonConfig):
    """Architecture and training settings of an evaluator; saved as config.json beside its weights."""

    KIND: ClassVar[str] = "evaluator"

    data: str = "builtin"
    fps: float = 20.0
    text_encoder: str = "minilm"
    text_dim: int = 384
    width: int = 256
    latent_dim: int = 256
    motion_layers: int = 2
    text_layers: int = 1
    heads: int = 4
    ff_dim: int = 512
    dropout: float = 0.1
    temperature: float = 0.1
    similarity_threshold: float = 0.8
    # 800 steps of 64 pairs (8 epochs of the built-in corpus) take about 9 minutes on one CPU core; the
    # validation R-precision levels off after about 300 (top-3 0.999 on the built-in corpus).
    steps: int = 800
    batch_size: int = 64
    learning_rate: float = 5e-4
    warmup_steps: int = 100
    weight_decay: float = 0.01
    grad_clip: float = 1.0
    # Training clips longer than this many feature rows are randomly cropped to it (10 s at 20 fps).
    max_rows: int = 200
    # The share of training clips replaced by a random crop of MIN_SEGMENT_SECONDS or more.
    crop_probability: float = 0.3
    seed: int = 0

    def __post_init__(self) -> None:
        for name in (
            "text_dim",
            "width",
            "latent_dim",
            "motion_layers",
            "text_layers",
            "heads",
            "ff_dim",
            "steps",
            "batch_size",
            "max_rows",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(f"evaluator setting {name} must be a positive whole number, got {value!r}")
        if self.width % self.heads:
            raise InputError(f"evaluator width {self.width} must be a multiple of heads {self.heads}")
        for name, low, high in (
            ("fps", 0.0, math.inf),
            ("temperature", 0.0, math.inf),
            ("learning_rate", 0.0, 1.0),
            ("dropout", -1e-12, 1.0),
            ("similarity_threshold", -1.0, 1.0 + 1e-12),
            ("crop_probability", -1e-12, 1.0 + 1e-12),
            ("weight_decay", -1e-12, math.inf),
            ("grad_clip", 0.0, math.inf),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not low < value < high:
                raise InputError(f"evaluator setting {name} is out of range: {value!r}")
        if self.warmup_steps < 0 or isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise InputError("evaluator settings warmup_steps and seed must be whole numbers (warmup_steps >= 0)")


# The evaluators shipped inside the package, by name (a folder of that name in the working directory wins):
# "default" and "procedural" are the one trained on the built-in corpus alone (every table of
# docs/results.md was measured with it); "mix" is trained on the corpus and the Bandai-Namco captures
# (CC BY-NC 4.0 like them), so real clips lie inside its data.
SHIPPED_EVALUATORS: dict[str, str] = {"default": "assets/evaluator", "procedural": "assets/evaluator",
                                      "mix": "assets/evaluator-mix"}  # fmt: skip


def default_evaluator_path(name: str = "default") -> Path:
    """The folder of an evaluator shipped inside the package."""
    from importlib import resources

    if name not in SHIPPED_EVALUATORS:
        raise InputError(f"unknown shipped evaluator '{name}'; choose one of {', '.join(SHIPPED_EVALUATORS)}")
    return Path(str(resources.files("keytween").joinpath(SHIPPED_EVALUATORS[name])))
