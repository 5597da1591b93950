"""keytween's built-in text-motion corpus: procedural clips with captions, made on the spot, no download.

A clip is one to three actions (see keytween.data.procedural) cross-faded over 0.3-0.5 s while both feet
stay planted, posed by keytween's own FK, 2-10 s at 20 fps, with at least three captions that name the
actions in order and the frame span of each action. Clips are deterministic in (seed, index), so any
number of worker processes gives the same corpus. The corpus is cached as one plain .npz (no pickle)
under the user's cache folder, keyed by CORPUS_VERSION, seed and size, and written atomically.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
import zipfile
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from keytween.data import SPLITS, ActionSpan, Caption, MotionItem
from keytween.data.captions import describe
from keytween.data.procedural import (
    ACTION_FAMILIES,
    ACTION_GENERATORS,
    FPS,
    ActionContext,
    Segment,
    crossfade,
    neutral_stance,
    sample_style,
    track_joints,
)
from keytween.errors import InputError
from keytween.features import RIC, ROOT_Y, VEL, canonicalize, features_to_joints, joints_to_features
from keytween.files import atomic_write, cache_dir, temp_files, temp_writer_pid, writer_running
from keytween.parallel import parallel_map

logger = logging.getLogger(__name__)

# Bump whenever generated clips change: caches of other versions are then rebuilt.
CORPUS_VERSION = "2"
DEFAULT_CLIPS = 8000
MIN_SECONDS, MAX_SECONDS = 2.0, 10.0
# Cross-fades stay within the actions' still-footed edges (actions.EDGE_SECONDS).
TRANSITION_SECONDS = (0.3, 0.5)
ACTION_COUNT_WEIGHTS = {1: 0.35, 2: 0.4, 3: 0.25}
SPLIT_FRACTIONS = {"train": 0.8, "val": 0.1, "test": 0.1}
MIN_CAPTIONS, MAX_CAPTIONS = 3, 5
# A temp file from a build whose process is gone, or older than this, is removed.
STALE_TEMP_SECONDS = 24 * 3600.0


@dataclass(frozen=True)
class GeneratedClip:
    """One generated clip before encoding: world joints and what happens in them."""

    joints: np.ndarray  # (frames, 22, 3) world positions in metres, as posed (not canonicalised)
    captions: tuple[str, ...]
    actions: tuple[ActionSpan, ...]  # frames [start, end) of each action in order, covering the clip
    params: tuple[dict, ...]  # each action's parameters, as its captions describe them
    fps: float = FPS


def _sample_families(rng: np.random.Generator) -> list[str]:
    counts = list(ACTION_COUNT_WEIGHTS)
    count = int(rng.choice(counts, p=list(ACTION_COUNT_WEIGHTS.values())))
    families: list[str] = []
    while len(families) < count:
        family = ACTION_FAMILIES[int(rng.integers(len(ACTION_FAMILIES)))]
        if not families or family != families[-1]:
            families.append(family)
    return families


def generate_clip(rng: np.random.Generator, families: Sequence[str] | None = None) -> GeneratedClip:
    """A random clip of 1-3 actions with captions and spans, 2-10 s long; or a clip of the given families
    in order (all of them are kept, so a long list may give a clip longer than 10 s)."""
    forced = families is not None
    families = list(families) if forced else _sample_families(rng)
    unknown = [f for f in families if f not in ACTION_GENERATORS]
    if unknown or not families:
        raise InputError(f"unknown action families {unknown}; known: {', '.join(ACTION_FAMILIES)}")
    fps = FPS
    max_frames, min_frames = int(round(MAX_SECONDS * fps)) + 1, int(round(MIN_SECONDS * fps)) + 1
    style = sample_style(rng)
    stance = neutral_stance(np.zeros(2), float(rng.uniform(-math.pi, math.pi)), style)
    segments: list[Segment] = []
    overlaps: list[int] = []
    total = 0
    for family in families:
        overlap = int(round(rng.uniform(*TRANSITION_SECONDS) * fps)) if segments else 0
        room = max_frames - total + overlap
        if segments and not forced and room < 2.5 * fps:
            break
        segment = None
        for _ in range(4):
            candidate = ACTION_GENERATORS[family](ActionContext(rng, style, stance, max_seconds=(room - 1) / fps))
            if segment is None or candidate.track.frames < segment.track.frames:
                segment = candidate
            if segment.track.frames <= room:
                break
        if segment.track.frames > room and segments and not forced:
            break  # this action does not fit the clip: end the clip before it
        segments.append(segment)
        overlaps.append(overlap)
        total += segment.track.frames - overlap
        stance = segment.track.end_stance()
    tracks = [s.track for s in segments]
    if total < min_frames:
        tracks[-1] = tracks[-1].extended(min_frames - total)
    track, starts = crossfade(tracks, overlaps[1:])
    joints = track_joints(track)
    ends = starts[1:] + [track.frames - 1]
    spans = tuple(ActionSpan(s.family, start, end) for s, start, end in zip(segments, starts, ends, strict=True))
    count = int(rng.integers(MIN_CAPTIONS, MAX_CAPTIONS + 1))
    captions = describe(rng, [(s.family, s.params) for s in segments], count)
    return GeneratedClip(joints, captions, spans, tuple(s.params for s in segments), fps)


def clip_item(clip: GeneratedClip, name: str, split: str = "train") -> MotionItem:
    """A MotionItem of a clip: canonicalised (HumanML3D's placement), absolute-layout features."""
    features = joints_to_features(canonicalize(clip.joints), layout="absolute")
    rows = len(features)
    spans = tuple(ActionSpan(a.label, min(a.start, rows), min(a.end, rows)) for a in clip.actions)
    return MotionItem(name, features, tuple(Caption(text) for text in clip.captions), clip.fps, split, spans)


def clip_rng(seed: int, index: int) -> np.random.Generator:
    """The random generator of clip `index` of the corpus with this seed (independent of the others)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index,)))


def split_names(num_clips: int, seed: int = 0) -> list[str]:
    """The split of each clip: a seeded shuffle cut 80 / 10 / 10 into train / val / test."""
    order = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2**31,))).permutation(num_clips)
    names = np.empty(num_clips, dtype=object)
    start = 0
    for k, (split, fraction) in enumerate(SPLIT_FRACTIONS.items()):
        stop = num_clips if k == len(SPLIT_FRACTIONS) - 1 else start + int(round(fraction * num_clips))
        names[order[start:stop]] = split
        start = stop
    return [str(n) for n in names]


def clip_name(seed: int, index: int) -> str:
    """Name of a clip of the built-in corpus."""
    return f"builtin-{seed}-{index:05d}"


def _build_range(seed: int, start: int, splits: list[str]) -> list[MotionItem]:
    items = []
    for offset, split in enumerate(splits):
        index = start + offset
        items.append(clip_item(generate_clip(clip_rng(seed, index)), clip_name(seed, index), split))
    return items


def default_workers() -> int:
    """Worker processes used by default: the machine's cores, at most 8."""
    return max(1, min(os.cpu_count() or 1, 8))


def build_corpus(
    num_clips: int = DEFAULT_CLIPS, seed: int = 0, workers: int | None = None, progress: bool = False
) -> list[MotionItem]:
    """Generate the corpus: num_clips MotionItems (absolute-layout features at 20 fps, captions, action
    spans, split). The result depends only on (num_clips, seed), not on the number of workers."""
    if num_clips < 1:
        raise InputError(f"the corpus needs at least one clip, got {num_clips}")
    splits = split_names(num_clips, seed)
    if workers is None:
        # Starting workers costs about as much as a hundred clips: small corpora build in-process.
        workers = min(default_workers(), max(1, num_clips // 200))
    workers = max(1, min(int(workers), num_clips))
    started = time.perf_counter()
    chunk = int(np.clip(math.ceil(num_clips / (workers * 8)), 1, 250))
    ranges = [(start, splits[start : start + chunk]) for start in range(0, num_clips, chunk)]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=num_clips, unit="clip", desc="building corpus")
    items: list[MotionItem] = []
    tasks = [(seed, start, part) for start, part in ranges]
    for (_, part), built in zip(ranges, parallel_map(_build_range, tasks, workers), strict=True):
        items += built
        if bar is not None:
            bar.update(len(part))
    if bar is not None:
        bar.close()
    logger.info("built %d clips in %.1f s with %d worker(s)", num_clips, time.perf_counter() - started, workers)
    return items


# ------------------------------------------------------------------------------------- cache
def cache_path(num_clips: int = DEFAULT_CLIPS, seed: int = 0) -> Path:
    """The cache file of the built-in corpus of this size and seed, for the current CORPUS_VERSION."""
    return cache_dir() / f"corpus-v{CORPUS_VERSION}-seed{seed}-n{num_clips}.npz"


def clean_stale_temps(path: Path) -> list[Path]:
    """Remove temp files left next to a cache file by interrupted builds; returns the removed paths."""
    removed = []
    for temp in temp_files(path):
        pid = temp_writer_pid(temp)
        try:
            stale = pid <= 0 or not writer_running(pid) or time.time() - temp.stat().st_mtime > STALE_TEMP_SECONDS
            if stale:
                temp.unlink()
                removed.append(temp)
        except FileNotFoundError:
            continue
    return removed


def save_corpus(items: Sequence[MotionItem], path: str | Path, seed: int, extra: dict | None = None) -> Path:
    """Write items to a plain .npz (features, offsets, splits, captions and spans as JSON bytes),
    through a temp file renamed into place, so a reader never sees a half-written file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    offsets = np.zeros(len(items) + 1, dtype=np.int64)
    offsets[1:] = np.cumsum([item.num_frames for item in items])
    # A caption is its text, or [text, start, end] when it spans part of the clip.
    clips = [
        {
            "name": item.name,
            "captions": [c.text if c.whole_clip else [c.text, c.start, c.end] for c in item.captions],
            "actions": [[a.label, a.start, a.end] for a in item.actions],
        }
        for item in items
    ]
    meta = {
        "version": CORPUS_VERSION,
        "seed": seed,
        "num_clips": len(items),
        "fps": float(items[0].fps),
        "families": list(ACTION_FAMILIES),
        "clips": clips,
        **(extra or {}),
    }
    if any(item.fps != items[0].fps for item in items):
        raise InputError("a corpus file holds clips of one frame rate")
    arrays = {
        "features": np.concatenate([item.features for item in items]).astype(np.float32, copy=False),
        "offsets": offsets,
        "split": np.array([SPLITS.index(item.split) for item in items], dtype=np.uint8),
        "meta": np.frombuffer(json.dumps(meta).encode("utf-8"), dtype=np.uint8),
    }

    def write(temp: Path) -> None:
        with open(temp, "wb") as handle:
            np.savez(handle, **arrays)

    return atomic_write(path, write, fsync=True)


def _read_member(path: Path, archive: zipfile.ZipFile, name: str) -> np.ndarray:
    """An array stored uncompressed in an .npz, mapped straight from the file (copy-on-write, so it is
    writable and the file never changes): numpy's zip reader checks a CRC and copies in chunks, several
    times slower for a gigabyte of features."""
    info = archive.getinfo(name)
    if info.compress_type != zipfile.ZIP_STORED:
        with archive.open(info) as member:
            return np.lib.format.read_array(member, allow_pickle=False)
    with open(path, "rb") as handle:
        handle.seek(info.header_offset)
        local = handle.read(30)
        if local[:4] != b"PK\x03\x04":
            raise ValueError(f"bad zip entry for {name}")
        name_length, extra_length = int.from_bytes(local[26:28], "little"), int.from_bytes(local[28:30], "little")
        handle.seek(info.header_offset + 30 + name_length + extra_length)
        version = np.lib.format.read_magic(handle)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(handle)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(handle)
        else:
            raise ValueError(f"{name}: unsupported .npy version {version}")
        start = handle.tell()
    if dtype.hasobject or fortran:
        raise ValueError(f"{name} is not a plain C-ordered array")
    size = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if start + size > info.header_offset + 30 + name_length + extra_length + info.file_size:
        raise ValueError(f"{name} is truncated")
    if size == 0:
        return np.zeros(shape, dtype)
    return np.asarray(np.memmap(path, dtype=dtype, mode="c", offset=start, shape=shape))


def _caption(entry: str | list) -> Caption:
    return Caption(entry) if isinstance(entry, str) else Caption(str(entry[0]), float(entry[1]), float(entry[2]))


def read_corpus(path: str | Path) -> tuple[list[MotionItem], dict]:
    """Items and metadata of a corpus file written by save_corpus(); InputError if unreadable."""
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as archive:
            meta = json.loads(_read_member(path, archive, "meta.npy").tobytes().decode("utf-8"))
            features = _read_member(path, archive, "features.npy")
            offsets = _read_member(path, archive, "offsets.npy")
            split = _read_member(path, archive, "split.npy")
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, UnicodeDecodeError) as error:
        raise InputError(f"{path}: not a readable corpus file ({error})") from None
    clips = meta.get("clips", [])
    if len(clips) != len(split) or len(offsets) != len(split) + 1 or offsets[-1] != len(features):
        raise InputError(f"{path}: corpus arrays do not match its metadata")
    fps = float(meta["fps"])
    items = []
    for k, clip in enumerate(clips):
        items.append(
            MotionItem(
                clip["name"],
                features[offsets[k] : offsets[k + 1]],
                tuple(_caption(entry) for entry in clip["captions"]),
                fps,
                SPLITS[int(split[k])],
                tuple(ActionSpan(label, int(s), int(e)) for label, s, e in clip["actions"]),
            )
        )
    return items, meta


def _filter(items: list[MotionItem], split: str | None) -> list[MotionItem]:
    if split is None:
        return items
    if split not in SPLITS:
        raise InputError(f"unknown split '{split}'; choose one of {', '.join(SPLITS)}")
    return [item for item in items if item.split == split]


def load_cached(num_clips: int = DEFAULT_CLIPS, seed: int = 0) -> tuple[list[MotionItem], dict] | None:
    """The cached corpus of this size and seed if a valid one of the current version exists, else None."""
    path = cache_path(num_clips, seed)
    if not path.is_file():
        return None
    try:
        items, meta = read_corpus(path)
    except InputError as error:
        logger.warning("ignoring the corpus cache: %s", error)
        return None
    if meta.get("version") != CORPUS_VERSION or meta.get("seed") != seed or meta.get("num_clips") != num_clips:
        logger.warning("ignoring %s: it was made by another corpus version or for another seed or size", path)
        return None
    return items, meta


def load_builtin(
    split: str | None = None,
    num_clips: int = DEFAULT_CLIPS,
    seed: int = 0,
    rebuild: bool = False,
    workers: int | None = None,
    progress: bool = False,
) -> list[MotionItem]:
    """The built-in corpus (or one split of it), from the cache, building and caching it first if needed."""
    if split is not None and split not in SPLITS:
        raise InputError(f"unknown split '{split}'; choose one of {', '.join(SPLITS)}")
    path = cache_path(num_clips, seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_temps(path)
    cached = None if rebuild else load_cached(num_clips, seed)
    if cached is not None:
        return _filter(cached[0], split)
    started = time.perf_counter()
    items = build_corpus(num_clips, seed, workers=workers, progress=progress)
    seconds = time.perf_counter() - started
    save_corpus(items, path, seed, {"build_seconds": round(seconds, 2)})
    logger.info("cached the corpus at %s", path)
    return _filter(items, split)


# ------------------------------------------------------------------------------------- inspection
def item_joints(item: MotionItem) -> np.ndarray:
    """World joints (frames, 22, 3) of a corpus item, decoded from its absolute-layout features."""
    return np.asarray(features_to_joints(item.features, "absolute"))


def corpus_summary(items: Sequence[MotionItem]) -> dict:
    """Counts per split and per action family, clip and frame totals, duration range (seconds)."""
    splits = Counter(item.split for item in items)
    families = Counter(span.label for item in items for span in item.actions)
    frames = [item.num_frames for item in items]
    return {
        "clips": len(items),
        "frames": int(sum(frames)),
        "hours": sum(frames) / FPS / 3600.0,
        "splits": {s: splits.get(s, 0) for s in SPLITS},
        "families": {f: families.get(f, 0) for f in ACTION_FAMILIES},
        "seconds": (min(frames) / FPS, max(frames) / FPS) if frames else (0.0, 0.0),
        "captions": sum(len(item.captions) for item in items),
    }


def clip_statistics(features: np.ndarray, fps: float) -> np.ndarray:
    """Simple per-clip statistics of absolute-layout features (frames, 263) for a stand-in action
    classifier: root height and speed, turning, pose ranges, mean joint speeds."""
    f = np.asarray(features, dtype=np.float64)
    speed = np.linalg.norm(np.diff(f[:, 1:3], axis=0), axis=-1) * fps
    ric = f[:, RIC]
    return np.concatenate(
        [
            [
                f[:, ROOT_Y].mean(),
                f[:, ROOT_Y].std(),
                f[:, ROOT_Y].min(),
                speed.mean(),
                speed.std(),
                abs(f[-1, 0] - f[0, 0]),
            ],
            ric.mean(0),
            ric.std(0),
            ric.min(0),
            ric.max(0),
            np.abs(f[:, VEL]).mean(0),
        ]
    )


class NearestCentroid:
    """A nearest-centroid classifier on standardised features (the stand-in action classifier)."""

    def fit(self, x: np.ndarray, labels: Sequence[str]) -> NearestCentroid:
        """Learn one centroid per label from rows of x."""
        x, labels = np.asarray(x, np.float64), np.asarray(labels)
        self.mean, self.std = x.mean(0), x.std(0) + 1e-6
        self.labels = sorted(set(labels.tolist()))
        z = (x - self.mean) / self.std
        self.centroids = np.stack([z[labels == label].mean(0) for label in self.labels])
        return self

    def predict(self, x: np.ndarray) -> list[str]:
        """The nearest centroid's label for each row of x."""
        z = (np.asarray(x, np.float64) - self.mean) / self.std
        distances = ((z[:, None] - self.centroids[None]) ** 2).sum(-1)
        return [self.labels[i] for i in distances.argmin(1)]
