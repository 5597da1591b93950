"""Real capture's own range on the animation measures (issue #14's targets): clips of a dataset by content.

    .venv/bin/python benchmarks/capture_range.py DATA_FOLDER [--preset bandai] [--per-content 12] \
        [--out docs/assets/capture-range.json]

Each clip is read as benchmarks/animation.py reads a --real clip (resampled to 20 fps, cropped to 196
frames, its lowest toe on the floor) and measured with keytween.metrics.animation_report, the functions
the benchmark and report.json use. Clips are grouped by the content in their name (Bandai-Namco:
dataset-2_<content>_<style>_<take>.bvh); --per-content picks that many of each (seeded), 0 takes all.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from keytween.metrics import animation_report

sys.path.insert(0, str(Path(__file__).parent))
from animation import real_clip  # noqa: E402

MEASURES = (
    "peak_joint_speed_m_per_s",
    "peak_joint_acceleration_m_per_s2",
    "jitter_m_per_s3",
    "foot_glide_cm_per_s",
    "floor_glide_median_cm_per_s",
    "floor_glide_p90_cm_per_s",
    "longest_foot_slide_cm",
    "floor_penetration_cm",
)


def content(path: Path) -> str:
    parts = path.stem.split("_")
    return parts[1] if len(parts) >= 3 else "clip"


def folder_arguments(description: str) -> argparse.ArgumentParser:
    """The options of a benchmark over a folder of real clips (this one's and swing_heights.py's)."""
    parser = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder", help="a folder of clips (.bvh, .npz, .npy)")
    parser.add_argument("--preset", help="BVH preset (e.g. bandai)")
    parser.add_argument("--per-content", type=int, default=12, help="clips per content (0: all)")
    parser.add_argument("--fps", type=float, default=20.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", help="JSON file to write")
    return parser


def clip_files(folder: str) -> list[Path]:
    """The clips of a folder, sorted."""
    return sorted(p for p in Path(folder).iterdir() if p.suffix in {".bvh", ".npz", ".npy"})


def main() -> None:
    args = folder_arguments(__doc__).parse_args()
    files = clip_files(args.folder)
    groups: dict[str, list[Path]] = defaultdict(list)
    for path in files:
        groups[content(path)].append(path)
    rng = np.random.default_rng(args.seed)
    result = {}
    print(
        f"{'content':22s} {'clips':>5s}  " + "  ".join(f"{m.split('_m_')[0].split('_cm_')[0]:>24s}" for m in MEASURES)
    )
    for name, paths in sorted(groups.items()):
        if args.per_content and len(paths) > args.per_content:
            paths = [paths[i] for i in sorted(rng.choice(len(paths), args.per_content, replace=False))]
        reports = [animation_report(real_clip(str(p), args.preset, args.fps, 196), args.fps) for p in paths]
        entry = {"clips": [p.name for p in paths]}
        for measure in MEASURES:
            values = np.array([r[measure] for r in reports])
            entry[measure] = {
                "median": float(np.median(values)),
                "min": float(values.min()),
                "max": float(values.max()),
            }
        result[name] = entry
        cells = "  ".join(
            f"{entry[m]['median']:8.1f} [{entry[m]['min']:6.1f}-{entry[m]['max']:6.1f}]" for m in MEASURES
        )
        print(f"{name:22s} {len(paths):5d}  {cells}")
    if args.out:
        Path(args.out).write_text(
            json.dumps({"fps": args.fps, "per_content": args.per_content, "contents": result}, indent=2) + "\n"
        )


if __name__ == "__main__":
    main()
