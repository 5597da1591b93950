"""Training an evaluator: TMR's symmetric InfoNCE with false negatives left out, random crops of the
clips, warm-up and cosine decay, an R-precision check on the validation split each epoch."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from keytween.data import MotionItem
from keytween.errors import InputError
from keytween.evaluator.config import (
    INPUT_CHANNELS,
    METRICS_FILE,
    MIN_MOTION_FRAMES,
    MIN_SEGMENT_SECONDS,
    EvaluatorConfig,
)
from keytween.evaluator.inputs import fit_normalizer, item_rows, pad_rows
from keytween.evaluator.model import Evaluator
from keytween.features import Normalizer
from keytween.text import TextEmbedding


def _caption_key(text: str) -> str:
    return text.strip().lower().rstrip(".").strip()


def false_negatives(
    captions: Sequence[str], pooled: torch.Tensor, clips: Sequence[int], threshold: float
) -> torch.Tensor:
    """(batch, batch) True where pair (i, j), i != j, must not count as a negative: the same caption text,
    sentence vectors (batch, dim) with a cosine above threshold, or the same clip."""
    keys = [_caption_key(c) for c in captions]
    same_text = torch.tensor([[a == b for b in keys] for a in keys])
    same_clip = torch.tensor([[a == b for b in clips] for a in clips])
    unit = F.normalize(pooled.float(), dim=-1)
    similar = unit @ unit.T > threshold
    return (same_text | same_clip | similar) & ~torch.eye(len(keys), dtype=torch.bool)


def contrastive_loss(
    motion: torch.Tensor, text: torch.Tensor, excluded: torch.Tensor, temperature: float
) -> torch.Tensor:
    """Symmetric InfoNCE of paired unit latents (batch, D), with the `excluded` pairs (batch, batch) left out."""
    logits = motion @ text.T / temperature
    logits = logits.masked_fill(excluded.to(logits.device), float("-inf"))
    labels = torch.arange(len(logits), device=logits.device)
    return (F.cross_entropy(logits, labels) + F.cross_entropy(logits.T, labels)) / 2


def _learning_rate(config: EvaluatorConfig, step: int) -> float:
    """Linear warm-up, then cosine decay to a tenth of the peak."""
    if step < config.warmup_steps:
        return config.learning_rate * (step + 1) / config.warmup_steps
    progress = min(1.0, (step - config.warmup_steps) / max(1, config.steps - config.warmup_steps))
    return config.learning_rate * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * progress)))


@dataclass
class _Clip:
    rows: np.ndarray  # normalised relative features (rows, 259)
    captions: tuple[tuple[str, int, int], ...]  # text and its [start, end) rows


def _training_clips(
    items: Sequence[MotionItem], rows_of_items: Sequence[np.ndarray], config: EvaluatorConfig, normalizer: Normalizer
) -> list[_Clip]:
    """The items long enough to embed, normalised, with the row spans of their captions."""
    clips = []
    for item, rows in zip(items, rows_of_items, strict=True):
        if len(rows) < MIN_MOTION_FRAMES - 1:
            continue
        normalized = normalizer.normalize(rows)[:, :INPUT_CHANNELS].astype(np.float32)
        captions = []
        for caption in item.captions:
            start, end = 0, len(rows)
            if not caption.whole_clip:
                span = (int(caption.start * config.fps), min(len(rows), int(caption.end * config.fps)))
                if span[1] - span[0] >= MIN_MOTION_FRAMES - 1:
                    start, end = span
            captions.append((caption.text, start, end))
        clips.append(_Clip(normalized, tuple(captions)))
    return clips


def _crop(clip: _Clip, rng: np.random.Generator, config: EvaluatorConfig) -> tuple[np.ndarray, str]:
    """A training view of a clip: the span of a random caption, or (crop_probability) a random crop of it."""
    text, start, end = clip.captions[int(rng.integers(len(clip.captions)))]
    rows = clip.rows[start:end]
    shortest = min(len(rows), int(round(MIN_SEGMENT_SECONDS * config.fps)))
    length = len(rows)
    if rng.random() < config.crop_probability:
        length = int(rng.integers(shortest, len(rows) + 1))
    length = min(length, config.max_rows)
    offset = int(rng.integers(0, len(rows) - length + 1))
    return rows[offset : offset + length], text


@dataclass
class EvaluatorTrainResult:
    """What train_evaluator did: the trained evaluator, where it is, the losses and validation records."""

    evaluator: Evaluator
    path: Path
    losses: list[float]
    validation: list[dict] = field(default_factory=list)
    seconds: float = 0.0


def _validate(evaluator: Evaluator, clips: list[_Clip], table: dict[str, TextEmbedding]) -> np.ndarray:
    from keytween.metrics_embedding import r_precision

    motions = evaluator.embed_normalized([c.rows for c in clips])
    texts = evaluator.embed_text(TextEmbedding.stack([table[c.captions[0][0]] for c in clips]))
    return r_precision(texts, motions, batch_size=min(32, len(clips)))


def _prepare(
    items: dict[str, list[MotionItem]], config: EvaluatorConfig
) -> tuple[list[_Clip], list[_Clip], Normalizer, dict[str, TextEmbedding]]:
    """The training and validation clips, the normalizer fitted on the training split, and every caption's
    embedding by the frozen text encoder."""
    from keytween.text import text_cache_file
    from keytween.training import text_table

    train_items = list(items.get("train") or [])
    if not train_items:
        raise InputError("no training clips for the evaluator")
    val_items = list(items.get("val") or [])
    train_rows = [item_rows(item, config.fps) for item in train_items]
    normalizer = fit_normalizer(train_rows)
    train = _training_clips(train_items, train_rows, config, normalizer)
    if not train:
        raise InputError(f"no training clip has the {MIN_MOTION_FRAMES} frames an evaluator needs")
    del train_rows  # the normalised copies in `train` are what training reads
    val = _training_clips(val_items, [item_rows(item, config.fps) for item in val_items], config, normalizer)
    table = text_table(train_items + val_items, config.text_encoder, text_cache_file(config.text_encoder))
    dim = next(iter(table.values())).tokens.shape[-1]
    if dim != config.text_dim:
        raise InputError(f"text encoder '{config.text_encoder}' gives {dim}-dim tokens; text_dim is {config.text_dim}")
    return train, val, normalizer, table


def _set_mode(evaluator: Evaluator, training: bool) -> None:
    for module in evaluator.modules():
        module.train(training)


def _step_loss(
    evaluator: Evaluator,
    train: list[_Clip],
    chosen: np.ndarray,
    step: int,
    table: dict[str, TextEmbedding],
    config: EvaluatorConfig,
) -> torch.Tensor:
    """The contrastive loss of one batch: the chosen clips' views (crops) against their captions."""
    from keytween.data.batching import step_rng

    rng = step_rng(config.seed, step, 0, "evaluator")
    views = [_crop(train[int(i)], rng, config) for i in chosen]
    features, mask = pad_rows([rows for rows, _ in views])
    captions = [text for _, text in views]
    text = TextEmbedding.stack([table[c] for c in captions])
    excluded = false_negatives(captions, text.pooled, chosen.tolist(), config.similarity_threshold)
    motion = evaluator.motion_encoder(features.to(evaluator.device), mask.to(evaluator.device))
    latent = evaluator.caption_encoder(text.tokens.to(evaluator.device), text.token_mask.to(evaluator.device))
    return contrastive_loss(motion, latent, excluded, config.temperature)


def train_evaluator(
    items: dict[str, list[MotionItem]],
    out: str | Path,
    config: EvaluatorConfig,
    device: str = "cpu",
    progress: bool = True,
) -> EvaluatorTrainResult:
    """Train an evaluator on items["train"] (validating on items["val"] each epoch) and save it in out.

    out gets the evaluator files and metrics.jsonl (rewritten: one line per epoch with the mean loss and
    the validation R-precision). Every random choice follows from config.seed.
    """
    from tqdm import tqdm

    out = Path(out)
    started = time.monotonic()
    train, val, normalizer, table = _prepare(items, config)
    torch.manual_seed(config.seed)
    evaluator = Evaluator(config, normalizer, device)
    parameters = [p for module in evaluator.modules() for p in module.parameters()]
    optimizer = torch.optim.AdamW(parameters, lr=config.learning_rate, weight_decay=config.weight_decay)
    batch_size = min(config.batch_size, len(train))
    steps_per_epoch = len(train) // batch_size
    out.mkdir(parents=True, exist_ok=True)
    (out / METRICS_FILE).write_text("")
    losses: list[float] = []
    validation: list[dict] = []
    bar = tqdm(total=config.steps, disable=not progress, desc="train evaluator", unit="step")
    _set_mode(evaluator, True)
    try:
        for step in range(config.steps):
            epoch, position = divmod(step, steps_per_epoch)
            # Each epoch visits the clips in its own seeded order, so a batch never holds a clip twice.
            order = np.random.default_rng([config.seed, epoch]).permutation(len(train))
            chosen = order[position * batch_size : (position + 1) * batch_size]
            for group in optimizer.param_groups:
                group["lr"] = _learning_rate(config, step)
            loss = _step_loss(evaluator, train, chosen, step, table, config)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            nn.utils.clip_grad_norm_(parameters, config.grad_clip)
            optimizer.step()
            losses.append(loss.item())
            bar.update(1)
            bar.set_postfix(loss=f"{losses[-1]:.3f}")
            if (step + 1) % steps_per_epoch == 0 or step + 1 == config.steps:
                record = {
                    "epoch": epoch,
                    "step": step,
                    "loss": float(np.mean(losses[-(position + 1) :])),
                    "seconds": round(time.monotonic() - started, 2),
                }
                from keytween.metrics_embedding import R_PRECISION_TOP_K

                if len(val) >= R_PRECISION_TOP_K:  # fewer validation clips cannot be ranked top-3
                    _set_mode(evaluator, False)
                    scores = _validate(evaluator, val, table)
                    record["val_r_precision"] = [round(float(s), 4) for s in scores]
                    bar.set_postfix(loss=f"{losses[-1]:.3f}", val_top3=f"{scores[-1]:.3f}")
                    _set_mode(evaluator, True)
                validation.append(record)
                with open(out / METRICS_FILE, "a") as handle:
                    handle.write(json.dumps(record) + "\n")
    finally:
        bar.close()
        _set_mode(evaluator, False)
    evaluator.save(out)
    return EvaluatorTrainResult(evaluator, out, losses, validation, time.monotonic() - started)
