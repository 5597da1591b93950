"""Text adherence without keyframes: the learned evaluator's R-precision of generated motions.

python tools/text_check.py MODEL [--clips 64] [--length 120] [--guidance 2.5] [--steps 25] [--spacing trailing] \
    [--ranks OUT.npy] [--paired-with OTHER.npy ...]

Generates one motion per built-in test clip for its first caption (no keyframes, generate's sampling), embeds
motions and captions with the shipped evaluator and prints R-precision top-1/2/3 in batches of 32,
for the own captions and for the captions shuffled among the clips. --ranks saves each clip's rank
(metrics_embedding.retrieval_ranks); --paired-with compares them with another model's saved ranks on the
same clips, clip by clip: the difference of top-1/2/3 hit rates (this model's minus the other's) with
its 95 % interval, narrower than the two models' own intervals combined as far as the clips' difficulty
is shared (800 captions, `mix4` against the procedural model: +-0.028 against +-0.033).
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
    parser.add_argument("--ranks", help="save each clip's rank among its batch (.npy)")
    parser.add_argument("--paired-with", nargs="*", default=[], help="other models' saved ranks to compare with")
    args = parser.parse_args()

    from keytween.data.corpus import load_builtin
    from keytween.evaluator import Evaluator
    from keytween.metrics_embedding import hit_rates, r_precision, retrieval_ranks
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
    ranks = retrieval_ranks(text_embeddings, motion_embeddings)
    own, other = hit_rates(ranks), r_precision(shuffled, motion_embeddings)
    guidance = "default" if args.guidance is None else args.guidance
    # Each clip's top-3 hit is a coin flip of probability R@3: its 95 % interval over this many clips.
    spread = 1.96 * np.sqrt(own[2] * (1 - own[2]) / len(texts))
    print(
        f"{args.model}: R-precision top-1/2/3 own captions {'/'.join(f'{v:.3f}' for v in own)} "
        f"(top-3 +-{spread:.3f}), shuffled {'/'.join(f'{v:.3f}' for v in other)} ({len(texts)} clips, "
        f"{args.length} frames, guidance {guidance}, {sampling.steps} steps, {sampling.timestep_spacing})"
    )
    if args.ranks:
        np.save(args.ranks, ranks)
    for path in args.paired_with:
        print(f"  paired with {path}: {paired_difference(ranks, np.load(path))}")


def paired_difference(ranks: np.ndarray, other: np.ndarray) -> str:
    """Top-1/2/3 hit rates of ranks minus other's (two models' retrieval_ranks on the same clips), each with
    the 95 % interval of a mean over clips of per-clip differences (normal approximation)."""
    if ranks.shape != other.shape:
        raise SystemExit(f"the ranks cover {len(ranks)} and {len(other)} clips: run both on the same --clips")
    kept = (ranks >= 0) & (other >= 0)
    parts = []
    for k in (1, 2, 3):
        difference = (ranks[kept] < k).astype(float) - (other[kept] < k)
        spread = 1.96 * difference.std(ddof=1) / np.sqrt(len(difference))
        parts.append(f"R@{k} {difference.mean():+.3f} +-{spread:.3f}")
    return ", ".join(parts) + f" ({int(kept.sum())} clips)"


if __name__ == "__main__":
    main()
