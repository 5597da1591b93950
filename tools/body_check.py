"""Do generated motions do what the whole-body, leg and locomotion captions say? The physical checks of
keytween.data.procedural.checks, applied to a model's motions (no keyframes) for captions of corpus
clips of those families:

    python tools/body_check.py [--model src/keytween/assets/model] [--per-family 3] [--steps 25]

Per family it prints how many motions pass, and how many pass only when mirrored (a left/right swap);
the corpus clips the captions come from are checked too (they all pass by construction).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=None, help="model folder (default: the shipped model)")
    parser.add_argument("--per-family", type=int, default=3, help="captions per family")
    parser.add_argument("--steps", type=int, default=25, help="DDIM steps")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--families", nargs="*", help="families to check (default: every one with a check)")
    args = parser.parse_args()

    from keytween.data.corpus import generate_clip
    from keytween.data.procedural.checks import CHECKS, mirrored
    from keytween.pipeline import MotionGenerator
    from keytween.sampling import SamplingConfig

    families = args.families or sorted(CHECKS)
    unknown = [f for f in families if f not in CHECKS]
    if unknown:
        parser.error(f"no check for {', '.join(unknown)}; known: {', '.join(sorted(CHECKS))}")
    generator = MotionGenerator(args.model)
    sampling = replace(SamplingConfig(), steps=args.steps)
    started, rows, corpus_fails = time.perf_counter(), {}, 0
    for k, family in enumerate(families):
        passed = swapped = 0
        for n in range(args.per_family):
            clip = generate_clip(np.random.default_rng(args.seed + 1000 * k + n), [family])
            params, caption = clip.params[0], clip.captions[0]
            corpus_fails += CHECKS[family](clip.joints, params, clip.fps) is not None
            motion = generator.generate(
                caption, length=min(len(clip.joints), 196), seed=args.seed + n, sampling=sampling
            ).motions[0]
            own = CHECKS[family](motion.joints, params, motion.fps) is None
            passed += own
            swapped += not own and CHECKS[family](mirrored(motion.joints), params, motion.fps) is None
        rows[family] = {"passed": passed, "swapped": swapped, "of": args.per_family}
    total = sum(r["of"] for r in rows.values())
    result = {
        "families": rows,
        "pass_rate": sum(r["passed"] for r in rows.values()) / total,
        "swap_rate": sum(r["swapped"] for r in rows.values()) / total,
        "corpus_clips_failing": corpus_fails,
        "steps": args.steps,
        "seconds": round(time.perf_counter() - started, 1),
    }
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
