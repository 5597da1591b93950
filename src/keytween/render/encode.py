"""The H.264 .mp4 encoder: frames drawn in the video's own colours, split into planes and piped to ffmpeg's x264
as they are drawn, so that drawing and encoding run at once in two processes.

What each choice saves (benchmarks/instant.py): frames drawn in Y'CbCr (keytween.render.colours) leave
ffmpeg no colour conversion, which cost its process more than x264's encoding; the planes are cut with
Pillow (a channel split and a 2x2 box reduction of the chroma, in C) and sent as yuv420p, 0.46 MB a frame
instead of 1.2; the pipe holds a whole frame, so the drawing rarely waits for the encoder to read.
x264 runs its `ultrafast` preset on one thread beside the drawing (its threads cost a fifth more CPU on
a clip this small), and `+faststart` puts the index first, so that a browser plays the file as it loads.
"""

from __future__ import annotations

import contextlib
import errno
import re
import subprocess
from collections.abc import Iterable, Sequence
from fractions import Fraction
from pathlib import Path

import numpy as np

from keytween.render.colours import FFMPEG_COLOUR_TAGS

F_SETPIPE_SZ = 1031  # Linux's fcntl to resize a pipe
CRF = 20  # x264's constant quality (lower is better; 23 is its default)


def yuv420p(image: np.ndarray) -> tuple[bytes, bytes, bytes]:
    """The Y', Cb and Cr planes (the chroma halved each way, 2x2 means) of a frame (H, W, 4) of (Cr, Cb, Y', A)."""
    from PIL import Image

    height, width = image.shape[:2]
    picture = Image.frombuffer("RGBA", (width, height), image, "raw", "RGBA", 0, 1)
    cr, cb, luma, _ = picture.split()
    return luma.tobytes(), cb.reduce(2).tobytes(), cr.reduce(2).tobytes()


def write_mp4(frames: Iterable[np.ndarray], size: tuple[int, int], fps: float, path: Path) -> None:
    """Encode frames (H, W, 4) holding (Cr, Cb, Y', A) bytes (keytween.render.colours) as an H.264 .mp4 at fps.

    Each frame is consumed before the next is asked for (the renderer may reuse its buffer). Raises OSError
    when ffmpeg fails or leaves a file without its index."""
    write_yuv420p((yuv420p(image) for image in frames), size, fps, path)


def exact_rate(fps: float) -> str:
    return str(Fraction(fps).limit_denominator(1_000_000))  # exact: 29.97 is 30000/1001


def write_yuv420p(
    frames: Iterable[Sequence[bytes | memoryview]],
    size: tuple[int, int],
    fps: float,
    path: Path,
    container: str = "mp4",
) -> None:
    """Encode frames given as their yuv420p planes (Y', Cb, Cr: any bytes-like objects, each written before the
    next frame is asked for) as H.264 at fps, in an .mp4 (container "mp4") or as a raw stream ("h264", for
    join_h264); OSError as write_mp4."""
    import imageio_ffmpeg

    width, height = size
    output = ["-movflags", "+faststart", "-f", "mp4"] if container == "mp4" else ["-f", "h264"]
    command = [
        imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error", "-nostdin",
        "-f", "rawvideo", "-pix_fmt", "yuv420p", "-s", f"{width}x{height}", "-r", exact_rate(fps), *FFMPEG_COLOUR_TAGS,
        "-i", "-", "-an", "-c:v", "libx264", "-preset", "ultrafast", "-crf", str(CRF), "-pix_fmt", "yuv420p",
        "-threads", "1", *FFMPEG_COLOUR_TAGS, *output, str(path),
    ]  # fmt: skip
    encoder = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    assert encoder.stdin is not None and encoder.stderr is not None
    with contextlib.suppress(OSError, ImportError):  # a smaller pipe (or none to resize) only costs waiting
        import fcntl

        fcntl.fcntl(encoder.stdin.fileno(), F_SETPIPE_SZ, width * height * 3 // 2)
    broken = False
    try:
        for planes in frames:
            try:
                for plane in planes:
                    encoder.stdin.write(plane)
            except BrokenPipeError:  # ffmpeg stopped: its message says why
                broken = True
                break
        with contextlib.suppress(BrokenPipeError):
            encoder.stdin.close()
        message = encoder.stderr.read().decode(errors="replace").strip()
        code = encoder.wait()
    finally:
        if encoder.poll() is None:  # the drawing failed: stop the encoder with it
            encoder.kill()
            encoder.wait()
        with contextlib.suppress(OSError):
            encoder.stdin.close()
        encoder.stderr.close()
    if code or broken:
        raise encoder_error(message, code, path)
    if container == "mp4":
        check_mp4(path)


def encoder_error(message: str, code: int, path: Path) -> OSError:
    """ffmpeg's failure as an OSError: its first line names the cause (those after it, what stopped because of
    it), less its "[muxer @ 0x..]"; a full disk is ENOSPC, for the CLI's and the studio's disk notes."""
    first = re.sub(r"^\[[^\]]*\]\s*", "", message.splitlines()[0]) if message else f"exit code {code}"
    full = "No space left" in message or "File too large" in message
    return OSError(errno.ENOSPC if full else errno.EIO, f"the video encoder failed: {first}", str(path))


def join_h264(stream: Path, fps: float, path: Path) -> None:
    """Put a raw H.264 stream (write_yuv420p's "h264", or several joined) into an .mp4 at fps, copying it."""
    import imageio_ffmpeg

    command = [
        imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error", "-nostdin", "-framerate", exact_rate(fps),
        "-f", "h264", "-i", str(stream), "-c", "copy", "-movflags", "+faststart", "-f", "mp4", str(path),
    ]  # fmt: skip
    done = subprocess.run(command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    if done.returncode:
        raise encoder_error(done.stderr.decode(errors="replace").strip(), done.returncode, path)
    check_mp4(path)


def check_mp4(path: Path) -> None:
    """Refuse an MP4 without its index (moov box): ffmpeg can exit 0 when the disk fills before it writes one,
    leaving a file no player opens. With +faststart the index is at the start; it is looked for in the boxes."""
    with open(path, "rb") as handle:
        while header := handle.read(8):
            if len(header) < 8:
                break
            size, kind = int.from_bytes(header[:4], "big"), header[4:]
            if kind == b"moov":
                return
            if size == 1:
                size = int.from_bytes(handle.read(8), "big") - 8
            if size < 8:
                break
            handle.seek(size - 8, 1)
    raise OSError(errno.ENOSPC, "the video was cut short before its index was written (a full disk?)", str(path))
