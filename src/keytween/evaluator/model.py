"""`Evaluator`: the trained encoders, their normalizer and settings; its folder (save, load with
checksums) and the embeddings of motions, features and captions."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch import nn

from keytween.errors import InputError
from keytween.evaluator.config import (
    CONFIG_FILE,
    ENCODE_BATCH,
    FORMAT_VERSION,
    INPUT_CHANNELS,
    MIN_MOTION_FRAMES,
    NORMALIZER_FILE,
    SHIPPED_EVALUATORS,
    WEIGHTS_FILE,
    EvaluatorConfig,
    default_evaluator_path,
)
from keytween.evaluator.encoders import CaptionEncoder, MotionEncoder
from keytween.evaluator.inputs import check_fps, joints_rows, pad_rows
from keytween.features import Normalizer, check_features, convert_layout
from keytween.files import atomic_write, atomic_write_text, read_record, save_tensors
from keytween.text import TextEmbedding


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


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
        atomic_write(folder / WEIGHTS_FILE, lambda tmp: save_tensors(weights, tmp, metadata), fsync=True)
        atomic_write(folder / NORMALIZER_FILE, lambda tmp: save_tensors(self.normalizer.state_dict(), tmp), fsync=True)
        # The checksums tie the three files together: a folder mixing two evaluators' files is refused.
        files = {name: sha256(folder / name) for name in (WEIGHTS_FILE, NORMALIZER_FILE)}
        record = {"format": FORMAT_VERSION, "files": files, **self.config.to_dict()}
        text = json.dumps(record, indent=2, sort_keys=True) + "\n"
        atomic_write_text(folder / CONFIG_FILE, text, fsync=True)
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
        record = read_record(file, FORMAT_VERSION, "evaluator config")
        try:
            config = EvaluatorConfig.from_dict({k: v for k, v in record.items() if k not in ("format", "files")})
        except (InputError, TypeError) as error:
            raise InputError(f"{file}: bad evaluator settings ({error})") from None
        checksums = record.get("files")
        if not isinstance(checksums, dict):
            raise InputError(f"{file}: lacks the checksums of the evaluator files")
        for name in (WEIGHTS_FILE, NORMALIZER_FILE):
            if (folder / name).is_file() and sha256(folder / name) != checksums.get(name):
                raise InputError(
                    f"{folder / name}: does not match {CONFIG_FILE} (the checksum differs: a changed "
                    "file, or one from another evaluator)"
                )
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
    def embed_rows(self, rows: Sequence[np.ndarray]) -> np.ndarray:
        """Unit embeddings (N, D) of relative-layout features, each (rows_i, 263) at the evaluator's fps."""
        return self.embed_normalized(
            [self.normalizer.normalize(np.asarray(r, np.float32))[:, :INPUT_CHANNELS] for r in rows]
        )

    @torch.inference_mode()
    def embed_normalized(self, normalized: Sequence[np.ndarray]) -> np.ndarray:
        """Unit embeddings (N, D) of normalised motion-encoder inputs, each (rows_i, 259)."""
        order = np.argsort([len(r) for r in normalized], kind="stable")  # similar lengths share a batch
        out = np.zeros((len(normalized), self.latent_dim))
        for start in range(0, len(order), ENCODE_BATCH):
            chunk = order[start : start + ENCODE_BATCH]
            features, mask = pad_rows([normalized[i] for i in chunk])
            out[chunk] = self.motion_encoder(features.to(self.device), mask.to(self.device)).double().cpu().numpy()
        return out / np.linalg.norm(out, axis=-1, keepdims=True)

    def encode_motions(self, motions: Sequence[np.ndarray], fps: float) -> np.ndarray:
        """Unit embeddings (N, D) float64 of world-joint clips, each (frames, 22, 3) in metres at fps."""
        fps = check_fps(fps)
        if isinstance(motions, np.ndarray) and motions.ndim == 3:
            raise InputError("motions is one clip (frames, 22, 3); pass a list of clips, e.g. [motion]")
        if len(motions) == 0:
            raise InputError("no motions to encode")
        return self.embed_rows([joints_rows(m, fps, self.fps, f"motions[{i}]") for i, m in enumerate(motions)])

    def encode_features(self, features: Sequence[np.ndarray], layout: str = "humanml3d") -> np.ndarray:
        """Unit embeddings (N, D) of feature clips, each (rows, 263) in `layout`, at the evaluator's fps."""
        if len(features) == 0:
            raise InputError("no features to encode")
        rows = []
        for i, clip in enumerate(features):
            check_features(clip, f"features[{i}]")
            if len(clip) < MIN_MOTION_FRAMES - 1:
                raise InputError(
                    f"features[{i}] is too short to embed: {len(clip)} row(s); it needs at least "
                    f"{MIN_MOTION_FRAMES - 1}"
                )
            rows.append(np.asarray(convert_layout(np.asarray(clip, np.float32), layout, "humanml3d")))
        return self.embed_rows(rows)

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
                raise InputError(
                    f"text encoder '{self.config.text_encoder}' gives {self._text.dim}-dim tokens; this "
                    f"evaluator was trained on {self.config.text_dim}"
                )
        return self.embed_text(self._text.encode([str(t) for t in texts]))
