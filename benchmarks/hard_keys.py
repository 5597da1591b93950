"""Hard but valid key sets (and a few implausible ones): how the default generation meets them.

    .venv/bin/python benchmarks/hard_keys.py [--seeds 3] [--length 120] [--threads 2] [--model DIR] \
        [--only KIND ...] [--check-only] [--out docs/assets/hard-keys.json] [--cache RAW.npz] [--solve-only] \
        [--real BVH ...] [--real-preset bandai]

Each kind is a key set of 120 frames at the model's rate, generated with the CLI's defaults (25 DDIM
steps, the skeleton solve for generation) once per seed (0, 1, 2: one sample each). Printed per
sample, beside the kind:

- pop (cm): the largest distance of a keyed joint from the mid-point of its neighbours at its key
  (half the second difference; at the first and last frame, from the line through the next two);
  target <= 5 cm;
- speed (m/s) and acceleration (m/s^2): the fastest joint of the motion and the largest second
  difference times fps^2; targets <= 12 and <= 150;
- slide (cm): the longest slide of a foot on the floor (keytween.metrics.foot_slides); target <= 10;
- air: frames with both toes more than 5 cm above the floor: target 0 for the kinds whose text asks for
  no flight. A text that asks for a jump, hop or leap (keytween.solve.plausible.asks_for_jump) or for a run
  or a jog (RUN_WORDS) asks for flight phases: a real run is in the air between its strides. Their share of
  frames in the air is printed beside that of real clips (--real: each BVH file read as
  benchmarks/animation.py's real_clip reads it, at the model's rate, counted the same way). A kick lifts
  one foot: it asks for no flight;
- miss (cm): the largest distance of a keyed joint from its key (the solve's misses; the implausible kinds'
  keys the policy of keytween.solve.plausible misses: the same in every sample);
- warned: the kinds keytween.plausibility.check_keyframes warns about (the same check generate runs);
  `expect` in the table says which kinds are meant to be implausible.

--check-only prints each kind's warnings and generates nothing. --cache keeps the network's joints and
foot-contact channels of every sample in a .npz; with --solve-only the samples are not generated again
but solved again from that file (the skeleton solve as generate runs it), to measure a change of the
solve alone on the same network output.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from keytween.features import CONTACT
from keytween.metrics import foot_slides, peak_joint_acceleration, peak_joint_speed
from keytween.motion import Keyframes
from keytween.pipeline import MotionGenerator
from keytween.plausibility import check_keyframes
from keytween.skeleton import JOINT_INDEX, NUM_JOINTS, Skeleton, forward_kinematics
from keytween.solve import SolveConfig, choose_skeleton, solve
from keytween.solve.plausible import asks_for_jump, check_keys

RUN_WORDS = re.compile(r"\b(run|runs|running|jog\w*|sprint\w*)\b", re.I)
TARGETS = {"pop_cm": 5.0, "speed": 12.0, "acceleration": 150.0, "slide_cm": 10.0, "air_frames": 0}
AIR_HEIGHT = 0.05
PELVIS_Y = 0.88  # a pelvis key a little under straight legs (0.92 m): standing, walking


def standing_pose(skeleton: Skeleton, arms_down: float = 1.25) -> np.ndarray:
    """(22, 3) the rest pose with the arms lowered by `arms_down` radians, toes on the floor, pelvis at x = z = 0."""
    local = torch.eye(3, dtype=torch.float64).repeat(NUM_JOINTS, 1, 1)
    for joint, sign in ((16, -1.0), (17, 1.0)):
        angle = torch.tensor(sign * arms_down, dtype=torch.float64)
        c, s = torch.cos(angle), torch.sin(angle)
        local[joint] = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    pose = forward_kinematics(local, torch.zeros(3, dtype=torch.float64), skeleton.tensor()).numpy()
    return pose - [0.0, pose[:, 1].min(), 0.0]


@dataclass
class Kind:
    """A key set: its name, the text, the keys (frame -> joint -> position, and facings) and the kinds of
    warning it is meant to raise (empty: a valid key set)."""

    name: str
    text: str
    keys: dict[int, dict[str, list[float]]]
    facing: dict[int, float] | None = None
    expect: tuple[str, ...] = ()
    full_body: dict[int, tuple[float, float]] | None = None  # frame -> (x, z) of a standing full-body key


def keyframes_of(kind: Kind, skeleton: Skeleton) -> Keyframes:
    """The kind's keys as Keyframes."""
    frames = sorted(set(kind.keys) | set(kind.facing or {}) | set(kind.full_body or {}))
    positions = np.zeros((len(frames), NUM_JOINTS, 3))
    mask = np.zeros((len(frames), NUM_JOINTS), bool)
    facing = np.zeros(len(frames))
    facing_mask = np.zeros(len(frames), bool)
    pose = standing_pose(skeleton)
    for row, frame in enumerate(frames):
        if kind.full_body and frame in kind.full_body:
            x, z = kind.full_body[frame]
            positions[row] = pose + [x, 0.0, z]
            mask[row] = True
        for name, value in kind.keys.get(frame, {}).items():
            positions[row, JOINT_INDEX[name]] = value
            mask[row, JOINT_INDEX[name]] = True
        if kind.facing and frame in kind.facing:
            facing[row], facing_mask[row] = math.radians(kind.facing[frame]), True
    return Keyframes(np.array(frames), positions, mask, facing, facing_mask)


def pelvis(x: float, z: float, y: float = PELVIS_Y) -> dict[str, list[float]]:
    return {"pelvis": [x, y, z]}


def kinds(length: int) -> list[Kind]:
    """The key sets (all at `length` frames)."""
    # One piece: the benchmark's table of key sets, one entry each.
    last = length - 1
    mid = length // 2
    circle = {f: pelvis(2.0 * math.sin(f / last * math.pi), 2.0 - 2.0 * math.cos(f / last * math.pi))
              for f in range(0, length, 10)}  # fmt: skip
    steps = {}
    for i, f in enumerate(range(10, last, 15)):
        side = "left_foot" if i % 2 == 0 else "right_foot"
        steps[f] = {side: [0.1 if side == "left_foot" else -0.1, 0.0, 0.35 * i + 0.3]}
    wave = {f: {"right_wrist": [-0.35, 1.5 if i % 2 else 1.8, 0.2]} for i, f in enumerate(range(20, 100, 10))}
    return [
        Kind("walk_6m", "a person walks forward", {0: pelvis(0, 0), last: pelvis(0, 6.0)}),
        Kind(
            "walk_zigzag",
            "a person walks in a zigzag",
            {f: pelvis(0.75 if i % 2 else -0.75, 1.2 * i) for i, f in enumerate(range(0, length, 30))},
        ),  # fmt: skip
        Kind("walk_circle", "a person walks in a circle", circle),
        Kind(
            "corner_90",
            "a person walks and turns right",
            {0: pelvis(0, 0), mid: pelvis(0, 2.5), last: pelvis(-2.5, 2.5)},
        ),
        Kind(
            "stop_and_go",
            "a person walks, stops, and walks on",
            {0: pelvis(0, 0), 40: pelvis(0, 2.0), 80: pelvis(0, 2.0), last: pelvis(0, 4.0)},
        ),  # fmt: skip
        Kind("walk_back", "a person walks backwards", {0: pelvis(0, 0), last: pelvis(0, -3.0)}, {0: 0.0, last: 0.0}),
        Kind(
            "sidestep", "a person side steps to the left", {0: pelvis(0, 0), last: pelvis(2.0, 0)}, {0: 0.0, last: 0.0}
        ),
        Kind("turn_around", "a person turns around", {0: pelvis(0, 0), last: pelvis(0, 0)}, {0: 0.0, last: 180.0}),
        Kind("jog_12m", "a person jogs forward", {0: pelvis(0, 0), last: pelvis(0, 12.0)}),
        Kind("run_20m", "a person runs forward", {0: pelvis(0, 0), last: pelvis(0, 20.0)}),
        Kind(
            "foot_keys_issue",
            "a person walks forward",
            {
                0: pelvis(0, 0) | {"left_foot": [0.1, 0.0, 0.12]},
                40: {"right_wrist": [-0.3, 1.1, 1.4]},
                80: pelvis(0, 2.6) | {"left_foot": [0.1, 0.0, 2.7]},
                last: pelvis(0, 4.0) | {"left_foot": [0.1, 0.0, 4.1]},
            },
        ),  # fmt: skip
        Kind("foot_first_frame", "a person walks forward", {0: {"right_foot": [-0.1, 0.0, 0.1]}, last: pelvis(0, 4.0)}),
        Kind("foot_last_frame", "a person walks forward", {0: pelvis(0, 0), last: {"left_foot": [0.1, 0.0, 4.0]}}),
        Kind("footsteps", "a person walks forward", steps),
        Kind("kick", "a person kicks with the right foot", {mid: {"right_foot": [-0.1, 0.75, 0.6]}}),
        Kind("step_up", "a person steps up onto a box", {mid: pelvis(0, 0.3, 1.0) | {"left_foot": [0.1, 0.3, 0.45]}}),
        Kind("reach_high", "a person reaches up with the right hand", {mid: {"right_wrist": [-0.2, 1.95, 0.1]}}),
        Kind(
            "reach_both_high",
            "a person raises both hands",
            {mid: {"right_wrist": [-0.2, 1.9, 0.0], "left_wrist": [0.2, 1.9, 0.0]}},
        ),
        Kind("pick_up", "a person picks something up from the floor", {mid: {"right_wrist": [-0.2, 0.15, 0.45]}}),
        Kind("touch_floor", "a person touches the floor", {mid: {"left_wrist": [0.2, 0.03, 0.4]}}),
        Kind("reach_forward", "a person reaches forward", {mid: pelvis(0, 0) | {"right_wrist": [-0.1, 1.0, 0.85]}}),
        Kind("clap", "a person claps", {mid: {"right_wrist": [-0.02, 1.2, 0.35], "left_wrist": [0.02, 1.2, 0.35]}}),
        Kind(
            "cross_arms",
            "a person crosses the arms",
            {mid: {"right_wrist": [0.15, 1.2, 0.25], "left_wrist": [-0.15, 1.2, 0.25]}},
        ),
        Kind("wave_fast", "a person waves the right hand", wave),
        Kind("crouch", "a person crouches down", {mid: {"head": [0.0, 0.95, 0.2]}}),
        Kind("squat", "a person squats", {mid: pelvis(0, 0, 0.55)}),
        Kind("sit_floor", "a person sits down on the floor", {last: pelvis(0, 0.5, 0.15)}),
        Kind(
            "wide_stance",
            "a person stands with feet apart",
            {mid: pelvis(0, 0, 0.85) | {"left_foot": [0.35, 0.0, 0.1], "right_foot": [-0.35, 0.0, 0.1]}},
        ),  # fmt: skip
        Kind("full_body_3m", "a person walks forward", {}, full_body={0: (0, 0), last: (0, 3.0)}),
        Kind(
            "full_body_and_hand",
            "a person walks and waves",
            {mid: pelvis(0, 1.5) | {"right_wrist": [-0.3, 1.7, 1.6]}},
            full_body={0: (0, 0), last: (0, 3.0)},
        ),  # fmt: skip
        Kind("head_and_pelvis", "a person bows", {mid: pelvis(0, 0, 0.85) | {"head": [0.0, 1.2, 0.5]}}),
        Kind("facing_spin", "a person turns in place", {}, {0: 0.0, 40: 120.0, 80: 240.0, last: 359.0}),
        # Implausible: meant to be warned about.
        Kind("wrist_3m", "a person reaches up", {mid: {"right_wrist": [0.0, 3.0, 0.0]}}, expect=("height",)),
        Kind("teleport_5m", "a person walks", {22: pelvis(0, 0), 23: pelvis(0, 5.0)}, expect=("speed",)),
        Kind(
            "wrist_far_from_pelvis",
            "a person reaches",
            {mid: pelvis(0, 0) | {"right_wrist": [-1.5, 0.9, 0.0]}},
            expect=("reach",),
        ),  # fmt: skip
        Kind("foot_under_floor", "a person walks", {mid: {"left_foot": [0.1, -0.15, 0.5]}}, expect=("floor",)),
        Kind("jump", "a person jumps", {mid: pelvis(0, 0, 1.4)}, expect=("height",)),
    ]


def asks_for_flight(text: str) -> bool:
    """Whether a kind's text asks for frames with both feet off the floor: a jump, hop or leap, a run or a jog."""
    return asks_for_jump(text) or RUN_WORDS.search(text) is not None


def air_frames(joints: np.ndarray) -> int:
    """Frames of a motion (frames, 22, 3) with both toes more than AIR_HEIGHT above the floor (y = 0)."""
    return int((joints[:, [10, 11], 1].min(axis=1) > AIR_HEIGHT).sum())


def real_air(paths: list[str], preset: str | None, fps: float, max_frames: int) -> list[dict]:
    """Each real clip's frames with both toes in the air (air_frames), read as benchmarks/animation.py's
    real_clip reads it (at fps, at most max_frames, its lowest toe on the floor)."""
    from animation import real_clip

    clips = []
    for path in paths:
        joints = real_clip(path, preset, fps, max_frames)
        clips.append({"clip": Path(path).stem, "frames": len(joints), "air_frames": air_frames(joints)})
    return clips


def pop(joints: np.ndarray, keyframes: Keyframes) -> float:
    """The largest distance (m) of a keyed joint from the mid-point of its neighbours at its key."""
    worst = 0.0
    frames = len(joints)
    for row, frame in enumerate(keyframes.frames):
        for joint in np.flatnonzero(keyframes.joint_mask[row]):
            path = joints[:, joint]
            if frames < 3:
                continue
            if 0 < frame < frames - 1:
                second = path[frame - 1] - 2 * path[frame] + path[frame + 1]
            elif frame == 0:
                second = path[0] - 2 * path[1] + path[2]
            else:
                second = path[-1] - 2 * path[-2] + path[-3]
            worst = max(worst, float(np.linalg.norm(second)) / 2)
    return worst


def measure(joints: np.ndarray, keyframes: Keyframes, fps: float) -> dict:
    """The benchmark's figures of one motion (frames, 22, 3)."""
    toes = joints[:, [10, 11], 1].min(axis=1)
    keyed = keyframes.joint_mask
    error = np.linalg.norm(joints[keyframes.frames] - keyframes.positions, axis=-1)[keyed]
    return {
        "pop_cm": 100 * pop(joints, keyframes),
        "speed": float(peak_joint_speed(joints, fps)),
        "acceleration": float(peak_joint_acceleration(joints, fps)),
        "slide_cm": 100 * foot_slides(joints, fps).longest,
        "air_frames": int((toes > AIR_HEIGHT).sum()),
        "air_share": float((toes > AIR_HEIGHT).mean()),
        "miss_cm": 100 * float(error.max()) if error.size else 0.0,
    }


class RecordingGenerator(MotionGenerator):
    """A MotionGenerator that keeps the network's world joints and contact channels of its last batch."""

    def _finish(self, joints, features, *rest):
        self.raw = (np.asarray(joints, np.float32), features[..., CONTACT].double().cpu().numpy().astype(np.float32))
        return super()._finish(joints, features, *rest)


def run(args: argparse.Namespace, log: Callable[[str], None] = print) -> dict:
    torch.set_num_threads(args.threads)
    if args.check_only:
        for kind in kinds(args.length):
            keyframes = keyframes_of(kind, Skeleton.default())
            warnings = check_keyframes(keyframes, choose_skeleton(keyframes), 20.0, args.length)
            log(f"{kind.name:22s} meant: {','.join(kind.expect) or '-':10s} warned: {len(warnings)}")
            for warning in warnings:
                log(f"    {warning.describe()}")
        return {}
    generator = RecordingGenerator(args.model)
    fps = generator.fps
    cache = dict(np.load(args.cache)) if args.solve_only else {}
    results = []
    columns = ("pop cm", "m/s", "m/s2", "slide", "air", "miss")
    log(f"{'kind':22s} {'seed':>4s} " + " ".join(f"{c:>6s}" for c in columns) + "  warned")
    started = time.perf_counter()
    for kind in kinds(args.length):
        if args.only and kind.name not in args.only:
            continue
        skeleton = Skeleton.default()
        keyframes = keyframes_of(kind, skeleton)
        warnings = check_keys(keyframes, choose_skeleton(keyframes), fps, args.length, kind.text, args.policy)
        warned = sorted({w.kind for w in warnings})
        for seed in range(args.seeds):
            key = f"{kind.name}/{seed}"
            if args.solve_only:
                raw, contacts = cache[f"{key}/joints"], cache[f"{key}/contacts"]
                solved = solve(raw.astype(np.float64), fps, choose_skeleton(keyframes), keyframes, contacts,
                               SolveConfig.for_generation(plausible_keys=args.policy),
                               jump=asks_for_jump(kind.text))  # fmt: skip
                joints, misses = solved.joints[0], solved.misses[0]
            else:
                result = generator.generate(
                    kind.text, keyframes, length=args.length, num_samples=1, seed=seed,
                    skeleton_solve=SolveConfig.for_generation(plausible_keys=args.policy),
                )  # fmt: skip
                joints, misses = result.motions[0].joints, result.info.misses[0]
                cache[f"{key}/joints"], cache[f"{key}/contacts"] = generator.raw
            figures = measure(joints, keyframes, fps)
            missed = sorted(f"{miss.joint}@{miss.frame}" for miss in misses)
            entry = {"kind": kind.name, "seed": seed, "expect": list(kind.expect), "flight": asks_for_flight(kind.text),
                     "warned": warned, "missed": missed, **figures}  # fmt: skip
            results.append(entry)
            meant = f" (meant: {','.join(kind.expect)})" if kind.expect else ""
            log(
                f"{kind.name:22s} {seed:4d} {figures['pop_cm']:6.1f} {figures['speed']:6.1f} "
                f"{figures['acceleration']:6.0f} {figures['slide_cm']:6.1f} {figures['air_frames']:4d} "
                f"{figures['miss_cm']:6.1f}  {','.join(warned) or '-'}{meant}"
            )
        if args.cache and not args.solve_only:
            np.savez_compressed(args.cache, **cache)
    seconds = time.perf_counter() - started
    real = real_air(args.real, args.real_preset, fps, args.length) if args.real else []
    summary = summarise(results, real)
    log(f"\n{len(results)} samples of {len({r['kind'] for r in results})} kinds in {seconds:.0f} s")
    for line in summary["lines"]:
        log(line)
    return {"length": args.length, "fps": fps, "seeds": args.seeds, "targets": TARGETS, "samples": results,
            "real": real, "summary": summary["counts"]}  # fmt: skip


def summarise(results: list[dict], real: list[dict] = ()) -> dict:
    """Per target, how many valid-kind samples meet it (the air target: those of kinds that ask for no flight);
    the share of frames in the air of the kinds that ask for flight, beside that of the real clips; and
    whether every implausible kind was warned about."""
    valid = [r for r in results if not r["expect"]]
    counts = {}
    lines = []
    for measure_name, limit in TARGETS.items():
        judged = [r for r in valid if not (measure_name == "air_frames" and r.get("flight"))]
        met = sum(r[measure_name] <= limit for r in judged)
        worst = max((r[measure_name] for r in judged), default=0.0)
        counts[measure_name] = {"met": met, "of": len(judged), "worst": worst}
        which = "valid kinds asking for no flight" if measure_name == "air_frames" else "valid kinds"
        lines.append(f"{which}, {measure_name} <= {limit}: {met} of {len(judged)} samples (worst {worst:.1f})")
    flight = [r for r in valid if r.get("flight")]
    if flight:
        shares = sorted(100 * r["air_share"] for r in flight)
        names = ", ".join(sorted({r["kind"] for r in flight}))
        counts["flight_air_percent"] = {"kinds": names, "min": shares[0], "median": float(np.median(shares)),
                                        "max": shares[-1]}  # fmt: skip
        lines.append(f"valid kinds asking for flight ({names}): frames in the air {shares[0]:.0f}-{shares[-1]:.0f} % "
                     f"(median {np.median(shares):.0f} %)")  # fmt: skip
    if real:
        running = [RUN_WORDS.search(c["clip"].replace("_", " ").replace("-", " ")) is not None for c in real]
        for group, wanted in (("runs", True), ("others", False)):
            clips = [c for c, run in zip(real, running, strict=True) if run == wanted]
            if not clips:
                continue
            shares = sorted(100 * c["air_frames"] / c["frames"] for c in clips)
            counts[f"real_{group}_air_percent"] = {"clips": len(clips), "min": shares[0],
                                                   "median": float(np.median(shares)), "max": shares[-1]}  # fmt: skip
            lines.append(f"real clips, {group} ({len(clips)}): frames in the air {shares[0]:.0f}-{shares[-1]:.0f} % "
                         f"(median {np.median(shares):.0f} %)")  # fmt: skip
    implausible = {r["kind"]: r for r in results if r["expect"]}
    caught = [k for k, r in implausible.items() if set(r["expect"]) <= set(r["warned"])]
    missed: dict[str, set] = {}
    for r in results:
        if r["expect"]:
            missed.setdefault(r["kind"], set()).add(tuple(r.get("missed", ())))
    consistent = [kind for kind, sets in missed.items() if len(sets) == 1]
    false = sorted({r["kind"] for r in valid if r["warned"]})
    counts["implausible_warned"] = {"caught": len(caught), "of": len(implausible)}
    counts["implausible_same_miss"] = {"kinds": len(consistent), "of": len(missed)}
    counts["valid_warned"] = false
    lines.append(f"implausible kinds warned about as meant: {len(caught)} of {len(implausible)}")
    lines.append(f"valid kinds warned about: {', '.join(false) or 'none'}")
    lines.append(f"implausible kinds missing the same keys in every sample: {len(consistent)} of {len(missed)}")
    return {"counts": counts, "lines": lines}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--no-policy", dest="policy", action="store_false",
                        help="solve without the policy for implausible keys (SolveConfig.plausible_keys)")  # fmt: skip
    parser.add_argument("--length", type=int, default=120)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--model", help="model folder (default: the shipped model)")
    parser.add_argument("--only", nargs="*", help="kinds to run (default all)")
    parser.add_argument("--check-only", action="store_true", help="print the warnings of each kind, generate nothing")
    parser.add_argument("--out", help="JSON file to write")
    parser.add_argument("--cache", help="a .npz to keep the network's output in (or, with --solve-only, read it from)")
    parser.add_argument("--solve-only", action="store_true", help="solve the --cache file's samples again")
    parser.add_argument("--real", nargs="*", default=[], help="real BVH clips whose frames in the air to print beside")
    parser.add_argument("--real-preset", default="bandai", help="the BVH preset of --real (keytween.io.load_motion)")
    args = parser.parse_args()
    if args.solve_only and not args.cache:
        parser.error("--solve-only needs --cache")
    report = run(args)
    if args.out and report:
        Path(args.out).write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
