"""Animation-grade output (issue #14): every sample, in the files users import, against real capture's range.

    .venv/bin/python benchmarks/animation.py --out docs/assets/benchmark-animation.json \
        [--real FILE.bvh ...] [--preset bandai] [--samples 3] [--seed 0] [--threads 2] [--model DIR] \
        [--examples DIR] [--timing-only]

Cases: the shipped example keyframe files, and for each --real clip (resampled to the model's rate, put
on the floor, cropped to the model's longest motion) three keyframe files made from it: the full body
every 2 s, the pelvis and wrists every 2 s, and the pelvis at both ends with the right wrist at the
middle frame. Every sample is generated with the default settings, written with keytween's own writer
(NPZ + BVH) and, when `blender` is on PATH, imported with Blender's BVH importer (tools/blender_bvh.py):
the figures "in the BVH" are Blender's bone heads. Each real clip's own measures are kept too
("real_clips"), and the summary counts, beside the samples that meet a target, those that meet it or
do no worse than the real clip their keys come from (a real run is outside the jerk and glide targets).
Timing: the solve alone and the whole generation of
one 196-frame motion with keyframes (the example stretched), default and fast presets, medians.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from importlib import resources
from pathlib import Path

import numpy as np
import torch

from keytween.io import load_motion
from keytween.keyframe_file import load_keyframes
from keytween.metrics import animation_report, max_keyframe_error
from keytween.motion import Keyframes, Motion
from keytween.outputs import write_results
from keytween.pipeline import MotionGenerator
from keytween.sampling import SamplingConfig
from keytween.skeleton import JOINT_INDEX, JOINT_NAMES
from keytween.solve import SolveConfig, choose_skeleton, solve

sys.path.insert(0, str(Path(__file__).parent))
from workloads import example_workload, time_runs  # noqa: E402

EXAMPLES = ("walk_pick_sit.json", "wave_hand.json", "root_path.json")
# The #14 targets: real capture's range at 20 fps.
TARGETS = {
    "bone_length_deviation_cm": ("<=", 0.1),
    "bvh_vs_npz_mm": ("<=", 1.0),
    "keyframe_error_npz_m": ("<", 1e-4),
    "keyframe_error_bvh_mm": ("<", 1.0),
    "peak_joint_speed_m_per_s": ("<=", 12.0),
    "peak_joint_acceleration_m_per_s2": ("<=", 150.0),
    "jitter_m_per_s3": ("<=", 120.0),
    "foot_glide_cm_per_s": ("<=", 6.0),
    "floor_penetration_cm": ("<=", 1.0),
}


def real_clip(path: str, preset: str | None, fps: float, max_frames: int) -> np.ndarray:
    """A real clip's joints as the benchmark uses them: at fps, cropped to max_frames, its lowest toe on the floor."""
    motion = load_motion(path, fps=fps, preset=preset)
    joints = motion.joints[:max_frames].astype(np.float64)
    joints[..., 1] -= joints[:, [10, 11], 1].min()
    return joints


def real_cases(path: str, joints: np.ndarray, fps: float) -> list[tuple[str, str, Keyframes, int]]:
    """(name, text, keyframes, length) for the three keyframe files made from one real clip (the file at
    path, read by real_clip as joints)."""
    length = len(joints)
    every = list(range(0, length, int(2 * fps))) + ([length - 1] if (length - 1) % int(2 * fps) else [])
    stem = Path(path).stem
    text = "a person " + stem.split("_")[1].replace("-", " ") if stem.count("_") >= 2 else "a person moves"
    pelvis_wrists = [JOINT_INDEX[name] for name in ("pelvis", "left_wrist", "right_wrist")]
    single = Keyframes(
        np.array([0, length // 2, length - 1]),
        joints[[0, length // 2, length - 1]],
        np.array(
            [
                [j == 0 for j in range(22)],
                [j == JOINT_INDEX["right_wrist"] for j in range(22)],
                [j == 0 for j in range(22)],
            ]
        ),
    )
    return [
        (f"{stem}/full", text, Keyframes.from_joints(joints, every), length),
        (f"{stem}/partial", text, Keyframes.from_joints(joints, every, pelvis_wrists), length),
        (f"{stem}/single", text, single, length),
    ]


def blender_heads(files: list[Path], work: Path) -> list[np.ndarray] | None:
    """Bone heads (frames, 22, 3) of each BVH as Blender imports it, or None without Blender."""
    if shutil.which("blender") is None:
        return None
    script = Path(__file__).parent.parent / "tools" / "blender_bvh.py"
    out = work / "blender.json"
    subprocess.run(
        ["blender", "-b", "--factory-startup", "--python", str(script), "--", str(out), *map(str, files)],
        check=True,
        capture_output=True,
        timeout=600,
    )
    heads = []
    for entry in json.loads(out.read_text()):
        array = np.array(entry["heads"])
        heads.append(array[:, [entry["names"].index(name) for name in JOINT_NAMES]])
    return heads


def check(value: float, target: tuple[str, float]) -> bool:
    op, bound = target
    return value < bound if op == "<" else value <= bound


def timing(generator: MotionGenerator, repeats: int) -> dict:
    """Medians for one 196-frame motion with keyframes: the solve alone, default and fast generation."""
    text, keyframes = example_workload(196)
    raw = generator.generate(text, keyframes, length=196, seed=0, skeleton_solve=None).motions[0]
    contacts = None
    solve_time = time_runs(
        lambda: solve(
            raw.joints, generator.fps, choose_skeleton(keyframes), keyframes, contacts, SolveConfig.for_generation()
        ),
        repeats,
    )
    default = time_runs(lambda: generator.generate(text, keyframes, length=196, seed=0), repeats)
    fast = SamplingConfig.preset("fast")
    fast_time = time_runs(lambda: generator.generate(text, keyframes, length=196, seed=0, sampling=fast), repeats)
    raw_time = time_runs(lambda: generator.generate(text, keyframes, length=196, seed=0, skeleton_solve=None), repeats)
    # The default until session 10 (50 leading steps), timed in the same run for the ratio.
    previous = SamplingConfig(steps=50, timestep_spacing="leading")
    previous_time = time_runs(
        lambda: generator.generate(text, keyframes, length=196, seed=0, sampling=previous), repeats
    )
    return {
        "solve_s": solve_time.to_dict(),
        "generate_default_s": default.to_dict(),
        "generate_fast_s": fast_time.to_dict(),
        "generate_raw_s": raw_time.to_dict(),
        "generate_50_leading_s": previous_time.to_dict(),
        "targets": {"solve_s": 0.3, "generate_default_s": 1.2, "generate_fast_s": 0.5},
    }


def run_cases(generator: MotionGenerator, cases: list[tuple], samples: int, seed: int = 0) -> list[dict]:
    """One row per sample of every case (name, text, keyframes, length): generated at default settings,
    written as keytween writes it, measured, and its BVH imported by Blender (where installed)."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        written: list[tuple[dict, Path, Motion]] = []
        for index, (name, text, keyframes, length) in enumerate(cases):
            started = time.perf_counter()
            result = generator.generate(text, keyframes, length=length, num_samples=samples, seed=seed)
            motions = list(result.motions)
            seconds = time.perf_counter() - started
            folder = work / f"case{index}"
            report = write_results(folder, motions, keyframes, {}, video=None, misses=result.info.misses)
            for sample, motion in zip(report["samples"], motions, strict=True):
                row = {
                    "case": name,
                    "sample": sample["sample"],
                    "frames": length,
                    "generation_s": round(seconds / samples, 3),
                    "warnings": sample["warnings"],
                    **animation_report(motion.joints, motion.fps),
                    "keyframe_error_npz_m": float(max_keyframe_error(motion.joints, keyframes)),
                }
                rows.append(row)
                written.append((row, folder / f"sample_{sample['sample']}.bvh", motion))
        heads = blender_heads([path for _, path, _ in written], work)
        for i, (row, _, motion) in enumerate(written):
            if heads is not None:
                row["bvh_vs_npz_mm"] = 1000 * float(np.linalg.norm(heads[i] - motion.joints, axis=-1).max())
                row["keyframe_error_bvh_mm"] = 1000 * float(max_keyframe_error(heads[i], motion.keyframes))
    return rows


def summarize(rows: list[dict], real: dict[str, dict] | None = None) -> dict:
    """Per measure of TARGETS: median, max, the target and how many samples meet it; with the real
    clips' own measures (real: {clip stem: animation_report}), also how many meet it or do no worse
    than the real clip their keyframes come from (real capture itself lies outside some targets: a
    run's jerk and glide)."""
    real = real or {}
    summary = {}
    for key, target in TARGETS.items():
        measured = [row for row in rows if key in row]
        if not measured:
            continue
        values = [row[key] for row in measured]
        passed = sum(check(v, target) for v in values)
        summary[key] = {
            "median": statistics.median(values),
            "max": max(values),
            "target": f"{target[0]} {target[1]}",
            "samples_meeting": f"{passed}/{len(values)}",
        }
        if real:
            own = [real.get(row["case"].split("/")[0], {}).get(key) for row in measured]
            within = sum(check(v, target) or (o is not None and v <= o) for v, o in zip(values, own, strict=True))
            summary[key]["samples_meeting_or_within_real_clip"] = f"{within}/{len(values)}"
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True, help="JSON file to write")
    parser.add_argument("--real", nargs="*", default=[], help="real clips (.bvh/.npz/.npy) to make keyframe files from")
    parser.add_argument("--preset", help="BVH preset of the real clips (e.g. bandai)")
    parser.add_argument("--samples", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0, help="seed of every case's samples (the timings always use 0)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--model", help="model folder or checkpoint to measure (default: the shipped model)")
    parser.add_argument("--examples", help="a folder of keyframe files to use instead of the shipped examples")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per timing (median)")
    parser.add_argument(
        "--timing-only",
        action="store_true",
        help="only the timings (on a quiet machine), merged into --out if it exists",
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    generator = MotionGenerator(args.model) if args.model else MotionGenerator()
    if args.timing_only:
        out = Path(args.out)
        result = json.loads(out.read_text()) if out.exists() else {}
        result |= {"timing": timing(generator, args.repeats), "timing_threads": args.threads}
        out.write_text(json.dumps(result, indent=2) + "\n")
        for key in ("solve_s", "generate_default_s", "generate_fast_s", "generate_raw_s", "generate_50_leading_s"):
            print(f"{key:36s} {result['timing'][key]['median_s']:10.3f} s (median of {args.repeats})")
        return
    cases = []
    if args.examples:
        examples = [(path.name, str(path)) for path in sorted(Path(args.examples).glob("*.json"))]
    else:
        examples = [(name, str(resources.files("keytween").joinpath(f"examples/{name}"))) for name in EXAMPLES]
    for name, path in examples:
        stated = load_keyframes(path)
        cases.append((name, stated.text, stated.keyframes, stated.length))
    real = {}
    for path in args.real:
        clip = real_clip(path, args.preset, generator.fps, generator.max_frames)
        cases += real_cases(path, clip, generator.fps)
        real[Path(path).stem] = animation_report(clip, generator.fps)
    rows = run_cases(generator, cases, args.samples, args.seed)
    summary = summarize(rows, real)
    result = {
        "blender": shutil.which("blender") is not None,
        "samples": rows,
        "real_clips": real,
        "summary": summary,
        "timing": timing(generator, args.repeats),
        "threads": args.threads,
        "model": args.model or "shipped",
        "seed": args.seed,
    }
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(f"{'measure':36s} {'median':>10s} {'max':>10s}  target      meeting  (or within the real clip)")
    for key, entry in summary.items():
        within = entry.get("samples_meeting_or_within_real_clip", "")
        print(
            f"{key:36s} {entry['median']:10.4g} {entry['max']:10.4g}  {entry['target']:10s}  "
            f"{entry['samples_meeting']:7s}  {within}"
        )
    for key in ("solve_s", "generate_default_s", "generate_fast_s", "generate_raw_s", "generate_50_leading_s"):
        print(f"{key:36s} {result['timing'][key]['median_s']:10.3f} s (median of {args.repeats})")
    # No target: real capture has both feet off the floor on 1 % of its frames (a run's flight, a tiptoe).
    for case in dict.fromkeys(row["case"] for row in rows):
        shares = [f"{row['feet_off_floor_pct']:.1f}" for row in rows if row["case"] == case]
        print(f"feet off the floor (% of frames) {case}: {' / '.join(shares)}")
    for row in rows:
        for warning in row["warnings"]:
            print(f"warning: {row['case']} sample {row['sample']}: {warning}")


if __name__ == "__main__":
    main()
