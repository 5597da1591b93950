"""The real-capture windows that the floor benchmarks score (real_floor, interpolation_floor,
real_raw_vs_solved): their shared command-line options and the windows drawn from a data source, as
`keytween eval --protocol real` draws them (keytween.evaluation.real)."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from typing import Any


def add_window_arguments(parser: argparse.ArgumentParser) -> None:
    """The data source, its split, the windows scored and the torch threads."""
    parser.add_argument("data", help="a data source, e.g. bvh:FOLDER")
    parser.add_argument("--split", default="test", help="test or all (default test)")
    parser.add_argument("--samples", type=int, default=16, help="windows scored (default 16)")
    parser.add_argument("--threads", type=int, default=1)


@dataclass(frozen=True)
class Windows:
    """A source's whole clips, the protocol's config, the windows it draws, their frame rate and the key
    interval in frames."""

    items: list[Any]
    config: Any  # keytween.evaluation.real.RealConfig
    clips: list[Any]
    fps: float
    interval: int


def load_windows(args: argparse.Namespace) -> Windows:
    """Set torch's threads (before anything else runs) and draw the windows add_window_arguments named."""
    import torch

    torch.set_num_threads(args.threads)
    from keytween.bvh import BvhOptions
    from keytween.data.sources import load_source
    from keytween.evaluation.real import RealConfig, real_clips

    items = load_source(args.data, args.split, BvhOptions(), whole_clips=True)
    config = RealConfig(samples=args.samples)
    fps = float(items[0].fps)
    return Windows(items, config, real_clips(items, config), fps, config.key_interval(fps))
