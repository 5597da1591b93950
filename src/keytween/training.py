# Long: one run's whole life (start, fine-tune, resume, steps, validation, checkpoints, DDP) in one Trainer.
"""Training the denoiser: AdamW, EMA weights, gradient clipping, validation, exact resume, DDP.

Every random choice of a step (batch, crops, keyframes, caption dropout, noise, timesteps) is a
function of (seed, step, rank), and checkpoints hold the full optimizer and EMA state, so a run that
is stopped (even by SIGKILL) and resumed computes exactly the losses of one that never stopped.
Under `torchrun` the environment switches DDP on (gloo on CPU, NCCL on GPU); rank 0 writes.
"""

from __future__ import annotations

import json
import logging
import math
import signal
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar

import numpy as np
import torch
from torch import nn

from keytween.checkpoint import (
    STATE_FILE,
    STATE_JSON,
    flatten_optimizer,
    latest_checkpoint,
    model_from_weights,
    read_config,
    read_tensors,
    save_checkpoint,
    unflatten_optimizer,
)
from keytween.config import JsonConfig
from keytween.data import MotionItem
from keytween.data.batching import Batch, TrainingBatcher, step_rng
from keytween.diffusion import DiffusionConfig, NoiseSchedule
from keytween.distributed import Distributed
from keytween.errors import CheckpointError, InputError
from keytween.features import FEATURE_DIM, Normalizer, features_to_joints
from keytween.files import atomic_write_text, parse_json, read_json
from keytween.limits import MAX_BATCH_SIZE, MAX_FRAMES
from keytween.model import Conditions, ModelConfig, MotionUNet
from keytween.settings import FPS, SEED, setting
from keytween.text import CachedTextEncoder, TextEmbedding, load_text_encoder, text_cache_file
from keytween.units import BVH_PRESETS

logger = logging.getLogger(__name__)
METRICS_FILE = "metrics.jsonl"
RUN_CONFIG_FILE = "run_config.json"


@dataclass(frozen=True)
class TrainConfig(JsonConfig):
    """Training settings; saved beside every checkpoint."""

    KIND: ClassVar[str] = "training"

    data: tuple[str, ...] = setting(
        ("builtin",),
        "data sources: 'builtin', 'humanml3d:PATH', 'bvh:PATH', each optionally '@WEIGHT' (keytween.data.sources); "
        "mixed, each drawn with probability weight / sum of weights",
        max_length=100,
    )
    # How BVH folders' joints map onto keytween's (keytween.bvh.BvhOptions): None detects a preset.
    bvh_preset: str | None = setting(None, "joint-name preset of BVH folders", choices=BVH_PRESETS,
                                      absent="detected from the names")  # fmt: skip
    bvh_mapping: str | None = setting(None, "a JSON file mapping keytween's joints to the BVH folders' names")
    bvh_scale: float | None = setting(None, "metres per BVH unit", absent="the preset's", low=0, low_open=True,
                                      high=1000)  # fmt: skip
    init_from: str | None = setting(None, "a model whose weights, normalizer and settings the run starts from")
    steps: int = setting(6000, "total optimizer steps", low=1, high=100_000_000, unit="steps")
    batch_size: int = setting(32, "clips per step and process", low=1, high=MAX_BATCH_SIZE)
    learning_rate: float = setting(4e-4, "peak learning rate", low=0, low_open=True, high=1, option="--lr")
    warmup_steps: int = setting(200, "learning-rate warm-up steps", low=0, high=100_000_000, unit="steps")
    min_lr_ratio: float = setting(0.1, "the learning rate's floor at the end of the cosine, over the peak", low=0,
                                  high=1)  # fmt: skip
    weight_decay: float = setting(0.01, "AdamW's weight decay", low=0, high=1)
    # The EMA's decay after n updates is min(ema_decay, (1 + n) / (10 + n)) (diffusers' EMAModel warm-up),
    # so a short run exports trained weights instead of mostly its initial ones.
    ema_decay: float = setting(0.999, "decay of the exported EMA weights", low=0, high=1, high_open=True)
    ema_warmup: bool = setting(True, "warm the EMA up as min(decay, (1 + n) / (10 + n)) after n steps")
    grad_clip: float = setting(1.0, "largest gradient norm", low=0, low_open=True, high=1e6)
    max_frames: int = setting(196, "longest training clip", low=2, high=MAX_FRAMES, unit="frames")
    text_drop: float = setting(0.1, "share of clips trained without their text (classifier-free guidance)", low=0,
                               high=1)  # fmt: skip
    keyframe_drop: float = setting(0.1, "share of clips trained without keyframes", low=0, high=1)
    seed: int = setting(0, SEED)
    checkpoint_every: int = setting(250, "steps between checkpoints", low=1, high=100_000_000, unit="steps")
    val_every: int = setting(250, "steps between validation losses", low=1, high=100_000_000, unit="steps")
    val_batches: int = setting(4, "batches of each validation loss", low=0, high=100_000)
    log_every: int = setting(10, "steps between logged losses", low=1, high=100_000_000, unit="steps")
    keep_checkpoints: int = setting(2, "checkpoints kept in the run folder", low=1, high=100_000)
    text_encoder: str = setting("minilm", "text encoder: minilm (shipped) or clip (from disk)", max_length=1000)
    fps: float = setting(20.0, FPS, help="frame rate the model is trained at")
    # The velocity term is MDM's L_vel, in normalized feature space: the masked MSE of the frame-to-frame
    # differences of x̂0 against those of x0. It penalizes the per-frame errors that show as jitter and foot
    # sliding more than the slow ones.
    velocity_weight: float = setting(1.0, "weight of the velocity loss term", low=0, high=1e4)
    # The joint-position term is MDM's geometric loss, in metres: the masked mean squared distance between
    # the world joints x̂0 and x0 decode to. Normalized features weigh a root 30 cm off the keys' path like a
    # joint 1 cm off its place (the root's absolute x, z spread over metres); this term weighs every joint
    # by its distance.
    position_weight: float = setting(0.0, "weight of the joint-position loss term (squared metres; 0: off)", low=0,
                                     high=1e4)  # fmt: skip
    # Per-channel loss weights (normalized to mean 1 over the 263 channels). The root's world channels
    # (yaw, x, z, height) are 4 of 263, so unweighted they are ~1 % of the loss, yet they decide the
    # world path and foot sliding (the first model's root x, z were 127 cm off at t = 0 as at t = 400;
    # the weight alone did not make a network read them, CHANGELOG.md). The rotation and velocity
    # channels (192 of 263) are never read when decoding joints, so they count less.
    root_weight: float = setting(10.0, "loss weight of the root's world channels", low=0, high=1e4)
    auxiliary_weight: float = setting(0.5, "loss weight of the rotation and velocity channels", low=0, high=1e4)
    # The interpolation pathway starts at zero (model card).
    interpolation_lr_scale: float = setting(
        1.0, "the interpolation pathway's learning rate as a multiple of the others'", low=0, high=1e4
    )

    @classmethod
    def _values(cls, values: dict) -> dict:
        """JSON's list (or one string) of data sources as the tuple TrainConfig holds."""
        if isinstance(values.get("data"), str | list):
            values["data"] = (values["data"],) if isinstance(values["data"], str) else tuple(values["data"])
        return values

    def bvh_options(self):
        """The BvhOptions of this run's BVH folders."""
        from keytween.bvh import BvhOptions

        return BvhOptions(self.bvh_preset, self.bvh_mapping, self.bvh_scale)


def ema_decay(config: TrainConfig, updates: int) -> float:
    """The EMA decay applied at the update after `updates` earlier ones (warm-up: see TrainConfig.ema_warmup)."""
    if not config.ema_warmup:
        return config.ema_decay
    return min(config.ema_decay, (1.0 + updates) / (10.0 + updates))


def _ema_update(config: TrainConfig):
    """AveragedModel's multi_avg_fn for this run: an EMA whose decay follows ema_decay()."""

    @torch.no_grad()
    def update(averaged: list[torch.Tensor], current: list[torch.Tensor], updates: torch.Tensor) -> None:
        weight = 1.0 - ema_decay(config, int(updates))
        for average, value in zip(averaged, current, strict=True):
            average.lerp_(value, weight)

    return update


def channel_weights(config: TrainConfig) -> torch.Tensor:
    """(263,) loss weight of each feature channel, mean 1: root_weight on the root, auxiliary_weight on
    the rotations and velocities, 1 elsewhere."""
    from keytween.features import ROOT_Y, ROT, VEL

    weights = torch.ones(FEATURE_DIM)
    weights[: ROOT_Y + 1] = config.root_weight
    weights[ROT] = config.auxiliary_weight
    weights[VEL] = config.auxiliary_weight
    return weights * FEATURE_DIM / weights.sum()


def learning_rate(config: TrainConfig, step: int) -> float:
    """Linear warm-up, then cosine decay to min_lr_ratio of the peak."""
    if step < config.warmup_steps:
        return config.learning_rate * (step + 1) / config.warmup_steps
    progress = (step - config.warmup_steps) / max(1, config.steps - config.warmup_steps)
    cosine = 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))
    return config.learning_rate * (config.min_lr_ratio + (1 - config.min_lr_ratio) * cosine)


def text_table(
    items: list[MotionItem], encoder_name: str, cache_file: Path | None, progress: bool = False
) -> dict[str, TextEmbedding]:
    """Embeddings of every caption of the items, encoded once (and cached on disk)."""
    captions = sorted({caption.text for item in items for caption in item.captions})
    cache = CachedTextEncoder(load_text_encoder(encoder_name), cache_file)
    before = len(cache)
    embedding = cache.encode(captions, progress)
    if len(cache) != before:
        cache.save()
    return {caption: embedding.select(i) for i, caption in enumerate(captions)}


@dataclass
class TrainResult:
    """What a training run did."""

    run_dir: Path
    start_step: int
    end_step: int
    losses: list[float]
    val_loss: float | None
    seconds: float
    rank_checksums: list[float]


class Trainer:
    """Owns one training run in RUN_DIR; `run()` trains until config.steps (or a time limit)."""

    def __init__(
        self,
        run_dir: str | Path,
        config: TrainConfig = TrainConfig(),
        model_config: ModelConfig = ModelConfig(),
        device: str = "cpu",
        resume: bool = False,
        items: dict[str, list[MotionItem]] | None = None,
        tensorboard: bool = True,
        progress: bool = True,
        diffusion: DiffusionConfig | None = None,
        force: bool = False,
    ):
        self.run_dir = Path(run_dir)
        # One piece: resume, fine-tune start and fresh start each decide the config, schedule and weights in turn.
        if self.run_dir.exists() and not self.run_dir.is_dir():
            raise InputError(f"{self.run_dir}: exists and is not a folder; choose another --out")
        self.distributed = Distributed(device)
        self.device = self.distributed.device
        self.progress = progress and self.distributed.main
        checkpoint = self._checkpoint_to_resume(resume, force)
        saved = read_config(checkpoint) if checkpoint is not None else None
        if saved is not None:
            # The saved settings define the run; only the number of steps may grow.
            stored = TrainConfig.from_dict(saved["train"])
            config = TrainConfig.from_dict({**stored.to_dict(), "steps": max(config.steps, stored.steps)})
            model_config = ModelConfig.from_dict(saved["model"])
        self.config, self.model_config = config, model_config
        if saved is not None:
            diffusion = DiffusionConfig.from_dict(saved["diffusion"])
        elif diffusion is None:
            diffusion = DiffusionConfig()
        self.schedule = NoiseSchedule(diffusion)
        self.channel_weights = channel_weights(config).to(self.device)

        start = None
        if saved is None and config.init_from is not None:
            start = self._initial_model(config.init_from)
            # The initial model's architecture, with the interpolation pathway (starting at zero) if asked for.
            interpolation = model_config.interpolation or start.model_config.interpolation
            model_config = replace(start.model_config, interpolation=interpolation)
            diffusion = start.diffusion_config
            self.model_config = model_config
            self.schedule = NoiseSchedule(diffusion)
            if start.text_encoder != config.text_encoder or start.fps != config.fps:
                raise InputError(
                    f"{config.init_from}: its text encoder ({start.text_encoder}) and frame rate "
                    f"({start.fps:g} fps) must be the run's ({config.text_encoder}, {config.fps:g} fps)"
                )
        probabilities: dict[str, np.ndarray | None] = {"train": None, "val": None}
        self.data_summary: dict[str, dict[str, dict]] = {}
        if items is None:
            items, probabilities, self.data_summary = self._load_items(config, self.progress)
        if not items.get("train"):
            raise InputError(f"data source {', '.join(config.data)} has no training clips")
        if saved is not None:
            self.normalizer = self._saved_normalizer(checkpoint)
        elif start is not None:
            self.normalizer = start.normalizer  # the initial weights expect its scaling
        else:
            self.normalizer = Normalizer.fit_rows(item.features for item in items["train"])
        self.batcher, self.val_batcher = self._batchers(items, probabilities)

        torch.manual_seed(config.seed)
        self.model = MotionUNet(model_config).to(self.device)
        if start is not None:
            missing, unexpected = self.model.load_state_dict(start.model.state_dict(), strict=False)
            added = [key for key in missing if not key.startswith("interpolation_")]
            if added or unexpected:
                raise CheckpointError(f"{config.init_from}: weights do not fit the model ({added + unexpected})")
        self.ema = torch.optim.swa_utils.AveragedModel(self.model, multi_avg_fn=_ema_update(config))
        self.optimizer = torch.optim.AdamW(
            self._parameter_groups(), lr=config.learning_rate, weight_decay=config.weight_decay
        )
        self.step = 0
        if checkpoint is not None:
            self._restore(checkpoint)
        self.train_model = self.distributed.wrap(self.model)
        self.writer = None
        if tensorboard and self.distributed.main:
            from keytween.extras import require

            require("training", "TensorBoard scalars (tensorboard=False writes none)")
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(str(self.run_dir / "tensorboard"), purge_step=self.step)
        self._stop = False
        self._pending_config: str | None = None
        self._pending_log: list[str] | None = None

    # ------------------------------------------------------------------------------------ setup
    def _checkpoint_to_resume(self, resume: bool, force: bool) -> Path | None:
        """The run folder's latest checkpoint when resuming; a folder that does not fit the request is refused."""
        checkpoint = latest_checkpoint(self.run_dir) if self.run_dir.exists() else None
        if checkpoint is None and resume:
            raise InputError(f"{self.run_dir}: nothing to resume (no checkpoint yet)")
        if checkpoint is not None and not resume:
            raise InputError(f"{self.run_dir}: holds a run already; use --resume to continue it or another --out")
        if checkpoint is None and not force and self.run_dir.is_dir() and any(self.run_dir.iterdir()):
            raise InputError(
                f"{self.run_dir}: is not empty and holds no training run; choose another --out "
                "(or --force to train into it, replacing run_config.json and metrics.jsonl)"
            )
        return checkpoint

    def _batchers(
        self, items: dict[str, list[MotionItem]], probabilities: dict[str, np.ndarray | None]
    ) -> tuple[TrainingBatcher, TrainingBatcher]:
        """The training and validation batchers (validation on the training clips when there are no others),
        with every caption's text embedding."""
        config = self.config
        cache_file = text_cache_file(config.text_encoder)
        table = text_table(items["train"] + items.get("val", []), config.text_encoder, cache_file, self.progress)
        if self.model_config.text_dim != next(iter(table.values())).tokens.shape[-1]:
            raise InputError(
                f"text encoder '{config.text_encoder}' gives {next(iter(table.values())).tokens.shape[-1]}"
                f"-dim tokens; the model expects {self.model_config.text_dim}"
            )
        multiple = self.model_config.length_multiple
        batcher = TrainingBatcher(
            items["train"], self.normalizer, table, config.max_frames, multiple, probabilities=probabilities["train"]
        )
        val_items, val_probabilities = items.get("val"), probabilities.get("val")
        if not val_items:
            val_items, val_probabilities = items["train"], probabilities["train"]
        val_batcher = TrainingBatcher(
            val_items, self.normalizer, table, config.max_frames, multiple, probabilities=val_probabilities
        )
        return batcher, val_batcher

    @staticmethod
    def _load_items(config: TrainConfig, progress: bool) -> tuple[dict, dict, dict]:
        """Items and sampling probabilities by split, and clips/hours/captions by split and source."""
        from keytween.data.sources import load_sources, summary

        items, probabilities, table = {}, {}, {}
        for split in ("train", "val"):
            items[split], probabilities[split], by_source = load_sources(
                config.data, split, config.bvh_options(), progress
            )
            table[split] = {name: summary(part) for name, part in by_source.items()}
        return items, probabilities, table

    def _parameter_groups(self) -> list[dict]:
        """The optimizer's groups (each with the "scale" of its learning rate): the interpolation pathway's
        own with interpolation_lr_scale, the rest."""
        named, scale = list(self.model.named_parameters()), self.config.interpolation_lr_scale
        pathway = [p for name, p in named if name.startswith("interpolation_")]
        rest = [p for name, p in named if not name.startswith("interpolation_")]
        return [{"params": [p for _, p in named], "scale": 1.0}] if scale == 1.0 or not pathway else [
            {"params": rest, "scale": 1.0}, {"params": pathway, "scale": scale}]  # fmt: skip

    @staticmethod
    def _initial_model(path: str):
        from keytween.checkpoint import load_model

        return load_model(path)

    @staticmethod
    def _saved_normalizer(checkpoint: Path) -> Normalizer:
        from keytween.checkpoint import WEIGHTS_FILE

        return Normalizer.from_state_dict(read_tensors(checkpoint / WEIGHTS_FILE))

    def _restore(self, checkpoint: Path) -> None:
        state = read_tensors(checkpoint / STATE_FILE)
        try:
            structure = read_json(checkpoint / STATE_JSON)
            self.model.load_state_dict(
                model_from_weights(self.model_config, state, checkpoint / STATE_FILE).state_dict()
            )
            ema_state = {k.removeprefix("ema."): v for k, v in state.items() if k.startswith("ema.")}
            self.ema.load_state_dict(ema_state)
            self.optimizer.load_state_dict(unflatten_optimizer(state, structure))
        except (OSError, KeyError, RuntimeError, ValueError) as error:  # InputError of read_json among them
            raise CheckpointError(f"{checkpoint}: cannot resume from this checkpoint ({error})") from None
        self.step = int(read_config(checkpoint)["step"])
        logger.info("resumed %s at step %d", checkpoint, self.step)

    def _config_record(self) -> dict:
        return {
            "model": self.model_config.to_dict(),
            "diffusion": self.schedule.config.to_dict(),
            "train": self.config.to_dict(),
            "text_encoder": self.config.text_encoder,
            "fps": self.config.fps,
            "layout": "absolute",
            "world_size": self.distributed.world,
        }

    # ------------------------------------------------------------------------------------ steps
    def conditions(self, batch: Batch, drop_text: torch.Tensor) -> Conditions:
        """Model conditions for a batch (already on the device)."""
        return Conditions(
            batch.keyframes, batch.keyframe_mask, batch.text.tokens, batch.text.token_mask, batch.frame_mask, drop_text
        )

    def loss(self, model: nn.Module, batch: Batch, step: int, purpose: str) -> torch.Tensor:
        """Masked x0 reconstruction loss of one batch, its randomness fixed by (seed, step, rank)."""
        rng = step_rng(self.config.seed, step, self.distributed.rank, purpose)
        size = batch.motion.shape[0]
        generator = torch.Generator().manual_seed(int(rng.integers(2**62)))
        noise = torch.randn(batch.motion.shape, generator=generator).to(self.device)
        timesteps = torch.randint(0, self.schedule.num_train_timesteps, (size,), generator=generator).to(self.device)
        drop_text = torch.from_numpy(rng.random(size) < self.config.text_drop).to(self.device)
        drop_keys = torch.from_numpy(rng.random(size) < self.config.keyframe_drop).to(self.device)
        keep = (~drop_keys).float()[:, None, None]
        batch.keyframes, batch.keyframe_mask = batch.keyframes * keep, batch.keyframe_mask * keep
        noisy = self.schedule.add_noise(batch.motion, noise, timesteps)
        predicted = self.schedule.predict_clean(
            model(noisy, timesteps, self.conditions(batch, drop_text)), noisy, timesteps
        )
        frame_mask = batch.frame_mask[..., None].float()
        weights = self.channel_weights
        loss = ((predicted - batch.motion) ** 2 * weights * frame_mask).sum() / (frame_mask.sum() * FEATURE_DIM)
        if self.config.velocity_weight:
            pair_mask = frame_mask[:, 1:] * frame_mask[:, :-1]
            velocity_error = (predicted.diff(dim=1) - batch.motion.diff(dim=1)) ** 2 * weights
            velocity = (velocity_error * pair_mask).sum() / (pair_mask.sum().clamp(min=1) * FEATURE_DIM)
            loss = loss + self.config.velocity_weight * velocity
        if self.config.position_weight:
            loss = loss + self.config.position_weight * self.position_error(predicted, batch.motion, batch.frame_mask)
        return loss

    def position_error(self, predicted: torch.Tensor, target: torch.Tensor, frame_mask: torch.Tensor) -> torch.Tensor:
        """Mean squared distance (m²) between the world joints of normalized features x̂0 and x0 (batch,
        frames, 263), over the frames of frame_mask (batch, frames)."""
        joints = features_to_joints(self.normalizer.denormalize(predicted), "absolute")
        real = features_to_joints(self.normalizer.denormalize(target), "absolute")
        squared = ((joints - real) ** 2).sum(-1).mean(-1)  # (batch, frames)
        weights = frame_mask.float()
        return (squared * weights).sum() / weights.sum().clamp(min=1)

    @torch.no_grad()
    def validate(self) -> float:
        """Mean loss of the EMA model on fixed validation batches."""
        model = self.ema.module.eval()
        losses = []
        for i in range(self.config.val_batches):
            batch = self.val_batcher.batch(self.config.batch_size, self.config.seed, -(i + 1), 0).to(self.device)
            losses.append(float(self.loss(model, batch, -(i + 1), "val")))
        return float(np.mean(losses))

    def _write_pending(self) -> None:
        """The run config and log lines that waited for the run's first checkpoint, each written whole."""
        if self._pending_config is not None:
            atomic_write_text(self.run_dir / RUN_CONFIG_FILE, self._pending_config)
            self._pending_config = None
        if self._pending_log is not None:
            atomic_write_text(self.run_dir / METRICS_FILE, "".join(self._pending_log))
            self._pending_log = None

    def save(self) -> Path | None:
        """Write a checkpoint (rank 0 only), and what waited for the run's first one."""
        if not self.distributed.main:
            return None
        saved = self._save_checkpoint()
        self._write_pending()
        return saved

    def _save_checkpoint(self) -> Path:
        tensors, structure = flatten_optimizer(self.optimizer.state_dict())
        tensors |= {f"model.{k}": v.detach().cpu().contiguous() for k, v in self.model.state_dict().items()}
        tensors |= {f"ema.{k}": v.detach().cpu().contiguous() for k, v in self.ema.state_dict().items()}
        ema_weights = self.ema.module.state_dict()
        return save_checkpoint(
            self.run_dir,
            self.step,
            self._config_record(),
            ema_weights,
            self.normalizer,
            tensors,
            structure,
            self.config.keep_checkpoints,
        )

    def _log(self, record: dict) -> None:
        if not self.distributed.main:
            return
        if self._pending_log is not None:
            self._pending_log.append(json.dumps(record) + "\n")
        else:
            with open(self.run_dir / METRICS_FILE, "a") as handle:
                handle.write(json.dumps(record) + "\n")
        if self.writer is not None:
            for key, value in record.items():
                if key != "step" and isinstance(value, float):
                    self.writer.add_scalar(key, value, record["step"])

    def _trim_metrics(self) -> None:
        """Forget log lines written after the checkpoint we resume from (the killed run's tail)."""
        file = self.run_dir / METRICS_FILE
        if not self.distributed.main or not file.is_file():
            return
        kept = []
        for line in file.read_text(encoding="utf-8", errors="replace").splitlines():
            try:
                if parse_json(line, str(file))["step"] < self.step:  # type: ignore[index]
                    kept.append(line)
            except (ValueError, KeyError, TypeError):
                continue  # a line cut short when the process was killed
        atomic_write_text(file, "".join(line + "\n" for line in kept))

    def run(self, time_limit: float | None = None, until: int | None = None) -> TrainResult:
        """Train to config.steps, or stop early (with a checkpoint) after `time_limit` seconds or at step `until`."""
        from tqdm import tqdm

        self.run_dir.mkdir(parents=True, exist_ok=True)
        if self.distributed.main:
            # The run's settings, for people; each checkpoint holds its own config.json. A new run writes it
            # and its log lines so far with its first checkpoint, each whole: until then a folder it was
            # --forced into keeps its earlier run_config.json and metrics.jsonl, and a run that fails before
            # it (a full disk) leaves the folder as it was. A resumed run writes it at once.
            self._pending_config = json.dumps(self._config_record(), indent=2, sort_keys=True) + "\n"
            if self.step > 0:
                self._write_pending()
                self._trim_metrics()
            else:
                self._pending_log = []
        previous = signal.signal(signal.SIGTERM, self._on_sigterm) if self.distributed.main else None
        start_step, started = self.step, time.monotonic()
        losses: list[float] = []
        val_loss = None
        last = self.config.steps if until is None else min(until, self.config.steps)
        bar = tqdm(total=self.config.steps, initial=self.step, disable=not self.progress, desc="train", unit="step")
        self.model.train()
        try:
            while self.step < last and not self._stop:
                lr = learning_rate(self.config, self.step)
                for group in self.optimizer.param_groups:
                    group["lr"] = lr * group.get("scale", 1.0)
                batch = self.batcher.batch(self.config.batch_size, self.config.seed, self.step, self.distributed.rank)
                loss = self.loss(self.train_model, batch.to(self.device), self.step, "train")
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                grad_norm = float(nn.utils.clip_grad_norm_(self.model.parameters(), self.config.grad_clip))
                if not (math.isfinite(loss.item()) and math.isfinite(grad_norm)):  # before NaN reaches the weights
                    raise InputError(
                        f"training diverged at step {self.step}: loss {loss.item():g}, gradient norm {grad_norm:g} "
                        "(lower --lr or the loss weights); the checkpoints written so far are kept"
                    )
                self.optimizer.step()
                self.ema.update_parameters(self.model)
                losses.append(loss.item())
                self.step += 1
                bar.update(1)
                if self.step % self.config.log_every == 0 or self.step == self.config.steps:
                    bar.set_postfix(loss=f"{losses[-1]:.4f}")
                self._log(
                    {
                        "step": self.step - 1,
                        "loss": losses[-1],
                        "lr": lr,
                        "grad_norm": grad_norm,
                        "seconds": time.monotonic() - started,
                    }
                )
                out_of_time = time_limit is not None and time.monotonic() - started > time_limit
                if self.step % self.config.val_every == 0 or self.step == self.config.steps:
                    val_loss = self.validate()
                    self.model.train()
                    self._log({"step": self.step - 1, "val_loss": val_loss})
                if self.step % self.config.checkpoint_every == 0 or self.step == last or out_of_time:
                    self.save()
                if out_of_time:
                    logger.info("time limit reached at step %d", self.step)
                    break
            if self._stop:
                self.save()
        finally:
            bar.close()
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
            if self.writer is not None:
                self.writer.close()
        checksums = self.distributed.checksums(self.model)
        if self.distributed.world > 1 and self.distributed.main:
            # A record that DDP kept every rank's weights identical (each rank saw its own batches).
            record = {"world_size": self.distributed.world, "step": self.step, "weight_checksums": checksums}
            (self.run_dir / "ddp_check.json").write_text(json.dumps(record, indent=2) + "\n")
        self.distributed.close()
        return TrainResult(self.run_dir, start_step, self.step, losses, val_loss, time.monotonic() - started, checksums)

    def _on_sigterm(self, signum, frame) -> None:
        self._stop = True  # finish the step, write a checkpoint, then stop
