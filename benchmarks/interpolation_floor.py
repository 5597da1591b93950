"""The interpolation floor on real capture: each window generated with the floor (the default) and without
(`interpolation_floor=False`), beside linear interpolation and the Interp baseline of the same keys.

The real protocol's windows and keys (full poses every 2 s and on the last frame, keytween.evaluation.real),
one seed per window as `keytween eval --protocol real` draws them; per window the full-key gap error (cm)
of each row, what the floor chose and the two errors it chose by (the held-out keys, pose about the
pelvis); then the means, the paired difference floor - off and floor - linear (± 95 % t-interval), the
largest key error and generation seconds with and without the floor. With `--setting partial` (the pelvis
and both wrists keyed) the floor leads each keyed wrist the check finds closer to the straight line between
its keys along that line (keytween.pipeline.floor, "wrists"); the rows are then linear, floor and off, each
with its pinned joints' gap error (the measure compared) and the other joints'.

    .venv/bin/python benchmarks/interpolation_floor.py bvh:DATASET1/data --split all --samples 16 [--model M]
        [--setting partial]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from real_windows import add_window_arguments, load_windows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_window_arguments(parser)
    parser.add_argument("--model", default=None, help="model folder (default: the shipped one)")
    parser.add_argument("--out", help="write every figure to this JSON file")
    parser.add_argument("--setting", choices=("full", "partial"), default="full", help="the keys (default full)")
    args = parser.parse_args()

    drawn = load_windows(args)
    from keytween.evaluation.methods import linear_interpolation
    from keytween.evaluation.real import measure, paired_difference, real_keyframes
    from keytween.interpolation import slerp_interpolation
    from keytween.metrics import max_keyframe_error
    from keytween.pipeline import MotionGenerator

    config, clips, fps, interval = drawn.config, drawn.clips, drawn.fps, drawn.interval
    generator = MotionGenerator(args.model)
    partial = args.setting == "partial"
    measure_name = "pinned_gap_error_cm" if partial else "gap_error_cm"
    rows: dict[str, list[float]] = {"linear": [], "floor": [], "off": []} if partial else {
        "linear": [], "interp": [], "floor": [], "off": []}  # fmt: skip
    others: dict[str, list[float]] = {row: [] for row in rows}
    seconds: dict[str, list[float]] = {"floor": [], "off": []}
    windows, worst_key = [], 0.0
    for number, clip in enumerate(clips):
        real, length = clip.joints, len(clip.joints)
        keys = real_keyframes(real, args.setting, interval)
        seed = config.seed * 100_003 + number
        made = {}
        for row, floor in (("floor", True), ("off", False)):
            started = time.perf_counter()
            result = generator.generate(clip.text, keys, length, seed=seed, interpolation_floor=floor)
            seconds[row].append(time.perf_counter() - started)
            made[row] = result
        joints = {
            "linear": linear_interpolation(keys, length),
            **({} if partial else {"interp": slerp_interpolation(keys, length)}),
            "floor": made["floor"].motions[0].joints,
            "off": made["off"].motions[0].joints,
        }
        figures = {row: measure(np.asarray(j, np.float64), real, keys, fps) for row, j in joints.items()}
        errors = {row: figure[measure_name] for row, figure in figures.items()}
        for row, error in errors.items():
            rows[row].append(error)
            others[row].append(figures[row]["other_gap_error_cm"] if partial else figures[row]["gap_error_cm"])
        worst_key = max(worst_key, 100 * max_keyframe_error(joints["floor"], keys))
        checks = [check.to_dict() for check in made["floor"].info.floor]
        windows.append({"window": clip.name, **{f"{row}_cm": e for row, e in errors.items()}, "checks": checks})
        chosen = "(no check)" if not checks else " and ".join(checks[0].get("led", [])) or checks[0]["chosen"]
        shown = " ".join(f"{row} {error:6.2f}" for row, error in errors.items())
        print(f"  {number + 1}/{len(clips)} {clip.name[:38]:38s} {shown}  {chosen}", flush=True)
    kind = "pelvis and wrist" if partial else "full-pose"
    print(f"\n{len(clips)} windows of {args.data} ({args.split}), {kind} keys every {interval} frames")
    for row, values in rows.items():
        other = f", other joints {np.mean(others[row]):6.2f} cm" if partial else ""
        print(f"{row:8s} {'pinned joints' if partial else 'gap error'} {np.mean(values):6.2f} cm{other}")
    versus_off = paired_difference(rows["floor"], rows["off"])
    versus_linear = paired_difference(rows["floor"], rows["linear"])
    for name, paired in (("off", versus_off), ("linear", versus_linear)):
        print(f"floor - {name}: {paired['mean']:+.2f} ± {paired['ci95']:.2f} cm, lower on {paired['wins']} windows")
    picked = sum(1 for w in windows if w["checks"] and w["checks"][0]["chosen"] == "interpolation")
    print(f"interpolation chosen in {picked} of {len(windows)} windows; largest key error {worst_key:.4f} cm")
    floor_s, off_s = np.median(seconds["floor"]), np.median(seconds["off"])
    print(f"seconds a generation (median): floor {floor_s:.2f}, off {off_s:.2f}")
    if args.out:
        summary = {row: float(np.mean(values)) for row, values in rows.items()}
        with open(args.out, "w") as file:
            record = {"data": args.data, "split": args.split, "setting": args.setting, "measure": measure_name}
            json.dump({**record, "means_cm": summary, "windows": windows}, file, indent=1)


if __name__ == "__main__":
    main()
