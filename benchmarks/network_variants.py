"""Ways to run the network's CPU path, against the network as MotionGenerator runs it ("plain": its
convolutions prepacked, keytween.prepack).

    .venv/bin/python benchmarks/network_variants.py [--runs 10] [--threads 1] [--rows 2 16]

For each row count (2 rows: one motion with both guidance branches), one 196-frame call of the default
model, alternating the variants so that they see the same load, median ms a call and the largest
difference from the plain module's output:

- frozen: `torch.jit.trace` of the denoiser, `torch.jit.freeze` and `torch.jit.optimize_for_inference`
  (oneDNN's prepacked weights); its tracing seconds are printed: a traced module holds for one shape
  (rows, frames, caption tokens) only.
- conv1d: the module with torch's own conv1d (the weights reordered at every call, the 1x1 convolutions
  through `_slow_conv2d`): what keytween.prepack saves.
- pointwise: the 1x1 skip convolutions (which run as `_slow_conv2d` in conv1d) as one matrix product each.
- rows: the plain module's ms per row, to see what sharing a call between requests can save.
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time
import warnings

import torch
from torch import nn

from keytween import MotionGenerator
from keytween.model import ConditionEncoding
from keytween.motion import Keyframes
from keytween.refinement import Constraints, Placement

LENGTH = 196


class Traceable(nn.Module):
    """denoise() with the encoding's tensors as arguments (what torch.jit.trace takes)."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, sample, timesteps, keyframe_embedding, tokens, padding, frame_mask):
        return self.model.denoise(sample, timesteps, ConditionEncoding(keyframe_embedding, tokens, padding, frame_mask))


class Pointwise(nn.Module):
    """A 1x1 Conv1d's weight and bias as one matrix product over (batch, channels, frames)."""

    def __init__(self, conv: nn.Conv1d) -> None:
        super().__init__()
        self.weight, self.bias = conv.weight, conv.bias

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        rows = x.transpose(1, 2).reshape(-1, x.shape[1])
        out = torch.addmm(self.bias, rows, self.weight[..., 0].t())
        return out.view(x.shape[0], x.shape[2], -1).transpose(1, 2)


def conv1d_copy(model: nn.Module) -> nn.Module:
    """The model with torch's own Conv1d forward (prepack_convolutions undone on a copy)."""
    model = copy.deepcopy(model)
    for module in model.modules():
        if isinstance(module, nn.Conv1d):
            module.__dict__.pop("forward", None)
    return model


def pointwise_copy(model: nn.Module) -> nn.Module:
    model = conv1d_copy(model)
    for module in model.modules():
        for name, child in list(module.named_children()):
            if isinstance(child, nn.Conv1d) and child.kernel_size == (1,):
                setattr(module, name, Pointwise(child))
    return model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--rows", type=int, nargs="+", default=[2, 16])
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    warnings.filterwarnings("ignore")  # the tracer's warnings about shapes
    generator = MotionGenerator()
    model = generator.model
    frames = generator.network_frames(LENGTH)
    constraints = Constraints(Keyframes.empty(), LENGTH, Placement(), "cpu")
    pointwise, conv1d = pointwise_copy(model), conv1d_copy(model)
    per_row: dict[int, float] = {}
    for rows in args.rows:
        run = generator._conditions(["a person walks forward"] * (rows // 2), constraints, frames, LENGTH)
        encoding = generator._encode(run, generator.normalizer.denormalize(torch.zeros(rows // 2, frames, 263)))
        sample, timesteps = torch.randn(rows, frames, 263), torch.full((rows,), 500)
        inputs = (
            sample,
            timesteps,
            encoding.keyframe_embedding,
            encoding.tokens,
            encoding.padding,
            encoding.frame_mask,
        )
        started = time.perf_counter()
        with torch.no_grad():
            frozen = torch.jit.optimize_for_inference(
                torch.jit.freeze(torch.jit.trace(Traceable(conv1d).eval(), inputs, check_trace=False))
            )
        tracing = time.perf_counter() - started
        variants = {  # each called with this row count's inputs
            "plain": lambda a: model.denoise(a[0], a[1], ConditionEncoding(*a[2:])),
            "conv1d": lambda a: conv1d.denoise(a[0], a[1], ConditionEncoding(*a[2:])),
            "frozen": lambda a, frozen=frozen: frozen(*a),
            "pointwise": lambda a: pointwise.denoise(a[0], a[1], ConditionEncoding(*a[2:])),
        }
        with torch.inference_mode():
            reference = variants["plain"](inputs)
            times: dict[str, list[float]] = {name: [] for name in variants}
            differences = {}
            for name, call in variants.items():
                for _ in range(3):
                    output = call(inputs)
                differences[name] = float((output - reference).abs().max())
            for _ in range(args.runs):
                for name, call in variants.items():
                    begun = time.perf_counter()
                    call(inputs)
                    times[name].append(time.perf_counter() - begun)
        medians = {name: 1000 * statistics.median(values) for name, values in times.items()}
        per_row[rows] = medians["plain"] / rows
        print(f"{rows} rows ({args.threads} thread(s)): tracing and freezing took {tracing:.2f} s")
        for name, ms in medians.items():
            print(
                f"  {name}: {ms:.1f} ms a call ({ms / medians['plain']:.2f}x plain), "
                f"largest difference from plain {differences[name]:.2g}"
            )
    smallest = min(per_row)
    for rows, ms in per_row.items():
        print(
            f"plain at {rows} rows: {ms:.1f} ms a row ({ms / per_row[smallest]:.2f}x the row cost at {smallest} rows)"
        )


if __name__ == "__main__":
    main()
