"""Edits that keep what they do not touch, measured: on motions the model generates from six keys (and on
real clips given by folder), an edit that changes nothing and edits that move one key, in each mode.

    .venv/bin/python benchmarks/editing.py --motions 4 [--real FOLDER --real-clips 4] [--out edits.json]

For each source: the no-op edit's largest joint deviation from the source (and, for comparison, the
source's solved again as a whole, as edits did before they kept frames); then each move (the right
wrist 30 cm across at frame 80 with frames 0-60 locked, as an animator fixing a reach; the pelvis 20 cm
sideways at frame 50; the left foot 15 cm forward at frame 30; a new text from frame 60 on), in each
mode: the largest deviation outside the windows and locks (cm), the largest error at the source's
other keys (cm), the peak joint acceleration (m/s^2) and mean jerk (m/s^3) inside the window, against
the source's over the same frames, the share of frames with both feet off the floor
(keytween.metrics.feet_off_floor, %) against the source's (real clips: over their lowest toe height,
as their toe joints stand above y = 0), and the seconds the edit took. Real clips (a folder of BVH
files, --preset, default bandai) are read at the model's frame rate, cut to --real-frames, and given
pelvis keys of their own at four frames.

With a folder, real capture's own range of jerk is measured too: the mean jerk over every run of
frames as long as an edit window (2 x window x fps + 1) in --capture-clips clips of the folder, whole.
Then, for each set, the targets of a key move in each mode are checked and printed one per line:
frames outside the windows and locks within 1 cm of the source, the source's other keys met (as
closely as in the source, or within 1e-4 m), peak acceleration in the window at most 150 m/s^2, mean
jerk in the window within the capture's range (at most its largest), feet off the floor at most the
source's + 2 points; and the no-op edit within 1e-4 cm.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from keytween.defaults import DEFAULT_WINDOW
from keytween.io import load_motion_at
from keytween.metrics import feet_off_floor, max_keyframe_error
from keytween.motion import Keyframes, Motion
from keytween.pipeline import MotionGenerator
from keytween.skeleton import NUM_JOINTS, TOE_JOINTS
from keytween.solve import SolveConfig, solve

TEXTS = ("a person walks forward", "a person walks in a circle", "a person jogs forward", "a person walks and waves")
# (name, frame, joint, offset in m, locked ranges)
MOVES = (
    ("right wrist 30 cm at 80, lock 0-60", 80, 21, (0.3, 0.0, 0.0), [(0, 60)]),
    ("pelvis 20 cm sideways at 50", 50, 0, (0.2, 0.0, 0.0), []),
    ("left foot 15 cm forward at 30", 30, 10, (0.0, 0.0, 0.15), []),
    # A new text over the second half (joint None: the frame is where its range starts).
    ("text 'a person jumps' from frame 60", 60, None, "a person jumps", []),
)


def six_keys(seed: int, frames: int) -> Keyframes:
    """Six keys as an animator sets them: the pelvis along a walk at four frames, a left-foot and a
    right-wrist key between them."""
    rng = np.random.default_rng(seed)
    heading = rng.uniform(-np.pi, np.pi)
    direction = np.array([np.sin(heading), 0.0, np.cos(heading)])
    side = np.array([direction[2], 0.0, -direction[0]])
    pace = rng.uniform(0.9, 1.3) / 20.0  # m per frame
    key_frames = [0, frames // 3, 2 * frames // 3, frames - 1]
    positions = np.zeros((6, NUM_JOINTS, 3))
    mask = np.zeros((6, NUM_JOINTS), bool)
    for row, frame in enumerate(key_frames):
        positions[row, 0] = pace * frame * direction + [0.0, 0.93, 0.0]
        mask[row, 0] = True
    foot_frame, wrist_frame = frames // 6, frames // 2
    positions[4, 10] = pace * foot_frame * direction + 0.1 * side + [0.0, 0.05, 0.0]
    positions[5, 21] = pace * wrist_frame * direction - 0.25 * side + [0.0, 1.1, 0.0] + 0.3 * direction
    mask[4, 10] = mask[5, 21] = True
    return Keyframes(np.array(key_frames + [foot_frame, wrist_frame]), positions, mask)


def moved_key(source: Motion, frame: int, joint: int, offset) -> Keyframes:
    positions = np.zeros((1, NUM_JOINTS, 3))
    positions[0, joint] = source.joints[frame, joint] + np.asarray(offset)
    mask = np.zeros((1, NUM_JOINTS), bool)
    mask[0, joint] = True
    return Keyframes(np.array([frame]), positions, mask)


def window_measures(joints: np.ndarray, fps: float, frames: np.ndarray) -> tuple[float, float]:
    """Peak joint acceleration (m/s^2) and mean jerk (m/s^3) of joints (T, 22, 3) at the given frames."""
    acceleration = np.linalg.norm(joints[2:] - 2 * joints[1:-1] + joints[:-2], axis=-1).max(-1) * fps**2
    jerk = np.linalg.norm(joints[3:] - 3 * joints[2:-1] + 3 * joints[1:-2] - joints[:-3], axis=-1).mean(-1) * fps**3
    inside_a = frames[(frames >= 1) & (frames < len(joints) - 1)] - 1
    inside_j = frames[(frames >= 1) & (frames < len(joints) - 2)] - 1
    return float(acceleration[inside_a].max()), float(jerk[inside_j].mean())


def measure(generator: MotionGenerator, source: Motion, modes: list[str], steps: int, floor: float = 0.0) -> dict:
    """The figures of one source; floor: the height feet stand on."""
    from keytween.sampling import SamplingConfig

    sampling = SamplingConfig(steps=steps)
    noop = generator.edit(source, sampling=sampling).motion
    # What edits did before they kept frames: the whole source solved again (with its keys).
    again = solve(source.joints, source.fps, source.skeleton, source.keyframes, None, SolveConfig()).joints
    row = {
        "noop_max_deviation_cm": 100 * float(np.linalg.norm(noop.joints - source.joints, axis=-1).max()),
        "resolve_max_deviation_cm": 100 * float(np.linalg.norm(again - source.joints, axis=-1).max()),
        "floor_m": floor,
        "source_feet_off_floor_pct": 100 * float(feet_off_floor(source.joints, floor)),
        "moves": [],
    }
    for name, frame, joint, offset, locked in MOVES:
        key = moved_key(source, frame, joint, offset) if joint is not None else Keyframes.empty()
        text = {} if joint is not None else {"text": offset, "text_range": (frame, source.num_frames)}
        # A text edit re-samples its range in local and resample modes alike: measured once.
        for mode in [m for m in modes if joint is not None or m != "resample"]:
            started = time.perf_counter()
            result = generator.edit(source, key, locked=locked, mode=mode, sampling=sampling, **text)
            seconds = time.perf_counter() - started
            edited, plan = result.motion, result.info.edit
            joints = np.asarray(edited.joints, np.float64)
            change = np.linalg.norm(joints - source.joints, axis=-1).max(-1)
            window = np.flatnonzero(plan.weight > 0)
            others = source.keyframes
            acceleration, jerk = window_measures(joints, source.fps, window)
            source_acceleration, source_jerk = window_measures(
                np.asarray(source.joints, np.float64), source.fps, window
            )
            row["moves"].append(
                {
                    "move": name,
                    "mode": mode,
                    "outside_max_deviation_cm": 100 * float(change[plan.weight == 0].max()),
                    "inside_max_deviation_cm": 100 * float(change.max()),
                    "other_keys_error_cm": 100 * float(max_keyframe_error(joints, others)) if len(others) else None,
                    "source_keys_error_cm": 100 * float(max_keyframe_error(source.joints, others))
                    if len(others)
                    else None,
                    "moved_key_error_cm": 100 * float(max_keyframe_error(joints, key)) if len(key) else None,
                    "window_peak_acceleration_m_per_s2": acceleration,
                    "source_window_peak_acceleration_m_per_s2": source_acceleration,
                    "window_mean_jerk_m_per_s3": jerk,
                    "source_window_mean_jerk_m_per_s3": source_jerk,
                    "feet_off_floor_pct": 100 * float(feet_off_floor(joints, floor)),
                    "seconds": seconds,
                }
            )
    return row


def real_sources(folder: Path, count: int, frames: int, fps: float, preset: str, pattern: str) -> list[Motion]:
    """`count` clips of a folder matching `pattern` (sorted by name, every len/count-th, skipping clips
    shorter than `frames`) at fps, cut to `frames`, with pelvis keys of their own at four frames."""
    paths = sorted(folder.glob(pattern))
    sources: list[Motion] = []
    stride = max(1, len(paths) // count)
    for path in paths[::stride] + [p for i, p in enumerate(paths) if i % stride]:
        if len(sources) == count:
            break
        motion, _ = load_motion_at(path, fps, preset=preset)
        motion = motion.skeletal()
        if motion.num_frames < frames:
            continue
        cut = slice(0, frames)
        keys = Keyframes.from_joints(motion.joints[cut], [0, frames // 3, 2 * frames // 3, frames - 1], [0])
        sources.append(Motion(motion.joints[cut], fps, path.stem, keys, motion.skeleton, motion.rotations[cut]))
    return sources


def capture_jerk(folder: Path, count: int, fps: float, preset: str, pattern: str, window: int) -> dict:
    """Real capture's range of mean jerk (m/s^3) over runs of `window` frames: every run of `count` clips of
    the folder (every len/count-th by name), whole, at fps."""
    paths = sorted(folder.glob(pattern))
    values: list[np.ndarray] = []
    names = []
    for path in paths[:: max(1, len(paths) // count)][:count]:
        motion, _ = load_motion_at(path, fps, preset=preset)
        joints = np.asarray(motion.joints, np.float64)
        if len(joints) < window + 3:
            continue
        jerk = np.linalg.norm(np.diff(joints, n=3, axis=0), axis=-1).mean(-1) * fps**3  # per frame
        runs = np.convolve(jerk, np.ones(window - 3) / (window - 3), mode="valid")  # a window's jerk frames
        values.append(runs)
        names.append(path.name)
    every = np.concatenate(values)
    return {
        "clips": names,
        "window_frames": window,
        "min": float(every.min()),
        "median": float(np.median(every)),
        "p99": float(np.percentile(every, 99)),
        "max": float(every.max()),
    }


ACCELERATION_TARGET = 150.0  # m/s^2
OUTSIDE_TARGET_CM = 1.0
NOOP_TARGET_CM = 1e-4
KEY_TOLERANCE_CM = 1e-2  # 1e-4 m, the solve's own bound for a met key
FEET_TARGET_POINTS = 2.0


def targets(rows: list[dict], capture: dict | None, mode: str = "local") -> list[str]:
    """One line per key move in `mode`: each target's figure (worst source) and whether it meets it."""

    def verdict(ok: bool) -> str:
        return "meets" if ok else "MISSES"

    lines = []
    for index, first in enumerate(rows[0]["moves"]):
        if first["mode"] != mode or first["moved_key_error_cm"] is None:
            continue
        cases = [r["moves"][index] for r in rows]
        outside = max(c["outside_max_deviation_cm"] for c in cases)
        keys = max(
            (c["other_keys_error_cm"] or 0.0) - max(c["source_keys_error_cm"] or 0.0, KEY_TOLERANCE_CM) for c in cases
        )
        key_worst = max(c["other_keys_error_cm"] or 0.0 for c in cases)
        moved = max(c["moved_key_error_cm"] for c in cases)
        acceleration = max(c["window_peak_acceleration_m_per_s2"] for c in cases)
        jerk = max(c["window_mean_jerk_m_per_s3"] for c in cases)
        feet = max(c["feet_off_floor_pct"] - r["source_feet_off_floor_pct"] for c, r in zip(cases, rows, strict=True))
        if capture is None:
            jerk_line = f"jerk {jerk:.1f} m/s^3 (no capture range: give --real)"
        else:
            ok = jerk <= capture["max"]
            jerk_line = (
                f"jerk {jerk:.1f} m/s^3 in capture's {capture['min']:.1f}-{capture['max']:.1f} "
                f"(p99 {capture['p99']:.1f}) {verdict(ok)}"
            )
        lines.append(
            f"target {first['move']} ({mode}): outside {outside:.1e} cm <= {OUTSIDE_TARGET_CM:g} "
            f"{verdict(outside <= OUTSIDE_TARGET_CM)}; other keys {key_worst:.1e} cm "
            f"{verdict(keys <= 0)}; moved key {moved:.1e} cm {verdict(moved <= KEY_TOLERANCE_CM)}; "
            f"acc {acceleration:.1f} <= {ACCELERATION_TARGET:g} {verdict(acceleration <= ACCELERATION_TARGET)}; "
            f"{jerk_line}; feet off {feet:+.1f} points <= +{FEET_TARGET_POINTS:g} "
            f"{verdict(feet <= FEET_TARGET_POINTS)}"
        )
    return lines


def summary(rows: list[dict]) -> list[str]:
    """Lines of the table: per move and mode, the worst over the sources."""
    lines = [
        f"no-op edit: max deviation {max(r['noop_max_deviation_cm'] for r in rows):.2e} cm (worst source); the "
        f"whole source solved again: {max(r['resolve_max_deviation_cm'] for r in rows):.1f} cm",
        "out: max deviation outside windows and locks; in: anywhere (both worst source); keys: the source's "
        "keys' max error (the source's own: "
        f"{max(r['moves'][0]['source_keys_error_cm'] or 0 for r in rows):.1e} cm); acc: peak acceleration in the "
        "window (worst source), jerk: mean jerk there (mean of sources), off: change of the share of frames with "
        "both feet off the floor, in points (worst / mean), s: seconds per edit",
    ]
    header = (
        f"{'move':36s} {'mode':9s} {'out cm':>8s} {'in cm':>6s} {'keys cm':>8s} {'acc':>6s} {'src acc':>7s} "
        f"{'jerk':>6s} {'src jerk':>8s} {'off max':>7s} {'mean':>5s} {'src off':>7s} {'s':>6s}"
    )
    lines.append(header)
    moves = rows[0]["moves"]
    for index, first in enumerate(moves):
        cases = [r["moves"][index] for r in rows]

        def worst(key: str, cases: list[dict] = cases) -> float:
            return max(c[key] for c in cases if c[key] is not None)

        def mean(key: str, cases: list[dict] = cases) -> float:
            return float(np.mean([c[key] for c in cases]))

        offs = [c["feet_off_floor_pct"] - r["source_feet_off_floor_pct"] for c, r in zip(cases, rows, strict=True)]
        lines.append(
            f"{first['move']:36s} {first['mode']:9s} {worst('outside_max_deviation_cm'):8.1e} "
            f"{worst('inside_max_deviation_cm'):6.1f} "
            f"{worst('other_keys_error_cm'):8.1e} {worst('window_peak_acceleration_m_per_s2'):6.1f} "
            f"{worst('source_window_peak_acceleration_m_per_s2'):7.1f} {mean('window_mean_jerk_m_per_s3'):6.1f} "
            f"{mean('source_window_mean_jerk_m_per_s3'):8.1f} {max(offs):+7.1f} {np.mean(offs):+5.1f} "
            f"{np.mean([r['source_feet_off_floor_pct'] for r in rows]):7.1f} {mean('seconds'):6.2f}"
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", help="model folder (default: the shipped one)")
    parser.add_argument("--motions", type=int, default=4, help="generated sources (default 4)")
    parser.add_argument("--frames", type=int, default=120, help="frames of each source (default 120)")
    parser.add_argument("--steps", type=int, default=25, help="DDIM steps of generation and of edits (default 25)")
    parser.add_argument("--modes", default="local,resample,inversion", help="edit modes to measure")
    parser.add_argument("--real", type=Path, help="a folder of real BVH clips (e.g. Bandai-Namco's data/)")
    parser.add_argument("--real-clips", type=int, default=4, help="real clips to take from the folder")
    parser.add_argument("--real-pattern", default="*.bvh", help="which files of the folder (default *.bvh)")
    parser.add_argument("--real-frames", type=int, default=100, help="frames of each real clip (default 100)")
    parser.add_argument("--preset", default="bandai", help="BVH preset of the real clips (default bandai)")
    parser.add_argument(
        "--capture-clips", type=int, default=30, help="clips of the folder whose jerk gives capture's range (30)"
    )
    parser.add_argument("--out", type=Path, help="JSON file to write the figures to")
    args = parser.parse_args()
    shortest = max(frame for _, frame, _, _, _ in MOVES) + 10
    if min(args.frames, args.real_frames) < shortest:
        parser.error(f"--frames and --real-frames must be at least {shortest} (the moves key frames up to 80)")
    torch.set_num_threads(1)
    generator = MotionGenerator(args.model)
    modes = args.modes.split(",")
    sets: dict[str, list[Motion]] = {"generated": []}
    for seed in range(args.motions):
        text = TEXTS[seed % len(TEXTS)]
        motion = generator.generate(text, six_keys(seed, args.frames), length=args.frames, seed=seed).motion
        sets["generated"].append(motion)
    if args.real is not None:
        sets["real"] = real_sources(
            args.real, args.real_clips, args.real_frames, generator.fps, args.preset, args.real_pattern
        )
    capture = None
    if args.real is not None:
        window = 2 * round(DEFAULT_WINDOW * generator.fps) + 1
        capture = capture_jerk(args.real, args.capture_clips, generator.fps, args.preset, args.real_pattern, window)
        print(
            f"real capture's mean jerk over {window}-frame runs ({len(capture['clips'])} clips): "
            f"{capture['min']:.1f}-{capture['max']:.1f} m/s^3, median {capture['median']:.1f}, p99 {capture['p99']:.1f}"
        )
    figures: dict = {"capture_jerk": capture}
    for name, sources in sets.items():
        # A capture's toe joint stands above y = 0 (Bandai-Namco's ~4 cm): its floor is its lowest toe.
        floors = [0.0 if name == "generated" else float(s.joints[:, list(TOE_JOINTS), 1].min()) for s in sources]
        rows = [measure(generator, s, modes, args.steps, floor) for s, floor in zip(sources, floors, strict=True)]
        figures[name] = rows
        frames = args.frames if name == "generated" else args.real_frames
        print(f"== {name} ({len(rows)} sources, {frames} frames, {args.steps} steps)")
        print("\n".join(summary(rows)))
        noop = max(r["noop_max_deviation_cm"] for r in rows)
        verdict = "meets" if noop <= NOOP_TARGET_CM else "MISSES"
        print(f"target no-op edit <= {NOOP_TARGET_CM:g} cm: {noop:.2e} cm, {verdict}")
        for mode in modes:
            print("\n".join(targets(rows, capture, mode)))
    if args.out is not None:
        args.out.write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
