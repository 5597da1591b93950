"""`keytween cleanup` on real capture: how far the cleaned motion is from the capture, and how it moves.

    .venv/bin/python benchmarks/cleanup.py --preset bandai --out docs/assets/benchmark-cleanup.json CLIP.bvh [...]

Each clip is cleaned with the command itself (`keytween cleanup CLIP out.npz --bvh-preset PRESET`,
default settings) and compared with the clip as keytween reads it (same frame rate, same joints): the
mean and largest distance of every joint on every frame, and the animation measures of both
(keytween.metrics.animation_report: peak speed and acceleration, mean jerk, foot glide, floor
penetration, bone-length deviation) and the share of foot frames the cleaned motion holds planted.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from keytween.cli import main as keytween
from keytween.io import load_motion
from keytween.metrics import animation_report
from keytween.motion import Motion


def measure(path: Path, preset: str | None, work: Path) -> dict:
    """The figures of one clip."""
    out = work / f"{path.stem}.npz"
    command = ["cleanup", str(path), str(out), "--force"] + (["--bvh-preset", preset] if preset else [])
    if keytween(command) != 0:
        raise SystemExit(f"keytween {' '.join(command)} failed")
    source = load_motion(path, preset=preset)
    cleaned = Motion.load(out)
    before = np.asarray(source.joints, np.float64)
    after = np.asarray(cleaned.joints, np.float64)
    distance = np.linalg.norm(after - before, axis=-1)
    return {
        "clip": path.stem,
        "frames": int(len(before)),
        "fps": float(source.fps),
        "mean_distance_cm": 100 * float(distance.mean()),
        "max_distance_cm": 100 * float(distance.max()),
        "pelvis_height_change_cm": 100 * float(np.abs(after[:, 0, 1] - before[:, 0, 1]).max()),
        "planted_share": float(np.asarray(cleaned.contacts).mean()) if cleaned.contacts is not None else 0.0,
        "capture": animation_report(before, source.fps),
        "cleaned": animation_report(after, source.fps),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("clips", nargs="+", type=Path, help="real clips (.bvh, .npz)")
    parser.add_argument("--preset", help="BVH preset of the clips (e.g. bandai)")
    parser.add_argument("--out", required=True, type=Path, help="JSON file to write")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows = [measure(path, args.preset, Path(tmp)) for path in args.clips]
    args.out.write_text(json.dumps({"preset": args.preset, "clips": rows}, indent=2) + "\n")
    header = f"{'clip':44s} {'mean cm':>8s} {'max cm':>7s} {'pelvis cm':>9s}"
    print(header + "  acc m/s² (capture)  jerk m/s³ (capture)  glide cm/s (capture)")
    for row in rows:
        c, k = row["capture"], row["cleaned"]
        print(
            f"{row['clip']:44s} {row['mean_distance_cm']:8.2f} {row['max_distance_cm']:7.1f} "
            f"{row['pelvis_height_change_cm']:9.2f}  {k['peak_joint_acceleration_m_per_s2']:6.1f} "
            f"({c['peak_joint_acceleration_m_per_s2']:5.1f})       "
            f"{k['jitter_m_per_s3']:6.1f} ({c['jitter_m_per_s3']:5.1f})"
            f"        {k['foot_glide_cm_per_s']:5.2f} ({c['foot_glide_cm_per_s']:5.2f})"
        )


if __name__ == "__main__":
    main()
