"""`keytween render MOTION... --out x.mp4|x.gif`: a stick-figure preview video, several motions side by side."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from keytween.errors import InputError

# Repeated from keytween.render so that `keytween --help` need not import matplotlib.
CAMERA_MODES = ("auto", "follow", "fixed")


def parse_size(text: str) -> tuple[int, int]:
    """A frame size 'WIDTHxHEIGHT' in pixels."""
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not match:
        raise InputError(f"size must look like 640x480 (width x height in pixels), got '{text}'")
    from keytween.limits import check_image_size

    return check_image_size(int(match[1]), int(match[2]))


def register(commands: argparse._SubParsersAction) -> None:
    """Add the render subcommand."""
    parser = commands.add_parser(
        "render",
        help="render a motion preview video (.mp4 or .gif); several motions play side by side",
        description="Draw a stick figure with its ground shadow, root path, keyframe ghosts (pinned joints as "
        "markers, full poses as skeletons), a highlight on each keyframe frame, the caption and a frame counter. "
        "The video plays at the motion's real speed: by default at the motion's own frame rate, exactly.",
    )
    parser.add_argument("motions", nargs="+", metavar="MOTION", help="a keytween .npz, a .bvh or a .npy motion")
    parser.add_argument("--out", required=True, metavar="VIDEO", help="output file: .mp4 (H.264) or .gif")
    parser.add_argument(
        "--fps",
        type=float,
        help="frame rate of the video (default: the motion's); at another rate the "
        "motion is resampled so that it still plays at its real speed",
    )
    parser.add_argument("--input-fps", type=float, help="frame rate of .npy inputs, which do not state it (default 20)")
    parser.add_argument(
        "--size",
        default=None,
        help="frame size WIDTHxHEIGHT in pixels, even for .mp4 (default 640x480, or 400 pixels wide per motion)",
    )
    parser.add_argument("--title", help="heading text (default: the motions' caption)")
    parser.add_argument(
        "--camera",
        choices=CAMERA_MODES,
        default="auto",
        help="'fixed' frames the whole motion, "
        "'follow' tracks the root; 'auto' (default): fixed unless the figure gets small",
    )
    parser.add_argument("--no-keyframes", action="store_true", help="leave out keyframe ghosts and highlights")
    parser.add_argument("--no-trajectory", action="store_true", help="leave out the root path on the ground")
    parser.add_argument("--force", action="store_true", help="overwrite an existing output file")
    parser.set_defaults(handler=run)


def load_inputs(names: list[str], input_fps: float | None) -> list:
    """Motions from files; --input-fps states the rate of .npy inputs only (other files state theirs)."""
    from keytween.io import load_motion

    motions = []
    for name in names:
        source = Path(name)
        is_npy = source.suffix.lower() == ".npy"
        if input_fps is not None and not is_npy:
            raise InputError(f"{source}: --input-fps only applies to .npy inputs (other files state their rate)")
        motions.append(load_motion(source, fps=input_fps if is_npy else None))
    return motions


def _check_stated_lengths(names: list[str], fps: float | None) -> None:
    """Refuse a video longer than the limit from the lengths the files state, before any is loaded (a
    100,000-frame BVH takes seconds and hundreds of MB to load)."""
    from keytween.io import stated_length
    from keytween.limits import check_video_frames
    from keytween.render import video_frame_count

    for name in names:
        stated = stated_length(name) if Path(name).is_file() else None
        if stated is not None and stated[0] > 0:
            rate = stated[1] if fps is None else fps
            check_video_frames(video_frame_count(stated[0], stated[1], rate), rate)


def run(args: argparse.Namespace) -> int:
    """Render args.motions to args.out."""
    from keytween.outputs import check_writable_file
    from keytween.render import render_motion, video_frame_count

    target = Path(args.out)
    if target.exists() and not args.force:
        raise InputError(f"{target}: already exists (use --force to overwrite)")
    check_writable_file(target, "--out")
    size = parse_size(args.size) if args.size is not None else None
    if args.title is not None:
        from keytween.limits import MAX_TITLE_CHARS, check_text

        check_text(args.title, "--title", MAX_TITLE_CHARS)
    if args.fps is not None:
        from keytween.resample import check_fps

        check_fps(args.fps, "--fps")
    _check_stated_lengths(args.motions, args.fps)
    motions = load_inputs(args.motions, args.input_fps)
    render_motion(
        motions,
        target,
        fps=args.fps,
        size=size,
        title=args.title,
        show_trajectory=not args.no_trajectory,
        show_keyframes=not args.no_keyframes,
        camera=args.camera,
    )
    fps = motions[0].fps if args.fps is None else args.fps
    frames = max(video_frame_count(m.num_frames, m.fps, fps) for m in motions)
    print(f"wrote {target} ({frames} frames at {fps:g} fps, {frames / fps:.2f} s, {len(motions)} motion(s))")
    return 0
