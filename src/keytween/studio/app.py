"""keytween studio's web app: an HTTP API over the Generator plus the page in static/.

Results live in one folder, each under a server-made uuid: `<id>/result.json`, `sample_<i>.npz`,
`keyframes.json`, `report.json`, and `sample_<i>.bvh` / `.mp4` made the first time they are asked for
(videos in worker processes, studio/renders.py, so that no other request waits behind one).
Only names on an allow-list are ever read or written there (matched in full, symbolic links never
followed), so no request reaches outside it; error messages never show the folder's path. Finished
jobs are recorded in `jobs/`, uploads kept in `uploads/`. Results and uploads older than a set age are
deleted, and the oldest first while the folder holds more than its quota.
"""

from __future__ import annotations

import base64
import contextlib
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
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import Body, FastAPI, File, Form, HTTPException, Query, Request, UploadFile
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, StrictBool, StrictFloat
from starlette.concurrency import run_in_threadpool

from keytween.commands.bvh_args import BVH_PRESETS, scale_of
from keytween.errors import InputError
from keytween.files import npz_directory
from keytween.keyframe_file import keyframes_to_json, parse_keyframes, warn_bone_lengths
from keytween.limits import MAX_FIXED_POINT_ITERS, MAX_FRAMES
from keytween.motion import Keyframes, Motion
from keytween.sampling import REFINEMENT_MODES, SamplingConfig
from keytween.skeleton import JOINT_NAMES, PARENTS
from keytween.studio.guard import RequestGuard, allowed_hosts, refuse
from keytween.studio.jobs import Job, JobQueue, QueueFull
from keytween.studio.posing import reach
from keytween.studio.renders import MAX_WAITING_RENDERS, RENDER_WORKERS, RenderFailed, RenderPool, RendersBusy

logger = logging.getLogger(__name__)
STATIC_DIR = Path(__file__).parent / "static"
MAX_SAMPLES = 8
MAX_STEPS = 200
MAX_TEXT = 1000
MAX_JOB_WAIT = 10.0  # seconds a poll of a job (or of the library's corpus) may wait for it to finish
MAX_PROBLEMS_SHOWN = 5  # of a request that does not validate (22 short joints are one mistake, not 22)
# Matched with fullmatch: `$` would also match before a trailing newline.
RESULT_ID = re.compile(r"[0-9a-f]{32}")
LIBRARY_ID = re.compile(r"c[0-9]{1,6}|u[0-9a-f]{32}")
FILE_NAME = re.compile(r"sample_(?P<index>[0-9])\.(?P<kind>npz|bvh|mp4)|keyframes\.json|report\.json")
MEDIA_TYPES = {".npz": "application/octet-stream", ".bvh": "text/plain", ".mp4": "video/mp4",
               ".json": "application/json"}  # fmt: skip
RESULT_SETTINGS = ("seed", "steps", "guidance_scale", "refinement", "seconds_taken", "created")
Refinement = Literal["none", "imputation", "uniform", "velocity-ratio", "gradient"]


def _whole_number(value: object) -> object:
    """A JSON number without a fraction (JSON Schema's integer: 3 or 3.0), not true or "3"."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError("must be a whole number")
    if isinstance(value, float):
        if not value.is_integer():
            raise ValueError("must be a whole number")
        return int(value)
    return value


WholeNumber = Annotated[int, BeforeValidator(_whole_number)]
# Constraints before the validator: on an optional field they would be published as non-JSON-Schema keys (ge, lt).
Length = Annotated[int, Field(ge=2, lt=MAX_FRAMES), BeforeValidator(_whole_number)]
JointName = Literal[JOINT_NAMES]  # type: ignore[valid-type]
Vec3 = Annotated[list[StrictFloat], Field(min_length=3, max_length=3, description="[x, y, z] metres")]
BvhPreset = Literal[BVH_PRESETS]  # type: ignore[valid-type]
# Requests are read strictly: a number is a JSON number (not true or "5"), an unknown field is refused (422), as
# the published schema says; a typo'd field would otherwise be ignored without a word.
REQUEST = ConfigDict(extra="forbid")


@dataclass(frozen=True)
class StudioLimits:
    """What one request may ask for."""

    max_samples: int = MAX_SAMPLES
    max_steps: int = MAX_STEPS
    max_body_bytes: int = 4 * 1024 * 1024
    max_upload_bytes: int = 64 * 1024 * 1024  # an upload's size after decompression (a .npz's arrays)
    max_queue: int = 8
    render_workers: int = RENDER_WORKERS  # processes drawing preview videos
    max_waiting_renders: int = MAX_WAITING_RENDERS  # videos that may wait for a worker; more get 429
    max_disk_bytes: int = 2 * 1024**3  # results and uploads together; the oldest are deleted above it
    max_age_days: float = 30.0  # results and uploads older than this are deleted (0: kept)


@dataclass(frozen=True)
class LibraryClip:
    """A motion to take keyframes from: a corpus clip or an upload."""

    id: str
    caption: str
    joints: np.ndarray  # (frames, 22, 3) world positions, metres
    fps: float
    source: Literal["corpus", "upload"] = "corpus"
    actions: tuple[str, ...] = ()  # the actions it shows, in order (a corpus clip's action spans)


def corpus_library(split: str = "test", num_clips: int | None = None) -> list[LibraryClip]:
    """The built-in corpus' clips of one split as library entries (built and cached on first use)."""
    from keytween.data.corpus import DEFAULT_CLIPS, item_joints, load_builtin

    items = load_builtin(split, num_clips=num_clips or DEFAULT_CLIPS, workers=1)
    return [LibraryClip(f"c{int(item.name.rsplit('-', 1)[-1])}", item.captions[0].text if item.captions else item.name,
                        item_joints(item), float(item.fps), "corpus", tuple(span.label for span in item.actions))
            for item in items]  # fmt: skip


# ----------------------------------------------------------------------------------- API models
class KeyframeEntryIn(BaseModel):
    """One keyframe: a frame and any subset of joints (world metres), optionally a facing."""

    model_config = REQUEST
    frame: WholeNumber = Field(ge=0, lt=MAX_FRAMES, description="0-based frame, below the motion's length")
    joints: dict[JointName, Vec3] | None = Field(None, description="SMPL joint name → [x, y, z]")
    facing_deg: StrictFloat | None = Field(None, description="heading in degrees: 0 faces +Z, 90 faces +X")


class KeyframeFileIn(BaseModel):
    """A keyframe file (see docs/formats.md): world space, Y up, joints left out are free."""

    model_config = REQUEST
    format: Literal["keytween-keyframes/1"] | None = None
    fps: Annotated[StrictFloat, Field(gt=0)] | None = None
    length: Length | None = None
    units: Literal["m", "cm"] | None = None
    text: str | None = None
    keyframes: list[KeyframeEntryIn] = Field(default_factory=list)


class GenerateRequest(BaseModel):
    """Generate motions from a prompt and keyframes."""

    model_config = REQUEST
    text: str = Field("", max_length=MAX_TEXT)
    length: Length | None = Field(None, description="frames; default: the keyframe file's length")
    samples: WholeNumber = Field(1, ge=1, le=MAX_SAMPLES)
    seed: WholeNumber = Field(0, ge=0, le=2**31 - 1)
    steps: WholeNumber = Field(SamplingConfig().steps, ge=1, le=MAX_STEPS, description="DDIM steps")
    guidance_scale: StrictFloat = Field(SamplingConfig().guidance(), ge=0, le=20)
    refinement: Refinement = SamplingConfig().refinement.name
    keyframes: KeyframeFileIn | None = None


class EditRequest(BaseModel):
    """Edit one sample of a result: new keyframes, locked frame ranges [a, b), a new prompt."""

    model_config = REQUEST
    result_id: str
    sample: WholeNumber = Field(0, ge=0, lt=MAX_SAMPLES)
    keyframes: KeyframeFileIn | None = None
    locked: list[tuple[WholeNumber, WholeNumber]] = Field(default_factory=list, max_length=MAX_FRAMES,
                                                      description="frame ranges [start, end) kept exactly")  # fmt: skip
    text: str | None = Field(None, max_length=MAX_TEXT)
    steps: WholeNumber = Field(SamplingConfig().steps, ge=1, le=MAX_STEPS, description="inversion and sampling steps")
    fixed_point_iters: WholeNumber = Field(3, ge=1, le=MAX_FIXED_POINT_ITERS)
    guidance_scale: StrictFloat = Field(SamplingConfig().guidance(editing=True), ge=0, le=20)
    refinement: Refinement = SamplingConfig().refinement.name


class KeyframesChecked(BaseModel):
    """A keyframe file as the studio reads it: in metres, entries for one frame merged, with warnings."""

    keyframes: dict[str, Any] = Field(description="the file as a keyframe file in metres")
    warnings: list[str] = Field(description="full-pose keys whose bones differ from the skeleton's (met anyway)")


class ReachRequest(BaseModel):
    """A pose to move so that some joints reach targets (world metres)."""

    model_config = REQUEST
    joints: list[Vec3] = Field(min_length=22, max_length=22, description="(22, 3) the pose to start from")
    hard: dict[JointName, Vec3] = Field(description="joint name → [x, y, z] met exactly where the body reaches")
    soft: dict[JointName, Vec3] = Field(default_factory=dict, description="joint name → [x, y, z] kept near")
    facing_deg: StrictFloat | None = Field(None, description="heading in degrees to face: 0 faces +Z, 90 faces +X")
    preview: StrictBool = Field(False, description="while dragging: a quick pose near the answer (every target "
                                "soft, one step from the last pose reached from these joints); ask without it on "
                                "release")  # fmt: skip


class ReachOut(BaseModel):
    """The pose reached, on the starting pose's bones."""

    joints: list[list[float]] = Field(description="(22, 3) world positions, metres")
    missed: list[str] = Field(description="hard joints out of reach (missed by more than 1 mm)")


class ErrorOut(BaseModel):
    """Why a request was refused."""

    detail: str


def _keyframe_file_schema() -> dict[str, Any]:
    """keytween's keyframe file JSON schema (schemas/keyframes.schema.json), as an OpenAPI request body."""
    schema = json.loads((Path(__file__).parents[1] / "schemas" / "keyframes.schema.json").read_text())
    schema = {key: value for key, value in schema.items() if key not in ("$schema", "$id")}
    return {"requestBody": {"required": True, "content": {"application/json": {"schema": schema}}}}


KEYFRAME_FILE_BODY = _keyframe_file_schema()
ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    status: {"model": ErrorOut, "description": description}
    for status, description in ((400, "Bad input, or a Host header not on the allow-list"),
                                (403, "A state change from another site"), (404, "No such id or file"),
                                (409, "A built-in corpus clip asked for while the corpus is being built"),
                                (413, "The request body is too large"), (422, "The request does not validate"),
                                (429, "The job queue or the video renders are full"),
                                (503, "A video's render stopped before it finished"))
}  # fmt: skip


class JobOut(BaseModel):
    """Where a job stands."""

    id: str
    kind: Literal["generate", "edit"]
    state: Literal["queued", "running", "done", "failed"]
    progress: float = Field(ge=0, le=1)
    error: str | None = None
    result_id: str | None = None


class EncodedArray(BaseModel):
    """A float32 array: little-endian bytes in base64, with its shape."""

    dtype: Literal["float32"] = "float32"
    shape: list[int]
    data: str


class SampleOut(BaseModel):
    """One generated motion."""

    index: int
    frames: int
    fps: float
    joints: EncodedArray = Field(description="(frames, 22, 3) world positions, metres, Y up")
    contacts: EncodedArray | None = Field(
        None, description="(frames, 4) 1 where planted: left ankle, left toe, right ankle, right toe"
    )
    keyframes: dict[str, Any] | None = Field(None, description="the keyframes it meets, as a keyframe file")
    report: dict[str, Any] = Field(
        description="report.json's entry for the sample: keyframe errors (cm, in the "
        "joints and in the BVH), animation measures, warnings and misses (the keyframe joints the skeleton "
        "cannot meet: frame, joint or 'facing', distance in metres or radians)"
    )
    files: list[str]


class ResultOut(BaseModel):
    """A finished generation or edit."""

    id: str
    kind: Literal["generate", "edit"]
    text: str
    length: int
    fps: float
    keyframes: dict[str, Any] = Field(description="the keyframes asked for, as a keyframe file")
    locked: list[tuple[int, int]] = Field(default_factory=list)
    parent: dict[str, Any] | None = Field(None, description="for an edit: the result id and sample edited")
    settings: dict[str, Any] = Field(default_factory=dict, description="what made it: seed, steps, guidance_scale, "
                                     "refinement, seconds_taken, created (Unix time)")  # fmt: skip
    samples: list[SampleOut]
    files: list[str]


class LibraryEntry(BaseModel):
    """A library motion, without its joints."""

    id: str
    caption: str
    frames: int
    fps: float
    source: Literal["corpus", "upload"]
    actions: list[str] = Field(default_factory=list, description="the actions it shows, in order (corpus clips)")


class LibraryOut(BaseModel):
    """The library as it stands: the built-in corpus is built in the background, uploads are there at once."""

    corpus: Literal["building", "ready", "failed"] = Field(
        description="building: the corpus' clips are not listed yet (minutes the first time, then read from the cache)"
    )
    corpus_seconds: float = Field(description="seconds the corpus has been building, or took to build")
    corpus_error: str | None = Field(None, description="why the corpus could not be built")
    actions: list[str] = Field(description="the actions of the clips listed, sorted")
    clips: list[LibraryEntry] = Field(description="the corpus' clips (once built), then uploads, oldest first")


class LibraryClipOut(LibraryEntry):
    """A library motion with its joints."""

    joints: EncodedArray = Field(description="(frames, 22, 3) world positions, metres, Y up")


class LimitsOut(BaseModel):
    """The server's limits."""

    max_frames: int
    max_samples: int
    max_steps: int
    max_body_bytes: int
    max_queue: int


class InfoOut(BaseModel):
    """What the page needs to know about the model and the skeleton."""

    fps: float
    joint_names: list[str]
    parents: list[int]
    refinements: list[str]
    limits: LimitsOut


def entry_of(clip: LibraryClip) -> LibraryEntry:
    """A library clip's entry, without its joints."""
    return LibraryEntry(id=clip.id, caption=clip.caption, frames=len(clip.joints), fps=clip.fps, source=clip.source,
                        actions=list(clip.actions))  # fmt: skip


def encode_array(array: np.ndarray) -> EncodedArray:
    """An array as little-endian float32 base64."""
    data = np.ascontiguousarray(array, dtype="<f4")
    return EncodedArray(shape=list(data.shape), data=base64.b64encode(data.tobytes()).decode("ascii"))


# ----------------------------------------------------------------------------------- storage
class ResultStore:
    """Result folders under one root, addressed only by server-made ids and allow-listed names."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root).resolve()
        self.root.mkdir(parents=True, exist_ok=True)
        self._make_lock = threading.Lock()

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
            if not (isinstance(meta["samples"], int) and isinstance(meta["reports"], list)
                    and len(meta["reports"]) == meta["samples"]):  # fmt: skip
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

    def save(self, kind: str, motions: list[Motion], keyframes: Keyframes, text: str, extra: dict,
             misses: list[list] | None = None) -> str:  # fmt: skip
        """Write a new result and return its id (result.json last, so a half-written result is never seen).
        Each sample's report has the keyframe error of its BVH as the download will hold it, and warnings
        for the keyframes its skeleton cannot meet (misses: the solve's, per sample)."""
        from keytween.outputs import bvh_report, motion_report

        result_id = uuid.uuid4().hex
        folder = self.root / result_id
        folder.mkdir()
        reports = []
        for index, motion in enumerate(motions):
            motion.save(folder / f"sample_{index}.npz")
            missed = misses[index] if misses else []
            reports.append({**motion_report(motion, motion.keyframes), **bvh_report(motion, motion.keyframes),
                            "warnings": [miss.describe() for miss in missed],
                            "misses": [{"frame": miss.frame, "joint": miss.joint, "distance": miss.distance}
                                       for miss in missed]})  # fmt: skip
        length, fps = motions[0].num_frames, motions[0].fps
        keyframe_json = keyframes_to_json(keyframes, length, fps, text)
        (folder / "keyframes.json").write_text(json.dumps(keyframe_json, indent=2) + "\n")
        (folder / "report.json").write_text(json.dumps({"samples": reports, **extra}, indent=2) + "\n")
        meta = {"id": result_id, "kind": kind, "text": text, "length": length, "fps": fps, "samples": len(motions),
                "reports": reports, "created": time.time(), **extra}  # fmt: skip
        partial = folder / "result.json.partial"
        partial.write_text(json.dumps(meta, indent=2) + "\n")
        partial.replace(folder / "result.json")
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

                    partial = path.with_name(path.name + ".partial")
                    partial.write_text(format_bvh(self.sample(result_id, index)))  # type: ignore[arg-type]
                    partial.replace(path)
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
        entries = []  # (modified, bytes, paths) of each result folder, upload and job record
        for path in self.root.iterdir():
            if RESULT_ID.fullmatch(path.name) and path.is_dir() and not path.is_symlink():
                entries.append((path.stat().st_mtime, _size(path), [path]))
        uploads = self.root / "uploads"
        for meta in uploads.glob("u*.json") if uploads.is_dir() else []:
            pair = [meta, meta.with_suffix(".npz")]
            entries.append((meta.stat().st_mtime, sum(_size(p) for p in pair), pair))
        jobs = self.root / "jobs"
        records = [(p.stat().st_mtime, 0, [p]) for p in jobs.glob("*.json")] if jobs.is_dir() else []
        cutoff = time.time() - max_age_days * 86400 if max_age_days > 0 else -math.inf
        doomed = [entry for entry in entries + records if entry[0] < cutoff]
        kept = sorted((entry for entry in entries if entry[0] >= cutoff), key=lambda entry: entry[0])
        total = sum(entry[1] for entry in kept)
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


def _size(path: Path) -> int:
    """Bytes of a file, or of the files in a folder (links not followed)."""
    if path.is_symlink() or not path.exists():
        return 0
    if path.is_file():
        return path.stat().st_size
    return sum(os.lstat(os.path.join(folder, name)).st_size for folder, _, names in os.walk(path) for name in names)


@dataclass(frozen=True)
class CorpusState:
    """Where the corpus' build stands: building, ready or failed, for how long, and why it failed."""

    state: Literal["building", "ready", "failed"]
    seconds: float
    error: str | None = None


class Library:
    """Corpus clips (built in a background thread from the first request on) and uploads (kept in the
    results folder's uploads/). Uploads are listed and read while the corpus is still being built."""

    def __init__(self, source: Callable[[], list[LibraryClip]], uploads: Path,
                 max_upload_bytes: int = StudioLimits.max_upload_bytes) -> None:  # fmt: skip
        self._source = source
        self._clips: dict[str, LibraryClip] = {}
        self._lock = threading.Lock()
        self._build: threading.Thread | None = None
        self._started = self._finished = 0.0
        self._error: str | None = None
        self.uploads = uploads
        self.uploads.mkdir(parents=True, exist_ok=True)
        self.max_upload_bytes = max_upload_bytes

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
            clips = {clip.id: clip for clip in self._source()}
        except Exception:  # whatever the build raises, the library keeps answering with the uploads
            logger.exception("studio: the built-in corpus could not be built")
            clips, error = {}, "the built-in corpus could not be built (the server's log says why)"
        with self._lock:
            self._clips, self._error, self._finished = clips, error, time.monotonic()
        if error is None:
            logger.info("studio: the library's corpus is ready: %d clips in %.1f s", len(clips),
                        self._finished - self._started)  # fmt: skip

    def entries(self) -> list[LibraryClip]:
        """Every clip: the corpus' (none while it is built), then uploads (oldest first); an upload that
        cannot be read is left out."""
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
        """One clip; 404 when there is none or it cannot be read, 409 for a corpus clip while it is built."""
        missing = HTTPException(404, f"no library motion '{clip_id[:100]}'")
        if not LIBRARY_ID.fullmatch(clip_id):
            raise missing
        if clip_id.startswith("c"):
            corpus = self.corpus_state()
            if corpus.state == "building":
                raise HTTPException(409, f"the built-in corpus is still being built ({corpus.seconds:.0f} s so far); "
                                    "/api/library says when it is ready")  # fmt: skip
            with self._lock:
                clip = self._clips.get(clip_id)
            if clip is None:
                raise missing
            return clip
        meta_path, motion_path = self.uploads / f"{clip_id}.json", self.uploads / f"{clip_id}.npz"
        if not (_plain_file(meta_path) and _plain_file(motion_path)):
            raise missing
        try:
            caption = str(json.loads(meta_path.read_text())["caption"])
            motion = Motion.load(motion_path)
        except (OSError, ValueError, KeyError, TypeError):  # InputError is a ValueError
            raise HTTPException(404, f"library motion '{clip_id}' is damaged and cannot be read") from None
        return LibraryClip(clip_id, caption, motion.joints, motion.fps, "upload")

    def add(self, filename: str, content: bytes, fps: float, bvh: dict | None = None) -> LibraryClip:
        """A new upload from an .npz or .bvh file's bytes, resampled by time to `fps` if it states another
        rate; bvh: load_bvh's preset, mapping and scale for a .bvh. A .npz whose arrays hold more than
        max_upload_bytes uncompressed is refused before any is read."""
        from keytween.io import load_motion_at

        suffix = Path(filename).suffix.lower()
        if suffix not in (".npz", ".bvh"):
            raise InputError(f"upload an .npz or .bvh motion, not '{suffix[:20] or filename[:100]}'")
        bvh = {key: value for key, value in (bvh or {}).items() if value is not None}
        if bvh and suffix != ".bvh":
            raise InputError(f"{Path(filename).name}: a joint preset, mapping or scale only applies to .bvh files")
        clip_id = "u" + uuid.uuid4().hex
        with tempfile.TemporaryDirectory(dir=self.uploads) as scratch:
            path = Path(scratch) / f"upload{suffix}"
            path.write_bytes(content)
            try:
                if suffix == ".npz":
                    npz_directory(path, self.max_upload_bytes)
                motion, _ = load_motion_at(path, fps, **bvh)
            except InputError as error:
                raise InputError(str(error).replace(str(path), Path(filename).name[:100])) from None
        Motion(motion.joints, motion.fps, motion.text).save(self.uploads / f"{clip_id}.npz")
        caption = motion.text or Path(filename).name[:200]
        (self.uploads / f"{clip_id}.json").write_text(json.dumps({"caption": caption, "filename": filename[:200]}))
        return LibraryClip(clip_id, caption, motion.joints, motion.fps, "upload")


# ----------------------------------------------------------------------------------- the app
class _BodyTooLarge(Exception):
    pass


class BodyLimit:
    """ASGI middleware: answer 413 to request bodies over `limit` bytes (stated or streamed)."""

    def __init__(self, app: Any, limit: int) -> None:
        self.app, self.limit = app, limit

    async def __call__(self, scope: dict, receive: Callable, send: Callable) -> None:
        """Pass the request on, counting its body."""
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])
        stated = headers.get(b"content-length")
        if stated is not None and stated.isdigit() and int(stated) > self.limit:
            await self._refuse(send)
            return
        received = 0
        started = False

        async def counted_receive() -> dict:
            nonlocal received
            message = await receive()
            received += len(message.get("body", b""))
            if received > self.limit:
                raise _BodyTooLarge
            return message

        async def tracked_send(message: dict) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, counted_receive, tracked_send)
        except _BodyTooLarge:
            if not started:
                await self._refuse(send)

    async def _refuse(self, send: Callable) -> None:
        await refuse(send, 413, f"the request body is larger than {self.limit} bytes")


def _validation_message(error: RequestValidationError) -> str:
    """One line naming each problem of a request that did not validate."""
    parts = []
    for problem in error.errors():
        if problem.get("type") == "json_invalid":
            reason = (problem.get("ctx") or {}).get("error", "")
            parts.append(f"the request body is not valid JSON{': ' + str(reason) if reason else ''}")
            continue
        where = ".".join(str(p) for p in problem.get("loc", ()) if p != "body")
        parts.append(f"{where or 'body'}: {problem.get('msg', 'invalid')}")
    shown = MAX_PROBLEMS_SHOWN
    more = f"; and {len(parts) - shown} more" if len(parts) > shown else ""
    return "; ".join(parts[:shown]) + more or "invalid request"


def _without_paths(message: str, root: Path) -> str:
    """A message with the results folder's path (and any folders inside it) left out of file names."""
    return re.sub(re.escape(str(root)) + r"(/[^\s/:']*)*/", "", message).replace(str(root), "results")


def _keyframes(data: KeyframeFileIn | None) -> tuple[Keyframes, int | None]:
    """Keyframes and stated length of a request's keyframe file (checked by keytween.keyframe_file)."""
    if data is None:
        return Keyframes.empty(), None
    parsed = parse_keyframes(data.model_dump(exclude_none=True), "keyframes")
    return parsed.keyframes, parsed.length


def create_app(
    generator_factory: Callable[[], Any],
    results_dir: str | Path,
    limits: StudioLimits | None = None,
    library: Callable[[], list[LibraryClip]] | None = None,
    host: str | None = None,
    allow_hosts: tuple[str, ...] = (),
) -> FastAPI:
    """The studio app: `generator_factory()` makes the Generator (once, on first need), results go to
    results_dir. It answers requests for this machine, `host` (the address it listens on) and allow_hosts."""
    limits = limits or StudioLimits()
    store = ResultStore(Path(results_dir))
    clips = Library(library or corpus_library, store.root / "uploads", limits.max_upload_bytes)
    jobs = JobQueue(limits.max_queue, store.root / "jobs")
    renders = RenderPool(limits.render_workers, limits.max_waiting_renders)

    def prune() -> None:
        store.prune(limits.max_disk_bytes, limits.max_age_days)

    prune()
    model_lock = threading.Lock()
    loaded: list[Any] = []

    def generator() -> Any:
        with model_lock:
            if not loaded:
                loaded.append(generator_factory())
            return loaded[0]

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        yield
        jobs.close()
        renders.close()

    # FastAPIOffline: FastAPI with /docs' Swagger UI served from the package, not from a CDN. No /redoc: the
    # bundled ReDoc still fetches its logo from a CDN.
    app = FastAPIOffline(title="keytween studio", version="1", description="Text- and keyframe-guided motion "
                         "generation.", lifespan=lifespan, responses=ERROR_RESPONSES, redoc_url=None)  # fmt: skip
    app.state.jobs, app.state.store, app.state.library, app.state.limits = jobs, store, clips, limits
    app.add_middleware(BodyLimit, limit=limits.max_body_bytes)
    app.add_middleware(RequestGuard, hosts=allowed_hosts(host, allow_hosts))  # added last: runs first

    def job_out(job: Job) -> JobOut:
        error = None if job.error is None else _without_paths(job.error, store.root)
        return JobOut(id=job.id, kind=job.kind, state=job.state, progress=round(job.progress, 4), error=error,
                      result_id=job.result_id)  # fmt: skip

    @app.exception_handler(InputError)
    async def input_error(request: Request, error: InputError) -> JSONResponse:
        return JSONResponse({"detail": _without_paths(str(error), store.root)}, status_code=400)

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, error: RequestValidationError) -> JSONResponse:
        return JSONResponse({"detail": _validation_message(error)}, status_code=422)

    def submit(kind: str, work: Callable[[Callable[[float], None]], str]) -> JobOut:
        prune()
        try:
            return job_out(jobs.submit(kind, work))
        except QueueFull as error:
            raise HTTPException(429, str(error)) from None

    def check_steps(steps: int, samples: int = 1) -> None:
        if steps > limits.max_steps:
            raise InputError(f"steps must be at most {limits.max_steps}, got {steps}")
        if samples > limits.max_samples:
            raise InputError(f"samples must be at most {limits.max_samples}, got {samples}")

    @app.get("/api/info", response_model=InfoOut)
    def info() -> InfoOut:
        """The model's frame rate and maximum length, the skeleton, the limits."""
        model = generator()
        return InfoOut(fps=model.fps, joint_names=list(JOINT_NAMES), parents=list(PARENTS),
                       refinements=list(REFINEMENT_MODES),
                       limits=LimitsOut(max_frames=model.max_frames, max_samples=limits.max_samples,
                                        max_steps=limits.max_steps, max_body_bytes=limits.max_body_bytes,
                                        max_queue=limits.max_queue))  # fmt: skip

    @app.post("/api/keyframes/check", response_model=KeyframesChecked, openapi_extra=KEYFRAME_FILE_BODY)
    def check_keyframes(data: Any = Body(..., description="a keyframe file (docs/formats.md)")) -> KeyframesChecked:  # noqa: B008
        """Read a keyframe file the way generate and edit will (nothing is stored)."""
        parsed = parse_keyframes(data, "the keyframe file")
        if parsed.length is not None and parsed.length > generator().max_frames:
            raise InputError(f"the keyframe file's length of {parsed.length} frames exceeds this model's maximum "
                             f"of {generator().max_frames}")  # fmt: skip
        return KeyframesChecked(keyframes=keyframes_to_json(parsed.keyframes, parsed.length, parsed.fps, parsed.text),
                                warnings=warn_bone_lengths(parsed.keyframes, "the keyframe file"))  # fmt: skip

    @app.post("/api/pose/reach", response_model=ReachOut)
    def pose_reach(request: ReachRequest) -> JSONResponse:
        """Move a pose so that its hard joints reach their targets: the skeleton solve's IK (reach_pose)."""
        started = time.perf_counter()
        reached = reach(request.joints, request.hard, request.soft, request.facing_deg, request.preview)
        took = f"reach;dur={(time.perf_counter() - started) * 1000:.1f}"
        # Answered as it is (ReachOut's shape), not validated again: a drag asks for dozens a second.
        return JSONResponse({"joints": np.round(reached.joints, 6).tolist(), "missed": reached.missed},
                            headers={"Server-Timing": took})  # fmt: skip

    @app.post("/api/generate", response_model=JobOut, status_code=202)
    def generate(request: GenerateRequest) -> JobOut:
        """Queue a generation; poll /api/jobs/{id}."""
        check_steps(request.steps, request.samples)
        keyframes, stated_length = _keyframes(request.keyframes)
        length = request.length or stated_length
        if length is None:
            if not len(keyframes):
                raise InputError("give a length (frames) or keyframes to take it from")
            length = int(keyframes.frames.max()) + 1
        model = generator()
        if length > model.max_frames:
            raise InputError(f"a length of {length} frames exceeds this model's maximum of {model.max_frames}")
        keyframes.check_length(length)
        text = request.text

        sampling = SamplingConfig(steps=request.steps, guidance_scale=request.guidance_scale,
                                  refinement=request.refinement)  # fmt: skip

        def work(report: Callable[[float], None]) -> str:
            result = model.generate(text, keyframes if len(keyframes) else None, length=length,
                                    num_samples=request.samples, seed=request.seed, sampling=sampling,
                                    progress=lambda done, total: report(done / total))  # fmt: skip
            extra = {"seed": request.seed, "steps": request.steps, "guidance_scale": request.guidance_scale,
                     "refinement": request.refinement, "seconds_taken": round(result.info.seconds, 3)}  # fmt: skip
            return store.save("generate", list(result.motions), keyframes, text, extra, result.info.misses)

        return submit("generate", work)

    @app.post("/api/edit", response_model=JobOut, status_code=202)
    def edit(request: EditRequest) -> JobOut:
        """Queue an edit of one sample of a result; poll /api/jobs/{id}."""
        from keytween.pipeline import merge_keyframes

        check_steps(request.steps)
        source = store.motion(request.result_id, request.sample)
        keyframes, _ = _keyframes(request.keyframes)
        locked = [(int(a), int(b)) for a, b in request.locked]
        merge_keyframes(source, keyframes, locked)  # refuses bad ranges and overlaps now, not in the worker
        text = request.text if request.text is not None else (source.text or "")
        model = generator()

        sampling = SamplingConfig(steps=request.steps, guidance_scale=request.guidance_scale,
                                  refinement=request.refinement)  # fmt: skip

        def work(report: Callable[[float], None]) -> str:
            result = model.edit(source, keyframes if len(keyframes) else None, text=text, locked=locked,
                                sampling=sampling, fixed_point_iters=request.fixed_point_iters,
                                progress=lambda done, total: report(done / total))  # fmt: skip
            extra = {"parent": {"result_id": request.result_id, "sample": request.sample}, "locked": locked,
                     "steps": request.steps, "refinement": request.refinement,
                     "seconds_taken": round(result.info.seconds, 3)}  # fmt: skip
            return store.save("edit", [result.motion], keyframes, text, extra, result.info.misses)

        return submit("edit", work)

    @app.get("/api/jobs/{job_id}", response_model=JobOut)
    def job(job_id: str, wait: float = Query(0.0, ge=0.0, le=MAX_JOB_WAIT)) -> JobOut:
        """A job's state, progress (0..1), error and result id; with `wait`, answered as soon as the job
        finishes or after that many seconds (a page polling so sees the end at once, not a poll later)."""
        found = jobs.wait(job_id, wait) if wait else jobs.get(job_id)
        if found is None:
            raise HTTPException(404, f"no job '{job_id}'")
        return job_out(found)

    @app.get("/api/results/{result_id}", response_model=ResultOut)
    def result(result_id: str) -> ResultOut:
        """A result's samples: joints, keyframes, report metrics and file names."""
        meta = store.meta(result_id)
        folder = store.folder(result_id)
        samples = []
        for index in range(meta["samples"]):
            motion = store.sample(result_id, index)
            kept = None if motion.keyframes is None else keyframes_to_json(motion.keyframes, motion.num_frames)
            contacts = None if motion.contacts is None else encode_array(motion.contacts)
            samples.append(SampleOut(index=index, frames=motion.num_frames, fps=motion.fps,
                                     joints=encode_array(motion.joints), contacts=contacts, keyframes=kept,
                                     report=meta["reports"][index],
                                     files=[f"sample_{index}.{kind}" for kind in ("npz", "bvh", "mp4")]))  # fmt: skip
        try:
            return ResultOut(id=result_id, kind=meta["kind"], text=meta["text"], length=meta["length"],
                             fps=meta["fps"], keyframes=json.loads((folder / "keyframes.json").read_text()),
                             locked=[tuple(r) for r in meta.get("locked", [])], parent=meta.get("parent"),
                             settings={key: meta[key] for key in RESULT_SETTINGS if key in meta},
                             samples=samples, files=store.file_names(meta["samples"]))  # fmt: skip
        except (OSError, ValueError, KeyError, TypeError):  # pydantic's ValidationError is a ValueError
            raise HTTPException(404, f"result '{result_id}' is damaged and cannot be read") from None

    @app.get("/api/results/{result_id}/files/{name}", response_class=FileResponse)
    async def result_file(result_id: str, name: str) -> FileResponse:
        """Download sample_<i>.npz / .bvh / .mp4 (made on demand), keyframes.json or report.json."""
        path, index = await run_in_threadpool(store.file, result_id, name)
        if not path.exists():  # a video not rendered yet: drawn in a worker, so other downloads need not wait
            motion = await run_in_threadpool(store.sample, result_id, index)
            try:
                await renders.render(motion, path)
            except RendersBusy as error:
                raise HTTPException(429, str(error)) from None
            except RenderFailed as error:
                raise HTTPException(503, str(error)) from None
            path = await run_in_threadpool(store.made, result_id, path)
        return FileResponse(path, media_type=MEDIA_TYPES[path.suffix], filename=f"keytween-{result_id[:8]}-{name}")

    @app.get("/api/library", response_model=LibraryOut)
    def library_list(wait: float = Query(0.0, ge=0.0, le=MAX_JOB_WAIT)) -> LibraryOut:
        """Motions to take keyframes from: built-in corpus test clips and uploads. Answered at once: the
        first request starts building the corpus in the background, and its clips are listed once it is
        ready (`corpus`); uploads are listed meanwhile. With `wait`, answered as soon as the build is over
        or after that many seconds."""
        corpus = clips.wait(wait) if wait else clips.corpus_state()
        entries = [entry_of(clip) for clip in clips.entries()]
        return LibraryOut(corpus=corpus.state, corpus_seconds=round(corpus.seconds, 1), corpus_error=corpus.error,
                          actions=sorted({action for entry in entries for action in entry.actions}),
                          clips=entries)  # fmt: skip

    @app.get("/api/library/{clip_id}", response_model=LibraryClipOut)
    def library_clip(clip_id: str) -> LibraryClipOut:
        """One library motion with its joints (409 for a corpus clip while the corpus is being built)."""
        clip = clips.get(clip_id)
        return LibraryClipOut(**entry_of(clip).model_dump(), joints=encode_array(clip.joints))

    @app.post("/api/upload", response_model=LibraryEntry, status_code=201)
    def upload(
        file: UploadFile = File(..., description="an .npz (keytween) or .bvh motion"),  # noqa: B008
        # Not nullable in the schema (a form cannot send null), though left out they are None.
        bvh_preset: BvhPreset = Form(None, description="joint names of a .bvh"),  # noqa: B008
        bvh_mapping: str = Form(None, description='a JSON object, e.g. {"pelvis": "Hips", ...}', max_length=20000),
        bvh_scale: str = Form(None, description="length unit of a .bvh: m, cm, mm, in, ft or metres per unit"),
    ) -> LibraryEntry:
        """Add an uploaded motion to the library (resampled by time to the model's frame rate)."""
        if bvh_preset is not None and bvh_preset not in BVH_PRESETS:
            raise InputError(f"unknown bvh_preset '{bvh_preset}'; choose one of {', '.join(BVH_PRESETS)}")
        mapping = None
        if bvh_mapping:
            try:
                mapping = json.loads(bvh_mapping)
            except ValueError:
                raise InputError("bvh_mapping is not valid JSON") from None
            if not isinstance(mapping, dict):
                raise InputError("bvh_mapping must be a JSON object from our joint names to BVH joint names")
        bvh = {"preset": bvh_preset, "mapping": mapping, "scale": scale_of(bvh_scale, "bvh_scale")}
        prune()
        clip = clips.add(file.filename or "upload", file.file.read(), generator().fps, bvh)
        return entry_of(clip)

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC_DIR / "index.html", headers={"Cache-Control": "no-cache"})

    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    return app
