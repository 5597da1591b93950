"""The model card's quality figures for a model folder, checkpoint or run.

python tools/model_check.py src/keytween/assets/model [--clips 8] [--seed 0]

1. Denoising: the x0 estimate for clean built-in test clips noised to t = 0, 100, 400 (no keyframes,
   own caption), as normalized MSE per feature group and as root x, z error in cm. A network that
   reads x_t gets better as t falls; one that ignores it scores the same at every t.
2. Generation: foot-skating ratio, jitter (m/s^3) and the largest bone-length error (cm) of motions
   generated for the example keyframe file and for two captions without keyframes, and the demo's
   maximum keyframe error.
3. Editing: `MotionGenerator.edit` with no new keyframes should give its source back; the mean joint change,
   with plain DDIM inversion (the model's own reconstruction) and with the default per-step correction.
"""

from __future__ import annotations

import argparse
from importlib import resources

import numpy as np
import torch

GROUPS = {"yaw": slice(0, 1), "root x,z": slice(1, 3), "root y": slice(3, 4), "ric": slice(4, 67),
          "rot": slice(67, 193), "vel": slice(193, 259), "contact": slice(259, 263)}  # fmt: skip
FRAMES = 96


def bone_error_cm(joints: np.ndarray) -> float:
    """Largest deviation (cm) of any bone's length from its median over the clip."""
    from keytween.skeleton import PARENTS

    children = [j for j in range(1, len(PARENTS))]
    lengths = np.stack([np.linalg.norm(joints[:, j] - joints[:, PARENTS[j]], axis=-1) for j in children], -1)
    return float(100 * np.abs(lengths - np.median(lengths, axis=0)).max())


def denoising(generator, clips: int, seed: int) -> None:
    from keytween.data.corpus import load_builtin
    from keytween.model import Conditions

    items = [i for i in load_builtin("test") if i.num_frames >= FRAMES][:clips]
    torch.manual_seed(seed)
    print(f"denoising, {len(items)} test clips x {FRAMES} frames, normalized MSE per feature group:")
    print(f"{'t':>4} " + " ".join(f"{name:>9}" for name in GROUPS) + "  root x,z cm")
    for t in (0, 100, 400):
        errors, root_cm = [], []
        for item in items:
            clean = torch.from_numpy(generator.normalizer.normalize(item.features[:FRAMES]))[None].float()
            text = generator.text.encode([item.captions[0].text])
            zeros = torch.zeros_like(clean)
            conditions = Conditions(
                zeros,
                zeros,
                text.tokens,
                text.token_mask,
                torch.ones(1, FRAMES, dtype=torch.bool),
                torch.tensor([False]),
            )
            alpha = generator.schedule.alphas_cumprod[t]
            noisy = alpha.sqrt() * clean + (1 - alpha).sqrt() * torch.randn_like(clean)
            timesteps = torch.tensor([t])
            with torch.inference_mode():
                estimate = generator.schedule.predict_clean(
                    generator.model(noisy, timesteps, conditions), noisy, timesteps
                )
            error = (estimate - clean)[0]
            errors.append((error**2).mean(0).numpy())
            world = generator.normalizer.denormalize(estimate)[0].numpy()[:, 1:3] - item.features[:FRAMES, 1:3]
            root_cm.append(100 * np.linalg.norm(world, axis=-1).mean())
        mean = np.mean(errors, axis=0)
        print(f"{t:>4} " + " ".join(f"{mean[s].mean():>9.4f}" for s in GROUPS.values()) + f"  {np.mean(root_cm):.1f}")


def generation(generator, seed: int) -> None:
    from keytween.keyframe_file import load_keyframes
    from keytween.metrics import jitter, max_keyframe_error, skating_ratio

    example = load_keyframes(resources.files("keytween").joinpath("examples/walk_pick_sit.json"))
    runs = [("example keyframes", example.text, example.keyframes, example.length)]
    runs += [(f"'{text}'", text, None, 100) for text in ("a person walks forward", "a person stands still")]
    print("generation, 3 samples each (skating ratio; jitter m/s^3; largest bone-length error cm):")
    for label, text, keyframes, length in runs:
        motions = generator.generate(text, keyframes, length=length, num_samples=3, seed=seed).motions
        skating = [f"{float(skating_ratio(m.joints, m.fps)):.3f}" for m in motions]
        jerk = [f"{float(jitter(m.joints, m.fps)):.0f}" for m in motions]
        bones = [f"{bone_error_cm(m.joints):.1f}" for m in motions]
        extra = ""
        if keyframes is not None:
            extra = f"; keyframe error max {100 * max(max_keyframe_error(m.joints, keyframes) for m in motions):.2e} cm"
        print(f"  {label}: skating {', '.join(skating)}; jitter {', '.join(jerk)}; bones {', '.join(bones)}{extra}")


def editing(generator, seed: int) -> None:
    source = generator.generate("a person walks forward and turns left", length=120, seed=3 + seed).motion
    for correction, label in ((False, "plain DDIM inversion"), (True, "with the per-step correction (default)")):
        edited = generator.edit(source, correction=correction).motion
        change = 100 * np.linalg.norm(edited.joints - source.joints, axis=-1).mean()
        print(f"editing with no new keyframes, {label}: mean joint change from the source {change:.4f} cm")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", help="model folder, checkpoint or run")
    parser.add_argument("--clips", type=int, default=8, help="test clips for the denoising check (default 8)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    from keytween.pipeline import MotionGenerator

    generator = MotionGenerator(args.model)
    denoising(generator, args.clips, args.seed)
    generation(generator, args.seed)
    editing(generator, args.seed)


if __name__ == "__main__":
    main()
