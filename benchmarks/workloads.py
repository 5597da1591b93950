"""What the benchmark runs and how it times it: workloads, medians, matmul peak, FLOP counts."""

from __future__ import annotations

import json
import os
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from importlib import resources

import numpy as np
import torch

from keytween.keyframe_file import load_keyframes
from keytween.motion import Keyframes

EXAMPLE = "walk_pick_sit.json"


@dataclass
class Timing:
    """Wall-clock seconds of repeated runs (median first) and the process CPU seconds of the median run."""

    median_s: float
    min_s: float
    max_s: float
    runs: int
    cpu_s: float

    def to_dict(self) -> dict:
        """Plain dict for JSON."""
        return {key: round(value, 6) if isinstance(value, float) else value for key, value in asdict(self).items()}


def time_runs(run: Callable[[], object], repeats: int, warmup: int = 1) -> Timing:
    """Median wall time of `repeats` calls of `run` after `warmup` untimed ones."""
    for _ in range(warmup):
        run()
    walls, cpus = [], []
    for _ in range(repeats):
        cpu, wall = time.process_time(), time.perf_counter()
        run()
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
    median = statistics.median(walls)
    return Timing(median, min(walls), max(walls), repeats, cpus[int(np.argsort(walls)[len(walls) // 2])])


def example_workload(length: int) -> tuple[str, Keyframes]:
    """The shipped example (walk, pick up, sit; 4 keyframes over 120 frames) stretched to `length` frames:
    keyframe frames scale with the length, positions stay."""
    path = resources.files("keytween").joinpath(f"examples/{EXAMPLE}")
    example = load_keyframes(str(path))
    keys = example.keyframes
    frames = np.round(keys.frames * (length - 1) / (example.length - 1)).astype(np.int64)
    return example.text, Keyframes(frames, keys.positions, keys.joint_mask, keys.facing, keys.facing_mask)


def available_cores() -> int:
    """CPU cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def matmul_peak(size: int, repeats: int) -> dict:
    """Measured float32 matmul rate (GFLOP/s, median of `repeats`) at the current torch thread count."""
    a, b = torch.randn(size, size), torch.randn(size, size)
    timing = time_runs(lambda: a @ b, repeats, warmup=2)
    return {"size": size, "runs": repeats, "gflops": round(2 * size**3 / timing.median_s / 1e9, 1)}


def count_flops(run: Callable[[], object]) -> int:
    """FLOPs of the matrix products (convolutions, linear layers, attention) that `run` makes.

    PyTorch's fused Transformer-encoder fast path is switched off while counting, so the keyframe
    Transformer's products are counted too (FlopCounterMode has no formula for the fused kernel)."""
    from torch.utils.flop_counter import FlopCounterMode

    fastpath = torch.backends.mha.get_fastpath_enabled()
    torch.backends.mha.set_fastpath_enabled(False)
    try:
        with FlopCounterMode(display=False) as counter:
            run()
    finally:
        torch.backends.mha.set_fastpath_enabled(fastpath)
    return int(counter.get_total_flops())


def corpus_clips(split: str, count: int, seed: int = 0) -> list:
    """The first `count` clips of one split of the built-in corpus, made on the spot (as its cache holds them)."""
    from keytween.data.corpus import DEFAULT_CLIPS, clip_item, clip_name, clip_rng, generate_clip, split_names

    names = split_names(DEFAULT_CLIPS, seed)
    indices = [i for i, name in enumerate(names) if name == split][:count]
    return [clip_item(generate_clip(clip_rng(seed, i)), clip_name(seed, i), split) for i in indices]


def write_json(path: str, results: dict) -> None:
    """The results as indented JSON."""
    with open(path, "w") as handle:
        json.dump(results, handle, indent=2)
        handle.write("\n")


def make_trainer(run_dir: str, items: list, batch_size: int, steps: int):
    """A Trainer of the shipped model's architecture on `items` that logs every step and checkpoints only at the end."""
    from keytween.checkpoint import read_config
    from keytween.model import ModelConfig
    from keytween.pipeline import default_model_path
    from keytween.training import TrainConfig, Trainer

    model_config = ModelConfig.from_dict(read_config(default_model_path())["model"])
    config = TrainConfig(
        steps=steps,
        batch_size=batch_size,
        checkpoint_every=10**9,
        val_every=10**9,
        val_batches=1,
        log_every=1,
        warmup_steps=1,
    )
    return Trainer(
        run_dir,
        config,
        model_config,
        items={"train": items, "val": items[:batch_size]},
        tensorboard=False,
        progress=False,
    )
