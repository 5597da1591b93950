"""The real protocol's two model-free rows at several key intervals: linear interpolation against Interp.

    .venv/bin/python benchmarks/interpolation_baselines.py bvh:DATA_FOLDER [--split all] [--intervals 5,10,20,40]

Every window of every clip of the source (keytween.evaluation.real.all_windows: 196 frames, one after
another, clips from 1 s) is keyed with full poses every N frames and on its last frame; each row's
full-key gap error (cm, mean over frames between keys and joints, keytween.evaluation.real.measure) is
averaged over windows, with the paired difference Interp - linear (± 95 % t-interval) and the windows
where Interp is the closer. No model runs: a minute for all of Bandai-Namco dataset 1 on one core.
"""

from __future__ import annotations

import argparse

from keytween.data.sources import load_source
from keytween.evaluation.methods import linear_interpolation
from keytween.evaluation.real import RealConfig, all_windows, measure, paired_difference, real_keyframes
from keytween.interpolation import slerp_interpolation


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("data", help="a data source: bvh:PATH or humanml3d:PATH")
    parser.add_argument("--split", default="all", help="test or all (default all)")
    parser.add_argument("--intervals", default="5,10,20,40", help="key intervals in frames at 20 fps")
    args = parser.parse_args()
    clips = all_windows(load_source(args.data, args.split, whole_clips=True), RealConfig())
    fps = 20.0
    print(f"{args.data} ({args.split}): {len(clips)} windows")
    print("| keys every | linear (cm) | Interp (cm) | Interp - linear (cm) | Interp closer |")
    print("|---|---|---|---|---|")
    for interval in (int(text) for text in args.intervals.split(",")):
        errors: dict[str, list[float]] = {"linear": [], "interp": []}
        for clip in clips:
            keys = real_keyframes(clip.joints, "full", interval)
            length = len(clip.joints)
            for row, motion in (
                ("linear", linear_interpolation(keys, length)),
                ("interp", slerp_interpolation(keys, length)),
            ):
                errors[row].append(measure(motion, clip.joints, keys, fps)["gap_error_cm"])
        difference = paired_difference(errors["interp"], errors["linear"])
        means = {row: sum(values) / len(values) for row, values in errors.items()}
        print(
            f"| {interval} frames ({interval / fps:g} s) | {means['linear']:.2f} | {means['interp']:.2f} | "
            f"{difference['mean']:+.2f} ± {difference['ci95']:.2f} | {difference['wins']} of {difference['n']} |"
        )


if __name__ == "__main__":
    main()
