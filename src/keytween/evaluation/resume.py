"""Finished units of an evaluation kept on disk, so that a run stopped part-way (a session's end, a
killed process) continues where it stopped: `keytween eval --resume` makes only the units it lacks.

A unit (one setting in one repeat) is stored when it ends as `units/r<repeat>-p<plan>.json` in the
output folder: its scores and seconds per row, and the fingerprint of what made them (the run's
settings, the setting, its rows, the weights of the models and of the evaluator); the figures'
examples, where the unit has them, beside it as a `.npz`. A file whose fingerprint differs from the
run's is made again."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from keytween.errors import InputError
from keytween.evaluation.making import Examples
from keytween.evaluation.protocols import Setting
from keytween.files import atomic_write, atomic_write_text, read_json


def fingerprint(config: dict, setting: Setting, rows: list[str], models: dict[str, str], evaluator: str) -> str:
    """A digest of everything a unit's scores depend on."""
    stated = {"config": config, "setting": asdict(setting), "rows": rows, "models": models, "evaluator": evaluator}
    return hashlib.sha256(json.dumps(stated, sort_keys=True, default=str).encode()).hexdigest()


def weights_digest(*holders) -> str:
    """A digest of the tensors in the state dicts of holders (networks, normalizers): what a model or an
    evaluator is, whatever folder it was read from (a retrained model at the same path differs)."""
    digest = hashlib.sha256()
    for holder in holders:
        for name, tensor in sorted(holder.state_dict().items()):
            digest.update(name.encode())
            digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()


def _name(repeat: int, plan: int) -> str:
    return f"r{repeat}-p{plan}"


def save_unit(
    folder: Path,
    repeat: int,
    plan: int,
    digest: str,
    values: list[dict[str, float]],
    seconds: list[float],
    examples: Examples | None,
) -> None:
    """Keep one finished unit (written atomically: a unit is on disk whole or not at all)."""
    folder.mkdir(parents=True, exist_ok=True)
    if examples is not None:
        arrays = {f"joints/{key}": value for key, value in examples.joints.items()}
        for key in ("keyframe_frames", "root_keyframes"):
            if getattr(examples, key) is not None:
                arrays[key] = getattr(examples, key)
        if examples.trajectory is not None:
            parts = ("trajectory/before", "trajectory/after", "trajectory/weights")
            arrays |= dict(zip(parts, examples.trajectory, strict=True))
        atomic_write(folder / f"{_name(repeat, plan)}.npz", lambda temp: _savez(temp, arrays))
    record = {
        "fingerprint": digest,
        "values": values,
        "seconds": seconds,
        "examples": None
        if examples is None
        else {
            "setting": asdict(examples.setting) if examples.setting else None,
            "clip_name": examples.clip_name,
            "fps": examples.fps,
            "trajectory_method": examples.trajectory_method,
        },
    }
    atomic_write_text(folder / f"{_name(repeat, plan)}.json", json.dumps(record))


def _savez(path: Path, arrays: dict[str, np.ndarray]) -> None:
    with open(path, "wb") as handle:
        np.savez(handle, **arrays)


def load_unit(
    folder: Path, repeat: int, plan: int, digest: str
) -> tuple[list[dict[str, float]], list[float], Examples | None] | None:
    """A unit kept by save_unit with this fingerprint: (values, seconds, examples); None if there is none
    (or it is unreadable, or it was made by other settings)."""
    path = folder / f"{_name(repeat, plan)}.json"
    try:
        record = read_json(path)
    except InputError:
        return None
    if not isinstance(record, dict) or record.get("fingerprint") != digest:
        return None
    examples = None
    if record.get("examples") is not None:
        stated = record["examples"]
        try:
            with np.load(folder / f"{_name(repeat, plan)}.npz", allow_pickle=False) as arrays:
                loaded = {key: arrays[key] for key in arrays.files}
        except (OSError, ValueError):
            return None
        examples = Examples(
            setting=None if stated["setting"] is None else Setting(**stated["setting"]),
            clip_name=stated["clip_name"],
            fps=stated["fps"],
            joints={key.split("/", 1)[1]: value for key, value in loaded.items() if key.startswith("joints/")},
            keyframe_frames=loaded.get("keyframe_frames"),
            trajectory_method=stated["trajectory_method"],
            trajectory=None
            if "trajectory/before" not in loaded
            else tuple(loaded[f"trajectory/{part}"] for part in ("before", "after", "weights")),
            root_keyframes=loaded.get("root_keyframes"),
        )
    return record["values"], record["seconds"], examples
