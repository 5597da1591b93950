"""What an evaluation runs (EvalConfig) and the bounds of its settings: one module that the runner, the
making of motions, the scoring and the resume files all read, and that reads none of them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from keytween.defaults import DEFAULT_SPACING, DEFAULT_STEPS, EDIT_GUIDANCE, GENERATE_GUIDANCE
from keytween.errors import InputError
from keytween.evaluation.methods import METHOD_KEYS, method
from keytween.evaluation.protocols import MAX_FRAMES, PROTOCOLS, SPARSITY_LEVELS
from keytween.metrics_embedding import MULTIMODALITY_PAIRS, R_PRECISION_BATCH, R_PRECISION_TOP_K
from keytween.sampling import TIMESTEP_SPACINGS

# Fewer samples make top-3 R-precision meaningless (a batch of 3 always ranks its own motion in the top 3).
MIN_SAMPLES = R_PRECISION_TOP_K + 1
# The field's multimodality (MDM on HumanML3D): 100 captions, 30 motions each.
FIELD_MM_TEXTS = 100
FIELD_MM_SAMPLES = 30
# Multimodality's field definition (MDM, T2M): 10 random pairs among the motions made for each caption,
# which must be more than 10 (T2M asserts it).
MIN_MULTIMODALITY_SAMPLES = MULTIMODALITY_PAIRS + 1


@dataclass(frozen=True)
class EvalConfig:
    """What to run. Samples are test clips per repeat (R-precision batches of 32 need fewer than 32 or a
    multiple of 32, unless whole_split says they are the whole test split: then, as T2M's loader, the last
    incomplete batch is dropped); every repeat draws new clips, keyframes and seeds from (seed, repeat).
    mm_texts captions of each repeat (its first clips) get mm_samples motions more per row, for
    multimodality in MULTIMODALITY_PROTOCOLS (0: not measured)."""

    protocols: tuple[str, ...] = PROTOCOLS
    samples: int = 32
    repeats: int = 3
    seed: int = 0
    steps: int = DEFAULT_STEPS
    timestep_spacing: str = DEFAULT_SPACING
    guidance_scale: float = GENERATE_GUIDANCE
    edit_guidance_scale: float = EDIT_GUIDANCE
    refine_fraction: float = 0.2
    fixed_point_iters: int = 3
    max_frames: int = MAX_FRAMES
    sparsity_levels: tuple[int, ...] = SPARSITY_LEVELS
    methods: tuple[str, ...] = METHOD_KEYS
    mm_texts: int = 0
    mm_samples: int = FIELD_MM_SAMPLES
    whole_split: bool = False

    def __post_init__(self) -> None:
        whole = lambda value: isinstance(value, int | np.integer) and not isinstance(value, bool)  # noqa: E731
        if not self.protocols or any(p not in PROTOCOLS for p in self.protocols):
            raise InputError(f"protocols must be some of {', '.join(PROTOCOLS)}, got {self.protocols}")
        if not whole(self.samples) or self.samples < MIN_SAMPLES:
            raise InputError(f"--samples must be a whole number >= {MIN_SAMPLES}, got {self.samples}")
        if self.samples > R_PRECISION_BATCH and self.samples % R_PRECISION_BATCH and not self.whole_split:
            batch = R_PRECISION_BATCH
            raise InputError(
                f"--samples {self.samples}: R-precision uses batches of {batch}, so give a multiple "
                f"of {batch} (or fewer than {batch}: one batch)"
            )
        if not whole(self.repeats) or self.repeats < 1:
            raise InputError(f"--repeats must be a whole number >= 1, got {self.repeats}")
        if not whole(self.steps) or self.steps < 1:
            raise InputError(f"--steps must be a whole number >= 1, got {self.steps}")
        if self.timestep_spacing not in TIMESTEP_SPACINGS:
            raise InputError(
                f"--timestep-spacing must be one of {', '.join(TIMESTEP_SPACINGS)}, got {self.timestep_spacing!r}"
            )
        if not whole(self.max_frames) or self.max_frames < 40:
            raise InputError(f"max_frames must be a whole number >= 40, got {self.max_frames}")
        if any(not whole(k) or k < 0 for k in self.sparsity_levels) or not self.sparsity_levels:
            raise InputError(f"sparsity levels must be whole numbers >= 0, got {self.sparsity_levels}")
        if not whole(self.mm_texts) or not 0 <= self.mm_texts <= self.samples:
            raise InputError(
                f"--mm-texts must be a whole number from 0 to --samples ({self.samples}), got {self.mm_texts}"
            )
        if not whole(self.mm_samples) or self.mm_samples < MIN_MULTIMODALITY_SAMPLES:
            raise InputError(
                f"--mm-samples must be a whole number >= {MIN_MULTIMODALITY_SAMPLES} (multimodality "
                f"draws 10 pairs among them), got {self.mm_samples}"
            )
        if not self.methods:
            raise InputError("give at least one method row")
        for key in self.methods:
            method(key)
