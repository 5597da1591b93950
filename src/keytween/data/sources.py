"""Choose data sources by name: 'builtin', 'humanml3d:PATH' or 'bvh:PATH', each with an optional weight.

A training run may mix sources ("builtin@1", "bvh:/data/bandai@2"): a batch draws each clip from
source s with probability weight_s / sum(weights) (default weight 1: an equal share per source,
whatever its size), then uniformly among that source's clips.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from keytween.data import SPLITS, MotionItem
from keytween.errors import InputError
from keytween.limits import MAX_DATA_WEIGHT

SOURCE_HELP = "builtin | humanml3d:PATH | bvh:PATH, optionally followed by @WEIGHT"
KINDS = ("builtin", "humanml3d", "bvh")
SIDECARS = ("captions.json", "captions.csv")
ALL_SPLITS = "all"  # load_source's name for every split of a source together


@dataclass(frozen=True)
class Source:
    """One data source of a run: its kind, its folder (none for builtin) and its sampling weight."""

    kind: str
    path: str = ""
    weight: float = 1.0

    @property
    def name(self) -> str:
        """The source as written, without its weight."""
        return self.kind if not self.path else f"{self.kind}:{self.path}"


def parse_source(spec: str) -> Source:
    """A Source from 'KIND[:PATH][@WEIGHT]'."""
    text = spec.strip()
    weight = 1.0
    head, at, tail = text.rpartition("@")
    if at:
        try:
            weight = float(tail)
        except ValueError:
            head = text  # an '@' that is part of a path
        else:
            text = head
            if not (math.isfinite(weight) and 0 < weight <= MAX_DATA_WEIGHT):
                raise InputError(
                    f"data source '{spec}': the weight must be a positive number up to {MAX_DATA_WEIGHT:g}, got {tail}"
                )
    kind, _, path = text.partition(":")
    if kind not in KINDS or (kind == "builtin") != (not path):
        raise InputError(f"unknown data source '{spec}'; use {SOURCE_HELP}")
    return Source(kind, path, weight)


def _sidecar(folder: Path) -> Path:
    for name in SIDECARS:
        if (folder / name).is_file():
            return folder / name
    raise InputError(
        f"{folder}: no captions sidecar ({' or '.join(SIDECARS)}); write one, e.g. with "
        "`keytween corpus captions` for a labelled dataset (docs/data.md)"
    )


def load_source(
    spec: str | Source, split: str, bvh: object | None = None, progress: bool = False, whole_clips: bool = False
) -> list[MotionItem]:
    """The items of one split of a data source, or of every split (split "all", in the source's order).

    bvh: keytween.bvh.BvhOptions for BVH folders. whole_clips: HumanML3D clips as long as they are (no crop
    at 196 rows, none left out for its length; BVH clips are always whole), for an evaluation that cuts
    its own windows."""
    if split not in (*SPLITS, ALL_SPLITS):
        raise InputError(f"unknown split '{split}'; choose one of {', '.join((*SPLITS, ALL_SPLITS))}")
    source = parse_source(spec) if isinstance(spec, str) else spec
    if source.kind == "builtin":
        from keytween.data.corpus import load_builtin

        if split == ALL_SPLITS:
            return [item for part in SPLITS for item in load_builtin(split=part)]
        return load_builtin(split=split)
    folder = Path(source.path).expanduser()
    if not folder.is_dir():
        raise InputError(f"{folder}: no such folder (data source '{source.name}')")
    if source.kind == "humanml3d":
        from keytween.data.humanml3d import available_splits, load_humanml3d

        lengths = {"min_frames": 2, "max_frames": None, "drop_from": None} if whole_clips else {}
        parts = available_splits(folder) if split == ALL_SPLITS else (split,)
        return [item for part in parts for item in load_humanml3d(folder, split=part, **lengths)]
    from keytween.data.bvh_folder import load_bvh_folder

    items = load_bvh_folder(folder, _sidecar(folder).resolve(), options=bvh, progress=progress)  # type: ignore[arg-type]
    return [item for item in items if split in (ALL_SPLITS, item.split)]


def load_sources(
    specs: list[str] | tuple[str, ...], split: str, bvh: object | None = None, progress: bool = False
) -> tuple[list[MotionItem], np.ndarray | None, dict[str, list[MotionItem]]]:
    """The items of one split of several sources, each item's sampling probability (None for a single
    source: uniform) and the items by source name."""
    sources = [parse_source(spec) for spec in specs]
    if not sources:
        raise InputError("no data source given")
    names = [source.name for source in sources]
    if len(set(names)) != len(names):
        raise InputError(f"a data source is given twice: {', '.join(names)}")
    by_source = {source.name: load_source(source, split, bvh, progress) for source in sources}
    items = [item for source in sources for item in by_source[source.name]]
    if len(sources) == 1:
        return items, None, by_source
    filled = [source for source in sources if by_source[source.name]]
    total = sum(source.weight for source in filled)
    probabilities = (
        np.concatenate([np.full(len(by_source[s.name]), s.weight / total / len(by_source[s.name])) for s in filled])
        if filled
        else np.zeros(0)
    )
    return items, probabilities, by_source


def summary(items: list[MotionItem]) -> dict:
    """Clips, hours and captions of some items."""
    seconds = sum(item.num_frames / item.fps for item in items)
    return {"clips": len(items), "hours": seconds / 3600.0, "captions": sum(len(item.captions) for item in items)}
