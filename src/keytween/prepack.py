"""The network's convolutions on the CPU with their weights reordered for oneDNN once, not at every call.

torch's `conv1d` on the CPU reorders each weight into oneDNN's blocked layout on every call, and runs its
1x1 convolutions through a slow generic kernel. `prepack_convolutions` gives each Conv1d of a model a
forward that runs, in inference (no gradient, float32, no autocast), oneDNN's convolution as a 2-D one of
height 1 with the weight reordered once (kept outside the module, so its state_dict, copies and
checkpoints are as before). Anything else (training, bfloat16 autocast, another device) takes the
module's own forward; a weight changed in place (an optimizer step, load_state_dict) is reordered again
at its next call. The outputs are conv1d's within float rounding (tests/test_model.py).
"""

from __future__ import annotations

import logging
import types
import weakref

import torch
from torch import nn

logger = logging.getLogger(__name__)
# Each prepared convolution's reordered weights, by input shape (oneDNN picks the layout for a shape: one
# reordered for another runs several times slower), with the weight's version they were made from.
_REORDERED: weakref.WeakKeyDictionary[nn.Conv1d, dict[tuple[int, ...], tuple[int, torch.Tensor]]] = (
    weakref.WeakKeyDictionary()
)
SHAPES_KEPT = 4  # reordered weights kept a convolution (the least recently used go first): 4 x 12.6 MB here


def _geometry(conv: nn.Conv1d) -> tuple[list[int], list[int], list[int]]:
    return [0, conv.padding[0]], [1, conv.stride[0]], [1, conv.dilation[0]]  # type: ignore[index]


def _version(weight: torch.Tensor) -> int:
    """The weight's in-place change counter (a weight made in inference mode has none: taken as unchanging)."""
    return -1 if weight.is_inference() else weight._version


def _reordered(conv: nn.Conv1d, shape: torch.Size) -> torch.Tensor:
    kept = _REORDERED.setdefault(conv, {})
    key = tuple(shape)
    entry = kept.pop(key, None)
    if entry is None or entry[0] != _version(conv.weight):
        padding, stride, dilation = _geometry(conv)
        weight = conv.weight.detach()[:, :, None, :].contiguous()
        size = [shape[0], shape[1], 1, shape[2]]
        entry = (_version(conv.weight), torch.ops.mkldnn._reorder_convolution_weight(
            weight, padding, stride, dilation, conv.groups, size))  # fmt: skip
    kept[key] = entry  # last: the most recently used
    while len(kept) > SHAPES_KEPT:
        del kept[next(iter(kept))]
    return entry[1]


def _run_reordered(conv: nn.Conv1d, x: torch.Tensor) -> torch.Tensor:
    """conv(x) for x (batch, channels, frames) through oneDNN with the reordered weight."""
    padding, stride, dilation = _geometry(conv)
    bias = None if conv.bias is None else conv.bias.detach()
    out = torch.ops.mkldnn._convolution_pointwise(
        x.unsqueeze(2), _reordered(conv, x.shape), bias, padding, stride, dilation, conv.groups, "none", [], ""
    )
    return out.squeeze(2)


def _forward(conv: nn.Conv1d, x: torch.Tensor) -> torch.Tensor:
    if (
        torch.is_grad_enabled()
        or x.dim() != 3
        or x.device.type != "cpu"
        or x.dtype != torch.float32
        or conv.weight.dtype != torch.float32
        or torch.is_autocast_enabled("cpu")
    ):
        return nn.Conv1d.forward(conv, x)
    return _run_reordered(conv, x.contiguous())


def prepack_convolutions(model: nn.Module) -> int:
    """Give model's Conv1d layers the reordered-weight forward (see the module); returns how many. None
    where this torch lacks oneDNN's convolution or its numbers differ from conv1d's: they stay as they are."""
    convs = [
        m
        for m in model.modules()
        if type(m) is nn.Conv1d and m.padding_mode == "zeros" and isinstance(m.padding, tuple) and m.weight.is_cpu
    ]
    if not convs or not torch.backends.mkldnn.is_available():
        return 0
    probe = convs[0]
    try:
        with torch.inference_mode():
            x = torch.randn(2, probe.in_channels, 24, generator=torch.Generator().manual_seed(0))
            same = torch.allclose(_run_reordered(probe, x), nn.Conv1d.forward(probe, x), rtol=1e-4, atol=1e-5)
    except (RuntimeError, AttributeError) as error:  # an op this build of torch does not have
        logger.debug("convolutions not prepacked: %s", error)
        return 0
    finally:
        _REORDERED.pop(probe, None)
    if not same:
        logger.debug("convolutions not prepacked: oneDNN's outputs differ from conv1d's")
        return 0
    for conv in convs:
        conv.forward = types.MethodType(_forward, conv)  # type: ignore[method-assign]
    return len(convs)
