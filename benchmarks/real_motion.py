"""Real motion (issue #15): keys every 2 s from real clips of any file type, scored against the clip.

    .venv/bin/python benchmarks/real_motion.py FILE [FILE ...] [--model default] [--baseline-model procedural] \
        [--bvh-preset bandai] [--text "a person walks"] [--threads 2] [--out results.json]

The same protocol as `keytween eval --protocol real` (keytween.evaluation.real) on clips that are not
in a dataset folder: a HumanML3D joints .npy, a LaFAN1 or Bandai-Namco BVH, a keytween NPZ. Each file is
read at the model's frame rate (resampled by time), its floor set where its planted feet stand
(keytween.features.stance_floor), frame 0 at the origin facing +Z, and scored in the protocol's windows
(196 frames, one after another; every window of every file). The caption is --text (one for all files) or
the file's own text, else "a person walks".
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

from keytween.data import Caption, MotionItem
from keytween.evaluation.real import RealConfig, evaluate_real, markdown
from keytween.features import canonicalize, joints_to_features
from keytween.io import load_motion_at
from keytween.pipeline import MotionGenerator


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("files", nargs="+", help="real clips (.bvh, .npz, joints .npy)")
    parser.add_argument("--model", default="default", help="the model scored (default: the shipped default)")
    parser.add_argument("--baseline-model", help="a second model scored beside it (e.g. procedural)")
    parser.add_argument("--bvh-preset", help="joint preset of .bvh files (default: detected)")
    parser.add_argument("--text", help="caption for every file (default: the file's own, else 'a person walks')")
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", help="JSON file to write the results to")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    generators = {"main": MotionGenerator(args.model)}
    if args.baseline_model:
        generators["baseline"] = MotionGenerator(args.baseline_model)
    fps = generators["main"].fps
    items = []
    for file in args.files:
        preset = {"preset": args.bvh_preset} if file.lower().endswith(".bvh") else {}
        motion, native = load_motion_at(file, fps, **preset)
        placed = canonicalize(motion.joints, floor=True, fps=motion.fps)
        text = args.text or motion.text or "a person walks"
        items.append(MotionItem(Path(file).stem, joints_to_features(placed, "absolute"), (Caption(text),), fps, "test"))
        print(
            f"{file}: {motion.num_frames} frames at {fps:g} fps" + (f" (from {native:g})" if native else ""),
            file=sys.stderr,
        )
    results = evaluate_real(items, generators, RealConfig(samples=None, steps=args.steps, min_seconds=2.0))
    titles = {role: f"keytween ({generator.loaded.path.name})" for role, generator in generators.items()}
    print(markdown(results, titles))
    if args.out:
        results["models"] = {role: str(generator.loaded.path) for role, generator in generators.items()}
        Path(args.out).write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
