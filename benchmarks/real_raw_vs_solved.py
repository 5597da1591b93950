"""The real-data protocol with the network's raw joints beside the skeleton solve's: how much of a model's
gap error is the network's and how much the solve takes away.

    .venv/bin/python benchmarks/real_raw_vs_solved.py bvh:DATASET1/data --split all --samples 16 \\
        --model default --model runs/mine/ckpt-0002000
"""

from __future__ import annotations

import argparse

from real_windows import add_window_arguments, load_windows


class _Raw:
    """A generator whose motions are the network's decoded joints (no skeleton solve)."""

    def __init__(self, generator):
        self.generator = generator

    def generate(self, *args, **kwargs):
        return self.generator.generate(*args, skeleton_solve=None, **kwargs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_window_arguments(parser)
    parser.add_argument("--model", action="append", help="a model (repeat it; default: the shipped one)")
    args = parser.parse_args()

    drawn = load_windows(args)
    from keytween.evaluation.real import evaluate_real
    from keytween.pipeline import MotionGenerator

    generators = {}
    for name in args.model or ["default"]:
        generator = MotionGenerator(None if name == "default" else name)
        generators[f"{name} solved"] = generator
        generators[f"{name} raw"] = _Raw(generator)
    results = evaluate_real(drawn.items, generators, drawn.config)
    print(f"{len(results['clips'])} windows; gap error (cm), mean over windows")
    for setting, table in results["tables"].items():
        for row, measures in table.items():
            if row == "real" or not measures["gap_error_cm"]["n"]:
                continue
            pinned = measures["pinned_gap_error_cm"]["mean"]
            extra = f", pinned joints {pinned:.2f}" if setting == "partial" else ""
            print(f"  {setting:8s} {row:40s} {measures['gap_error_cm']['mean']:6.2f}{extra}")


if __name__ == "__main__":
    main()
