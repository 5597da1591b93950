"""Limits on what one argument or input file may ask for, checked before any work, in one place.

Each limit bounds the memory or time a single input can cost, far above what real use needs, so a
hostile or mistyped value is refused with one line that names the limit instead of running until the
machine runs out of memory.
"""

from __future__ import annotations

import math
import numbers
import operator

from keytween.errors import InputError

MAX_FPS = 1000.0  # frame rates of motions, videos and resampling
MAX_FRAMES = 100_000  # frames of any motion read, made or resampled (83 minutes at 20 fps)
MAX_BVH_BYTES = 256 * 1024 * 1024  # a BVH file's size (100,000 frames of 70 channels is about 70 MB)
MAX_BVH_VALUES = 10_000_000  # frames x channels of a BVH's motion (80 MB as float64)
MAX_BVH_JOINTS = 1000  # joints and end sites of a BVH hierarchy
MAX_BVH_DEPTH = 100  # nesting of BVH joints (real skeletons are under 20 deep)
MAX_NPZ_BYTES = 1024 * 1024 * 1024  # uncompressed size of all the members of a .npz, read from its zip directory
# Seeds: every whole number a JSON number holds exactly (2^53 - 1, JavaScript's largest safe integer), so the studio's
# page, its published schema and the command line take the same seeds; torch takes any up to 2^64 - 1.
MAX_SEED = 2**53 - 1
MAX_IMAGE_PIXELS = 7680 * 4320  # a video frame: 8K
MAX_FIXED_POINT_ITERS = 10  # an edit's fixed-point iterations per inversion step (the studio's limit too)
MAX_BATCH_SIZE = 65_536  # training batch size
MAX_SAMPLES = 64  # samples of one sampling run (one batch: 64 x 2 guidance branches of the network)
MAX_STEPS = 1000  # DDIM steps of one run: at most one per training timestep of the noise schedule (T = 1000)
MAX_COORDINATE = 10_000.0  # metres: a keyframe position's distance from the origin along any axis (10 km)
MAX_BONE_LENGTH = 5.0  # metres: a skeleton measured from poses (a human's longest bone is under 0.6 m)
MAX_CORPUS_CLIPS = 1_000_000  # clips of the built-in corpus (8,000 by default; its split table is made whole)
MAX_DATA_WEIGHT = 1e6  # a training data source's sampling weight, relative to the others' (sums of any stay finite)


def check_int(value: object, what: str, low: int | None = None, high: int | None = None) -> int:
    """value as an int, refused unless it is a whole number in [low, high] (either bound may be open)."""
    try:
        number = operator.index(value)  # type: ignore[arg-type]
    except TypeError:
        raise InputError(f"{what} must be a whole number, got {value!r}") from None
    if (low is not None and number < low) or (high is not None and number > high):
        raise InputError(f"{what} must be {_range(low, high)}, got {number}")
    return number


def check_float(
    value: object, what: str, low: float | None = None, high: float | None = None, low_open: bool = False
) -> float:
    """value as a finite float in [low, high] ((low, high] when low_open), else an InputError."""
    if not isinstance(value, numbers.Real) or isinstance(value, bool) or not math.isfinite(float(value)):
        raise InputError(f"{what} must be a finite number, got {value!r}")
    number = float(value)
    below = low is not None and (number <= low if low_open else number < low)
    if below or (high is not None and number > high):
        raise InputError(f"{what} must be {_range(low, high, low_open)}, got {number:g}")
    return number


def check_frames(count: int, what: str = "the motion") -> int:
    """A frame count, refused above MAX_FRAMES."""
    if count > MAX_FRAMES:
        raise InputError(f"{what} has {count:,} frames; the limit is {MAX_FRAMES:,}")
    return count


def _range(low: float | None, high: float | None, low_open: bool = False) -> str:
    def show(bound: float) -> str:
        return str(bound) if isinstance(bound, int) else f"{bound:g}"

    parts = [] if low is None else [f"{'above' if low_open else 'at least'} {show(low)}"]
    return " and ".join(parts + ([] if high is None else [f"at most {show(high)}"]))


def check_device(device: str, what: str = "--device") -> str:
    """A torch device name that this torch build can use now (cpu, cuda[:N] with a GPU, mps on a Mac)."""
    import torch

    try:
        parsed = torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        raise InputError(f"{what}: '{device}' is not a torch device; use cpu, cuda, cuda:N or mps") from None
    if parsed.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise InputError(f"{what} {device}: this torch build sees no CUDA GPU; use cpu")
        if parsed.index is not None and parsed.index >= count:
            raise InputError(f"{what} {device}: there are {count} CUDA GPU(s), numbered from 0")
    elif parsed.type == "mps":
        if not torch.backends.mps.is_available():
            raise InputError(f"{what} {device}: MPS (Apple GPUs) is not available here; use cpu")
    elif parsed.type != "cpu":
        raise InputError(f"{what} {device}: keytween runs on cpu, cuda or mps")
    return device


def check_image_size(width: int, height: int, what: str = "--size") -> tuple[int, int]:
    """A frame size in pixels, refused above MAX_IMAGE_PIXELS or with a side outside MIN_IMAGE_SIDE to
    MAX_IMAGE_SIDE (H.264 encoders refuse a frame 80,000 pixels high)."""
    for side, name in ((width, "width"), (height, "height")):
        if not MIN_IMAGE_SIDE <= side <= MAX_IMAGE_SIDE:
            raise InputError(f"{what} {width}x{height}: the {name} must be {MIN_IMAGE_SIDE} to {MAX_IMAGE_SIDE} pixels")
    if width * height > MAX_IMAGE_PIXELS:
        raise InputError(
            f"{what} {width}x{height} is {width * height:,} pixels a frame; the limit is {MAX_IMAGE_PIXELS:,} (8K)"
        )
    return width, height


# A preview video is drawn frame by frame (2,000 frames at 640x480 took 10 s on one core here): 18,000 frames
# (15 minutes at 20 fps, the studio's longest upload) take a minute or two; 100,000 would take many minutes.
MAX_VIDEO_FRAMES = 18_000
# A .gif holds every frame (a byte a pixel, twice while it is written) until the file is complete.
MAX_GIF_PIXELS = 512 * 1024 * 1024


def check_video(frames: int, fps: float, width: int, height: int, gif: bool) -> None:
    """Refuse a preview video longer than MAX_VIDEO_FRAMES, or a .gif of more than MAX_GIF_PIXELS in all."""
    check_video_frames(frames, fps)
    if gif and frames * width * height > MAX_GIF_PIXELS:
        most = MAX_GIF_PIXELS // (width * height)
        raise InputError(
            f"a .gif of {frames:,} frames of {width}x{height} holds {frames * width * height:,} pixels until it is "
            f"written; the limit is {MAX_GIF_PIXELS:,} (at most {most:,} frames at this size): write .mp4, "
            "or a smaller size"
        )


def check_video_frames(frames: int, fps: float) -> None:
    """Refuse a preview video of more than MAX_VIDEO_FRAMES frames at fps."""
    if frames > MAX_VIDEO_FRAMES:
        slowest = math.floor(MAX_VIDEO_FRAMES / (frames / fps) * 10) / 10
        advice = f"render it at {slowest:g} fps or less, or a shorter part of it" if slowest >= 0.1 else "cut it"
        raise InputError(
            f"the video would have {frames:,} frames ({frames / fps / 60:.1f} minutes at {fps:g} fps); the limit "
            f"is {MAX_VIDEO_FRAMES:,} frames: {advice}"
        )


# Bounds on what enters through files and text (JSON, captions, prompts), checked before parsing or use.
MAX_JSON_BYTES = 64 * 1024 * 1024  # a JSON file read (keyframes, mappings, captions, configs, records)
MAX_JSON_DEPTH = 64  # nesting of JSON arrays and objects (keytween's own files are under 6 deep)
MAX_JSON_DIGITS = 100  # digits in one JSON number (a 64-bit integer has 20; Python refuses 4,300 with a traceback)
MAX_TEXT_CHARS = 1000  # a prompt (the settings' TEXT), a keyframe file's or a motion's text (captions: under 300)
MAX_TITLE_CHARS = 300  # a video's title
MIN_FPS = 0.5  # frame rates of motions read (a BVH Frame Time of 2 s; 1e-320 s is 10^320 fps)
MIN_IMAGE_SIDE, MAX_IMAGE_SIDE = 16, 8192  # a video frame's width and height in pixels
MAX_KEYFRAME_ENTRIES = 20_000  # entries of a keyframe file (each may pin every joint; checked before the schema)
MAX_FACING_DEG = 3600.0  # a keyframe's facing, in degrees either way (ten turns)
MAX_CAPTION_CHARS = 10_000  # one caption of a dataset's sidecar (longer ones are cut to MAX_TEXT_CHARS for use)


def check_text(text: str, what: str, limit: int = MAX_TEXT_CHARS) -> str:
    """A text refused when it is longer than `limit` characters or is not valid Unicode (a surrogate from
    undecodable bytes in a command line)."""
    if len(text) > limit:
        raise InputError(f"{what} has {len(text):,} characters; the limit is {limit:,}")
    try:
        text.encode("utf-8")
    except UnicodeEncodeError as error:
        raise InputError(f"{what} is not valid UTF-8 text (undecodable byte at character {error.start})") from None
    return text
