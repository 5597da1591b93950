"""How high real feet lift in a step, by the step's length: the data behind keytween.solve.swing.step_lift.

    .venv/bin/python benchmarks/swing_heights.py DATA_FOLDER [--preset bandai] [--contents walk run ...] \
        [--per-content 12] [--out docs/assets/swing-heights.json]

Each clip is read as benchmarks/animation.py reads a --real clip (20 fps, its lowest toe on the floor,
here uncropped). A toe is planted while it is below PLANT_HEIGHT and slower than PLANT_SPEED; a swing
is the frames between two plants, and counts as a step as solve.swing counts one (at most SwingConfig.step_duration
long, step_length or more along the path of the ankle-toe midpoint). Per step: its length, the toe's
peak above the line between its heights at the two plants (what step_lift models), and the nearest the
ankle comes to its hip as a share of thigh + shank (what SwingConfig.min_fold bounds). Printed and written: the
medians (and quartiles) per length bin beside step_lift of the bin's median length.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from keytween.solve.contacts import LEGS
from keytween.solve.swing import SwingConfig, runs, step_lift

MIN_FOLD, STEP_DURATION, STEP_LENGTH = SwingConfig.min_fold, SwingConfig.step_duration, SwingConfig.step_length

sys.path.insert(0, str(Path(__file__).parent))
from animation import real_clip  # noqa: E402
from capture_range import clip_files, content, folder_arguments  # noqa: E402

PLANT_HEIGHT = 0.03  # m
PLANT_SPEED = 0.5  # m/s
BINS = (0.0, 0.8, 1.2, 1.6, 2.0, 2.5, 3.0, 4.0)


def steps(joints: np.ndarray, fps: float) -> list[tuple[float, float, float]]:
    """(length m, toe peak m above its plants' line, nearest ankle-hip distance / leg length) of each step."""
    found = []
    for hip, knee, ankle, toe in LEGS:
        leg = np.linalg.norm(joints[0, knee] - joints[0, hip]) + np.linalg.norm(joints[0, ankle] - joints[0, knee])
        toes = joints[:, toe]
        speed = np.linalg.norm(np.diff(toes[:, [0, 2]], axis=0), axis=-1) * fps
        speed = np.concatenate([speed, speed[-1:]])
        planted = (toes[:, 1] < PLANT_HEIGHT) & (speed < PLANT_SPEED)
        for start, end in runs(~planted):
            if start == 0 or end == len(planted):
                continue
            frames = np.arange(start - 1, end + 1)
            middle = 0.5 * (toes[frames] + joints[frames, ankle])
            length = float(np.linalg.norm(np.diff(middle[:, [0, 2]], axis=0), axis=-1).sum())
            if len(frames) / fps > STEP_DURATION or length < STEP_LENGTH:
                continue
            line = np.linspace(toes[frames[0], 1], toes[frames[-1], 1], len(frames))
            fold = np.linalg.norm(joints[frames, hip] - joints[frames, ankle], axis=-1).min() / leg
            found.append((length, float((toes[frames, 1] - line).max()), float(fold)))
    return found


def main() -> None:
    parser = folder_arguments(__doc__)
    parser.add_argument("--contents", nargs="*", default=["walk", "walk-turn-left", "walk-turn-right", "run"])
    args = parser.parse_args()
    files = [p for p in clip_files(args.folder) if content(p) in args.contents]
    rng = np.random.default_rng(args.seed)
    if args.per_content:
        chosen = []
        for name in args.contents:
            group = [p for p in files if content(p) == name]
            picks = rng.choice(len(group), min(args.per_content, len(group)), replace=False) if group else []
            chosen += [group[i] for i in sorted(picks)]
        files = chosen
    found = np.array([s for p in files for s in steps(real_clip(str(p), args.preset, args.fps, 10**6), args.fps)])
    print(f"{len(files)} clips, {len(found)} steps; MIN_FOLD = {MIN_FOLD}")
    print(f"{'length (m)':>12s} {'steps':>5s} {'toe peak: median [q25-q75]':>30s} {'step_lift':>9s} {'fold min':>8s}")
    rows = []
    for low, high in zip(BINS[:-1], BINS[1:], strict=True):
        inside = found[(found[:, 0] >= low) & (found[:, 0] < high)]
        if not len(inside):
            continue
        length = float(np.median(inside[:, 0]))
        peak = np.quantile(inside[:, 1], [0.25, 0.5, 0.75])
        row = {
            "length_m": [low, high],
            "steps": len(inside),
            "median_length_m": length,
            "toe_peak_m": {"q25": float(peak[0]), "median": float(peak[1]), "q75": float(peak[2])},
            "step_lift_m": step_lift(length),
            "fold_min": float(inside[:, 2].min()),
            "fold_median": float(np.median(inside[:, 2])),
        }
        rows.append(row)
        print(
            f"{low:5.1f}-{high:<5.1f} {len(inside):5d} {peak[1]:14.3f} [{peak[0]:.3f}-{peak[2]:.3f}] "
            f"{row['step_lift_m']:9.3f} {row['fold_min']:8.2f}"
        )
    if args.out:
        Path(args.out).write_text(
            json.dumps({"clips": [p.name for p in files], "steps": len(found), "bins": rows}, indent=2) + "\n"
        )


if __name__ == "__main__":
    main()
