"""Training batches: random crops, on-the-fly keyframes, caption choice, padding and masks.

A batch is a pure function of (seed, step, rank), so a resumed run sees exactly the batches an
uninterrupted run would have seen.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
import torch

from keytween.conditioning import feature_constraints
from keytween.data import Caption, MotionItem
from keytween.errors import InputError
from keytween.features import Normalizer, recenter_absolute
from keytween.keyframes import sample_training
from keytween.model import pad_length
from keytween.text import TextEmbedding


@dataclass
class Batch:
    """Normalized clean motion (batch, frames, 263), keyframe targets K (normalized, 0 where free) and
    mask m, frame_mask (batch, frames), the chosen captions and their embedding."""

    motion: torch.Tensor
    keyframes: torch.Tensor
    keyframe_mask: torch.Tensor
    frame_mask: torch.Tensor
    captions: list[str]
    text: TextEmbedding

    def to(self, device: torch.device | str) -> Batch:
        """The same batch on another device."""
        return Batch(
            self.motion.to(device),
            self.keyframes.to(device),
            self.keyframe_mask.to(device),
            self.frame_mask.to(device),
            self.captions,
            self.text.to(device),
        )


def step_rng(seed: int, step: int, rank: int, purpose: str) -> np.random.Generator:
    """A generator that depends only on (seed, step, rank, purpose)."""
    digest = hashlib.sha256(f"{seed}:{step}:{rank}:{purpose}".encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "little"))


class TrainingBatcher:
    """Draws batches from items; captions must already be in the text embedding table."""

    def __init__(
        self,
        items: list[MotionItem],
        normalizer: Normalizer,
        text_table: dict[str, TextEmbedding],
        max_frames: int,
        length_multiple: int,
        min_frames: int = 16,
        probabilities: np.ndarray | None = None,
    ):
        keep = [i for i, item in enumerate(items) if item.num_frames >= min_frames]
        if not keep:
            raise InputError(f"no training clips with at least {min_frames} frames")
        self.items = [items[i] for i in keep]
        # Each clip's chance of being drawn (None: uniform), renormalized over the usable clips.
        self.probabilities = None
        if probabilities is not None:
            chosen = np.asarray(probabilities, dtype=np.float64)[keep]
            self.probabilities = chosen / chosen.sum()
        usable = self.items
        self.normalizer = normalizer
        self.text_table = text_table
        self.max_frames = max_frames
        self.length_multiple = length_multiple
        missing = {c.text for item in usable for c in item.captions} - set(text_table)
        if missing:
            raise InputError(f"{len(missing)} captions have no text embedding (e.g. '{next(iter(missing))}')")

    def _crop(self, item: MotionItem, caption: Caption, rng: np.random.Generator) -> np.ndarray:
        features = item.features
        if not caption.whole_clip:
            start, end = int(caption.start * item.fps), int(caption.end * item.fps)
            if end - start >= 2:
                features = features[start:end]
        length = min(len(features), self.max_frames)
        start = int(rng.integers(0, len(features) - length + 1))
        return recenter_absolute(features[start : start + length])

    def batch(self, size: int, seed: int, step: int, rank: int = 0) -> Batch:
        """The batch for this (seed, step, rank)."""
        rng = step_rng(seed, step, rank, "batch")
        crops, captions, constraints = [], [], []
        if self.probabilities is None:
            indices = rng.integers(0, len(self.items), size)
        else:
            indices = rng.choice(len(self.items), size, p=self.probabilities)
        for index in indices:
            item = self.items[int(index)]
            caption = item.captions[int(rng.integers(0, len(item.captions)))]
            crop = self._crop(item, caption, rng)
            crops.append(crop)
            captions.append(caption.text)
            constraints.append(feature_constraints(crop, sample_training(len(crop), rng)))
        frames = pad_length(max(len(c) for c in crops), self.length_multiple)
        motion = np.zeros((size, frames, crops[0].shape[1]), np.float32)
        keyframes = np.zeros_like(motion)
        mask = np.zeros_like(motion)
        frame_mask = np.zeros((size, frames), bool)
        for i, (crop, (k, m)) in enumerate(zip(crops, constraints, strict=True)):
            n = len(crop)
            motion[i, :n] = self.normalizer.normalize(crop)
            keyframes[i, :n] = self.normalizer.normalize(k) * m
            mask[i, :n] = m
            frame_mask[i, :n] = True
        text = TextEmbedding.stack([self.text_table[c] for c in captions])
        return Batch(
            torch.from_numpy(motion),
            torch.from_numpy(keyframes),
            torch.from_numpy(mask),
            torch.from_numpy(frame_mask),
            captions,
            text,
        )
