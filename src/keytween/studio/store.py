"""Where the studio keeps things: results (`ResultStore`: server-made ids, allow-listed names, pruned by
age and quota) and the library of motions to take keys from (`Library`: the built-in corpus, built in
the background, and uploads)."""

from __future__ import annotations

import errno
import json
import logging
import math
import os
import re
import shutil
import tempfile
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from fastapi import HTTPException

from keytween.errors import InputError
from keytween.files import atomic_write_text, npz_directory, read_json
from keytween.keyframe_file import keyframes_to_json
from keytween.limits import MAX_TEXT_CHARS
from keytween.motion import Keyframes, Motion

logger = logging.getLogger(__name__)
MAX_UPLOAD_BYTES = 64 * 1024 * 1024  # an upload's size after decompression (a .npz's arrays)
MAX_UPLOAD_FRAMES = 20 * 60 * 15  # an upload's frames at the model's rate (15 minutes at 20 fps; 3.2 MB stored)
MIN_FREE_BYTES = 64 * 1024 * 1024  # left free on the results' disk after any write
DISK_FULL_ERRORS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


class DiskFull(InputError):
    """No room for a write: the studio's quota, or the disk (HTTP 507)."""


def stored(write: Callable[[], object], cleanup: Callable[[], object]) -> None:
    """write(), with cleanup() after a failure; a full disk is a DiskFull."""
    try:
        write()
    except BaseException as error:
        cleanup()
        if isinstance(error, OSError) and error.errno in DISK_FULL_ERRORS:
            raise DiskFull("the disk holding the studio's results is full; nothing was kept") from None
        raise


# Matched with fullmatch: `$` would also match before a trailing newline.
RESULT_ID = re.compile(r"[0-9a-f]{32}")
LIBRARY_ID = re.compile(r"c[0-9]{1,6}|u[0-9a-f]{32}")
FILE_NAME = re.compile(r"sample_(?P<index>[0-9])\.(?P<kind>npz|bvh|mp4)|keyframes\.json|report\.json")


@dataclass(frozen=True)
class LibraryClip:
    """A motion to take keyframes from: a corpus clip or an upload."""

    id: str
    caption: str
    joints: np.ndarray  # (frames, 22, 3) world positions, metres
    fps: float
    source: Literal["corpus", "upload"] = "corpus"
    actions: tuple[str, ...] = ()  # the actions it shows, in order (a corpus clip's action spans)


def corpus_library(split: str = "test", num_clips: int | None = None) -> Iterator[LibraryClip]:
    """The built-in corpus' clips of one split as library entries, one at a time: from the corpus' cache
    where it is built, else each clip generated on its own (the same clip as the corpus holds: a clip
    depends only on its seed and index), so the library lists its first clips at once."""
    from keytween.data.corpus import (
        DEFAULT_CLIPS,
        clip_item,
        clip_name,
        clip_rng,
        generate_clip,
        load_cached,
        split_names,
    )

    count = num_clips or DEFAULT_CLIPS
    cached = load_cached(count, 0)
    if cached is not None:
        items = (item for item in cached[0] if item.split == split)
    else:
        items = (
            clip_item(generate_clip(clip_rng(0, index)), clip_name(0, index), name)
            for index, name in enumerate(split_names(count, 0))
            if name == split
        )
    for item in items:
        yield _library_clip(item)


def _library_clip(item) -> LibraryClip:
    from keytween.data.corpus import item_joints

    return LibraryClip(
        f"c{int(item.name.rsplit('-', 1)[-1])}",
        item.captions[0].text if item.captions else item.name,
        item_joints(item),
        float(item.fps),
        "corpus",
        tuple(span.label for span in item.actions),
    )


class ResultStore:
    """Result folders under one root, addressed only by server-made ids and allow-listed names."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root).resolve()
        self.root.mkdir(parents=True, exist_ok=True)
        self._make_lock = threading.Lock()
        self._prune_lock = threading.Lock()
        self._writing: set[str] = set()  # results being written now: pruning leaves them alone
        self.room: Callable[[int], None] = lambda needed: None  # raises DiskFull when `needed` bytes do not fit

    def folder(self, result_id: str) -> Path:
        """The folder of an existing result; 404 for anything else."""
        folder = self.root / result_id
        if not RESULT_ID.fullmatch(result_id) or folder.is_symlink() or not _plain_file(folder / "result.json"):
            raise HTTPException(404, f"no result '{result_id}'")
        return folder

    def meta(self, result_id: str) -> dict:
        """result.json of a result; 404 when it cannot be read."""
        try:
            meta = json.loads((self.folder(result_id) / "result.json").read_text())
            if not (
                isinstance(meta["samples"], int)
                and isinstance(meta["reports"], list)
                and len(meta["reports"]) == meta["samples"]
            ):
                raise ValueError("samples and reports disagree")
            return meta
        except (OSError, ValueError, KeyError, TypeError):
            raise HTTPException(404, f"result '{result_id}' is damaged: its result.json cannot be read") from None

    def motion(self, result_id: str, index: int) -> Motion:
        """Sample `index` of a result."""
        meta = self.meta(result_id)
        if not 0 <= index < meta["samples"]:
            raise HTTPException(404, f"result {result_id} has {meta['samples']} sample(s); there is no sample {index}")
        return self.sample(result_id, index)

    def sample(self, result_id: str, index: int) -> Motion:
        """sample_<index>.npz of a result; 404 when it is missing or damaged."""
        path = self.folder(result_id) / f"sample_{index}.npz"
        try:
            if not _plain_file(path):
                raise InputError("missing")
            return Motion.load(path)
        except InputError:
            raise HTTPException(404, f"result '{result_id}' is damaged: sample {index} cannot be read") from None

    def save(
        self,
        kind: str,
        motions: list[Motion],
        keyframes: Keyframes,
        text: str,
        extra: dict,
        misses: list[list] | None = None,
    ) -> str:
        """Write a new result and return its id (result.json last, so a half-written result is never seen).
        Each sample's report has the keyframe error of its BVH as the download will hold it, and warnings
        for the keyframes its skeleton cannot meet (misses: the solve's, per sample). Room is made first
        (self.room: the quota, the disk); a write that fails part-way leaves nothing."""
        result_id = uuid.uuid4().hex
        folder = self.root / result_id
        self.room(sum(3 * motion.joints.nbytes for motion in motions) + 256 * 1024)  # npz, report, BVH later
        with self._prune_lock:
            self._writing.add(result_id)
            folder.mkdir()
        written: dict = {}
        try:
            stored(
                lambda: written.update(
                    id=self._write(folder, result_id, kind, motions, keyframes, text, extra, misses)
                ),
                lambda: shutil.rmtree(folder, ignore_errors=True),
            )
        finally:
            with self._prune_lock:
                self._writing.discard(result_id)
        return written["id"]

    def _write(
        self,
        folder: Path,
        result_id: str,
        kind: str,
        motions: list[Motion],
        keyframes: Keyframes,
        text: str,
        extra: dict,
        misses: list[list] | None,
    ) -> str:
        from keytween.outputs import bvh_report, motion_report

        reports = []
        for index, motion in enumerate(motions):
            motion.save(folder / f"sample_{index}.npz")
            missed = misses[index] if misses else []
            reports.append(
                {
                    **motion_report(motion, motion.keyframes),
                    **bvh_report(motion, motion.keyframes),
                    "warnings": [miss.describe() for miss in missed],
                    "misses": [
                        {"frame": miss.frame, "joint": miss.joint, "distance": miss.distance, "reason": miss.reason}
                        for miss in missed
                    ],
                }
            )
        length, fps = motions[0].num_frames, motions[0].fps
        keyframe_json = keyframes_to_json(keyframes, length, fps, text)
        (folder / "keyframes.json").write_text(json.dumps(keyframe_json, indent=2) + "\n")
        (folder / "report.json").write_text(json.dumps({"samples": reports, **extra}, indent=2) + "\n")
        meta = {
            "id": result_id,
            "kind": kind,
            "text": text,
            "length": length,
            "fps": fps,
            "samples": len(motions),
            "reports": reports,
            "created": time.time(),
            **extra,
        }
        atomic_write_text(folder / "result.json", json.dumps(meta, indent=2) + "\n")
        return result_id

    def file_names(self, samples: int) -> list[str]:
        """The downloadable names of a result with this many samples."""
        names = [f"sample_{i}.{kind}" for i in range(samples) for kind in ("npz", "bvh", "mp4")]
        return names + ["keyframes.json", "report.json"]

    def file(self, result_id: str, name: str) -> tuple[Path, int | None]:
        """The path of a downloadable file and its sample's index (None for the JSON files), with a BVH made
        now if it is not made yet; 404 for other names. An MP4 not rendered yet is a path that does not exist
        yet: the caller renders it (studio.renders, in a worker process) and checks it with `made`."""
        match = FILE_NAME.fullmatch(name)
        folder = self.folder(result_id)
        if match is None:
            raise self._missing(result_id, name)
        index = None if match["index"] is None else int(match["index"])
        if index is not None and index >= self.meta(result_id)["samples"]:
            raise self._missing(result_id, name)
        path = folder / name
        if match["kind"] == "bvh" and not path.exists() and not path.is_symlink():
            with self._make_lock:  # one maker at a time: two requests never write the same file
                if not path.exists():
                    from keytween.bvh import format_bvh

                    atomic_write_text(path, format_bvh(self.sample(result_id, index)))  # type: ignore[arg-type]
        if match["kind"] == "mp4" and not path.exists() and not path.is_symlink():
            return path, index
        return self.made(result_id, path), index

    def made(self, result_id: str, path: Path) -> Path:
        """path, once it is checked to be a plain file inside its result's folder; else 404."""
        if not _plain_file(path) or path.resolve().parent != self.folder(result_id).resolve():
            raise self._missing(result_id, path.name)
        return path

    @staticmethod
    def _missing(result_id: str, name: str) -> HTTPException:
        return HTTPException(404, f"no file '{name[:100]}' in result {result_id}")

    def prune(self, max_bytes: int, max_age_days: float) -> int:
        """Delete results, uploads and job records older than max_age_days (0: none), then the oldest results
        and uploads while they hold more than max_bytes together; return how many were deleted."""
        with self._prune_lock:  # jobs finishing together each make room: one at a time
            return self._prune(max_bytes, max_age_days)

    def _prune(self, max_bytes: int, max_age_days: float) -> int:
        # Other threads write results meanwhile: a file or folder may vanish between listing and reading it.
        entries = []  # (modified, bytes, paths) of each result folder, upload and job record
        writing = 0  # bytes of the results being written: counted against the quota, never deleted
        for path in self.root.iterdir():
            if path.name in self._writing:
                writing += _size(path)
            elif RESULT_ID.fullmatch(path.name) and path.is_dir() and not path.is_symlink():
                entries.append((_modified(path), _size(path), [path]))
        uploads = self.root / "uploads"
        for meta in uploads.glob("u*.json") if uploads.is_dir() else []:
            pair = [meta, meta.with_suffix(".npz")]
            entries.append((_modified(meta), sum(_size(p) for p in pair), pair))
        jobs = self.root / "jobs"
        records = [(_modified(p), 0, [p]) for p in jobs.glob("*.json")] if jobs.is_dir() else []
        cutoff = time.time() - max_age_days * 86400 if max_age_days > 0 else -math.inf
        doomed = [entry for entry in entries + records if entry[0] < cutoff]
        kept = sorted((entry for entry in entries if entry[0] >= cutoff), key=lambda entry: entry[0])
        total = writing + sum(entry[1] for entry in kept)
        while kept and total > max_bytes:
            total -= kept[0][1]
            doomed.append(kept.pop(0))
        for _, _, paths in doomed:
            for path in paths:
                if path.is_dir() and not path.is_symlink():
                    shutil.rmtree(path, ignore_errors=True)
                else:
                    path.unlink(missing_ok=True)
        if doomed:
            logger.info("studio: deleted %d old result(s), upload(s) and job record(s)", len(doomed))
        return len(doomed)


def _plain_file(path: Path) -> bool:
    """Whether path is a regular file and not a symbolic link."""
    return path.is_file() and not path.is_symlink()


def _modified(path: Path) -> float:
    """When a file or folder was last modified; now, when it has just been removed (nothing to delete)."""
    try:
        return path.lstat().st_mtime
    except FileNotFoundError:
        return time.time()


def _size(path: Path) -> int:
    """Bytes of a file, or of the files in a folder (links not followed; a file removed meanwhile counts 0)."""
    if path.is_symlink() or not path.exists():
        return 0
    if not path.is_dir():
        return _bytes(str(path))
    return sum(_bytes(os.path.join(folder, name)) for folder, _, names in os.walk(path) for name in names)


def _bytes(path: str) -> int:
    try:
        return os.lstat(path).st_size
    except FileNotFoundError:
        return 0


@dataclass(frozen=True)
class CorpusState:
    """Where the corpus' build stands: building, ready or failed, for how long, and why it failed."""

    state: Literal["building", "ready", "failed"]
    seconds: float
    error: str | None = None


def _check_upload_length(filename: str, frames: int, rate: float, fps: float) -> None:
    """Refuse an upload of `frames` at `rate` that is longer than MAX_UPLOAD_FRAMES at the model's `fps`."""
    if round(frames / rate * fps) > MAX_UPLOAD_FRAMES:
        raise InputError(
            f"{Path(filename).name[:100]}: {frames:,} frames at {rate:g} fps ({frames / rate / 60:.1f} minutes); "
            f"the library keeps at most {MAX_UPLOAD_FRAMES:,} frames at {fps:g} fps "
            f"({MAX_UPLOAD_FRAMES / fps / 60:g} minutes)"
        )


class Library:
    """Corpus clips (built in a background thread from the first request on, each listed as it is built)
    and uploads (kept in the results folder's uploads/). Uploads and the clips built so far are listed
    and read while the corpus is still being built."""

    def __init__(
        self, source: Callable[[], Iterable[LibraryClip]], uploads: Path, max_upload_bytes: int = MAX_UPLOAD_BYTES
    ) -> None:
        self._source = source
        self._clips: dict[str, LibraryClip] = {}
        self._lock = threading.Lock()
        self._build: threading.Thread | None = None
        self._started = self._finished = 0.0
        self._error: str | None = None
        self.uploads = uploads
        self.uploads.mkdir(parents=True, exist_ok=True)
        self.max_upload_bytes = max_upload_bytes
        self.room: Callable[[int], None] = lambda needed: None  # raises DiskFull when `needed` bytes do not fit

    def corpus_state(self) -> CorpusState:
        """The corpus' build, started now if it has not been (it takes minutes on a fresh machine)."""
        with self._lock:
            if self._build is None:
                self._started = time.monotonic()
                self._build = threading.Thread(target=self._build_corpus, name="studio-corpus", daemon=True)
                self._build.start()
            if self._build.is_alive():
                return CorpusState("building", time.monotonic() - self._started)
            return CorpusState("failed" if self._error else "ready", self._finished - self._started, self._error)

    def wait(self, seconds: float) -> CorpusState:
        """The corpus' build once it is over, or after `seconds` if it is not."""
        self.corpus_state()
        assert self._build is not None
        self._build.join(seconds)
        return self.corpus_state()

    def _build_corpus(self) -> None:
        error = None
        try:
            for clip in self._source():  # listed as each is built
                with self._lock:
                    self._clips[clip.id] = clip
        except Exception:  # whatever the build raises, the library keeps answering with the uploads
            logger.exception("studio: the built-in corpus could not be built")
            error = "the built-in corpus could not be built (the server's log says why)"
        with self._lock:
            self._error, self._finished = error, time.monotonic()
            clips = self._clips
        if error is None:
            logger.info(
                "studio: the library's corpus is ready: %d clips in %.1f s", len(clips), self._finished - self._started
            )

    def entries(self) -> list[LibraryClip]:
        """Every clip: the corpus' (those built so far while it is built), then uploads (oldest first); an
        upload that cannot be read is left out."""
        self.corpus_state()
        uploads = []
        for path in self.uploads.glob("u*.json"):
            try:
                uploads.append((path.stat().st_mtime, self.get(path.stem)))
            except (HTTPException, OSError):
                logger.warning("studio: upload %s cannot be read; left out of the library", path.stem)
        with self._lock:
            corpus = list(self._clips.values())
        return corpus + [clip for _, clip in sorted(uploads, key=lambda entry: entry[0])]

    def get(self, clip_id: str) -> LibraryClip:
        """One clip; 404 when there is none or it cannot be read, 409 for a corpus clip not built yet."""
        missing = HTTPException(404, f"no library motion '{clip_id[:100]}'")
        if not LIBRARY_ID.fullmatch(clip_id):
            raise missing
        if clip_id.startswith("c"):
            corpus = self.corpus_state()
            with self._lock:
                built = self._clips.get(clip_id)
            if built is not None:
                return built
            if corpus.state == "building":
                raise HTTPException(
                    409,
                    f"the built-in corpus is still being built ({corpus.seconds:.0f} s so far); "
                    "/api/library says when it is ready",
                )
            with self._lock:
                clip = self._clips.get(clip_id)
            if clip is None:
                raise missing
            return clip
        meta_path, motion_path = self.uploads / f"{clip_id}.json", self.uploads / f"{clip_id}.npz"
        if not (_plain_file(meta_path) and _plain_file(motion_path)):
            raise missing
        try:
            caption = str(read_json(meta_path, 64 * 1024)["caption"])[:MAX_TEXT_CHARS]  # type: ignore[index]
            motion = Motion.load(motion_path)
        except (OSError, ValueError, KeyError, TypeError):  # InputError is a ValueError
            raise HTTPException(404, f"library motion '{clip_id}' is damaged and cannot be read") from None
        return LibraryClip(clip_id, caption, motion.joints, motion.fps, "upload")

    def add(self, filename: str, content: bytes, fps: float, bvh: dict | None = None) -> LibraryClip:
        """A new upload from an .npz or .bvh file's bytes, resampled by time to `fps` if it states another
        rate; bvh: load_bvh's preset, mapping and scale for a .bvh. A .npz whose arrays hold more than
        max_upload_bytes uncompressed is refused before any is read."""
        from keytween.io import load_motion_at, stated_length

        suffix = Path(filename).suffix.lower()
        if suffix not in (".npz", ".bvh"):
            raise InputError(f"upload an .npz or .bvh motion, not '{suffix[:20] or filename[:100]}'")
        bvh = {key: value for key, value in (bvh or {}).items() if value is not None}
        if bvh and suffix != ".bvh":
            raise InputError(f"{Path(filename).name}: a joint preset, mapping or scale only applies to .bvh files")
        clip_id = "u" + uuid.uuid4().hex
        self.room(len(content))
        with tempfile.TemporaryDirectory(dir=self.uploads) as scratch:
            path = Path(scratch) / f"upload{suffix}"
            stored(lambda: path.write_bytes(content), lambda: path.unlink(missing_ok=True))
            try:
                if suffix == ".npz":
                    npz_directory(path, self.max_upload_bytes)
                # The length the file states, from its headers, before anything is decoded: a long motion is
                # refused without the memory its values, posed and resampled, would take first.
                stated = stated_length(path)
                if stated is not None:
                    _check_upload_length(filename, *stated, fps)
                motion, _ = load_motion_at(path, fps, **bvh)
            except InputError as error:
                raise InputError(str(error).replace(str(path), Path(filename).name[:100])) from None
        _check_upload_length(filename, motion.num_frames, motion.fps, fps)
        caption = motion.text or Path(filename).name[:200]
        self.room(motion.joints.nbytes + 64 * 1024)
        files = [self.uploads / f"{clip_id}.npz", self.uploads / f"{clip_id}.json"]

        def write() -> None:
            Motion(motion.joints, motion.fps, motion.text).save(files[0])
            atomic_write_text(files[1], json.dumps({"caption": caption, "filename": filename[:200]}))

        stored(write, lambda: [path.unlink(missing_ok=True) for path in files])
        return LibraryClip(clip_id, caption, motion.joints, motion.fps, "upload")
