"""Designs of the interpolation floor scored on real capture, beside the one generation uses: how the
fallback is planted, what decides, and keys that are not full poses.

The real protocol's windows and keys (benchmarks/real_windows.py), one seed per window. Per window the
model's take (the floor off) and its check pass (the same seed and noise from the kept keys, which is what
the floor's second pass samples) are generated once; every row is then made from them:

- model: the take; fallback: the interpolation of all keys made skeletal (keytween.pipeline.floor);
- floor: what generation does (the fallback where it met the held-out keys more closely, its glide gated);
- own contacts / take's contacts: the fallback planted on its own contacts alone, or on the take's alone;
- per gap: each stretch between kept keys takes the model or the fallback by the held-out key inside it
  alone (the last stretch, with none, by the whole check);
- blend: per sample, the weight (0, 0.25, ..., 1) of the fallback in a blend with the take (local
  rotations slerped, root lerped) that met the held-out keys best, each weight in that order solved
  (FLOOR_SOLVE) and taken if its glide is within FLOOR_GLIDE_CM_S;
- partial: pelvis and wrist keys; the take, and the take solved with those joints keyed on every frame
  on the linear interpolation of the keys (the fallback partial keys would have).

Each row: the full-key gap error (partial rows: the pinned joints' and the others'), foot glide, feet off
the floor, jitter, largest key error.

    .venv/bin/python benchmarks/floor_variants.py bvh:DATASET1/data --split all --samples 16
"""

from __future__ import annotations

import argparse

import numpy as np
from real_windows import add_window_arguments, load_windows

WEIGHTS = (0.0, 0.25, 0.5, 0.75, 1.0)
# The rows of each setting, in the order printed; a window with no key between its first and last (no
# check to make) scores the model's take in each.
FULL = (
    "model",
    "fallback",
    "floor",
    "own contacts",
    "floor, own contacts",
    "take's contacts",
    "floor, take's contacts",
    "per gap",
    "blend",
)
PARTIAL = ("partial: model", "partial: keyed on linear every frame")


class Rows:
    """Each row's measures (keytween.evaluation.real.measure) per window."""

    def __init__(self, fps: float) -> None:
        self.fps, self.figures = fps, {row: [] for row in (*FULL, *PARTIAL)}

    def add(self, row: str, joints, real: np.ndarray, keys) -> None:
        from keytween.evaluation.real import measure

        self.figures.setdefault(row, []).append(measure(np.asarray(joints, np.float64), real, keys, self.fps))

    def print(self) -> None:
        for row, figures in self.figures.items():
            mean = {key: float(np.mean([f[key] for f in figures])) for key in figures[0]}
            if row.startswith("partial"):
                error = f"pinned {mean['pinned_gap_error_cm']:6.2f} other {mean['other_gap_error_cm']:6.2f}"
            else:
                error = f"gap {mean['gap_error_cm']:6.2f}"
            worst = max(f["max_key_error_cm"] for f in figures)
            print(
                f"{row:38s} {error}  glide {mean['foot_glide_cm_s']:5.2f} cm/s  feet off "
                f"{mean['feet_off_floor_pct']:5.1f} %  jitter {mean['jitter']:6.1f}  key error {worst:.4f} cm"
            )


def split(keys):
    """The floor's check keys (every other key between the first and the last held out): kept, held frames."""
    from keytween.motion import Keyframes

    order = np.argsort(keys.frames, kind="stable")
    held = order[1:-1][0::2]
    kept = np.setdiff1d(np.arange(len(keys)), held)
    return Keyframes(*(part[kept] for part in (keys.frames, keys.positions, keys.joint_mask))), np.sort(
        keys.frames[held]
    )


def gliding(joints: np.ndarray, fps: float) -> bool:
    from keytween.metrics import foot_glide
    from keytween.pipeline.floor import FLOOR_GLIDE_CM_S

    return 100 * float(foot_glide(joints, fps)) > FLOOR_GLIDE_CM_S


def fallbacks(keys, kept, take, check, fps: float) -> dict:
    """Per way of planting, the fallback from the kept keys (check pass's contacts) and from all keys."""
    from keytween.interpolation import slerp_interpolation
    from keytween.pipeline.floor import FLOOR_SOLVE, interpolation_fallback
    from keytween.solve import solve

    made, length = {}, len(take.joints)
    for row, own, steps in (("fallback", True, True), ("own contacts", True, False), ("take's contacts", False, True)):
        pair = []
        for keyed, motion in ((kept, check), (keys, take)):
            stood = motion.contacts[None] if steps else np.zeros((1, length, 4), bool)
            if own:
                pair.append(interpolation_fallback(keyed, length, fps, take.skeleton, stood))
            else:
                joints = slerp_interpolation(keyed, length)[None]
                pair.append(solve(joints, fps, take.skeleton, keyed, None, FLOOR_SOLVE, contacts=stood))
        made[row] = pair
    return made


def per_gap(keys, kept, held, take, check, partly, fully, whole: bool, fps: float) -> np.ndarray:
    """Each stretch between kept keys from the model or the fallback, by the held-out key inside it."""
    from keytween.pipeline.floor import pose_error_cm

    chosen = np.zeros(len(take.joints), bool)
    for start, end in zip(kept.frames[:-1], kept.frames[1:], strict=True):
        inside = held[(held > start) & (held < end)][:1]
        if len(inside):
            closer = pose_error_cm(partly.joints, keys, inside)[0] < pose_error_cm(check.joints[None], keys, inside)[0]
        else:
            closer = whole
        chosen[start : end + 1] = closer and not gliding(fully.joints[0], fps)
    return np.where(chosen[:, None, None], fully.joints[0], take.joints)


def blend(take_rotations, take_root, rotations, root, weight: float, offsets) -> np.ndarray:
    """Two poses blended (local rotations slerped, root lerped), posed by forward kinematics."""
    import roma
    import torch

    from keytween.skeleton import forward_kinematics

    ours, theirs = (
        roma.rotmat_to_unitquat(torch.tensor(np.array(r), dtype=torch.float64)) for r in (take_rotations, rotations)
    )
    mixed = roma.unitquat_slerp(ours, theirs, torch.tensor([weight], dtype=torch.float64))[0]
    place = (1 - weight) * torch.as_tensor(take_root, dtype=torch.float64) + weight * torch.as_tensor(root)
    return forward_kinematics(roma.unitquat_to_rotmat(mixed), place, offsets).numpy()


def blended(keys, held, take, check, partly, fully, fps: float) -> np.ndarray:
    """The blend whose weight met the held-out keys best, each weight in that order solved and taken if
    its feet do not glide."""
    import torch

    from keytween.pipeline.floor import FLOOR_SOLVE, pose_error_cm
    from keytween.solve import solve

    offsets = torch.tensor(np.array(take.skeleton.offsets), dtype=torch.float64)
    tried = {
        weight: float(
            pose_error_cm(
                blend(check.rotations, check.joints[:, 0], partly.rotations[0], partly.root[0], weight, offsets)[None],
                keys,
                held,
            )[0]
        )
        for weight in WEIGHTS
    }
    contacts = take.contacts[None] | fully.contacts
    for weight in sorted(WEIGHTS, key=tried.get):
        if weight == 0.0:
            break
        joints = blend(take.rotations, take.joints[:, 0], fully.rotations[0], fully.root[0], weight, offsets)
        made = solve(joints[None], fps, take.skeleton, keys, None, FLOOR_SOLVE, contacts=contacts).joints[0]
        if not gliding(made, fps):
            return made
    return take.joints


def full_rows(rows: Rows, real, keys, take, check, fps: float) -> None:
    from keytween.pipeline.floor import pose_error_cm

    kept, held = split(keys)
    rows.add("model", take.joints, real, keys)
    model_cm = float(pose_error_cm(check.joints[None], keys, held)[0])
    made, whole = fallbacks(keys, kept, take, check, fps), False
    for row, (partly, fully) in made.items():
        rows.add(row, fully.joints[0], real, keys)
        closer = float(pose_error_cm(partly.joints, keys, held)[0]) < model_cm and not gliding(fully.joints[0], fps)
        name = "floor" if row == "fallback" else f"floor, {row}"
        rows.add(name, fully.joints[0] if closer else take.joints, real, keys)
        whole = closer if row == "fallback" else whole
    partly, fully = made["fallback"]
    rows.add("per gap", per_gap(keys, kept, held, take, check, partly, fully, whole, fps), real, keys)
    rows.add("blend", blended(keys, held, take, check, partly, fully, fps), real, keys)


def partial_rows(rows: Rows, real, keys, take, fps: float) -> None:
    from keytween.evaluation.methods import linear_interpolation
    from keytween.motion import Keyframes
    from keytween.solve import SolveConfig, solve

    rows.add("partial: model", take.joints, real, keys)
    dense = linear_interpolation(keys, len(real))
    mask = np.zeros(dense.shape[:2], bool)
    mask[:, keys.joint_mask.any(axis=0)] = True
    every = Keyframes(np.arange(len(real)), dense, mask)
    solved = solve(take.joints, fps, None, every, None, SolveConfig.for_generation(), contacts=take.contacts)
    rows.add("partial: keyed on linear every frame", solved.joints, real, keys)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_window_arguments(parser)
    parser.add_argument("--model", default=None, help="model folder (default: the shipped one)")
    args = parser.parse_args()
    drawn = load_windows(args)
    from keytween.evaluation.real import real_keyframes
    from keytween.pipeline import MotionGenerator

    generator, rows = MotionGenerator(args.model), Rows(drawn.fps)
    for number, clip in enumerate(drawn.clips):
        real, length = clip.joints, len(clip.joints)
        seed = drawn.config.seed * 100_003 + number
        for setting in ("full", "partial"):
            keys = real_keyframes(real, setting, drawn.interval)
            if len(keys) < 3:
                take = generator.generate(clip.text, keys, length, seed=seed, interpolation_floor=False).motions[0]
                for row in FULL if setting == "full" else PARTIAL:
                    rows.add(row, take.joints, real, keys)
                continue
            kept, _ = split(keys)
            take, check = (
                generator.generate(clip.text, keyed, length, seed=seed, interpolation_floor=False).motions[0]
                for keyed in (keys, kept)
            )
            if setting == "full":
                full_rows(rows, real, keys, take, check, drawn.fps)
            else:
                partial_rows(rows, real, keys, take, drawn.fps)
        print(f"  {number + 1}/{len(drawn.clips)} {clip.name}", flush=True)
    print(f"\n{len(drawn.clips)} windows of {args.data} ({args.split}), keys every {drawn.interval} frames")
    rows.print()


if __name__ == "__main__":
    main()
