"""Text adherence without keyframes: the learned evaluator's R-precision of generated motions.

python tools/text_check.py MODEL [--clips 64] [--length 120] [--guidance 2.5] [--steps 25] [--spacing trailing]

Generates one motion per built-in test clip for its first caption (no keyframes, generate's sampling), embeds
motions and captions with the shipped evaluator and prints R-precision top-1/2/3 in batches of 32,
for the own captions and for the captions shuffled among the clips.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", help="model folder, checkpoint or run")
    parser.add_argument("--clips", type=int, default=64, help="test clips, a multiple of 32 (default 64)")
    parser.add_argument("--length", type=int, default=120, help="frames per motion (default 120)")
    parser.add_argument("--guidance", type=float, help="classifier-free guidance scale (default: generate's)")
    parser.add_argument("--steps", type=int, help="DDIM steps (default: generate's)")
    parser.add_argument("--spacing", choices=("leading", "trailing"), help="timestep spacing (default: generate's)")
    parser.add_argument("--evaluator", help="evaluator folder or shipped name: default, procedural (default: default)")
    args = parser.parse_args()

    from keytween.data.corpus import load_builtin
    from keytween.evaluator import Evaluator
    from keytween.metrics_embedding import r_precision
    from keytween.pipeline import MotionGenerator
    from keytween.sampling import SamplingConfig

    generator, evaluator = MotionGenerator(args.model), Evaluator.load(args.evaluator)
    texts = [item.captions[0].text for item in load_builtin("test")[: args.clips]]
    motions = []
    for start in range(0, len(texts), 16):
        sampling = SamplingConfig(guidance_scale=args.guidance)
        if args.steps is not None:
            sampling = replace(sampling, steps=args.steps)
        if args.spacing is not None:
            sampling = replace(sampling, timestep_spacing=args.spacing)
        motions += generator.generate(
            texts[start : start + 16], length=args.length, seed=start, sampling=sampling
        ).motions
    motion_embeddings = evaluator.encode_motions([m.joints for m in motions], generator.fps)
    text_embeddings = evaluator.encode_texts(texts)
    shuffled = text_embeddings[np.random.default_rng(0).permutation(len(texts))]
    own, other = r_precision(text_embeddings, motion_embeddings), r_precision(shuffled, motion_embeddings)
    guidance = "default" if args.guidance is None else args.guidance
    # Each clip's top-3 hit is a coin flip of probability R@3: its 95 % interval over this many clips.
    spread = 1.96 * np.sqrt(own[2] * (1 - own[2]) / len(texts))
    print(
        f"{args.model}: R-precision top-1/2/3 own captions {'/'.join(f'{v:.3f}' for v in own)} "
        f"(top-3 +-{spread:.3f}), shuffled {'/'.join(f'{v:.3f}' for v in other)} ({len(texts)} clips, "
        f"{args.length} frames, guidance {guidance}, {sampling.steps} steps, {sampling.timestep_spacing})"
    )


if __name__ == "__main__":
    main()
