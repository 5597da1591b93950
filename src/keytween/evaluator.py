"""The learned evaluator of the benchmark (docs/results.md, "Metrics (columns)"): TMR-style contrastive text and
motion encoders. (The benchmark itself is keytween.evaluation; the metric functions keytween.metrics.)

Both encoders map into one L2-normalised latent space, trained with TMR's symmetric InfoNCE. FID,
R-precision, MM-Dist and diversity (keytween.metrics) and SS Similarity (here) are measured on its
embeddings.

Motion side. World joints (frames, 22, 3) in metres, Y up, the ground at y = 0, are resampled to the
evaluator's fps, placed as HumanML3D places a clip (frame 0's root at x = z = 0, facing +Z; heights
kept, so a clip floating above the ground stays floating) and turned into HumanML3D's relative-layout
features. The 4 foot-contact channels are left out, as in T2M's evaluators: they are thresholds of
the foot velocities, which are already channels, and a threshold would make the embedding jump when
a generated foot moves by a hair. The other 259 channels are normalised with a per-channel mean and
a per-group std (HumanML3D's convention) fitted on the training split. A linear layer, two stride-2
convolutions (4x fewer tokens, as T2M's movement encoder) and a Transformer with a CLS token give the
latent; padding is masked at every stage, so a clip's embedding does not depend on its batch.

Text side. The frozen MiniLM token features (keytween.text), a linear layer and a Transformer with a
CLS token. Training encodes each unique caption once, through keytween.training's text table and its
cache file.

Negatives. The built-in corpus repeats templated captions across clips, so, as TMR, a pair in a batch
is no negative when the two captions are the same text (ignoring case and a final full stop), when
their MiniLM sentence vectors have a cosine above `similarity_threshold` (0.8), or when both come from
the same clip.

Segments. SS Similarity embeds the stretches between adjacent keyframes, some of which are a few
frames long. A segment shorter than MIN_SEGMENT_SECONDS is widened symmetrically about its middle to
that length (shifted inwards at a clip end; the whole clip when the clip is shorter), and training
mixes random crops of at least that length with whole clips, so such windows embed like the motions
the encoder has seen.

An evaluator folder holds config.json (the EvaluatorConfig and the SHA-256 of the other two files),
evaluator.safetensors (both encoders) and normalizer.safetensors; each file is written to a temporary
name and renamed into place, config last. Nothing is pickled.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from keytween.data import MotionItem
from keytween.errors import InputError
from keytween.features import (
    CONTACT,
    FEATURE_DIM,
    RIC,
    ROOT_XZ,
    ROOT_Y,
    ROOT_YAW,
    ROT,
    VEL,
    Normalizer,
    canonicalize,
    check_features,
    check_joints,
    convert_layout,
    features_to_joints,
    joints_to_features,
)
from keytween.files import save_tensors
from keytween.text import TextEmbedding

logger = logging.getLogger(__name__)

FORMAT_VERSION = 1
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "evaluator.safetensors"
NORMALIZER_FILE = "normalizer.safetensors"
METRICS_FILE = "metrics.jsonl"
# Feature channels the motion encoder reads: all but the foot contacts (see the module docstring).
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
class EvaluatorConfig:
    """Architecture and training settings of an evaluator; saved as config.json beside its weights."""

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
        for name in ("text_dim", "width", "latent_dim", "motion_layers", "text_layers", "heads", "ff_dim", "steps",
                     "batch_size", "max_rows"):  # fmt: skip
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(f"evaluator setting {name} must be a positive whole number, got {value!r}")
        if self.width % self.heads:
            raise InputError(f"evaluator width {self.width} must be a multiple of heads {self.heads}")
        for name, low, high in (("fps", 0.0, math.inf), ("temperature", 0.0, math.inf), ("learning_rate", 0.0, 1.0),
                                ("dropout", -1e-12, 1.0), ("similarity_threshold", -1.0, 1.0 + 1e-12),
                                ("crop_probability", -1e-12, 1.0 + 1e-12), ("weight_decay", -1e-12, math.inf),
                                ("grad_clip", 0.0, math.inf)):  # fmt: skip
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not low < value < high:
                raise InputError(f"evaluator setting {name} is out of range: {value!r}")
        if self.warmup_steps < 0 or isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise InputError("evaluator settings warmup_steps and seed must be whole numbers (warmup_steps >= 0)")

    def to_dict(self) -> dict:
        """Plain dict for JSON."""
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> EvaluatorConfig:
        """Inverse of to_dict()."""
        if not isinstance(values, dict):
            raise InputError(f"evaluator settings must be a JSON object, got {type(values).__name__}")
        unknown = set(values) - {f.name for f in fields(cls)}
        if unknown:
            raise InputError(f"unknown evaluator settings {sorted(unknown)}")
        return cls(**values)


# ------------------------------------------------------------------------------------------ networks
def _sinusoids(length: int, width: int, device: torch.device) -> torch.Tensor:
    """Transformer sinusoidal positions (length, width): any length, nothing learned."""
    position = torch.arange(length, device=device, dtype=torch.float32)[:, None]
    frequency = torch.exp(torch.arange(0, width, 2, device=device, dtype=torch.float32) * (-math.log(1e4) / width))
    table = torch.zeros(length, width, device=device)
    table[:, 0::2] = torch.sin(position * frequency)
    table[:, 1::2] = torch.cos(position * frequency)
    return table


class _ClsTransformer(nn.Module):
    """Tokens (batch, tokens, width) with mask (batch, tokens) True where real → the CLS output (batch, width)."""

    def __init__(self, width: int, layers: int, heads: int, ff_dim: int, dropout: float):
        super().__init__()
        self.cls = nn.Parameter(torch.randn(width) * 0.02)
        layer = nn.TransformerEncoderLayer(width, heads, ff_dim, dropout, activation="gelu", batch_first=True,
                                           norm_first=True)  # fmt: skip
        self.encoder = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(width)

    def forward(self, tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        batch, length, width = tokens.shape
        tokens = tokens + _sinusoids(length, width, tokens.device)
        x = torch.cat([self.cls.expand(batch, 1, width), tokens], dim=1)
        real = torch.cat([torch.ones(batch, 1, dtype=torch.bool, device=mask.device), mask], dim=1)
        return self.norm(self.encoder(x, src_key_padding_mask=~real)[:, 0])


class MotionEncoder(nn.Module):
    """Normalised features (batch, rows, 259) with row_mask (batch, rows) → unit latents (batch, latent_dim)."""

    def __init__(self, config: EvaluatorConfig):
        super().__init__()
        width = config.width
        self.project = nn.Linear(INPUT_CHANNELS, width)
        self.downsample = nn.ModuleList(nn.Conv1d(width, width, 3, stride=2, padding=1)
                                        for _ in range(DOWNSAMPLE_STAGES))  # fmt: skip
        self.body = _ClsTransformer(width, config.motion_layers, config.heads, config.ff_dim, config.dropout)
        self.out = nn.Linear(width, config.latent_dim)

    def forward(self, features: torch.Tensor, row_mask: torch.Tensor) -> torch.Tensor:
        x, mask = self.project(features), row_mask
        for conv in self.downsample:
            # Zeroed padding reads as the convolution's own zero padding: batching changes nothing.
            x = x * mask[..., None]
            x = F.gelu(conv(x.transpose(1, 2))).transpose(1, 2)
            mask = mask[:, ::2]  # output j is real when its centre row 2j is
        return F.normalize(self.out(self.body(x, mask)), dim=-1)


class CaptionEncoder(nn.Module):
    """Frozen text-encoder tokens (batch, tokens, text_dim) with token_mask → unit latents (batch, latent_dim)."""

    def __init__(self, config: EvaluatorConfig):
        super().__init__()
        self.project = nn.Linear(config.text_dim, config.width)
        self.body = _ClsTransformer(config.width, config.text_layers, config.heads, config.ff_dim, config.dropout)
        self.out = nn.Linear(config.width, config.latent_dim)

    def forward(self, tokens: torch.Tensor, token_mask: torch.Tensor) -> torch.Tensor:
        return F.normalize(self.out(self.body(self.project(tokens), token_mask)), dim=-1)


# -------------------------------------------------------------------------------------------- inputs
def _check_fps(fps: float) -> float:
    if isinstance(fps, bool) or not isinstance(fps, int | float | np.number) or not math.isfinite(fps) or fps <= 0:
        raise InputError(f"fps must be a positive number, got {fps!r}")
    return float(fps)


def joints_rows(joints: np.ndarray, fps: float, evaluator_fps: float, name: str = "motion") -> np.ndarray:
    """Relative-layout features (frames-1, 263) of world joints (frames, 22, 3), resampled to evaluator_fps."""
    from keytween.resample import resample_joints

    check_joints(joints, min_frames=1, name=name)
    positions = np.asarray(joints, dtype=np.float64)
    if fps != evaluator_fps:
        positions = resample_joints(positions, fps, evaluator_fps)
    if len(positions) < MIN_MOTION_FRAMES:
        raise InputError(f"{name} is too short to embed: {len(joints)} frame(s) at {fps:g} fps are "
                         f"{len(positions)} at the evaluator's {evaluator_fps:g} fps; it needs at least "
                         f"{MIN_MOTION_FRAMES} ({MIN_MOTION_FRAMES / evaluator_fps:g} s)")  # fmt: skip
    return joints_to_features(canonicalize(positions, floor=False), "humanml3d")


def item_rows(item: MotionItem, evaluator_fps: float) -> np.ndarray:
    """Relative-layout features (rows, 263) of a training item at evaluator_fps (converted, not re-encoded,
    when the item already has that frame rate)."""
    if item.fps == evaluator_fps:
        return np.asarray(convert_layout(item.features, "absolute", "humanml3d"), dtype=np.float32)
    joints = np.asarray(features_to_joints(item.features.astype(np.float64), "absolute"))
    return joints_rows(joints, item.fps, evaluator_fps, item.name)


def _fit_normalizer(rows: Sequence[np.ndarray]) -> Normalizer:
    """Per-channel mean and per-group std over every row (streamed in float64).

    As HumanML3D's cal_mean_variance (and so T2M's evaluators), each feature group shares one std, the
    mean of its channels' stds: a channel that hardly moves in the training data (the built-in corpus
    has several) would otherwise turn a millimetre of difference into a hundred standard deviations.
    """
    total, squares, count = np.zeros(FEATURE_DIM), np.zeros(FEATURE_DIM), 0
    for values in rows:
        values = values.astype(np.float64)
        total += values.sum(0)
        squares += (values**2).sum(0)
        count += len(values)
    mean = total / count
    std = np.sqrt(np.maximum(squares / count - mean**2, 0.0))
    for group in FEATURE_GROUPS:
        std[group] = std[group].mean()
    return Normalizer(mean, np.maximum(std, 1e-3))


def _pad(rows: Sequence[np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
    """Rows (n_i, C) → padded (batch, max n, C) float32 and mask (batch, max n)."""
    length = max(len(r) for r in rows)
    padded = np.zeros((len(rows), length, rows[0].shape[1]), np.float32)
    mask = np.zeros((len(rows), length), bool)
    for i, r in enumerate(rows):
        padded[i, : len(r)] = r
        mask[i, : len(r)] = True
    return torch.from_numpy(padded), torch.from_numpy(mask)


def _atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    with open(tmp, "rb") as handle:
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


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


# ------------------------------------------------------------------------------------------ evaluator
class Evaluator:
    """Trained motion and caption encoders into one latent space, their normalizer and settings."""

    def __init__(self, config: EvaluatorConfig, normalizer: Normalizer, device: str | torch.device = "cpu"):
        self.config = config
        self.normalizer = normalizer
        self.device = torch.device(device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise InputError("device cuda was asked for, but torch sees no CUDA device")
        self.motion_encoder = MotionEncoder(config).to(self.device).eval()
        self.caption_encoder = CaptionEncoder(config).to(self.device).eval()
        self._text = None  # the frozen text encoder, loaded on the first encode_texts

    @property
    def fps(self) -> float:
        """The frame rate the motion encoder works at."""
        return self.config.fps

    @property
    def latent_dim(self) -> int:
        """Dimension D of the embeddings."""
        return self.config.latent_dim

    def modules(self) -> list[nn.Module]:
        """The two trainable encoders."""
        return [self.motion_encoder, self.caption_encoder]

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Both encoders' weights under motion.* and caption.*."""
        state = {f"motion.{k}": v for k, v in self.motion_encoder.state_dict().items()}
        return state | {f"caption.{k}": v for k, v in self.caption_encoder.state_dict().items()}

    # ------------------------------------------------------------------------------------ files
    def save(self, folder: str | Path) -> Path:
        """Write config.json, evaluator.safetensors and normalizer.safetensors into folder (config last)."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        weights = {k: v.detach().cpu().contiguous() for k, v in self.state_dict().items()}
        metadata = {"format": str(FORMAT_VERSION)}
        _atomic_write(folder / WEIGHTS_FILE, lambda tmp: save_tensors(weights, tmp, metadata))
        _atomic_write(folder / NORMALIZER_FILE, lambda tmp: save_tensors(self.normalizer.state_dict(), tmp))
        # The checksums tie the three files together: a folder mixing two evaluators' files is refused.
        files = {name: _sha256(folder / name) for name in (WEIGHTS_FILE, NORMALIZER_FILE)}
        record = {"format": FORMAT_VERSION, "files": files, **self.config.to_dict()}
        text = json.dumps(record, indent=2, sort_keys=True) + "\n"
        _atomic_write(folder / CONFIG_FILE, lambda tmp: tmp.write_text(text))
        return folder

    @classmethod
    def load(cls, path: str | Path | None = None, device: str | torch.device = "cpu") -> Evaluator:
        """An evaluator from its folder or a shipped one's name (None: the default); a bad file gives an
        InputError naming it."""
        from keytween.checkpoint import read_tensors

        if isinstance(path, str) and path in SHIPPED_EVALUATORS and not Path(path).exists():
            path = default_evaluator_path(path)
        folder = default_evaluator_path() if path is None else Path(path).expanduser()
        if not (folder / CONFIG_FILE).is_file():
            hint = " (none is shipped yet: train one with `keytween train-evaluator`)" if path is None else ""
            raise InputError(f"{folder}: not an evaluator folder (no {CONFIG_FILE}){hint}")
        file = folder / CONFIG_FILE
        try:
            record = json.loads(file.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
            raise InputError(f"{file}: unreadable evaluator config ({error})") from None
        if not isinstance(record, dict) or record.get("format") != FORMAT_VERSION:
            raise InputError(f"{file}: not an evaluator config of format {FORMAT_VERSION}")
        try:
            config = EvaluatorConfig.from_dict({k: v for k, v in record.items() if k not in ("format", "files")})
        except (InputError, TypeError) as error:
            raise InputError(f"{file}: bad evaluator settings ({error})") from None
        checksums = record.get("files")
        if not isinstance(checksums, dict):
            raise InputError(f"{file}: lacks the checksums of the evaluator files")
        for name in (WEIGHTS_FILE, NORMALIZER_FILE):
            if (folder / name).is_file() and _sha256(folder / name) != checksums.get(name):
                raise InputError(f"{folder / name}: does not match {CONFIG_FILE} (the checksum differs: a changed "
                                 "file, or one from another evaluator)")  # fmt: skip
        try:
            normalizer = Normalizer.from_state_dict(read_tensors(folder / NORMALIZER_FILE))
        except InputError as error:
            message = str(error)
            name = str(folder / NORMALIZER_FILE)
            raise InputError(message if message.startswith(name) else f"{name}: {message}") from None
        with torch.random.fork_rng(devices=[]):  # the weights are overwritten: keep the caller's random state
            evaluator = cls(config, normalizer, device)
        weights = read_tensors(folder / WEIGHTS_FILE)
        try:
            for prefix, module in (("motion.", evaluator.motion_encoder), ("caption.", evaluator.caption_encoder)):
                module.load_state_dict({k.removeprefix(prefix): v for k, v in weights.items() if k.startswith(prefix)})
        except RuntimeError as error:
            first = str(error).splitlines()[0] if str(error) else "mismatch"
            raise InputError(f"{folder / WEIGHTS_FILE}: weights do not match {CONFIG_FILE} ({first})") from None
        return evaluator

    # ---------------------------------------------------------------------------------- encoding
    def _embed_rows(self, rows: Sequence[np.ndarray]) -> np.ndarray:
        """Unit embeddings (N, D) of relative-layout features, each (rows_i, 263) at the evaluator's fps."""
        return self._embed_normalized(
            [self.normalizer.normalize(np.asarray(r, np.float32))[:, :INPUT_CHANNELS] for r in rows]
        )

    @torch.inference_mode()
    def _embed_normalized(self, normalized: Sequence[np.ndarray]) -> np.ndarray:
        """Unit embeddings (N, D) of normalised motion-encoder inputs, each (rows_i, 259)."""
        order = np.argsort([len(r) for r in normalized], kind="stable")  # similar lengths share a batch
        out = np.zeros((len(normalized), self.latent_dim))
        for start in range(0, len(order), ENCODE_BATCH):
            chunk = order[start : start + ENCODE_BATCH]
            features, mask = _pad([normalized[i] for i in chunk])
            out[chunk] = self.motion_encoder(features.to(self.device), mask.to(self.device)).double().cpu().numpy()
        return out / np.linalg.norm(out, axis=-1, keepdims=True)

    def encode_motions(self, motions: Sequence[np.ndarray], fps: float) -> np.ndarray:
        """Unit embeddings (N, D) float64 of world-joint clips, each (frames, 22, 3) in metres at fps."""
        fps = _check_fps(fps)
        if isinstance(motions, np.ndarray) and motions.ndim == 3:
            raise InputError("motions is one clip (frames, 22, 3); pass a list of clips, e.g. [motion]")
        if len(motions) == 0:
            raise InputError("no motions to encode")
        return self._embed_rows([joints_rows(m, fps, self.fps, f"motions[{i}]") for i, m in enumerate(motions)])

    def encode_features(self, features: Sequence[np.ndarray], layout: str = "humanml3d") -> np.ndarray:
        """Unit embeddings (N, D) of feature clips, each (rows, 263) in `layout`, at the evaluator's fps."""
        if len(features) == 0:
            raise InputError("no features to encode")
        rows = []
        for i, clip in enumerate(features):
            check_features(clip, f"features[{i}]")
            if len(clip) < MIN_MOTION_FRAMES - 1:
                raise InputError(f"features[{i}] is too short to embed: {len(clip)} row(s); it needs at least "
                                 f"{MIN_MOTION_FRAMES - 1}")  # fmt: skip
            rows.append(np.asarray(convert_layout(np.asarray(clip, np.float32), layout, "humanml3d")))
        return self._embed_rows(rows)

    @torch.inference_mode()
    def embed_text(self, embedding: TextEmbedding) -> np.ndarray:
        """Unit embeddings (N, D) of already encoded captions (a TextEmbedding of the frozen text encoder)."""
        out = np.zeros((len(embedding), self.latent_dim))
        for start in range(0, len(embedding), ENCODE_BATCH):
            tokens = embedding.tokens[start : start + ENCODE_BATCH].to(self.device)
            mask = embedding.token_mask[start : start + ENCODE_BATCH].to(self.device)
            out[start : start + len(tokens)] = self.caption_encoder(tokens, mask).double().cpu().numpy()
        return out / np.linalg.norm(out, axis=-1, keepdims=True)

    def encode_texts(self, texts: Sequence[str]) -> np.ndarray:
        """Unit embeddings (N, D) float64 of captions."""
        if isinstance(texts, str):
            raise InputError("texts is one string; pass a list of captions, e.g. [text]")
        if len(texts) == 0:
            raise InputError("no texts to encode")
        if self._text is None:
            from keytween.text import CachedTextEncoder, load_text_encoder

            self._text = CachedTextEncoder(load_text_encoder(self.config.text_encoder, self.device))
            if self._text.dim != self.config.text_dim:
                raise InputError(f"text encoder '{self.config.text_encoder}' gives {self._text.dim}-dim tokens; this "
                                 f"evaluator was trained on {self.config.text_dim}")  # fmt: skip
        return self.embed_text(self._text.encode([str(t) for t in texts]))


# ------------------------------------------------------------------------------------ SS Similarity
def segment_bounds(keyframe_frames: np.ndarray, frames: int, fps: float) -> list[tuple[int, int]]:
    """Inclusive (first, last) frames of the segments between adjacent keyframes of a clip of `frames` frames.

    A segment shorter than MIN_SEGMENT_SECONDS is widened symmetrically about its middle to that length
    and shifted inwards where it would leave the clip (the whole clip when the clip is shorter). A clip
    with fewer than two distinct keyframes has one segment: the whole clip.
    """
    keys = np.asarray(keyframe_frames)
    if keys.ndim != 1 or (keys.size and not np.all(np.equal(np.mod(keys, 1), 0))):
        raise InputError(f"keyframe frames must be a 1-D list of whole frame numbers, got {keys.tolist()!r}")
    keys = np.unique(keys.astype(np.int64))
    if keys.size and (keys[0] < 0 or keys[-1] >= frames):
        raise InputError(f"keyframe frames must lie in 0..{frames - 1}, got {keys[0]}..{keys[-1]}")
    if len(keys) < 2:
        return [(0, frames - 1)]
    minimum = min(frames, int(math.ceil(MIN_SEGMENT_SECONDS * fps - 1e-9)) + 1)
    bounds = []
    for first, last in zip(keys[:-1].tolist(), keys[1:].tolist(), strict=True):
        missing = minimum - (last - first + 1)
        if missing > 0:
            first, last = first - missing // 2, last + missing - missing // 2
            shift = max(0, -first) - max(0, last - (frames - 1))
            first, last = first + shift, last + shift
        bounds.append((first, last))
    return bounds


def ss_similarity(
    evaluator: Evaluator,
    generated: Sequence[np.ndarray],
    real: Sequence[np.ndarray],
    keyframe_frames: Sequence[np.ndarray],
    fps: float,
) -> float:
    """SS Similarity: mean cosine between the embeddings of each generated segment between adjacent
    keyframes and the same segment of the real clip, over all segments of all clips (see segment_bounds).

    generated[i] and real[i] are world joints (frames, 22, 3) of the same length at fps; keyframe_frames[i]
    lists clip i's keyframed frame numbers.
    """
    fps = _check_fps(fps)
    if not (len(generated) == len(real) == len(keyframe_frames)) or not len(generated):
        raise InputError(f"give one real clip and one list of keyframe frames per generated clip, got "
                         f"{len(generated)}, {len(real)} and {len(keyframe_frames)}")  # fmt: skip
    generated_segments, real_segments = [], []
    for i, (ours, theirs, keys) in enumerate(zip(generated, real, keyframe_frames, strict=True)):
        ours, theirs = np.asarray(ours), np.asarray(theirs)
        check_joints(ours, 1, f"generated[{i}]")
        check_joints(theirs, 1, f"real[{i}]")
        if len(ours) != len(theirs):
            raise InputError(f"generated[{i}] has {len(ours)} frames and real[{i}] {len(theirs)}; they must match")
        for first, last in segment_bounds(keys, len(ours), fps):
            generated_segments.append(ours[first : last + 1])
            real_segments.append(theirs[first : last + 1])
    ours = evaluator.encode_motions(generated_segments, fps)
    theirs = evaluator.encode_motions(real_segments, fps)
    return float((ours * theirs).sum(axis=1).mean())


# ------------------------------------------------------------------------------------------ training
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


def first_captions(items: Sequence[MotionItem]) -> list[str]:
    """Each item's first caption: the fixed text of a clip in retrieval checks."""
    return [item.captions[0].text for item in items]


def _validate(evaluator: Evaluator, clips: list[_Clip], table: dict[str, TextEmbedding]) -> np.ndarray:
    from keytween.metrics import r_precision

    motions = evaluator._embed_normalized([c.rows for c in clips])
    texts = evaluator.embed_text(TextEmbedding.stack([table[c.captions[0][0]] for c in clips]))
    return r_precision(texts, motions, batch_size=min(32, len(clips)))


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

    from keytween.data.batching import step_rng
    from keytween.training import text_cache_file, text_table

    out = Path(out)
    started = time.monotonic()
    train_items = list(items.get("train") or [])
    if not train_items:
        raise InputError("no training clips for the evaluator")
    val_items = list(items.get("val") or [])
    train_rows = [item_rows(item, config.fps) for item in train_items]
    normalizer = _fit_normalizer(train_rows)
    train = _training_clips(train_items, train_rows, config, normalizer)
    if not train:
        raise InputError(f"no training clip has the {MIN_MOTION_FRAMES} frames an evaluator needs")
    del train_rows  # the normalised copies in `train` are what training reads
    val = _training_clips(val_items, [item_rows(item, config.fps) for item in val_items], config, normalizer)
    table = text_table(train_items + val_items, config.text_encoder, text_cache_file(config.text_encoder))
    dim = next(iter(table.values())).tokens.shape[-1]
    if dim != config.text_dim:
        raise InputError(f"text encoder '{config.text_encoder}' gives {dim}-dim tokens; text_dim is {config.text_dim}")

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
    for module in evaluator.modules():
        module.train()
    try:
        for step in range(config.steps):
            epoch, position = divmod(step, steps_per_epoch)
            # Each epoch visits the clips in its own seeded order, so a batch never holds a clip twice.
            order = np.random.default_rng([config.seed, epoch]).permutation(len(train))
            chosen = order[position * batch_size : (position + 1) * batch_size]
            rng = step_rng(config.seed, step, 0, "evaluator")
            views = [_crop(train[int(i)], rng, config) for i in chosen]
            features, mask = _pad([rows for rows, _ in views])
            captions = [text for _, text in views]
            text = TextEmbedding.stack([table[c] for c in captions])
            excluded = false_negatives(captions, text.pooled, chosen.tolist(), config.similarity_threshold)
            for group in optimizer.param_groups:
                group["lr"] = _learning_rate(config, step)
            motion = evaluator.motion_encoder(features.to(evaluator.device), mask.to(evaluator.device))
            latent = evaluator.caption_encoder(text.tokens.to(evaluator.device), text.token_mask.to(evaluator.device))
            loss = contrastive_loss(motion, latent, excluded, config.temperature)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            nn.utils.clip_grad_norm_(parameters, config.grad_clip)
            optimizer.step()
            losses.append(loss.item())
            bar.update(1)
            bar.set_postfix(loss=f"{losses[-1]:.3f}")
            if (step + 1) % steps_per_epoch == 0 or step + 1 == config.steps:
                record = {"epoch": epoch, "step": step, "loss": float(np.mean(losses[-(position + 1) :])),
                          "seconds": round(time.monotonic() - started, 2)}  # fmt: skip
                if val:
                    for module in evaluator.modules():
                        module.eval()
                    scores = _validate(evaluator, val, table)
                    record["val_r_precision"] = [round(float(s), 4) for s in scores]
                    bar.set_postfix(loss=f"{losses[-1]:.3f}", val_top3=f"{scores[-1]:.3f}")
                    for module in evaluator.modules():
                        module.train()
                validation.append(record)
                with open(out / METRICS_FILE, "a") as handle:
                    handle.write(json.dumps(record) + "\n")
    finally:
        bar.close()
        for module in evaluator.modules():
            module.eval()
    evaluator.save(out)
    return EvaluatorTrainResult(evaluator, out, losses, validation, time.monotonic() - started)


@dataclass(frozen=True)
class RetrievalCheck:
    """R-precision top-1..3 of clips against their own captions, shuffled captions, and chance."""

    clips: int
    own: np.ndarray
    shuffled: np.ndarray
    chance: np.ndarray

    def describe(self, split: str = "test") -> str:
        """The figures in one sentence, for a command's output."""
        from keytween.metrics import R_PRECISION_BATCH

        figures = lambda values: " / ".join(f"{value:.3f}" for value in values)  # noqa: E731
        batch = min(R_PRECISION_BATCH, self.clips)
        return (f"R-precision top-1/2/3 of {self.clips} {split} clips (batches of {batch}): own captions "
                f"{figures(self.own)}, shuffled captions {figures(self.shuffled)}, "
                f"chance {figures(self.chance)}")  # fmt: skip


def retrieval_check(evaluator: Evaluator, items: Sequence[MotionItem], rng: int = 0) -> RetrievalCheck:
    """How well an evaluator matches clips (at its fps) with their first captions, in batches of 32 (fewer
    when there are fewer clips); shuffled captions should sit at chance."""
    from keytween.metrics import R_PRECISION_BATCH, R_PRECISION_TOP_K, r_precision

    items = [item for item in items if item.num_frames >= MIN_MOTION_FRAMES - 1]
    if len(items) < R_PRECISION_TOP_K:
        raise InputError(f"a retrieval check needs at least {R_PRECISION_TOP_K} clips, got {len(items)}")
    motions = evaluator._embed_rows([item_rows(item, evaluator.fps) for item in items])
    texts = evaluator.encode_texts(first_captions(items))
    batch = min(R_PRECISION_BATCH, len(items))
    shuffled = texts[np.random.default_rng(rng).permutation(len(texts))]
    chance = np.arange(1, R_PRECISION_TOP_K + 1) / batch
    return RetrievalCheck(len(items), r_precision(texts, motions, batch, rng=rng),
                          r_precision(shuffled, motions, batch, rng=rng), chance)  # fmt: skip
