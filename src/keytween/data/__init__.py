"""Training data: sources (built-in corpus, HumanML3D folders, BVH folders) give MotionItems.

Every source yields the same record, so training, evaluation and the studio never care where a
clip came from. Features are in the absolute-root layout (docs/design.md, "The absolute-root layout"),
placed as HumanML3D places them: frame 0's root at x=z=0 and facing +Z; heights as the source gives
them (HumanML3D crops keep the whole clip's floor, as its reference loader does).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from keytween.errors import InputError
from keytween.features import FEATURE_DIM

SPLITS: tuple[str, ...] = ("train", "val", "test")


@dataclass(frozen=True)
class Caption:
    """One description of a clip. start/end are seconds; 0, 0 means the whole clip (HumanML3D's rule)."""

    text: str
    start: float = 0.0
    end: float = 0.0
    tokens: str = ""  # HumanML3D's word/POS tokens, kept when a source has them

    def __post_init__(self) -> None:
        if not self.text.strip():
            raise InputError("a caption is empty")
        if self.start < 0 or self.end < 0 or (self.end and self.end <= self.start):
            raise InputError(f"caption '{self.text}' has a bad time span {self.start}..{self.end}")

    @property
    def whole_clip(self) -> bool:
        """True when the caption describes the whole clip."""
        return self.start == 0.0 and self.end == 0.0


@dataclass(frozen=True)
class ActionSpan:
    """A labelled action inside a clip, frames [start, end)."""

    label: str
    start: int
    end: int


@dataclass
class MotionItem:
    """One training clip: absolute-layout features (frames, 263), its captions, its frame rate."""

    name: str
    features: np.ndarray
    captions: tuple[Caption, ...]
    fps: float
    split: str = "train"
    actions: tuple[ActionSpan, ...] = field(default=())

    def __post_init__(self) -> None:
        self.features = np.asarray(self.features, dtype=np.float32)
        if self.features.ndim != 2 or self.features.shape[1] != FEATURE_DIM:
            raise InputError(
                f"{self.name}: features must have shape (frames, {FEATURE_DIM}), got {self.features.shape}"
            )
        if not np.isfinite(self.features).all():
            raise InputError(f"{self.name}: features contain NaN or infinite values")
        if not self.captions:
            raise InputError(f"{self.name}: a clip needs at least one caption")
        if self.split not in SPLITS:
            raise InputError(f"{self.name}: unknown split '{self.split}'")

    @property
    def num_frames(self) -> int:
        """Number of feature rows (frames)."""
        return int(self.features.shape[0])
