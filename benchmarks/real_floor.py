"""Where a model's gap error on real capture comes from: the skeleton solve's own cost, the root and the pose.

The real-data protocol's windows (keys every 2 s, full poses), scored as `keytween eval --protocol real`
scores them (evaluation.real.measure), with rows that take the error apart:

- the solve applied to the capture itself (the generation preset, the generation preset without the
  route, the cleanup preset): what any model scores at best through that solve;
- the solve applied to linear interpolation of the keys;
- each model: its solved motion and its network joints, each split into the root's error and the error
  of the pose about the root; its solved motion blended with linear interpolation (joint positions,
  weights 0.25 / 0.5 / 0.75: does the model add anything interpolation lacks?); the mean of K samples'
  features (`--mean-of`: is the error the samples' spread or a bias they share?).

    .venv/bin/python benchmarks/real_floor.py bvh:DATASET1/data --split all --samples 16 \\
        --model default --model runs/mine/ckpt-0002000 [--mean-of 4] [--out floor.json]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from real_windows import add_window_arguments, load_windows

BLENDS = (0.25, 0.5, 0.75)


def split_error(joints: np.ndarray, real: np.ndarray, frames: np.ndarray) -> tuple[float, float]:
    """Mean root distance and mean distance of the pose about the root (cm) over `frames`."""
    root = np.linalg.norm(joints[frames, 0] - real[frames, 0], axis=-1).mean()
    about = (joints - joints[:, :1]) - (real - real[:, :1])
    return 100 * float(root), 100 * float(np.linalg.norm(about[frames], axis=-1).mean())


def solved(joints: np.ndarray, keyframes, fps: float, config) -> np.ndarray:
    """The world joints of the skeleton solve of `joints` (frames, 22, 3) on the keys' skeleton."""
    from keytween.solve import choose_skeleton, solve

    return solve(joints[None], fps, choose_skeleton(keyframes), keyframes, None, config).joints[0]


def mean_of_samples(generator, text: str, keyframes, length: int, seed: int, count: int) -> np.ndarray:
    """The solved motion of the mean of `count` samples' network features (the solve run on their mean)."""
    import torch

    from keytween.features import features_to_joints
    from keytween.refinement import Constraints, Placement
    from keytween.sampling import SamplingConfig
    from keytween.solve import SolveConfig

    placement = Placement.for_keyframes(keyframes)
    constraints = Constraints(keyframes, length, placement, generator.device)
    frames = generator.network_frames(length)
    noise = torch.Generator().manual_seed(seed)
    start = torch.randn(count, frames, 263, generator=noise)
    features, _ = generator._sample([text] * count, constraints, length, start, SamplingConfig())
    mean = features[:, :length].mean(0, keepdim=True)
    joints = placement.to_world(features_to_joints(mean.double(), "absolute").numpy())
    solve = SolveConfig.for_generation()
    motions, _, _ = generator._finish(joints, mean, [text], keyframes, SamplingConfig().refinement, None, solve)
    return motions[0].joints


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_window_arguments(parser)
    parser.add_argument("--model", action="append", help="a model (repeat it; default: the shipped one)")
    parser.add_argument("--mean-of", type=int, default=0, help="also score the mean of this many samples")
    parser.add_argument("--out", help="write every figure to this JSON file")
    args = parser.parse_args()

    drawn = load_windows(args)
    from keytween.evaluation.methods import linear_interpolation
    from keytween.evaluation.real import measure, real_keyframes
    from keytween.pipeline import MotionGenerator
    from keytween.solve import SolveConfig

    config, clips, fps, interval = drawn.config, drawn.clips, drawn.fps, drawn.interval
    presets = {
        "generation": SolveConfig.for_generation(),
        "generation, no route": SolveConfig.for_generation(route_gap=0.0),
        "cleanup": SolveConfig(),
    }
    models = {name: MotionGenerator(None if name == "default" else name) for name in args.model or ["default"]}
    rows: dict[str, list[tuple[float, float, float]]] = {}

    def add(row: str, joints: np.ndarray, real: np.ndarray, keyframes, between: np.ndarray) -> None:
        gap = measure(np.asarray(joints, np.float64), real, keyframes, fps)["gap_error_cm"]
        rows.setdefault(row, []).append((gap, *split_error(joints, real, between)))

    for number, clip in enumerate(clips):
        real, length = clip.joints, len(clip.joints)
        keyframes = real_keyframes(real, "full", interval)
        between = np.setdiff1d(np.arange(length), keyframes.frames)
        linear = linear_interpolation(keyframes, length)
        add("linear interpolation", linear, real, keyframes, between)
        for preset, solve_config in presets.items():
            add(f"capture, solved ({preset})", solved(real, keyframes, fps, solve_config), real, keyframes, between)
        add("linear, solved (generation)", solved(linear, keyframes, fps, presets["generation"]), real, keyframes,
            between)  # fmt: skip
        seed = config.seed * 100_003 + number
        for name, generator in models.items():
            motion = generator.generate(clip.text, keyframes, length, seed=seed).motions[0].joints
            raw = generator.generate(clip.text, keyframes, length, seed=seed, skeleton_solve=None).motions[0].joints
            add(f"{name}", motion, real, keyframes, between)
            add(f"{name}, network joints", raw, real, keyframes, between)
            for weight in BLENDS:
                add(f"{name} x {weight:g} + linear x {1 - weight:g}", weight * motion + (1 - weight) * linear, real,
                    keyframes, between)  # fmt: skip
            if args.mean_of > 1:
                mean = mean_of_samples(generator, clip.text, keyframes, length, seed, args.mean_of)
                add(f"{name}, mean of {args.mean_of} samples", mean, real, keyframes, between)
        print(f"  {number + 1}/{len(clips)} {clip.name}", flush=True)

    print(f"\n{len(clips)} windows of {args.data} ({args.split}), full-pose keys every {interval} frames")
    print(f"{'row':48s} {'gap (cm)':>9s} {'root (cm)':>10s} {'pose (cm)':>10s}")
    summary = {}
    for row, values in rows.items():
        gap, root, pose = np.mean(values, axis=0)
        summary[row] = {"gap_error_cm": gap, "root_cm": root, "pose_cm": pose, "per_window": values}
        print(f"{row:48s} {gap:9.2f} {root:10.2f} {pose:10.2f}")
    if args.out:
        with open(args.out, "w") as file:
            json.dump({"data": args.data, "split": args.split, "windows": [c.name for c in clips], "rows": summary},
                      file, indent=1)  # fmt: skip


if __name__ == "__main__":
    main()
