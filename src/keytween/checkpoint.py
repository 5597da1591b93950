"""Checkpoints: safetensors weights + JSON configs, written atomically, read without pickle.

A training run folder holds `ckpt-NNNNNNN/` folders and a `latest` file naming the newest complete
one. Each checkpoint folder has
    config.json             model, diffusion, training and text-encoder settings, step, format
    model.safetensors       EMA weights (what inference uses) and the feature normalizer
    train_state.safetensors raw weights, EMA state and optimizer tensors (only needed to resume)
    train_state.json        the optimizer's structure
A shipped model is a folder with just config.json and model.safetensors.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import torch

from keytween.diffusion import DiffusionConfig
from keytween.errors import CheckpointError, InputError
from keytween.features import Normalizer
from keytween.files import atomic_write_text, publish_folder, read_record, save_tensors
from keytween.limits import MAX_FPS, MAX_FRAMES
from keytween.model import ModelConfig, MotionUNet
from keytween.settings import FPS, check_fields, setting

# Format 2 (issue #18) dropped the settings of failed experiments from config.json; format 1 configs are
# read once they are shown not to use any of them (_upgrade_format_1).
FORMAT_VERSION = 2
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
STATE_FILE = "train_state.safetensors"
STATE_JSON = "train_state.json"
LATEST_FILE = "latest"


@dataclass
class LoadedModel:
    """A model ready for inference: EMA weights in eval mode, its normalizer and its settings."""

    model: MotionUNet
    normalizer: Normalizer
    model_config: ModelConfig
    diffusion_config: DiffusionConfig
    text_encoder: str
    fps: float
    step: int
    path: Path


def _write_json(path: Path, data: dict) -> None:
    path.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")


def _replace_file(path: Path, text: str) -> None:
    atomic_write_text(path, text, fsync=True)


def _fsync_folder(folder: Path) -> None:
    for file in folder.iterdir():
        with open(file, "rb") as handle:
            os.fsync(handle.fileno())


def flatten_optimizer(state: dict) -> tuple[dict[str, torch.Tensor], dict]:
    """Optimizer state_dict → (tensors, JSON-able structure), so no pickle is needed."""
    tensors: dict[str, torch.Tensor] = {}
    layout: dict[str, dict[str, object]] = {}
    for index, values in state["state"].items():
        layout[str(index)] = {}
        for key, value in values.items():
            if isinstance(value, torch.Tensor):
                tensors[f"optim.{index}.{key}"] = value.detach().cpu().contiguous()
                layout[str(index)][key] = "tensor"
            else:
                layout[str(index)][key] = value
    groups = [
        {k: (list(v) if isinstance(v, tuple) else v) for k, v in group.items()} for group in state["param_groups"]
    ]
    return tensors, {"state": layout, "param_groups": groups}


def unflatten_optimizer(tensors: dict[str, torch.Tensor], structure: dict) -> dict:
    """Inverse of flatten_optimizer()."""
    state = {}
    for index, values in structure["state"].items():
        state[int(index)] = {
            key: (tensors[f"optim.{index}.{key}"] if value == "tensor" else value) for key, value in values.items()
        }
    groups = [{k: (tuple(v) if k == "betas" else v) for k, v in group.items()} for group in structure["param_groups"]]
    return {"state": state, "param_groups": groups}


def save_checkpoint(
    run_dir: Path,
    step: int,
    config: dict,
    ema_state: dict[str, torch.Tensor],
    normalizer: Normalizer,
    train_state: dict[str, torch.Tensor],
    optimizer_structure: dict,
    keep: int = 2,
) -> Path:
    """Write ckpt-<step>/ atomically, point `latest` at it, keep the newest `keep` checkpoints."""
    run_dir.mkdir(parents=True, exist_ok=True)
    final = run_dir / f"ckpt-{step:07d}"
    staging = run_dir / f".ckpt-{step:07d}.tmp"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    try:
        weights = {f"model.{k}": v.detach().cpu().contiguous() for k, v in ema_state.items()}
        weights |= normalizer.state_dict()
        save_tensors(weights, staging / WEIGHTS_FILE, {"format": str(FORMAT_VERSION)})
        save_tensors(train_state, staging / STATE_FILE)
        _write_json(staging / STATE_JSON, optimizer_structure)
        _write_json(staging / CONFIG_FILE, {**config, "format": FORMAT_VERSION, "step": step})
        _fsync_folder(staging)
    except BaseException:  # a full disk part-way: no half-written checkpoint left beside the run's
        shutil.rmtree(staging, ignore_errors=True)
        raise
    shutil.rmtree(final, ignore_errors=True)
    staging.rename(final)
    _replace_file(run_dir / LATEST_FILE, final.name + "\n")
    checkpoints = sorted(p for p in run_dir.glob("ckpt-*") if p.is_dir())
    for old in checkpoints[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    for leftover in run_dir.glob(".ckpt-*.tmp"):
        shutil.rmtree(leftover, ignore_errors=True)
    return final


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The newest complete checkpoint of a run folder, or None."""
    pointer = run_dir / LATEST_FILE
    if not pointer.is_file():
        return None
    try:
        if pointer.stat().st_size > 4096:
            raise CheckpointError(f"{pointer}: {pointer.stat().st_size:,} bytes; a checkpoint pointer is one name")
        name = pointer.read_text(encoding="utf-8").strip()
    except (OSError, UnicodeDecodeError):
        raise CheckpointError(f"{pointer}: unreadable (not one checkpoint's name in UTF-8 text)") from None
    if not name or "/" in name or "\\" in name or name in (".", "..") or not name.isprintable():
        raise CheckpointError(f"{pointer}: does not name a checkpoint folder of this run ({name[:40]!r})")
    folder = run_dir / name
    if not (folder / CONFIG_FILE).is_file():
        raise CheckpointError(f"{pointer}: names {folder.name}, which is missing or incomplete")
    return folder


# The models shipped inside the package, by name (a folder of that name in the working directory wins).
SHIPPED_MODELS: dict[str, str] = {
    "default": "assets/model",
    "procedural": "assets/model-procedural",
    "vocabulary": "assets/model-vocabulary",
}


def shipped_model_path(name: str = "default") -> Path:
    """The folder of a model shipped inside the package."""
    from importlib import resources

    if name not in SHIPPED_MODELS:
        raise InputError(f"unknown shipped model '{name}'; choose one of {', '.join(SHIPPED_MODELS)}")
    return Path(str(resources.files("keytween").joinpath(SHIPPED_MODELS[name])))


def resolve(path: str | Path) -> Path:
    """A checkpoint folder from a checkpoint folder, a run folder (its latest), a config.json path or the
    name of a shipped model (SHIPPED_MODELS: 'default', 'procedural', 'vocabulary')."""
    if isinstance(path, str) and path in SHIPPED_MODELS and not Path(path).exists():
        path = shipped_model_path(path)
    path = Path(path).expanduser()
    if path.is_file() and path.name == CONFIG_FILE:
        path = path.parent
    if not path.exists():
        raise CheckpointError(f"{path}: no such model or checkpoint")
    if (path / CONFIG_FILE).is_file():
        return path
    found = latest_checkpoint(path) if path.is_dir() else None
    if found is None:
        raise CheckpointError(f"{path}: not a keytween model (no {CONFIG_FILE}, no '{LATEST_FILE}' checkpoint)")
    return found


@dataclass(frozen=True)
class SavedSettings:
    """The settings of a checkpoint's config.json beside its model, diffusion and training configs."""

    text_encoder: str = setting("minilm", "the text encoder the model reads captions with", max_length=1000)
    fps: float = setting(20.0, FPS, help="frame rate of the model's motions")
    step: int = setting(0, "optimizer steps the weights have had", low=0, high=10**12)

    def __post_init__(self) -> None:
        check_fields(self, "checkpoint")


def read_config(folder: Path) -> dict:
    """The checkpoint's config.json in the current format, checked for format, required keys and the values
    of the settings beside the configs (SavedSettings; the configs are checked as they are read)."""
    file = folder / CONFIG_FILE
    config = read_record(file, (1, FORMAT_VERSION), "checkpoint", CheckpointError)
    if config["format"] == 1:
        config = _upgrade_format_1(config, file)
    for key in ("model", "diffusion", "text_encoder", "fps", "step"):
        if key not in config:
            raise CheckpointError(f"{file}: checkpoint config lacks '{key}'")
    try:
        SavedSettings(config["text_encoder"], config["fps"], config["step"])
    except InputError as error:
        raise CheckpointError(f"{file}: {error}") from None
    return config


# Experiments tried and retired (CHANGELOG.md), as format 1 configs stated them:
# section, setting, the value every kept model has, what a format 1 config lacking it meant, and why it went.
RETIRED_SETTINGS: tuple[tuple[str, str, object, object, str], ...] = (
    ("model", "norm", "layer", "group", "GroupNorm over channels and time takes each group's mean over time away, "
     "so the network could not carry a clip's root path"),
    ("model", "output_norm", False, True, "GroupNorm before the output convolution, the same loss"),
    ("model", "input_skip", False, False, "a learned gate adding g(t) * x_t to the output learned to copy x_t's "
     "noise"),
    ("diffusion", "parametrization", "x0", "x0", "the skip variants x0-skip / x0-root-skip left the output near 0 "
     "on the skipped channels, so DDIM kept the initial noise there"),
)  # fmt: skip
# Training terms added during format 1: a run saved before one existed trained without it, and resumes so.
FORMAT_1_TRAIN_DEFAULTS: dict[str, object] = {"velocity_weight": 0.0, "root_weight": 1.0, "auxiliary_weight": 1.0,
                                              "ema_warmup": False}  # fmt: skip


def _upgrade_format_1(config: dict, file: Path) -> dict:
    """A format 1 config as format 2: its retired settings checked against the kept values and dropped (one
    that differs is a CheckpointError naming it), the training terms it predates filled in."""
    config = {**config, "format": FORMAT_VERSION}
    for section, key, kept, absent, why in RETIRED_SETTINGS:
        if not isinstance(config.get(section), dict):
            continue  # read_config and load_model say what is wrong with it
        values = dict(config[section])
        stated = f"{key}={values[key]!r}" if key in values else f"{key}={absent!r} (by leaving it out)"
        if values.pop(key, absent) != kept:
            raise CheckpointError(
                f"{file}: a checkpoint of format 1 with the retired {section} setting {stated}, "
                f"which keytween no longer has ({why}; CHANGELOG.md); load it with the "
                "keytween that made it"
            )
        config[section] = values
    if isinstance(config.get("train"), dict):
        config["train"] = {**FORMAT_1_TRAIN_DEFAULTS, **config["train"]}
    return config


def read_tensors(file: Path) -> dict[str, torch.Tensor]:
    """All tensors of a safetensors file; corrupt or truncated files give a CheckpointError naming it."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    if not file.is_file():
        raise CheckpointError(f"{file}: missing")
    try:
        return load_file(str(file))
    except (SafetensorError, OSError, ValueError, RuntimeError) as error:
        raise CheckpointError(f"{file}: corrupt or truncated weights ({error})") from None


def _network_shapes(config: ModelConfig, source: Path) -> dict[str, tuple[int, ...]]:
    """The parameter shapes the settings make, from a network built on torch's meta device (no memory), so
    settings that build no network, or an enormous one (channels: 200000), are refused before anything is
    allocated."""
    try:
        with torch.device("meta"):
            return {name: tuple(value.shape) for name, value in MotionUNet(config).state_dict().items()}
    except (TypeError, ValueError, ZeroDivisionError, RuntimeError, OverflowError, AssertionError) as error:
        raise CheckpointError(f"{source}: the model settings build no network ({str(error)[:150]})") from None


def _check_shapes(expected: dict[str, tuple[int, ...]], found: dict[str, tuple[int, ...]], source: Path) -> None:
    for name, shape in found.items():
        if name in expected and expected[name] != shape:
            raise CheckpointError(
                f"{source}: weights do not match the model settings ({name}: {shape} in the file, "
                f"{expected[name]} by the settings)"
            )


def model_from_weights(config: ModelConfig, weights: dict[str, torch.Tensor], source: Path) -> MotionUNet:
    """A MotionUNet with the given `model.*` weights; shape or name mismatches name the file (checked on the
    meta device first, _network_shapes)."""
    state = {k.removeprefix("model."): v.float() for k, v in weights.items() if k.startswith("model.")}
    _check_shapes(_network_shapes(config, source), {name: tuple(v.shape) for name, v in state.items()}, source)
    model = MotionUNet(config)
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as error:
        first = str(error).splitlines()[0] if str(error) else "mismatch"
        raise CheckpointError(f"{source}: weights do not match the model settings ({first})") from None
    return model


def _network_size_problem(values: dict) -> str | None:
    """Why a model's settings ask for a network no checkpoint has (a billion layers would take hours to
    build even on the meta device), or None: counts of layers, blocks and heads at most 64, widths at
    most 16,384, at most 8 levels."""
    for name, value in values.items():
        numbers = value if isinstance(value, list | tuple) else [value]
        if name == "channel_mults" and len(numbers) > 8:
            return f"{name} has {len(numbers)} levels; the limit is 8"
        bound = 64 if name.endswith(("layers", "heads", "blocks_per_level", "mults")) else 16_384
        if name == "max_frames":
            bound = MAX_FRAMES
        for number in numbers:
            if isinstance(number, int) and not isinstance(number, bool) and abs(number) > bound:
                return f"{name} {number} is beyond {bound:,}"
    return None


def checked_settings(folder: Path, config: dict) -> tuple[ModelConfig, DiffusionConfig, float, int]:
    """The model and diffusion settings, fps and step of a checkpoint's config (read_config's), each checked."""
    problem = _network_size_problem(config["model"]) if isinstance(config["model"], dict) else None
    if problem:
        raise CheckpointError(f"{folder / CONFIG_FILE}: bad model settings ({problem})")
    try:
        model_config = ModelConfig.from_dict(config["model"])
        diffusion_config = DiffusionConfig.from_dict(config["diffusion"])
    except (InputError, TypeError, ValueError, OverflowError) as error:
        raise CheckpointError(f"{folder / CONFIG_FILE}: bad model settings ({error})") from None
    fps, step = config["fps"], config["step"]
    if isinstance(fps, bool) or not isinstance(fps, int | float) or not 0 < fps <= MAX_FPS:
        raise CheckpointError(f"{folder / CONFIG_FILE}: fps must be a number in (0, {MAX_FPS:g}], got {fps!r:.40}")
    if isinstance(step, bool) or not isinstance(step, int) or step < 0:
        raise CheckpointError(f"{folder / CONFIG_FILE}: step must be a whole number >= 0, got {step!r:.40}")
    if not isinstance(config["text_encoder"], str):
        raise CheckpointError(
            f"{folder / CONFIG_FILE}: text_encoder must be a name, got {config['text_encoder']!r:.40}"
        )
    return model_config, diffusion_config, float(fps), step


def check_model(path: str | Path) -> Path:
    """The checkpoint folder of a model, its config and its weights' shapes checked as load_model would,
    without reading the weights (their file's header only): for a server to refuse a broken model at start."""
    from safetensors import SafetensorError, safe_open

    folder = resolve(path)
    model_config, *_ = checked_settings(folder, read_config(folder))
    file = folder / WEIGHTS_FILE
    if not file.is_file():
        raise CheckpointError(f"{file}: missing")
    try:
        with safe_open(str(file), "pt") as weights:
            found = {
                key.removeprefix("model."): tuple(weights.get_slice(key).get_shape())
                for key in weights.keys()  # noqa: SIM118  (safe_open is no mapping)
                if key.startswith("model.")
            }
    except (SafetensorError, OSError, ValueError, RuntimeError) as error:
        raise CheckpointError(f"{file}: corrupt or truncated weights ({str(error)[:150]})") from None
    expected = _network_shapes(model_config, file)
    _check_shapes(expected, found, file)
    if set(expected) != set(found):
        missing = sorted(set(expected) ^ set(found))[0]
        raise CheckpointError(f"{file}: weights do not match the model settings ({missing} is in only one of them)")
    return folder


def load_model(path: str | Path, device: str | torch.device = "cpu") -> LoadedModel:
    """Load a model for inference from a model folder, checkpoint folder or run folder."""
    folder = resolve(path)
    config = read_config(folder)
    model_config, diffusion_config, fps, step = checked_settings(folder, config)
    weights = read_tensors(folder / WEIGHTS_FILE)
    try:
        normalizer = Normalizer.from_state_dict(weights)
    except InputError as error:
        raise CheckpointError(f"{folder / WEIGHTS_FILE}: {error}") from None
    model = model_from_weights(model_config, weights, folder / WEIGHTS_FILE).to(device).eval()
    return LoadedModel(model, normalizer, model_config, diffusion_config, config["text_encoder"], fps, step, folder)


def export_model(source: str | Path, target: str | Path, force: bool = False) -> Path:
    """Copy what inference needs (config.json, model.safetensors) of a run's latest checkpoint into a
    model folder; the folder is written beside the target and renamed into place. Replacing a model
    folder (force) keeps the files in it that are not the model's own (a LICENSE.md, a README)."""
    folder = check_model(source)
    read_tensors(folder / WEIGHTS_FILE)
    target = Path(target)
    if target.exists() and any(target.iterdir()) and not force:
        raise InputError(f"{target}: already exists and is not empty (use --force to replace it)")
    staging = target.with_name(target.name + ".tmp")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    try:
        shutil.copy2(folder / CONFIG_FILE, staging / CONFIG_FILE)
        shutil.copy2(folder / WEIGHTS_FILE, staging / WEIGHTS_FILE)
        if target.is_dir():
            for kept in target.iterdir():
                if kept.name in (CONFIG_FILE, WEIGHTS_FILE):
                    continue
                if kept.is_dir():
                    shutil.copytree(kept, staging / kept.name, symlinks=True)
                else:
                    shutil.copy2(kept, staging / kept.name, follow_symlinks=False)
        publish_folder(staging, target)  # the earlier folder is removed only once the new one is in place
    finally:
        shutil.rmtree(staging, ignore_errors=True)  # what a failure (a full disk) left
    return target
