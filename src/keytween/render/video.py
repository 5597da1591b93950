"""Writing previews: the checks on what to render, the frame size, and the .mp4 and .gif writers.

Videos play at the motion's real speed: an .mp4 states the frame rate exactly, and a .gif spreads its
whole-centisecond delays so that every frame starts within 5 ms of its true time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from keytween.errors import InputError
from keytween.files import atomic_write
from keytween.limits import check_video
from keytween.motion import Motion
from keytween.render.camera import Camera, CameraMode
from keytween.render.forked import write_mp4
from keytween.render.panels import MIN_PANEL_SIZE, FrameRenderer
from keytween.render.scene import Scene, video_frame_count

VIDEO_SUFFIXES = (".mp4", ".gif")
DEFAULT_SIZE = (640, 480)
# GIF delays are whole centiseconds, and players slow down delays under 2 cs.
GIF_MAX_FPS = 50.0


def _as_list(motions: Motion | Sequence[Motion]) -> list[Motion]:
    items = [motions] if isinstance(motions, Motion) else list(motions)
    if not items:
        raise InputError("nothing to render: no motions given")
    for i, motion in enumerate(items):
        if not isinstance(motion, Motion):
            raise InputError(f"item {i} to render is a {type(motion).__name__}, not a Motion")
        if motion.num_frames == 0:
            raise InputError("cannot render an empty motion (0 frames)")
    rates = sorted({m.fps for m in items})
    if len(rates) > 1:
        raise InputError(
            f"motions shown side by side need one frame rate, got {', '.join(f'{r:g}' for r in rates)}"
            " fps; resample them first"
        )
    return items


def _check_size(size: tuple[int, int] | None, panels: int, suffix: str) -> tuple[int, int]:
    if size is None:
        return DEFAULT_SIZE if panels == 1 else (min(400 * panels, 1920), 480)
    try:
        width, height = (int(v) for v in size)
    except (TypeError, ValueError):
        raise InputError(f"size must be (width, height) in pixels, got {size!r}") from None
    if width / panels < MIN_PANEL_SIZE[0] or height < MIN_PANEL_SIZE[1]:
        raise InputError(
            f"size {width}x{height} is too small for {panels} panel(s): each needs at least "
            f"{MIN_PANEL_SIZE[0]}x{MIN_PANEL_SIZE[1]} pixels"
        )
    if suffix == ".mp4" and (width % 2 or height % 2):
        raise InputError(f"H.264 .mp4 needs an even width and height, got {width}x{height}")
    return width, height


def gif_delays_cs(frames: int, fps: float) -> list[int]:
    """Per-frame GIF delays in centiseconds whose running sum keeps every frame within 5 ms of k / fps."""
    starts = [math.floor(100 * k / fps + 0.5) for k in range(frames + 1)]
    return [b - a for a, b in zip(starts[:-1], starts[1:], strict=True)]


def _write_mp4(renderer: FrameRenderer, path: Path) -> None:
    write_mp4(renderer, path)  # in two halves at once where it can: keytween.render.forked


def _write_gif(renderer: FrameRenderer, path: Path) -> None:
    from PIL import Image

    # One palette for the whole clip, from a few frames that include the keyframe highlights: no flicker,
    # and mapping each frame to a given palette is much faster than choosing one per frame.
    samples = set(np.linspace(0, renderer.frames - 1, 6).round().astype(int).tolist())
    samples |= {k for panel in renderer.panels for k in sorted(panel.scene.keyframe_at)[:4] if panel.at_keyframe(k)}
    mosaic = Image.fromarray(np.concatenate([renderer.frame(k) for k in sorted(samples)], axis=0))
    palette = mosaic.quantize(colors=192, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    pictures = [
        Image.fromarray(image).quantize(palette=palette, dither=Image.Dither.NONE) for image in renderer.frames_iter()
    ]
    delays_ms = [10 * cs for cs in gif_delays_cs(renderer.frames, renderer.fps)]
    pictures[0].save(path, format="GIF", save_all=True, append_images=pictures[1:], duration=delays_ms, loop=0)


def _build_renderer(
    items: list[Motion],
    fps: float,
    size: tuple[int, int] | None,
    suffix: str,
    title: str | None,
    camera: Camera | CameraMode,
    show_trajectory: bool,
    show_keyframes: bool,
) -> FrameRenderer:
    """The heading is the title, else the motions' shared text; a panel's caption is its own differing text."""
    width, height = _check_size(size, len(items), suffix)
    view = camera if isinstance(camera, Camera) else Camera(mode=camera)
    heading = title if title is not None else (items[0].text if len({m.text for m in items}) == 1 else None)
    scenes = []
    for i, motion in enumerate(items):
        caption = motion.text if motion.text and motion.text != heading else None
        if caption is None and len(items) > 1:
            caption = f"sample {i + 1}"
        scenes.append(Scene.of(motion, fps, caption))
    return FrameRenderer(
        scenes, fps, (width, height), heading, view, show_trajectory, show_keyframes, video_colours=suffix == ".mp4"
    )


def render_motion(
    motions: Motion | Sequence[Motion],
    path: str | Path,
    fps: float | None = None,
    size: tuple[int, int] | None = None,
    title: str | None = None,
    show_trajectory: bool = True,
    show_keyframes: bool = True,
    camera: Camera | CameraMode = "auto",
) -> Path:
    """Render one motion, or several side by side on one timeline, as an .mp4 (H.264) or .gif preview.

    fps is the video's frame rate (default: the motions' own); at another rate the motions are resampled so
    they still play at their real speed. size is the whole frame in pixels (default 640x480, or 400 pixels
    wide per panel). The caption is title, else the motions' shared text; a motion's own differing text
    heads its panel. Returns the written path.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise InputError(
            f"{path}: unsupported video type '{suffix or '(none)'}'; use one of {', '.join(VIDEO_SUFFIXES)}"
        )
    if not path.parent.is_dir():
        raise InputError(f"{path}: folder {path.parent} does not exist")
    items = _as_list(motions)
    rate = items[0].fps if fps is None else fps
    if not (isinstance(rate, int | float) and math.isfinite(rate) and rate > 0):
        raise InputError(f"fps must be a positive number, got {rate!r}")
    rate = float(rate)
    if suffix == ".gif" and rate > GIF_MAX_FPS:
        raise InputError(f"a .gif cannot play {rate:g} fps (at most {GIF_MAX_FPS:g}); pass a lower fps or write .mp4")
    frames = max(video_frame_count(motion.num_frames, motion.fps, rate) for motion in items)
    check_video(frames, rate, *_check_size(size, len(items), suffix), gif=suffix == ".gif")
    renderer = _build_renderer(items, rate, size, suffix, title, camera, show_trajectory, show_keyframes)
    return atomic_write(
        path, lambda temp: _write_mp4(renderer, temp) if suffix == ".mp4" else _write_gif(renderer, temp)
    )


def render_frame(
    motions: Motion | Sequence[Motion],
    frame: int,
    size: tuple[int, int] | None = None,
    title: str | None = None,
    show_trajectory: bool = True,
    show_keyframes: bool = True,
    camera: Camera | CameraMode = "auto",
) -> np.ndarray:
    """One frame (H, W, 3) of the preview render_motion would write at the motions' own frame rate."""
    items = _as_list(motions)
    renderer = _build_renderer(items, items[0].fps, size, ".png", title, camera, show_trajectory, show_keyframes)
    if not 0 <= frame < renderer.frames:
        raise InputError(f"frame {frame} is outside the preview's {renderer.frames} frames")
    return renderer.frame(frame)
