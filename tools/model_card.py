"""Figures for docs/model-card.md from a training run: steps, wall time, sizes, and the loss curve.

python tools/model_card.py runs/shipped --plot docs/assets/loss_curve.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--plot", type=Path, required=True)
    args = parser.parse_args()

    from keytween.checkpoint import load_model

    records = []
    for line in (args.run / "metrics.jsonl").read_text().splitlines():
        try:
            records.append(json.loads(line))
        except ValueError:
            continue
    train = [r for r in records if "loss" in r]
    val = [r for r in records if "val_loss" in r]
    steps = np.array([r["step"] for r in train])
    losses = np.array([r["loss"] for r in train])
    # Wall time: the sum of each uninterrupted stretch's last 'seconds' (a resume restarts the clock).
    seconds = [r["seconds"] for r in train]
    wall = sum(a for a, b in zip(seconds, seconds[1:] + [0.0], strict=True) if b < a)
    loaded = load_model(args.run)
    parameters = sum(p.numel() for p in loaded.model.parameters())
    weights = loaded.path / "model.safetensors"

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    window = 50
    smooth = np.convolve(losses, np.ones(window) / window, mode="valid")
    figure, axes = plt.subplots(figsize=(7, 4), dpi=120)
    axes.plot(steps, losses, color="#c8d3e0", linewidth=0.6, label="training loss (per step)")
    axes.plot(steps[window - 1 :], smooth, color="#1f4e79", linewidth=1.5, label=f"training loss ({window}-step mean)")
    if val:
        axes.plot(
            [r["step"] for r in val],
            [r["val_loss"] for r in val],
            "o-",
            color="#d1495b",
            markersize=3,
            label="validation loss (EMA weights)",
        )
    axes.set_yscale("log")
    axes.set_xlabel("optimizer step")
    axes.set_ylabel("training loss (TrainConfig: weighted x0 MSE + velocity term)")
    axes.set_title("keytween default model: training on the built-in corpus")
    axes.grid(alpha=0.3)
    axes.legend()
    figure.tight_layout()
    args.plot.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(args.plot)

    summary = {
        "checkpoint": str(loaded.path),
        "steps": int(steps.max()) + 1,
        "wall_time_minutes": round(wall / 60, 1),
        "parameters": parameters,
        "weights_mib": round(weights.stat().st_size / 2**20, 2),
        "first_loss_mean_50": float(losses[:window].mean()),
        "last_loss_mean_50": float(losses[-window:].mean()),
        "last_val_loss": val[-1]["val_loss"] if val else None,
    }
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
