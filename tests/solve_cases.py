"""Fixed inputs of the skeleton solve and the presets they are solved with, for the recorded-output test
(tests/test_solve_stages.py): a noisy keyed walk, a batch with contact channels and the raw output of a
tiny model with keys (recorded once in tests/data/solve_tiny_raw.npz, so no model is trained to read it)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from conftest import walking_clip
from keytween.motion import Keyframes
from keytween.skeleton import NUM_JOINTS
from keytween.solve import SolveConfig

DATA = Path(__file__).parent / "data"
TINY_RAW = DATA / "solve_tiny_raw.npz"
RECORDED = DATA / "solve_presets.npz"


def _keys(clip: np.ndarray, rows: dict[int, list[int]], shift=(0.0, 0.0, 0.0), facing: dict | None = None) -> Keyframes:
    frames = np.array(sorted(rows))
    mask = np.zeros((len(frames), NUM_JOINTS), bool)
    for i, frame in enumerate(frames):
        mask[i, rows[frame]] = True
    facing = facing or {}
    return Keyframes(
        frames,
        clip[frames] + np.asarray(shift),
        mask,
        np.array([facing.get(int(f), 0.0) for f in frames]),
        np.array([int(f) in facing for f in frames]),
    )


def noisy_walk(frames: int = 60, seed: int = 3) -> np.ndarray:
    """A walk whose joints jitter by about a centimetre and whose bones stretch (a network's output)."""
    clip = walking_clip(frames=frames, seed=seed, turn=1.0)
    rng = np.random.default_rng(seed)
    noisy = clip + rng.normal(0.0, 0.01, clip.shape)
    noisy[:, 1:] += 0.03 * (noisy[:, 1:] - noisy[:, :1])
    return noisy


def cases() -> dict[str, tuple[tuple, dict]]:
    """name -> (solve's positional arguments, its keyword arguments)."""
    walk = noisy_walk()
    clean = walking_clip(frames=60, seed=5, turn=0.5)
    keys = _keys(clean, {0: [0], 15: [0, 20], 30: [10], 45: [15, 21], 59: [0]}, (0.1, 0.0, 0.2), {30: 1.0})
    far = _keys(clean, {10: [0], 11: [0], 40: [21]}, (0.0, 0.0, 0.0))
    far.positions[1, 0] += np.array([3.0, 0.0, 0.0])  # a pelvis teleported 3 m in one frame
    far.positions[2, 21] += np.array([0.0, 1.5, 0.0])  # a wrist above any standing reach
    height = walk[..., [7, 10, 8, 11], 1]
    probabilities = np.clip(1.0 - height / 0.1, 0.0, 1.0)
    batch = np.stack([walk, noisy_walk(seed=4)])
    generation, cleanup = SolveConfig.for_generation(), SolveConfig()
    command_line = SolveConfig(smoothing=0.0, max_jerk=3000.0, pelvis_drop=False)
    out = {
        "walk-generation": ((walk, 20.0, None, keys, None, generation), {}),
        "walk-cleanup": ((walk, 20.0, None, keys, None, cleanup), {}),
        "walk-cleanup-cli": ((clean, 20.0, None, keys, None, command_line), {}),
        "batch-generation-contacts": ((batch, 20.0, None, keys, np.stack([probabilities] * 2), generation), {}),
        "far-generation-policy": ((walk, 20.0, None, far, None, SolveConfig.for_generation(plausible_keys=True)), {}),
        "far-generation-no-policy": (
            (walk, 20.0, None, far, None, SolveConfig.for_generation(plausible_keys=False)),
            {},
        ),
        "given-contacts-cleanup": ((walk, 20.0, None, None, None, cleanup), {"contacts": probabilities > 0.5}),
    }
    if TINY_RAW.is_file():
        raw = np.load(TINY_RAW)
        tiny = Keyframes(
            raw["key_frames"], raw["key_positions"], raw["key_mask"], raw["key_facing"], raw["key_facing_mask"]
        )
        out["tiny-generation"] = ((raw["joints"], 20.0, None, tiny, raw["contacts"], generation), {})
        out["tiny-cleanup"] = ((raw["joints"], 20.0, None, tiny, raw["contacts"], cleanup), {})
    return out
