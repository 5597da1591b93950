"""Are generated motions told apart by action? A stand-in for the learned evaluator's R-precision.

A nearest-centroid action classifier is fit on single-action clips of the built-in corpus's train
split. Motions are then generated (no keyframes) for the captions of single-action test clips, once
with their own captions and once with the captions shuffled among them, and classified:

    python tools/action_check.py --model src/keytween/assets/model --per-family 4

With --physical, each family that has a physical check (keytween.data.procedural.checks_arms: a punch
reaches out fast with the named hand, a kick lifts that ankle...) is checked instead: fresh single-action
clips are generated, and the check is run on each clip itself (the calibration: it should pass) and on
a motion generated for one of its captions (its length, no keyframes):

    python tools/action_check.py --physical --per-family 3 [--families punch,kick,clap]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=None, help="model folder (default: the shipped model)")
    parser.add_argument("--per-family", type=int, default=4, help="test clips per action family")
    parser.add_argument("--length", type=int, default=120, help="frames per generated motion")
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--physical", action="store_true", help="physical checks of generated motions instead")
    parser.add_argument("--families", default=None, help="with --physical: comma-separated families (default all)")
    args = parser.parse_args()
    if args.physical:
        physical(args)
        return

    from keytween.data.corpus import NearestCentroid, clip_statistics, load_builtin
    from keytween.features import joints_to_features
    from keytween.pipeline import MotionGenerator
    from keytween.sampling import SamplingConfig

    def single(items):
        return [item for item in items if len(item.actions) == 1]

    train = single(load_builtin("train"))
    classifier = NearestCentroid().fit(
        [clip_statistics(i.features, i.fps) for i in train], [i.actions[0].label for i in train]
    )
    rng = np.random.default_rng(args.seed)
    test = single(load_builtin("test"))
    chosen = []
    for family in classifier.labels:
        members = [item for item in test if item.actions[0].label == family]
        chosen += [members[i] for i in rng.permutation(len(members))[: args.per_family]]
    labels = [item.actions[0].label for item in chosen]
    captions = [item.captions[int(rng.integers(len(item.captions)))].text for item in chosen]
    real_accuracy = np.mean(
        np.array(classifier.predict([clip_statistics(i.features, i.fps) for i in chosen])) == np.array(labels)
    )
    # Shuffle the captions among the chosen clips so that none keeps a caption of its own family.
    order = rng.permutation(len(chosen))
    while any(labels[i] == labels[j] for i, j in enumerate(order)):
        order = rng.permutation(len(chosen))
    shuffled = [captions[j] for j in order]

    generator = MotionGenerator(args.model)
    started = time.perf_counter()

    def classify(texts):
        predicted = []
        for start in range(0, len(texts), 20):
            motions = generator.generate(
                texts[start : start + 20],
                length=args.length,
                seed=args.seed + start,
                sampling=SamplingConfig(steps=args.steps),
            ).motions
            features = [joints_to_features(m.joints, "absolute") for m in motions]
            predicted += classifier.predict([clip_statistics(f, m.fps) for f, m in zip(features, motions, strict=True)])
        return np.array(predicted)

    own = classify(captions)
    swapped = classify(shuffled)
    result = {
        "families": len(classifier.labels),
        "clips": len(chosen),
        "chance": 1.0 / len(classifier.labels),
        "classifier_accuracy_on_real_test_clips": float(real_accuracy),
        "generated_own_captions_accuracy": float(np.mean(own == np.array(labels))),
        "generated_shuffled_captions_accuracy_vs_clip_label": float(np.mean(swapped == np.array(labels))),
        "generated_shuffled_captions_accuracy_vs_caption_label": float(
            np.mean(swapped == np.array([labels[j] for j in order]))
        ),
        "seconds": round(time.perf_counter() - started, 1),
        "steps": args.steps,
        "length": args.length,
    }
    print(json.dumps(result, indent=2))


def physical(args: argparse.Namespace) -> None:
    """Pass rates of the physical checks by family: on fresh procedural clips and on generated motions."""
    from keytween.data.corpus import generate_clip
    from keytween.data.procedural.checks_arms import CHECKS, check
    from keytween.pipeline import MotionGenerator
    from keytween.sampling import SamplingConfig

    families = args.families.split(",") if args.families else list(CHECKS)
    unknown = sorted(set(families) - set(CHECKS))
    if unknown:
        raise SystemExit(f"no physical check for {', '.join(unknown)}; known: {', '.join(CHECKS)}")
    generator = MotionGenerator(args.model)
    started = time.perf_counter()
    rows = {}
    for index, family in enumerate(families):
        clip_passes, generated_passes = 0, 0
        for k in range(args.per_family):
            clip = generate_clip(np.random.default_rng([args.seed, index, k]), [family])
            clip_passes += check(family, clip.joints, clip.params[0], clip.fps)[0]
            sampling = SamplingConfig(steps=args.steps)
            texts, frames = [clip.captions[0]], len(clip.joints)
            motion = generator.generate(texts, length=frames, seed=args.seed + k, sampling=sampling).motions[0]
            generated_passes += check(family, motion.joints, clip.params[0], motion.fps)[0]
        rows[family] = {"clips": clip_passes / args.per_family, "generated": generated_passes / args.per_family}
    total = np.mean([row["generated"] for row in rows.values()])
    print(json.dumps({"per_family": args.per_family, "families": rows, "generated_mean": float(total),
                      "seconds": round(time.perf_counter() - started, 1), "steps": args.steps}, indent=2))  # fmt: skip


if __name__ == "__main__":
    main()
