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
from keytween.files import atomic_write_text, read_record, save_tensors
from keytween.model import ModelConfig, MotionUNet

FORMAT_VERSION = 1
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
    weights = {f"model.{k}": v.detach().cpu().contiguous() for k, v in ema_state.items()}
    weights |= normalizer.state_dict()
    save_tensors(weights, staging / WEIGHTS_FILE, {"format": str(FORMAT_VERSION)})
    save_tensors(train_state, staging / STATE_FILE)
    _write_json(staging / STATE_JSON, optimizer_structure)
    _write_json(staging / CONFIG_FILE, {**config, "format": FORMAT_VERSION, "step": step})
    _fsync_folder(staging)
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
    folder = run_dir / pointer.read_text().strip()
    if not (folder / CONFIG_FILE).is_file():
        raise CheckpointError(f"{pointer}: names {folder.name}, which is missing or incomplete")
    return folder


# The models shipped inside the package, by name (a folder of that name in the working directory wins).
SHIPPED_MODELS: dict[str, str] = {"default": "assets/model", "procedural": "assets/model-procedural"}


def shipped_model_path(name: str = "default") -> Path:
    """The folder of a model shipped inside the package."""
    from importlib import resources

    if name not in SHIPPED_MODELS:
        raise InputError(f"unknown shipped model '{name}'; choose one of {', '.join(SHIPPED_MODELS)}")
    return Path(str(resources.files("keytween").joinpath(SHIPPED_MODELS[name])))


def resolve(path: str | Path) -> Path:
    """A checkpoint folder from a checkpoint folder, a run folder (its latest), a config.json path or the
    name of a shipped model (SHIPPED_MODELS: 'default', 'procedural')."""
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


def read_config(folder: Path) -> dict:
    """The checkpoint's config.json, checked for format and required keys."""
    file = folder / CONFIG_FILE
    config = read_record(file, FORMAT_VERSION, "checkpoint config", CheckpointError)
    for key in ("model", "diffusion", "text_encoder", "fps", "step"):
        if key not in config:
            raise CheckpointError(f"{file}: checkpoint config lacks '{key}'")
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


def model_from_weights(config: ModelConfig, weights: dict[str, torch.Tensor], source: Path) -> MotionUNet:
    """A MotionUNet with the given `model.*` weights; shape or name mismatches name the file."""
    model = MotionUNet(config)
    state = {k.removeprefix("model."): v.float() for k, v in weights.items() if k.startswith("model.")}
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as error:
        first = str(error).splitlines()[0] if str(error) else "mismatch"
        raise CheckpointError(f"{source}: weights do not match the model settings ({first})") from None
    return model


def load_model(path: str | Path, device: str | torch.device = "cpu") -> LoadedModel:
    """Load a model for inference from a model folder, checkpoint folder or run folder."""
    folder = resolve(path)
    config = read_config(folder)
    try:
        model_config = ModelConfig.from_dict(config["model"])
        diffusion_config = DiffusionConfig.from_dict(config["diffusion"])
    except (InputError, TypeError) as error:
        raise CheckpointError(f"{folder / CONFIG_FILE}: bad model settings ({error})") from None
    weights = read_tensors(folder / WEIGHTS_FILE)
    try:
        normalizer = Normalizer.from_state_dict(weights)
    except InputError as error:
        raise CheckpointError(f"{folder / WEIGHTS_FILE}: {error}") from None
    model = model_from_weights(model_config, weights, folder / WEIGHTS_FILE).to(device).eval()
    return LoadedModel(model, normalizer, model_config, diffusion_config, str(config["text_encoder"]),
                       float(config["fps"]), int(config["step"]), folder)  # fmt: skip


def export_model(source: str | Path, target: str | Path, force: bool = False) -> Path:
    """Copy what inference needs (config.json, model.safetensors) of a run's latest checkpoint into a
    model folder; the folder is written beside the target and renamed into place."""
    folder = resolve(source)
    read_config(folder)
    read_tensors(folder / WEIGHTS_FILE)
    target = Path(target)
    if target.exists() and any(target.iterdir()) and not force:
        raise InputError(f"{target}: already exists and is not empty (use --force to replace it)")
    staging = target.with_name(target.name + ".tmp")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    shutil.copy2(folder / CONFIG_FILE, staging / CONFIG_FILE)
    shutil.copy2(folder / WEIGHTS_FILE, staging / WEIGHTS_FILE)
    shutil.rmtree(target, ignore_errors=True)
    staging.rename(target)
    return target
