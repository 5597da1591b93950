"""The studio API's request and response models (pydantic), read strictly and published in its OpenAPI
schema, and the helpers that fill them."""

from __future__ import annotations

import base64
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, StrictBool, StrictFloat

from keytween.defaults import EDIT_MODES
from keytween.limits import MAX_FRAMES
from keytween.sampling import REFINEMENT_MODES, SamplingConfig
from keytween.settings import spec
from keytween.settings.keyframes import JointName, KeyframeFileIn, WholeNumber, file_schema, whole_number
from keytween.settings.run import STUDIO, EditSettings, GenerateSettings
from keytween.studio.store import LibraryClip
from keytween.units import BVH_PRESETS

# The library's sampling defaults, which requests that leave a setting out get.
DEFAULTS = SamplingConfig()
# The studio's caps: the STUDIO profile of the same settings the command line reads (keytween.settings.run).
STEPS = STUDIO.spec(SamplingConfig, "steps")
SAMPLES = STUDIO.spec(GenerateSettings, "samples")
MAX_SAMPLES = int(SAMPLES.setting.high)
MAX_STEPS = int(STEPS.setting.high)
MAX_TEXT = int(spec(GenerateSettings, "text").setting.max_length)
# Every mode the library has (the studio listed seven in /api/info and accepted five).
Refinement = Literal[REFINEMENT_MODES]  # type: ignore[valid-type]
EditMode = Literal[EDIT_MODES]  # type: ignore[valid-type]
Vec3 = Annotated[list[StrictFloat], Field(min_length=3, max_length=3, description="[x, y, z] metres")]
BvhPreset = Literal[BVH_PRESETS]  # type: ignore[valid-type]
# Requests are read strictly: a number is a JSON number (not true or "5"), an unknown field is refused (422), as
# the published schema says; a typo'd field would otherwise be ignored without a word.
REQUEST = ConfigDict(extra="forbid")
# The settings of a request: the same fields (default, bound, help) as the command line's options.
Length = Annotated[int, Field(**spec(GenerateSettings, "length").pydantic_bounds()), BeforeValidator(whole_number)]


# ----------------------------------------------------------------------------------- API models
class GenerateRequest(BaseModel):
    """Generate motions from a prompt and keyframes."""

    model_config = REQUEST
    text: str = spec(GenerateSettings, "text").pydantic_field("")
    length: Length | None = Field(None, description="frames; default: the keyframe file's length")
    samples: WholeNumber = SAMPLES.pydantic_field()
    seed: WholeNumber = spec(GenerateSettings, "seed").pydantic_field()
    steps: WholeNumber = STEPS.pydantic_field()
    guidance_scale: StrictFloat = STUDIO.spec(SamplingConfig, "guidance_scale").pydantic_field(DEFAULTS.guidance())
    refinement: Refinement = spec(SamplingConfig, "refinement").pydantic_field(DEFAULTS.refinement.name)
    interpolation_floor: StrictBool = spec(GenerateSettings, "interpolation_floor").pydantic_field()
    keyframes: KeyframeFileIn | None = None


class EditRequest(BaseModel):
    """Edit one sample of a result: new keyframes, locked frame ranges [a, b), a new prompt."""

    model_config = REQUEST
    result_id: str
    sample: WholeNumber = Field(0, ge=0, lt=MAX_SAMPLES, description="which sample of the result")
    keyframes: KeyframeFileIn | None = None
    locked: list[tuple[WholeNumber, WholeNumber]] = Field(
        default_factory=list, max_length=MAX_FRAMES, description="frame ranges [start, end) kept exactly"
    )
    text: str | None = spec(GenerateSettings, "text").pydantic_field()
    steps: WholeNumber = STEPS.pydantic_field()
    fixed_point_iters: WholeNumber = spec(EditSettings, "fixed_point_iters").pydantic_field()
    guidance_scale: StrictFloat = STUDIO.spec(SamplingConfig, "guidance_scale").pydantic_field(
        DEFAULTS.guidance(editing=True)
    )
    refinement: Refinement = spec(SamplingConfig, "refinement").pydantic_field(DEFAULTS.refinement.name)
    mode: EditMode = spec(EditSettings, "mode").pydantic_field()
    window: StrictFloat = spec(EditSettings, "window").pydantic_field()
    text_range: tuple[WholeNumber, WholeNumber] | None = Field(
        None, description="frames [start, end) where a new text applies (default: the whole clip)"
    )
    drop_keys: list[WholeNumber] = Field(
        default_factory=list, max_length=MAX_FRAMES, description="frames of the source's keys to remove (others kept)"
    )


class KeyWarningOut(BaseModel):
    """An implausible key (keytween.plausibility.KeyWarning)."""

    kind: Literal["reach", "height", "floor", "speed", "acceleration", "facing"]
    joint: str
    frame: int
    value: float = Field(description="what the keys ask for, in `unit`")
    limit: float = Field(description="what a human body with this skeleton does at most (or, for a rigid pair, at)")
    unit: str
    excess: float = Field(description="by how much the keys pass the limit, in `unit`")
    message: str
    other_joint: str | None = Field(None, description="the key it conflicts with: joint")
    other_frame: int | None = Field(None, description="the key it conflicts with: frame")
    missed_joint: str | None = Field(None, description="the key the solve misses (the policy for implausible keys)")
    missed_frame: int | None = Field(None, description="the frame of the key the solve misses")
    missed_by: float | None = Field(None, description="by how much the solve misses it (m; radians for a facing)")


class KeyframesChecked(BaseModel):
    """A keyframe file as the studio reads it: in metres, entries for one frame merged, with warnings."""

    keyframes: dict[str, Any] = Field(description="the file as a keyframe file in metres")
    warnings: list[str] = Field(
        description="full-pose keys whose bones differ from the skeleton's, and every implausible key's message "
        "(all met anyway, or missed as closely as the body allows)"
    )
    implausible: list[KeyWarningOut] = Field(
        default_factory=list, description="the plausibility check of the keys (the one generate runs)"
    )


class ReachRequest(BaseModel):
    """A pose to move so that some joints reach targets (world metres)."""

    model_config = REQUEST
    joints: list[Vec3] = Field(min_length=22, max_length=22, description="(22, 3) the pose to start from")
    hard: dict[JointName, Vec3] = Field(description="joint name → [x, y, z] met exactly where the body reaches")
    soft: dict[JointName, Vec3] = Field(default_factory=dict, description="joint name → [x, y, z] kept near")
    facing_deg: StrictFloat | None = Field(None, description="heading in degrees to face: 0 faces +Z, 90 faces +X")
    preview: StrictBool = Field(
        False,
        description="while dragging: a quick pose near the answer (every target "
        "soft, one step from the last pose reached from these joints); ask without it on "
        "release",
    )


class ReachOut(BaseModel):
    """The pose reached, on the starting pose's bones."""

    joints: list[list[float]] = Field(description="(22, 3) world positions, metres")
    missed: list[str] = Field(description="hard joints out of reach (missed by more than 1 mm)")


class ErrorOut(BaseModel):
    """Why a request was refused."""

    detail: str


def _inlined(schema: Any, definitions: dict[str, Any]) -> Any:
    """schema with each "$ref" to one of its own definitions replaced by that definition (an OpenAPI body
    cannot refer to the JSON Schema's $defs)."""
    if isinstance(schema, dict):
        reference = schema.get("$ref", "")
        if reference.startswith("#/$defs/"):
            return _inlined(definitions[reference.removeprefix("#/$defs/")], definitions)
        return {key: _inlined(value, definitions) for key, value in schema.items()}
    if isinstance(schema, list):
        return [_inlined(value, definitions) for value in schema]
    return schema


def _keyframe_file_schema() -> dict[str, Any]:
    """keytween's keyframe file JSON schema (keytween.settings.keyframes), as an OpenAPI request body."""
    schema = {key: value for key, value in file_schema().items() if key not in ("$schema", "$id")}
    schema = _inlined(schema, schema.pop("$defs", {}))
    return {"requestBody": {"required": True, "content": {"application/json": {"schema": schema}}}}


KEYFRAME_FILE_BODY = _keyframe_file_schema()
ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    status: {"model": ErrorOut, "description": description}
    for status, description in (
        (400, "Bad input, or a Host header not on the allow-list"),
        (403, "A state change, or an API request, from another site"),
        (404, "No such id or file"),
        (409, "A built-in corpus clip asked for while the corpus is being built"),
        (413, "The request body is too large"),
        (422, "The request does not validate"),
        (429, "The job queue or the video renders are full"),
        (503, "A video's render stopped before it finished"),
        (507, "No room for it: the studio's disk quota, or the disk itself"),
    )
}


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
    headings_deg: EncodedArray = Field(
        description="(frames,) the body's heading per frame, degrees (0 faces +Z, 90 faces +X), by the one heading "
        "rule (keytween.geometry.body_headings)"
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
    edit: dict[str, Any] | None = Field(
        None,
        description="for an edit: its mode, window_s, the source's keys kept, dropped and changed (frames), the "
        "windows [start, end) it may change, the locked ranges and the text's range",
    )
    settings: dict[str, Any] = Field(
        default_factory=dict,
        description="what made it: seed, steps, guidance_scale, refinement, seconds_taken, created (Unix time)",
    )
    interpolation_floor: list[dict[str, Any]] = Field(
        default_factory=list,
        description="per sample, the interpolation floor's check (held_frames, model_cm, interpolation_cm, chosen); "
        "empty where it did not run",
    )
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


class DefaultsOut(BaseModel):
    """The sampling settings a request that leaves them out gets: the library's and the CLI's
    (keytween.defaults, through SamplingConfig)."""

    steps: int
    guidance_scale: float
    edit_guidance_scale: float
    refinement: str
    timestep_spacing: str


def sampling_defaults() -> DefaultsOut:
    """DEFAULTS as the page shows them."""
    return DefaultsOut(
        steps=DEFAULTS.steps,
        guidance_scale=DEFAULTS.guidance(),
        edit_guidance_scale=DEFAULTS.guidance(editing=True),
        refinement=DEFAULTS.refinement.name,
        timestep_spacing=DEFAULTS.timestep_spacing,
    )


class InfoOut(BaseModel):
    """What the page needs to know about the model and the skeleton."""

    fps: float
    joint_names: list[str]
    parents: list[int]
    heading_weights: list[float] = Field(
        description="per joint, its weight in the across vector of the heading rule (keytween.geometry.across_weights):"
        " a pose's heading is atan2(across_z, -across_x) of across = the weighted sum of its joints"
    )
    refinements: list[str]
    limits: LimitsOut
    defaults: DefaultsOut


def entry_of(clip: LibraryClip) -> LibraryEntry:
    """A library clip's entry, without its joints."""
    return LibraryEntry(
        id=clip.id,
        caption=clip.caption,
        frames=len(clip.joints),
        fps=clip.fps,
        source=clip.source,
        actions=list(clip.actions),
    )


def encode_array(array: np.ndarray) -> EncodedArray:
    """An array as little-endian float32 base64."""
    data = np.ascontiguousarray(array, dtype="<f4")
    return EncodedArray(shape=list(data.shape), data=base64.b64encode(data.tobytes()).decode("ascii"))
