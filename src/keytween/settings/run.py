"""The settings of a generation, an edit and the studio's server that are not the sampler's (SamplingConfig), and
the studio's profile: the tighter caps it serves the same fields with."""

from __future__ import annotations

from dataclasses import dataclass

from keytween.defaults import DEFAULT_EDIT_MODE, DEFAULT_WINDOW, EDIT_MODES
from keytween.limits import MAX_FIXED_POINT_ITERS, MAX_SAMPLES
from keytween.settings import FRAMES, SEED, TEXT, Profile, check_fields, setting


@dataclass(frozen=True)
class GenerateSettings:
    """What a generation asks for besides how to sample: the prompt, the length, how many motions, the seed."""

    text: str | None = setting(None, TEXT, absent="the keyframe file's text")
    length: int | None = setting(None, FRAMES, help="frames to generate", absent="the keyframe file's length")
    samples: int = setting(1, "how many motions", low=1, high=MAX_SAMPLES)
    seed: int = setting(0, SEED, help="random seed (sample i of a run is the i-th motion of its noise)")
    interpolation_floor: bool = setting(
        True,
        "check the model on keys held out of a second pass: with full-pose keys give a sample the "
        "interpolation of its keys, with keyed wrists lead a wrist along the line between its keys, where "
        "that meets them more closely (keytween.pipeline.floor)",
    )

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class EditSettings:
    """What an edit asks for besides how to sample (keytween.pipeline.edit_plan)."""

    mode: str = setting(
        DEFAULT_EDIT_MODE,
        "local: the skeleton solve bends the source to changed keys, the network re-samples only where a new "
        "text applies; resample: the network re-samples around changed keys too; inversion: the paper's "
        "whole-clip DDIM inversion (every frame may change)",
        choices=EDIT_MODES,
    )
    window: float = setting(
        DEFAULT_WINDOW,
        "seconds either side of a changed key over which the motion may change (local and resample modes)",
        low=0,
        high=60,
        unit="s",
    )
    fixed_point_iters: int = setting(
        3, "fixed-point iterations per inversion step (inversion mode)", low=1, high=MAX_FIXED_POINT_ITERS
    )

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class ServeSettings:
    """How `keytween serve` runs the studio: where it listens, its job queue, disk quota and retention."""

    host: str = setting("127.0.0.1", "address to listen on (127.0.0.1: this machine; 0.0.0.0: every one)")
    port: int = setting(8000, "port to listen on", low=1, high=65535)
    results: str = setting("studio-results", "folder for results and uploads", option="--results")
    queue: int = setting(8, "most jobs that may wait", low=1, high=1000)
    quota_mb: float = setting(
        2048.0,
        "most disk the results and uploads may use; the oldest are deleted above it",
        low=0,
        low_open=True,
        high=1_000_000_000,
        unit="MB",
    )
    keep_days: float = setting(
        30.0, "results and uploads older than this are deleted; 0 keeps them", low=0, high=36500, unit="days"
    )

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class CleanupSettings:
    """The skeleton solve's switches that `keytween cleanup` exposes (keytween.solve.SolveConfig holds the rest)."""

    smoothing: float = setting(
        0.0, "Whittaker smoothing weight on third differences (0: none; generate uses 16 on the network's output)",
        low=0, high=1e6,
    )  # fmt: skip
    max_jerk: float = setting(
        3000.0,
        "smooth away only third differences beyond this, per coordinate, leaving plausible motion as it is (the "
        "default is about the most real capture shows at 20 fps)",
        low=0,
        high=1e9,
        unit="m/s^3",
        unbounded="none",
    )
    floor: float = setting(0.0, "height of the floor", low=-1e4, high=1e4, unit="m")

    def __post_init__(self) -> None:
        check_fields(self)


# The studio serves the same fields with tighter caps: its page runs generations on the machine it is served
# from, for anyone who can reach it, so a request may ask for less than one command line.
STUDIO = Profile(
    "studio",
    {("SamplingConfig", "steps"): 200, ("SamplingConfig", "guidance_scale"): 20, ("GenerateSettings", "samples"): 8},
    "what one studio request may ask for",
)
