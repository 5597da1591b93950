"""The studio's HTTP API, on four routers: the motion tools (info, keyframe check, reach), jobs (generate,
edit, their state), results (samples and downloads) and the library (clips, uploads). Every route
reads the studio's parts from `app.state.studio` (state.StudioDep)."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from fastapi import APIRouter, Body, File, Form, HTTPException, Query, UploadFile
from fastapi.responses import FileResponse, JSONResponse
from starlette.concurrency import run_in_threadpool

from keytween.errors import InputError
from keytween.files import parse_json
from keytween.geometry import across_weights, body_headings
from keytween.keyframe_file import keyframes_to_json, parse_keyframes, warn_bone_lengths
from keytween.motion import Keyframes
from keytween.sampling import REFINEMENT_MODES, SamplingConfig
from keytween.skeleton import JOINT_NAMES, PARENTS
from keytween.solve import choose_skeleton
from keytween.solve.plausible import check_keys as plausibility_check
from keytween.studio.posing import reach
from keytween.studio.renders import RenderFailed, RendersBusy
from keytween.studio.schemas import (
    KEYFRAME_FILE_BODY,
    BvhPreset,
    EditRequest,
    GenerateRequest,
    InfoOut,
    JobOut,
    KeyframeFileIn,
    KeyframesChecked,
    LibraryClipOut,
    LibraryEntry,
    LibraryOut,
    LimitsOut,
    ReachOut,
    ReachRequest,
    ResultOut,
    SampleOut,
    encode_array,
    entry_of,
    sampling_defaults,
)
from keytween.studio.state import StudioDep, StudioLimits
from keytween.units import BVH_PRESETS, scale_of

MAX_JOB_WAIT = 10.0  # seconds a poll of a job (or of the library's corpus) may wait for it to finish
MEDIA_TYPES = {".npz": "application/octet-stream", ".bvh": "text/plain", ".mp4": "video/mp4",
               ".json": "application/json"}  # fmt: skip
RESULT_SETTINGS = ("seed", "steps", "guidance_scale", "refinement", "seconds_taken", "created")


def _keyframes(data: KeyframeFileIn | None) -> tuple[Keyframes, int | None]:
    """Keyframes and stated length of a request's keyframe file (checked by keytween.keyframe_file)."""
    if data is None:
        return Keyframes.empty(), None
    parsed = parse_keyframes(data.model_dump(exclude_none=True), "keyframes")
    return parsed.keyframes, parsed.length


def _check_steps(limits: StudioLimits, steps: int, samples: int = 1) -> None:
    if steps > limits.max_steps:
        raise InputError(f"steps must be at most {limits.max_steps}, got {steps}")
    if samples > limits.max_samples:
        raise InputError(f"samples must be at most {limits.max_samples}, got {samples}")


def _sampling(request: GenerateRequest | EditRequest) -> SamplingConfig:
    """The sampling settings a generate or edit request asks for."""
    return SamplingConfig(steps=request.steps, guidance_scale=request.guidance_scale, refinement=request.refinement)


motion_routes = APIRouter()


@motion_routes.get("/api/info", response_model=InfoOut)
def info(studio: StudioDep) -> InfoOut:
    """The model's frame rate and maximum length, the skeleton, the limits."""
    model = studio.generator()
    return InfoOut(
        fps=model.fps,
        joint_names=list(JOINT_NAMES),
        parents=list(PARENTS),
        heading_weights=across_weights().tolist(),
        refinements=list(REFINEMENT_MODES),
        limits=LimitsOut(
            max_frames=model.max_frames,
            max_samples=studio.limits.max_samples,
            max_steps=studio.limits.max_steps,
            max_body_bytes=studio.limits.max_body_bytes,
            max_queue=studio.limits.max_queue,
        ),
        defaults=sampling_defaults(),
    )


@motion_routes.post("/api/keyframes/check", response_model=KeyframesChecked, openapi_extra=KEYFRAME_FILE_BODY)
def check_keyframes(
    studio: StudioDep,
    data: Any = Body(..., description="a keyframe file (docs/formats.md)"),  # noqa: B008
) -> KeyframesChecked:
    """Read a keyframe file the way generate and edit will (nothing is stored)."""
    parsed = parse_keyframes(data, "the keyframe file")
    if parsed.length is not None and parsed.length > studio.generator().max_frames:
        raise InputError(
            f"the keyframe file's length of {parsed.length} frames exceeds this model's maximum "
            f"of {studio.generator().max_frames}"
        )
    fps = parsed.fps or studio.generator().fps
    implausible = plausibility_check(
        parsed.keyframes, choose_skeleton(parsed.keyframes), fps, parsed.length, parsed.text
    )
    return KeyframesChecked(
        keyframes=keyframes_to_json(parsed.keyframes, parsed.length, parsed.fps, parsed.text),
        warnings=warn_bone_lengths(parsed.keyframes, "the keyframe file") + [w.describe() for w in implausible],
        implausible=[w.to_dict() for w in implausible],
    )


@motion_routes.post("/api/pose/reach", response_model=ReachOut)
def pose_reach(studio: StudioDep, request: ReachRequest) -> JSONResponse:
    """Move a pose so that its hard joints reach their targets: the skeleton solve's IK (reach_pose)."""
    started = time.perf_counter()
    reached = reach(request.joints, request.hard, request.soft, request.facing_deg, request.preview)
    took = f"reach;dur={(time.perf_counter() - started) * 1000:.1f}"
    # Answered as it is (ReachOut's shape), not validated again: a drag asks for dozens a second.
    return JSONResponse(
        {"joints": np.round(reached.joints, 6).tolist(), "missed": reached.missed}, headers={"Server-Timing": took}
    )


job_routes = APIRouter()


@job_routes.post("/api/generate", response_model=JobOut, status_code=202)
def generate(studio: StudioDep, request: GenerateRequest) -> JobOut:
    """Queue a generation; poll /api/jobs/{id}."""
    _check_steps(studio.limits, request.steps, request.samples)
    keyframes, stated_length = _keyframes(request.keyframes)
    length = request.length or stated_length
    if length is None:
        if not len(keyframes):
            raise InputError("give a length (frames) or keyframes to take it from")
        length = int(keyframes.frames.max()) + 1
    model = studio.generator()
    if length > model.max_frames:
        raise InputError(f"a length of {length} frames exceeds this model's maximum of {model.max_frames}")
    keyframes.check_length(length)
    text = request.text
    key_warnings = [
        w.to_dict() for w in plausibility_check(keyframes, choose_skeleton(keyframes), model.fps, length, text)
    ]

    sampling = _sampling(request)

    def work(report: Callable[[float], None]) -> str:
        result = model.generate(
            text,
            keyframes if len(keyframes) else None,
            length=length,
            num_samples=request.samples,
            seed=request.seed,
            sampling=sampling,
            progress=lambda done, total: report(done / total),
            interpolation_floor=request.interpolation_floor,
        )
        extra = {
            "seed": request.seed,
            "steps": request.steps,
            "guidance_scale": request.guidance_scale,
            "refinement": request.refinement,
            "seconds_taken": round(result.info.seconds, 3),
            "keyframe_warnings": key_warnings,
            "interpolation_floor": result.info.floor_report(),
        }
        return studio.store.save("generate", list(result.motions), keyframes, text, extra, result.info.misses)

    # Its network calls are shared with the other generations running (both guidance branches: 2 rows a sample).
    return studio.submit("generate", work, rows=2 * request.samples)


@job_routes.post("/api/edit", response_model=JobOut, status_code=202)
def edit(studio: StudioDep, request: EditRequest) -> JobOut:
    """Queue an edit of one sample of a result; poll /api/jobs/{id}."""
    from keytween.pipeline.edit_plan import plan_edit

    _check_steps(studio.limits, request.steps)
    source = studio.store.motion(request.result_id, request.sample)
    keyframes, _ = _keyframes(request.keyframes)
    locked = [(int(a), int(b)) for a, b in request.locked]
    text = request.text if request.text is not None else (source.text or "")
    # Refuses bad ranges, overlaps and unknown keys to drop now, not in the worker.
    plan_edit(source, keyframes, locked, text != (source.text or ""), request.text_range, request.window,
              request.drop_keys)  # fmt: skip
    model = studio.generator()
    character = source.skeleton or choose_skeleton(keyframes)
    key_warnings = [
        w.to_dict() for w in plausibility_check(keyframes, character, source.fps, source.num_frames, policy=False)
    ]

    sampling = _sampling(request)

    def work(report: Callable[[float], None]) -> str:
        result = model.edit(
            source,
            keyframes if len(keyframes) else None,
            text=text,
            locked=locked,
            sampling=sampling,
            fixed_point_iters=request.fixed_point_iters,
            progress=lambda done, total: report(done / total),
            mode=request.mode,
            window=request.window,
            text_range=request.text_range,
            drop_keys=request.drop_keys,
        )
        extra = {
            "parent": {"result_id": request.result_id, "sample": request.sample},
            "locked": locked,
            "edit": {"mode": request.mode, "window_s": request.window, **result.info.edit.summary()},
            "steps": request.steps,
            "refinement": request.refinement,
            "seconds_taken": round(result.info.seconds, 3),
            "keyframe_warnings": key_warnings,
        }
        return studio.store.save("edit", [result.motion], keyframes, text, extra, result.info.misses)

    return studio.submit("edit", work)


@job_routes.get("/api/jobs/{job_id}", response_model=JobOut)
def job(studio: StudioDep, job_id: str, wait: float = Query(0.0, ge=0.0, le=MAX_JOB_WAIT)) -> JobOut:
    """A job's state, progress (0..1), error and result id; with `wait`, answered as soon as the job
    finishes or after that many seconds (a page polling so sees the end at once, not a poll later)."""
    found = studio.jobs.wait(job_id, wait) if wait else studio.jobs.get(job_id)
    if found is None:
        raise HTTPException(404, f"no job '{job_id}'")
    return studio.job_out(found)


result_routes = APIRouter()


@result_routes.get("/api/results/{result_id}", response_model=ResultOut)
def result(studio: StudioDep, result_id: str) -> ResultOut:
    """A result's samples: joints, keyframes, report metrics and file names."""
    meta = studio.store.meta(result_id)
    folder = studio.store.folder(result_id)
    samples = []
    for index in range(meta["samples"]):
        motion = studio.store.sample(result_id, index)
        kept = None if motion.keyframes is None else keyframes_to_json(motion.keyframes, motion.num_frames)
        contacts = None if motion.contacts is None else encode_array(motion.contacts)
        samples.append(
            SampleOut(
                index=index,
                frames=motion.num_frames,
                fps=motion.fps,
                joints=encode_array(motion.joints),
                headings_deg=encode_array(np.degrees(body_headings(motion.joints.astype(np.float64)))),
                contacts=contacts,
                keyframes=kept,
                report=meta["reports"][index],
                files=[f"sample_{index}.{kind}" for kind in ("npz", "bvh", "mp4")],
            )
        )
    try:
        return ResultOut(
            id=result_id,
            kind=meta["kind"],
            text=meta["text"],
            length=meta["length"],
            fps=meta["fps"],
            keyframes=json.loads((folder / "keyframes.json").read_text()),
            locked=[tuple(r) for r in meta.get("locked", [])],
            parent=meta.get("parent"),
            edit=meta.get("edit"),
            settings={key: meta[key] for key in RESULT_SETTINGS if key in meta},
            interpolation_floor=meta.get("interpolation_floor", []),
            samples=samples,
            files=studio.store.file_names(meta["samples"]),
        )
    except (OSError, ValueError, KeyError, TypeError):  # pydantic's ValidationError is a ValueError
        raise HTTPException(404, f"result '{result_id}' is damaged and cannot be read") from None


@result_routes.get("/api/results/{result_id}/files/{name}", response_class=FileResponse)
async def result_file(studio: StudioDep, result_id: str, name: str) -> FileResponse:
    """Download sample_<i>.npz / .bvh / .mp4 (made on demand), keyframes.json or report.json."""
    path, index = await run_in_threadpool(studio.store.file, result_id, name)
    if not path.exists():  # a video not rendered yet: drawn in a worker, so other downloads need not wait
        motion = await run_in_threadpool(studio.store.sample, result_id, index)
        try:
            await studio.renders.render(motion, path)
        except RendersBusy as error:
            raise HTTPException(429, str(error)) from None
        except RenderFailed as error:
            raise HTTPException(503, str(error)) from None
        path = await run_in_threadpool(studio.store.made, result_id, path)
    return FileResponse(path, media_type=MEDIA_TYPES[path.suffix], filename=f"keytween-{result_id[:8]}-{name}")


library_routes = APIRouter()


@library_routes.get("/api/library", response_model=LibraryOut)
def library_list(studio: StudioDep, wait: float = Query(0.0, ge=0.0, le=MAX_JOB_WAIT)) -> LibraryOut:
    """Motions to take keyframes from: built-in corpus test clips and uploads. Answered at once: the
    first request starts building the corpus in the background, and its clips are listed once it is
    ready (`corpus`); uploads are listed meanwhile. With `wait`, answered as soon as the build is over
    or after that many seconds."""
    corpus = studio.library.wait(wait) if wait else studio.library.corpus_state()
    entries = [entry_of(clip) for clip in studio.library.entries()]
    return LibraryOut(
        corpus=corpus.state,
        corpus_seconds=round(corpus.seconds, 1),
        corpus_error=corpus.error,
        actions=sorted({action for entry in entries for action in entry.actions}),
        clips=entries,
    )


@library_routes.get("/api/library/{clip_id}", response_model=LibraryClipOut)
def library_clip(studio: StudioDep, clip_id: str) -> LibraryClipOut:
    """One library motion with its joints (409 for a corpus clip while the corpus is being built)."""
    clip = studio.library.get(clip_id)
    return LibraryClipOut(**entry_of(clip).model_dump(), joints=encode_array(clip.joints))


@library_routes.post("/api/upload", response_model=LibraryEntry, status_code=201)
def upload(
    studio: StudioDep,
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
        mapping = parse_json(bvh_mapping, "bvh_mapping")
        if not isinstance(mapping, dict):
            raise InputError("bvh_mapping must be a JSON object from our joint names to BVH joint names")
    bvh = {"preset": bvh_preset, "mapping": mapping, "scale": scale_of(bvh_scale, "bvh_scale")}
    studio.prune()
    clip = studio.library.add(file.filename or "upload", file.file.read(), studio.generator().fps, bvh)
    return entry_of(clip)


ROUTERS = (motion_routes, job_routes, result_routes, library_routes)
