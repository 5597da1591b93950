"""Real capture's peak speed and acceleration of the pelvis, the hands and the feet: the human limits the
keyframe plausibility check (keytween.plausibility.HUMAN_LIMITS) compares the keys' demands with.

    .venv/bin/python benchmarks/key_limits.py DATA_FOLDER [--also OTHER_FOLDER ...] [--preset bandai] \
        [--per-content 12] [--out docs/assets/key-limits.json]

Each clip is read as benchmarks/capture_range.py reads one (20 fps, 196 frames, its lowest toe on the
floor); a group's speed on a frame step is the fastest of its joints' (the distance between two frames
times fps), its acceleration the largest norm of a second difference times fps^2. Printed per content:
the median and the largest peak of the clips; then the largest over all clips, and the 99th percentile
of the clips' peaks.
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from animation import real_clip  # noqa: E402
from capture_range import clip_files, content, folder_arguments  # noqa: E402

from keytween.plausibility import LIMB_GROUPS  # noqa: E402


def peaks(joints: np.ndarray, fps: float) -> dict[str, float]:
    """Each group's peak speed (m/s) and acceleration (m/s^2) in one clip (frames, 22, 3)."""
    result = {}
    for group, members in LIMB_GROUPS.items():
        part = joints[:, list(members)]
        result[f"{group}_speed"] = float(np.linalg.norm(np.diff(part, axis=0), axis=-1).max() * fps)
        result[f"{group}_acceleration"] = float(np.linalg.norm(np.diff(part, n=2, axis=0), axis=-1).max() * fps**2)
    return result


def main() -> None:
    parser = folder_arguments(__doc__)
    parser.add_argument("--also", nargs="*", default=[], help="more folders of clips, grouped with the first's")
    args = parser.parse_args()
    groups: dict[str, list[Path]] = defaultdict(list)
    for folder in [args.folder, *args.also]:
        for path in clip_files(folder):
            groups[content(path)].append(path)
    rng = np.random.default_rng(args.seed)
    measures = [f"{g}_{m}" for g in LIMB_GROUPS for m in ("speed", "acceleration")]
    print(f"{'content':22s} {'clips':>5s}  " + "  ".join(f"{m:>22s}" for m in measures))
    every: list[dict[str, float]] = []
    result: dict = {}
    for name, paths in sorted(groups.items()):
        if args.per_content and len(paths) > args.per_content:
            paths = [paths[i] for i in sorted(rng.choice(len(paths), args.per_content, replace=False))]
        clips = [peaks(real_clip(str(p), args.preset, args.fps, 196), args.fps) for p in paths]
        every += clips
        result[name] = {m: {"median": float(np.median([c[m] for c in clips])), "max": max(c[m] for c in clips)}
                        for m in measures}  # fmt: skip
        print(f"{name:22s} {len(paths):5d}  " + "  ".join(
            f"{result[name][m]['median']:9.1f} [max {result[name][m]['max']:6.1f}]" for m in measures))  # fmt: skip
    overall = {m: {"max": max(c[m] for c in every), "p99": float(np.percentile([c[m] for c in every], 99))}
               for m in measures}  # fmt: skip
    print(f"{'all':22s} {len(every):5d}  " + "  ".join(
        f"{overall[m]['p99']:6.1f} [max {overall[m]['max']:6.1f}]" for m in measures))  # fmt: skip
    if args.out:
        Path(args.out).write_text(
            json.dumps({"fps": args.fps, "per_content": args.per_content, "all": overall, "contents": result}, indent=2)
            + "\n"
        )


if __name__ == "__main__":
    main()
