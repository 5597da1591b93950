"""Training clips from a folder of BVH files and a captions sidecar (JSON or CSV).

A folder of real captures becomes MotionItems: every file is read onto keytween's skeleton
(keytween.bvh.load_bvh with retarget=True; the feet turned at the ankle by one angle for the whole folder,
so the capture's flat foot stands flat on keytween's), resampled to the model's frame rate, calibrated (the
floor from the planted feet, keytween.features.stance_floor; frame 0 at the origin facing +Z) and
encoded as absolute-layout features. Parsing thousands of files takes minutes, so the result is
cached in keytween's cache folder as one plain .npz (keytween.data.corpus.save_corpus), keyed by
every input that changes it: each file's size and modification time, the sidecar's bytes, the
joint mapping and the frame rate. A re-start reads the cache in seconds.
"""

from __future__ import annotations

import csv
import difflib
import hashlib
import json
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from keytween.bvh import BvhOptions
from keytween.data import SPLITS, Caption, MotionItem
from keytween.errors import InputError
from keytween.files import read_json
from keytween.parallel import parallel_map

logger = logging.getLogger(__name__)
# Bump when the way files become features changes: caches of other versions are rebuilt.
CACHE_VERSION = 2
# The feet of a folder's clips are aligned by one turn (keytween.bvh.retarget_joints), measured on this many
# of its files spread over the folder: one capture's foot joint sits the same way in every clip.
FOOT_SAMPLE_FILES = 32


def default_split(name: str) -> str:
    """train, val or test (80/10/10) from a hash of a clip's name: the same on every machine and run."""
    bucket = int.from_bytes(hashlib.sha256(name.encode("utf-8")).digest()[:8], "big") % 10
    return "train" if bucket < 8 else "val" if bucket == 8 else "test"


@dataclass(frozen=True)
class _SidecarEntry:
    captions: tuple[Caption, ...]
    where: tuple[str, ...]  # where each caption was given, for error messages
    split: str | None
    origin: str  # where the entry starts


def _caption(text: object, start: object, end: object, where: str) -> Caption:
    if not isinstance(text, str):
        raise InputError(f"{where}: the caption text must be a string")
    times = []
    for label, value in (("start", start), ("end", end)):
        if isinstance(value, str):
            value = value.strip() or 0.0
            try:
                value = float(value)
            except ValueError:
                raise InputError(f"{where}: {label} '{value}' is not a number of seconds") from None
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise InputError(f"{where}: {label} must be a number of seconds, got {value!r}")
        times.append(float(value))
    try:
        return Caption(text.strip(), times[0], times[1])
    except InputError as error:
        raise InputError(f"{where}: {error}") from None


def _check_split(split: object, where: str) -> str | None:
    if split is None or split == "":
        return None
    if split not in SPLITS:
        raise InputError(f"{where}: unknown split {split!r}; choose one of {', '.join(SPLITS)}")
    return str(split)


def _read_json_sidecar(path: Path) -> dict[str, _SidecarEntry]:
    data = read_json(path)
    if not isinstance(data, dict):
        raise InputError(f"{path}: expected a JSON object mapping BVH file names to lists of captions")
    entries = {}
    for file, value in data.items():
        origin = f"{path}: entry '{file}'"
        split = None
        if isinstance(value, dict):
            unknown = sorted(set(value) - {"captions", "split"})
            if unknown:
                raise InputError(f"{origin}: unknown key '{unknown[0]}' (expected captions, split)")
            split = _check_split(value.get("split"), origin)
            value = value.get("captions", [])
        items = [value] if isinstance(value, str) else value
        if not isinstance(items, list):
            raise InputError(f"{origin}: expected a list of captions")
        captions, where = [], []
        for number, item in enumerate(items, start=1):
            location = f"{origin}, caption {number}"
            if isinstance(item, dict):
                unknown = sorted(set(item) - {"text", "start", "end"})
                if unknown:
                    raise InputError(f"{location}: unknown key '{unknown[0]}' (expected text, start, end)")
                captions.append(_caption(item.get("text"), item.get("start", 0.0), item.get("end", 0.0), location))
            else:
                captions.append(_caption(item, 0.0, 0.0, location))
            where.append(location)
        if not captions:
            raise InputError(f"{origin}: has no captions")
        entries[str(file)] = _SidecarEntry(tuple(captions), tuple(where), split, origin)
    return entries


def _read_csv_sidecar(path: Path) -> dict[str, _SidecarEntry]:
    with open(path, newline="", encoding="utf-8-sig") as handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        if header is None:
            raise InputError(f"{path}: the file is empty; expected a header file,caption,start,end")
        columns = [name.strip().lower() for name in header]
        if "file" not in columns or "caption" not in columns:
            raise InputError(
                f"{path}: line 1: the header needs the columns file and caption (and optionally "
                f"start, end, split), found {','.join(header)}"
            )
        grouped: dict[str, tuple[list[Caption], list[str], list[str | None], str]] = {}
        for row in reader:
            where = f"{path}: line {reader.line_num}"
            if not any(cell.strip() for cell in row):
                continue
            if len(row) > len(columns):
                raise InputError(f"{where}: {len(row)} values but the header has {len(columns)} columns")
            cells = dict(zip(columns, row + [""] * (len(columns) - len(row)), strict=True))
            file = cells["file"].strip()
            if not file:
                raise InputError(f"{where}: the file column is empty")
            caption = _caption(cells["caption"], cells.get("start", ""), cells.get("end", ""), where)
            captions, places, splits, _ = grouped.setdefault(file, ([], [], [], where))
            captions.append(caption)
            places.append(where)
            splits.append(_check_split(cells.get("split", "").strip(), where))
    entries = {}
    for file, (captions, places, splits, origin) in grouped.items():
        given = {split for split in splits if split is not None}
        if len(given) > 1:
            raise InputError(f"{origin}: file '{file}' is given the splits {', '.join(sorted(given))}; choose one")
        entries[file] = _SidecarEntry(tuple(captions), tuple(places), given.pop() if given else None, origin)
    return entries


def _read_sidecar(path: Path) -> dict[str, _SidecarEntry]:
    if not path.is_file():
        raise InputError(f"{path}: captions file not found")
    suffix = path.suffix.lower()
    try:
        if suffix == ".json":
            return _read_json_sidecar(path)
        if suffix == ".csv":
            return _read_csv_sidecar(path)
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a UTF-8 text file") from None
    raise InputError(f"{path}: captions must be a .json or .csv file")


def _foot_corrections(paths: list[Path], options: BvhOptions, fps: float | None) -> list[float | None]:
    """Each file's foot_pitch_correction (radians; None where it cannot be measured)."""
    from keytween.bvh import load_bvh
    from keytween.bvh.retarget import foot_pitch_correction

    corrections = []
    for path in paths:
        motion = load_bvh(path, fps=fps, **options.kwargs())
        corrections.append(foot_pitch_correction(motion.joints, motion.fps))
    return corrections


def folder_foot_correction(paths: list[Path], options: BvhOptions, fps: float | None, workers: int = 1) -> float | None:
    """The turn (radians) that aligns the feet of a folder's clips: the median of the clips' own measures
    over FOOT_SAMPLE_FILES of them spread evenly through the list; None when none can be measured."""
    step = max(1, len(paths) // FOOT_SAMPLE_FILES)
    sample = paths[::step][:FOOT_SAMPLE_FILES]
    chunks = [sample[i :: max(1, workers)] for i in range(max(1, workers))]
    tasks = [(chunk, options, fps) for chunk in chunks if chunk]
    found = [c for result in parallel_map(_foot_corrections, tasks, workers) for c in result if c is not None]
    return float(np.median(found)) if found else None


def _encode_file(
    path: Path, options: BvhOptions, fps: float | None, foot_correction: float | None
) -> tuple[np.ndarray, float, float]:
    """One file as training features: (features, fps, duration in seconds)."""
    from keytween.bvh import load_bvh
    from keytween.features import canonicalize, joints_to_features

    motion = load_bvh(path, fps=fps, retarget=True, foot_correction=foot_correction, **options.kwargs())
    if motion.num_frames < 2:
        raise InputError(f"{path}: a training clip needs at least 2 frames, it has {motion.num_frames}")
    placed = canonicalize(motion.joints, floor=True, fps=motion.fps)
    return joints_to_features(placed, layout="absolute"), motion.fps, motion.duration


def _encode_files(
    paths: list[Path], options: BvhOptions, fps: float | None, foot_correction: float | None
) -> list[tuple[np.ndarray, float, float]]:
    return [_encode_file(path, options, fps, foot_correction) for path in paths]


def _cache_key(folder: Path, files: dict[str, Path], sidecar: Path, options: BvhOptions, fps: float | None) -> str:
    stats = []
    for name, path in files.items():
        stat = path.stat()
        stats.append([name, stat.st_size, stat.st_mtime_ns])
    record = {
        "version": CACHE_VERSION,
        "folder": str(folder.resolve()),
        "files": stats,
        "fps": fps,
        "sidecar": hashlib.sha256(sidecar.read_bytes()).hexdigest(),
        "options": options.identity(),
    }
    return hashlib.sha256(json.dumps(record, sort_keys=True).encode("utf-8")).hexdigest()[:24]


def cache_file(key: str) -> Path:
    """Where the parse of a BVH folder with this cache key is kept."""
    from keytween.files import cache_dir

    return cache_dir() / f"bvh-folder-v{CACHE_VERSION}-{key}.npz"


def _parse(
    files: list[tuple[str, Path]], options: BvhOptions, fps: float | None, workers: int, progress: bool
) -> list[tuple[np.ndarray, float, float]]:
    """Every file encoded, in order, by `workers` processes."""
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(files), unit="file", desc="reading BVH files")
    results: list[tuple[np.ndarray, float, float]] = []
    foot = folder_foot_correction([path for _, path in files], options, fps, workers)
    logger.info("feet aligned by %s", "nothing" if foot is None else f"{math.degrees(foot):.1f} degrees")
    chunk = max(1, min(64, math.ceil(len(files) / (workers * 8))))
    chunks = [[path for _, path in files[start : start + chunk]] for start in range(0, len(files), chunk)]
    tasks = [(paths, options, fps, foot) for paths in chunks]
    for paths, encoded in zip(chunks, parallel_map(_encode_files, tasks, workers), strict=True):
        results += encoded
        if bar is not None:
            bar.update(len(paths))
    if bar is not None:
        bar.close()
    return results


def load_bvh_folder(
    folder: str | Path,
    captions: str | Path = "captions.json",
    options: BvhOptions | None = None,
    fps: float | None = 20.0,
    workers: int | None = None,
    cache: bool = True,
    progress: bool = False,
) -> list[MotionItem]:
    """Training clips from a folder of BVH files (searched recursively) and a captions sidecar.

    The sidecar (relative to the folder unless absolute) maps each file's path relative to the folder
    to its captions. JSON: {"walk.bvh": ["a person walks", {"text": "...", "start": 0.5, "end": 2.0}],
    "run.bvh": {"captions": [...], "split": "test"}}; CSV: columns file,caption[,start,end,split], one
    caption a row. Times are seconds (0, 0: the whole clip). Without a split a file gets
    default_split(its path). Files without captions are skipped with a warning. Clips are resampled
    to fps, calibrated and encoded (see the module's docstring), by `workers` processes (default:
    the machine's cores, at most 8), and the result is cached unless cache=False.
    """
    from keytween.data.corpus import default_workers, read_corpus, save_corpus

    options = options or BvhOptions()
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder")
    sidecar = Path(captions) if Path(captions).is_absolute() else folder / captions
    entries = _read_sidecar(sidecar)
    files = {
        path.relative_to(folder).as_posix(): path
        for path in sorted(folder.rglob("*"))
        if path.suffix.lower() == ".bvh" and path.is_file()
    }
    if not files:
        raise InputError(f"{folder}: no .bvh files found")
    for file, entry in entries.items():
        if file not in files:
            close = difflib.get_close_matches(file, list(files), n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise InputError(f"{entry.origin}: no BVH file '{file}' in {folder}{hint}")
    uncaptioned = [file for file in files if file not in entries]
    if uncaptioned:
        logger.warning(
            "%s: %d BVH file(s) have no captions and are skipped: %s",
            sidecar,
            len(uncaptioned),
            ", ".join(uncaptioned[:5]) + (" ..." if len(uncaptioned) > 5 else ""),
        )
    captioned = {file: files[file] for file in entries}
    path = cache_file(_cache_key(folder, captioned, sidecar, options, fps)) if cache else None
    if path is not None and path.is_file():
        try:
            items, _ = read_corpus(path)
            if [item.name for item in items] == [file[: -len(".bvh")] for file in entries]:
                logger.info("%s: %d clips from the cache %s", folder, len(items), path)
                return items
        except InputError as error:
            logger.warning("ignoring the BVH folder cache: %s", error)
    started = time.perf_counter()
    workers = max(1, min(default_workers() if workers is None else int(workers), len(entries)))
    encoded = _parse([(file, files[file]) for file in entries], options, fps, workers, progress)
    items = []
    for (file, entry), (features, rate, duration) in zip(entries.items(), encoded, strict=True):
        for caption, where in zip(entry.captions, entry.where, strict=True):
            # Half a frame of slack: spans are often rounded up to the clip's end.
            if caption.start >= duration or caption.end > duration + 0.5 / rate:
                raise InputError(
                    f"{where}: the span {caption.start:g}..{caption.end:g} s lies outside the clip "
                    f"'{file}', which lasts {duration:.3f} s"
                )
        name = file[: -len(".bvh")]
        items.append(MotionItem(name, features, entry.captions, rate, entry.split or default_split(name)))
    logger.info(
        "%s: read %d BVH files in %.1f s with %d worker(s)", folder, len(items), time.perf_counter() - started, workers
    )
    if path is not None:
        if len({item.fps for item in items}) == 1:
            save_corpus(items, path, seed=0, extra={"source": str(folder.resolve())})
        else:
            logger.warning("%s: clips at several frame rates are not cached (pass fps to resample them)", folder)
    return items
