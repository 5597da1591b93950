"""Shared fixtures: motions made by keytween's own FK, so their answers are known."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import roma
import torch

from keytween.skeleton import NUM_JOINTS, forward_kinematics, standing_height

# Markers by test file (pyproject.toml registers them): `-m studio`, `-m "not browser"`... `slow` is set on
# each slow test where it is defined (`make test-fast` runs -m "not slow").
FILE_MARKERS = {
    "test_studio_api.py": ("studio",),
    "test_studio_live.py": ("studio",),
    "test_studio_schemathesis.py": ("studio",),
    "test_studio_browser.py": ("studio", "browser"),
    "test_training.py": ("training",),
}


def pytest_collection_modifyitems(items) -> None:
    for item in items:
        for name in FILE_MARKERS.get(item.path.name, ()):
            item.add_marker(name)


def random_rotations(
    generator: torch.Generator, shape: tuple[int, ...], scale: float, dtype=torch.float64
) -> torch.Tensor:
    """Random rotation matrices of the given batch shape, angles up to about `scale` radians."""
    rotvec = (torch.rand(*shape, 3, generator=generator, dtype=dtype) * 2 - 1) * scale
    return roma.rotvec_to_rotmat(rotvec)


def walking_clip(
    frames: int = 80, seed: int = 0, turn: float = 1.5, speed: float = 1.2, fps: float = 20.0
) -> np.ndarray:
    """A clip (frames, 22, 3) made by FK: swinging limbs, a root walking along a turning path."""
    generator = torch.Generator().manual_seed(seed)
    t = torch.arange(frames, dtype=torch.float64) / fps
    local = torch.eye(3, dtype=torch.float64).repeat(frames, NUM_JOINTS, 1, 1)
    heading = turn * t / t[-1]
    phase = 2 * torch.pi * 1.8 * t
    axis_x = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
    for joint, amplitude, offset in (
        (1, 0.5, 0.0),
        (2, 0.5, torch.pi),
        (4, 0.4, 0.5),
        (5, 0.4, torch.pi + 0.5),
        (16, 0.3, torch.pi),
        (17, 0.3, 0.0),
    ):
        local[:, joint] = roma.rotvec_to_rotmat((amplitude * torch.sin(phase + offset))[:, None] * axis_x)
    local[:, 18] = roma.rotvec_to_rotmat(torch.tensor([0.0, 0.0, -1.3], dtype=torch.float64)).expand(frames, 3, 3)
    local[:, 19] = roma.rotvec_to_rotmat(torch.tensor([0.0, 0.0, 1.3], dtype=torch.float64)).expand(frames, 3, 3)
    noise = random_rotations(generator, (frames, NUM_JOINTS), 0.05)
    local = local @ noise
    local[:, 0] = roma.rotvec_to_rotmat(heading[:, None] * torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64))
    step = speed / fps * torch.stack([torch.sin(heading), torch.zeros_like(heading), torch.cos(heading)], -1)
    root = torch.cumsum(step, 0) + torch.tensor([0.3, standing_height(), -0.7], dtype=torch.float64)
    root[:, 1] += 0.02 * torch.sin(2 * phase)
    return forward_kinematics(local, root).numpy()


@pytest.fixture
def walk() -> np.ndarray:
    return walking_clip()


@pytest.fixture(scope="session")
def tiny_model(tmp_path_factory) -> Path:
    """A tiny model trained for a few steps: keyframe guarantees may not depend on the model being good."""
    import os

    from keytween.data import Caption, MotionItem
    from keytween.features import canonicalize, joints_to_features
    from keytween.model import ModelConfig
    from keytween.training import TrainConfig, Trainer

    root = tmp_path_factory.mktemp("tiny_model")
    os.environ.setdefault("KEYTWEEN_CACHE", str(root / "cache"))
    clips = [canonicalize(walking_clip(frames=60, seed=i, turn=i * 0.5 - 1)) for i in range(4)]
    items = [
        MotionItem(f"c{i}", joints_to_features(c, "absolute"), (Caption("a person walks"),), 20.0)
        for i, c in enumerate(clips)
    ]
    config = TrainConfig(steps=3, batch_size=2, checkpoint_every=3, val_every=3, val_batches=1, warmup_steps=1)
    Trainer(
        root / "run",
        config,
        ModelConfig.of_size("tiny"),
        items={"train": items, "val": items},
        tensorboard=False,
        progress=False,
    ).run()
    return root / "run"
