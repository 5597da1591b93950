"""HumanML3D folders: read one as MotionItems, and write one from a folder of joint arrays.

A HumanML3D folder holds
    new_joint_vecs/NAME.npy         features (rows, 263) in HumanML3D's relative layout
    new_joints/NAME.npy             canonicalised joints (rows + 1, 22, 3) (optional; not read here)
    texts/NAME.txt                  one caption a line, ``caption#tokens#start#end`` (seconds);
                                    a span of 0#0 (or NaN) means the whole clip
    train.txt, val.txt, test.txt    clip names, one a line (a folder with none of them: every clip
                                    of new_joint_vecs/ is a test clip, e.g. a capture to evaluate on)
    Mean.npy, Std.npy               per-channel statistics of the relative-layout features

Reading follows HumanML3D's reference loader (Text2MotionDatasetV2): a caption with a time span
becomes a clip of its own, rows ``int(start * fps):int(end * fps)`` of its source, named ``A_NAME``,
``B_NAME``, ... (the reference picks the letter at random; here it is the crop's order in the file);
a source clip or crop shorter than min_frames rows, or at least drop_from rows long, is left out.
Unlike the reference, which silently skips whatever it cannot read, bad input raises InputError
naming the file, the line and the problem.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from keytween.data import SPLITS, Caption, MotionItem
from keytween.errors import InputError
from keytween.features import (
    FEATURE_DIM,
    FOOT_CONTACT_THRESHOLD,
    Normalizer,
    canonicalize,
    joints_to_features,
    relative_to_absolute,
)
from keytween.files import read_json, read_text
from keytween.geometry import check_joints
from keytween.io import HUMANML3D_FPS, load_npy

logger = logging.getLogger(__name__)

DEFAULT_MIN_FRAMES = 40  # the reference loader's min_motion_len for HumanML3D ('t2m')
DEFAULT_MAX_FRAMES = 196  # HumanML3D's max_motion_length: training crops never exceed it
REFERENCE_DROP_FROM = 200  # the reference loader skips clips and crops of 200 rows or more
FEATURE_DIR, JOINT_DIR, TEXT_DIR = "new_joint_vecs", "new_joints", "texts"
# Split shares of import_joints_folder: a name's hash (mod 100) below 80 is train, below 90 val.
SPLIT_PERCENTAGES: tuple[tuple[str, int], ...] = (("train", 80), ("val", 10), ("test", 10))


# ------------------------------------------------------------------------------------------ parsing
@dataclass(frozen=True)
class CaptionLine:
    """A caption read from a text file, with the 1-based line it came from."""

    line: int
    caption: Caption


def parse_caption_line(path: Path, number: int, line: str) -> Caption:
    """One ``caption#tokens#start#end`` line of a HumanML3D text file; errors name file and line."""
    fields = line.strip().split("#")
    if len(fields) != 4:
        raise InputError(
            f"{path}:{number}: expected 4 '#'-separated fields (caption#tokens#start#end), found {len(fields)}"
        )
    text, tokens, start, end = (field.strip() for field in fields)
    if not text:
        raise InputError(f"{path}:{number}: the caption is empty")
    times = []
    for label, value in (("start", start), ("end", end)):
        try:
            seconds = float(value)
        except ValueError:
            raise InputError(f"{path}:{number}: the {label} time '{value}' is not a number") from None
        if math.isinf(seconds):
            raise InputError(f"{path}:{number}: the {label} time '{value}' is not finite")
        # The reference loader reads a NaN start or end as 0 (so NaN#NaN is the whole clip).
        times.append(0.0 if math.isnan(seconds) else seconds)
    if times[0] > 0.0 and times[1] == 0.0:
        raise InputError(f"{path}:{number}: the time span starts at {times[0]} s but has no end")
    try:
        return Caption(text, times[0], times[1], tokens)
    except InputError as error:
        raise InputError(f"{path}:{number}: {error}") from None


def read_caption_file(path: Path, strict: bool = True) -> list[CaptionLine]:
    """All captions of a HumanML3D text file; strict=False logs and skips bad lines instead of raising."""
    text = read_text(path)
    lines = text.splitlines()
    while lines and not lines[-1].strip():  # a file may end with blank lines
        lines.pop()
    captions = []
    for number, line in enumerate(lines, start=1):
        try:
            if not line.strip():
                raise InputError(f"{path}:{number}: the line is empty; every line must hold a caption")
            captions.append(CaptionLine(number, parse_caption_line(path, number, line)))
        except InputError as error:
            if strict:
                raise
            logger.warning("skipped: %s", error)
    if not captions:
        if strict or not lines:
            raise InputError(f"{path}: no captions")
        logger.warning("skipped: %s: no usable captions", path)
    return captions


def read_split_file(path: Path, strict: bool = True) -> list[tuple[int, str]]:
    """Clip names listed in a split file, with their 1-based line numbers (blank lines ignored)."""
    if not path.is_file():
        raise InputError(
            f"{path}: split file not found (a HumanML3D folder lists its clips in "
            f"{', '.join(s + '.txt' for s in SPLITS)})"
        )
    seen: dict[str, int] = {}
    entries = []
    for number, line in enumerate(read_text(path).splitlines(), start=1):
        name = line.strip()
        if not name:
            continue
        if name in seen:
            message = f"{path}:{number}: '{name}' is listed again (first on line {seen[name]})"
            if strict:
                raise InputError(message)
            logger.warning("skipped: %s", message)
            continue
        seen[name] = number
        entries.append((number, name))
    return entries


def available_splits(root: str | Path) -> tuple[str, ...]:
    """The splits a HumanML3D folder lists clips in: those with a split file, or ("test",) when it has
    none (then every clip of new_joint_vecs/ is a test clip)."""
    root = Path(root)
    listed = tuple(split for split in SPLITS if (root / f"{split}.txt").is_file())
    return listed or ("test",)


def _entries(root: Path, split: str, strict: bool) -> tuple[list[tuple[int, str]], str]:
    """The clip names of one split with their line numbers, and where they are listed (for errors)."""
    if split == "test" and not any((root / f"{s}.txt").is_file() for s in SPLITS):
        if not (root / FEATURE_DIR).is_dir():
            listed = ", ".join(s + ".txt" for s in SPLITS)
            raise InputError(f"{root}: no split files ({listed}) and no {FEATURE_DIR}/ folder: not a HumanML3D folder")
        names = sorted(path.stem for path in (root / FEATURE_DIR).glob("*.npy"))
        logger.info("%s: no split files; its %d clips are all test clips", root, len(names))
        return [(0, name) for name in names], f"{root / FEATURE_DIR} (no split files: every clip is a test clip)"
    split_file = root / f"{split}.txt"
    return read_split_file(split_file, strict), str(split_file)


def crop_rows(caption: Caption, rows: int, fps: float) -> tuple[int, int] | None:
    """Rows [start, end) of a spanned caption in a clip of `rows` feature rows; None for the whole clip.

    Raises InputError (without a file name) when the span lies outside the clip.
    """
    if caption.whole_clip:
        return None
    # int() truncation, as the reference does, so that crops match it row for row.
    start, end = int(caption.start * fps), int(caption.end * fps)
    # rows feature rows come from rows + 1 joint frames: the clip lasts (rows + 1) / fps seconds.
    duration = (rows + 1) / fps
    if start >= rows or caption.end * fps > rows + 1 + 1e-6:
        raise InputError(
            f"the time span {caption.start:g}..{caption.end:g} s lies outside the clip "
            f"({rows + 1} frames, {duration:.2f} s at {fps:g} fps)"
        )
    return start, min(end, rows)


def load_feature_file(path: Path) -> np.ndarray:
    """A finite (rows, 263) feature array from a .npy file; errors name the file."""
    features = load_npy(path)
    if features.ndim != 2 or features.shape[1] != FEATURE_DIM or features.shape[0] < 1:
        raise InputError(f"{path}: features must have shape (frames, {FEATURE_DIM}), got {features.shape}")
    if not np.issubdtype(features.dtype, np.floating) and not np.issubdtype(features.dtype, np.integer):
        raise InputError(f"{path}: features must be numbers, got dtype {features.dtype}")
    if not np.isfinite(features).all():
        bad_row = int(np.flatnonzero(~np.isfinite(features).all(axis=1))[0])
        raise InputError(f"{path}: features contain NaN or infinite values (first in row {bad_row})")
    return features


# ------------------------------------------------------------------------------------------ loading
def load_humanml3d(
    root: str | Path,
    split: str = "train",
    min_frames: int = DEFAULT_MIN_FRAMES,
    max_frames: int | None = DEFAULT_MAX_FRAMES,
    fps: float = HUMANML3D_FPS,
    drop_from: int | None = REFERENCE_DROP_FROM,
    strict: bool = True,
) -> list[MotionItem]:
    """The clips of one split of a HumanML3D folder, with absolute-layout features (frames, 263).

    A folder without split files has only a test split: every clip of new_joint_vecs/ (available_splits).

    Clips and caption crops shorter than min_frames rows, or of drop_from rows or more, are left out
    (as the reference loader does; a source clip left out takes its crops with it); an item longer
    than max_frames keeps its first max_frames rows (None keeps all). Every crop starts at x = z = 0
    with yaw 0, as relative_to_absolute gives it. strict=False logs and skips bad caption lines and
    repeated split entries instead of raising; missing files and bad arrays always raise.
    """
    root = Path(root)
    if split not in SPLITS:
        raise InputError(f"unknown split '{split}'; choose one of {', '.join(SPLITS)}")
    if not root.is_dir():
        raise InputError(f"{root}: not a folder")
    if min_frames < 1 or (max_frames is not None and max_frames < min_frames):
        raise InputError(f"need 1 <= min_frames <= max_frames, got {min_frames} and {max_frames}")
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"fps must be a positive number, got {fps}")

    def in_range(rows: int) -> bool:
        return rows >= min_frames and (drop_from is None or rows < drop_from)

    entries, listed = _entries(root, split, strict)
    used_names = {name for _, name in entries}
    items: list[MotionItem] = []
    left_out = 0
    for number, name in entries:
        where = f"{listed}:{number}" if number else listed
        feature_file = root / FEATURE_DIR / f"{name}.npy"
        if not feature_file.is_file():
            raise InputError(f"{feature_file}: file not found ('{name}' is listed in {where})")
        text_file = root / TEXT_DIR / f"{name}.txt"
        if not text_file.is_file():
            raise InputError(f"{text_file}: file not found ('{name}' is listed in {where})")
        features = load_feature_file(feature_file)
        captions = read_caption_file(text_file, strict)
        rows = len(features)
        whole: list[Caption] = []
        crops: list[tuple[Caption, int, int]] = []
        for entry in captions:
            try:
                span = crop_rows(entry.caption, rows, fps)
            except InputError as error:
                located = InputError(f"{text_file}:{entry.line}: {error}")
                if strict:
                    raise located from None
                logger.warning("skipped: %s", located)
                continue
            if span is None:
                whole.append(entry.caption)
            else:
                crops.append((entry.caption, *span))
        if not in_range(rows):
            left_out += bool(whole) + len(crops)
            continue
        if whole:
            items.append(_item(name, features, tuple(whole), fps, split, max_frames))
        letters = _crop_prefixes()
        for caption, start, end in crops:
            if not in_range(end - start):
                left_out += 1
                continue
            crop_name = next(f"{p}_{name}" for p in letters if f"{p}_{name}" not in used_names)
            used_names.add(crop_name)
            # The crop's caption describes the whole crop, so its span becomes 0..0.
            crop_caption = Caption(caption.text, 0.0, 0.0, caption.tokens)
            items.append(_item(crop_name, features[start:end], (crop_caption,), fps, split, max_frames))
    logger.info("%s: %d %s clips (%d left out by length)", root, len(items), split, left_out)
    return items


def _item(
    name: str, relative: np.ndarray, captions: tuple[Caption, ...], fps: float, split: str, max_frames: int | None
) -> MotionItem:
    if max_frames is not None:
        relative = relative[:max_frames]
    # float64 keeps the cumulative root path as exact as the stored velocities allow.
    absolute = relative_to_absolute(np.asarray(relative, dtype=np.float64)).astype(np.float32)
    return MotionItem(name, absolute, captions, fps, split)


def _crop_prefixes() -> Iterator[str]:
    """A, B, ..., Z, AA, AB, ...: the prefixes that name a clip's crops."""
    letters = [chr(ord("A") + i) for i in range(26)]
    width = 1
    while True:
        for index in range(26**width):
            prefix = ""
            for _ in range(width):
                index, digit = divmod(index, 26)
                prefix = letters[digit] + prefix
            yield prefix
        width += 1


def load_humanml3d_normalizer(root: str | Path) -> Normalizer | None:
    """The folder's Mean.npy/Std.npy as a Normalizer, or None when it has neither.

    These statistics are of HumanML3D's relative layout; channels 0:3 of keytween's absolute layout
    (yaw, root x, z) have other statistics, so a model trained on absolute features needs its own fit.
    """
    root = Path(root)
    mean_file, std_file = root / "Mean.npy", root / "Std.npy"
    if not mean_file.exists() and not std_file.exists():
        return None
    for path in (mean_file, std_file):
        if not path.is_file():
            raise InputError(f"{path}: file not found (Mean.npy and Std.npy come as a pair)")
    try:
        return Normalizer(load_npy(mean_file), load_npy(std_file))
    except InputError as error:
        raise InputError(f"{mean_file}, {std_file}: {error}") from None


# ------------------------------------------------------------------------------------------ writing
def split_of(name: str) -> str:
    """The split (train/val/test, 80/10/10) a clip name falls in, by a hash stable across runs."""
    bucket = int.from_bytes(hashlib.sha256(name.encode("utf-8")).digest()[:8], "big") % 100
    threshold = 0
    for split, share in SPLIT_PERCENTAGES:
        threshold += share
        if bucket < threshold:
            return split
    return SPLIT_PERCENTAGES[-1][0]


def simple_tokens(caption: str) -> str:
    """HumanML3D-style tokens without a tagger: lowercase words, each tagged OTHER ('walks/OTHER')."""
    return " ".join(f"{word}/OTHER" for word in re.findall(r"[a-z0-9']+", caption.lower()))


def _format_caption_line(caption: Caption) -> str:
    tokens = caption.tokens or simple_tokens(caption.text)
    return f"{caption.text}#{tokens}#{float(caption.start)!r}#{float(caption.end)!r}"


def _check_caption_text(text: str, where: str) -> str:
    text = text.strip()
    if not text:
        raise InputError(f"{where}: the caption is empty")
    if "#" in text or "\n" in text or "\r" in text:
        raise InputError(f"{where}: a caption cannot contain '#' or a line break (HumanML3D's text format)")
    return text


def _captions_from_json(path: Path) -> dict[str, list[Caption]]:
    data = read_json(path)
    if not isinstance(data, dict):
        raise InputError(f"{path}: expected a JSON object mapping clip names to lists of captions")
    captions: dict[str, list[Caption]] = {}
    for name, value in data.items():
        texts = [value] if isinstance(value, str) else value
        if not isinstance(texts, list) or not texts or not all(isinstance(t, str) for t in texts):
            raise InputError(f"{path}: captions of '{name}' must be a non-empty list of strings")
        captions[name] = [Caption(_check_caption_text(t, f"{path}: '{name}'")) for t in texts]
    return captions


def _captions_from_text(path: Path) -> list[Caption]:
    """Input captions: plain lines, or HumanML3D ``caption#tokens#start#end`` lines (kept as they are)."""
    captions = []
    for number, line in enumerate(read_text(path).splitlines(), start=1):
        if not line.strip():
            continue
        if "#" in line:
            captions.append(parse_caption_line(path, number, line))
        else:
            captions.append(Caption(_check_caption_text(line, f"{path}:{number}")))
    if not captions:
        raise InputError(f"{path}: no captions")
    return captions


def import_joints_folder(
    in_dir: str | Path,
    out_dir: str | Path,
    fps: float = HUMANML3D_FPS,
    captions_file: str | Path | None = None,
    force: bool = False,
) -> dict[str, list[str]]:
    """Write a HumanML3D folder from joint arrays IN_DIR/NAME.npy (frames, 22, 3) and their captions.

    Captions come from captions_file (JSON: name -> caption or list of captions) or else from
    IN_DIR/texts/NAME.txt (one caption a line, or HumanML3D lines whose span and tokens are kept).
    Written captions carry simple tokens (lowercase words tagged OTHER, no part-of-speech tagger) and
    the span 0.0#0.0 unless one was given. Joints are canonicalised (floor=True) and encoded in the
    relative layout; the foot-contact threshold is scaled from 20 fps so it means the same speed.
    Splits are 80/10/10 by split_of(); Mean.npy/Std.npy are Normalizer.fit over the train split (over
    all clips when no clip falls in train). The folder appears complete or not at all: it is built in
    a temporary folder beside OUT_DIR and renamed. Returns the clip names of each split.
    """
    in_dir, out_dir = Path(in_dir), Path(out_dir)
    if not in_dir.is_dir():
        raise InputError(f"{in_dir}: not a folder")
    if isinstance(fps, bool) or not isinstance(fps, int | float | np.number) or not (math.isfinite(fps) and fps > 0):
        raise InputError(f"fps must be a positive number, got {fps!r}")
    fps = float(fps)
    if out_dir.exists() and not force:
        raise InputError(f"{out_dir}: already exists (use --force to overwrite)")
    resolved_in, resolved_out = in_dir.resolve(), out_dir.resolve()
    if resolved_in == resolved_out or resolved_out in resolved_in.parents:
        raise InputError(f"{out_dir}: the output folder would replace the input folder {in_dir}")
    joint_files = sorted(in_dir.glob("*.npy"))
    if not joint_files:
        raise InputError(f"{in_dir}: no joint arrays (*.npy) found")
    names = [f.stem for f in joint_files]
    for name, path in zip(names, joint_files, strict=True):
        if name != name.strip() or not name:
            raise InputError(f"{path}: a clip name cannot begin or end with spaces (split files hold one a line)")
    captions = _gather_captions(in_dir, names, None if captions_file is None else Path(captions_file))

    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".partial", dir=out_dir.parent))
    try:
        splits = _write_folder(staging, joint_files, names, captions, fps)
        _replace_folder(staging, out_dir)
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
    logger.info("%s: wrote %s", out_dir, ", ".join(f"{len(v)} {k}" for k, v in splits.items()))
    return splits


def _gather_captions(in_dir: Path, names: list[str], captions_file: Path | None) -> dict[str, list[Caption]]:
    if captions_file is not None:
        captions = _captions_from_json(captions_file)
        missing = [n for n in names if n not in captions]
        if missing:
            raise InputError(
                f"{captions_file}: no captions for {', '.join(repr(n) for n in missing[:5])}"
                f"{' and more' if len(missing) > 5 else ''}"
            )
        extra = sorted(set(captions) - set(names))
        if extra:
            raise InputError(
                f"{captions_file}: captions for {', '.join(repr(n) for n in extra[:5])} have no joint file in {in_dir}"
            )
        return captions
    text_dir = in_dir / TEXT_DIR
    if not text_dir.is_dir():
        raise InputError(f"{text_dir}: not found; give captions as texts/NAME.txt or with --captions FILE.json")
    return {name: _captions_from_text(text_dir / f"{name}.txt") for name in names}


def _write_folder(
    staging: Path, joint_files: list[Path], names: list[str], captions: dict[str, list[Caption]], fps: float
) -> dict[str, list[str]]:
    for sub in (FEATURE_DIR, JOINT_DIR, TEXT_DIR):
        (staging / sub).mkdir()
    # HumanML3D's contact threshold is on the squared step per frame at 20 fps; keep the speed it means.
    feet_threshold = FOOT_CONTACT_THRESHOLD * (HUMANML3D_FPS / fps) ** 2
    splits: dict[str, list[str]] = {split: [] for split in SPLITS}
    train_features: list[np.ndarray] = []
    other_features: list[np.ndarray] = []
    for name, path in zip(names, joint_files, strict=True):
        joints = load_npy(path)
        try:
            check_joints(joints, min_frames=2, name="joints")
            positions = canonicalize(np.asarray(joints, dtype=np.float64), floor=True)
            features = joints_to_features(positions, "humanml3d", feet_threshold)
        except InputError as error:
            raise InputError(f"{path}: {error}") from None
        text_file = staging / TEXT_DIR / f"{name}.txt"
        for caption in captions[name]:
            try:
                crop_rows(caption, len(features), fps)
            except InputError as error:
                raise InputError(f"{path}: caption '{caption.text}': {error}") from None
        np.save(staging / JOINT_DIR / f"{name}.npy", positions.astype(np.float32))
        np.save(staging / FEATURE_DIR / f"{name}.npy", features)
        text_file.write_text("".join(_format_caption_line(c) + "\n" for c in captions[name]), encoding="utf-8")
        split = split_of(name)
        splits[split].append(name)
        (train_features if split == "train" else other_features).append(features)
    for split, members in splits.items():
        (staging / f"{split}.txt").write_text("".join(n + "\n" for n in members), encoding="utf-8")
    if not train_features:
        logger.warning("no clip fell into the train split; Mean.npy/Std.npy are computed over all clips")
    normalizer = Normalizer.fit(np.concatenate(train_features or other_features, axis=0))
    np.save(staging / "Mean.npy", normalizer.mean)
    np.save(staging / "Std.npy", normalizer.std)
    return splits


def _replace_folder(staging: Path, out_dir: Path) -> None:
    """Move the finished staging folder to out_dir, replacing what is there (already allowed by --force)."""
    if not out_dir.exists() and not out_dir.is_symlink():
        os.replace(staging, out_dir)
        return
    # A folder cannot be renamed over a non-empty one: move the old one aside first, then drop it.
    backup = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".old", dir=out_dir.parent))
    backup.rmdir()
    os.replace(out_dir, backup)
    try:
        os.replace(staging, out_dir)
    except OSError:
        os.replace(backup, out_dir)
        raise
    if backup.is_dir() and not backup.is_symlink():
        shutil.rmtree(backup, ignore_errors=True)
    else:
        backup.unlink()
