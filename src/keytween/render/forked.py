"""An MP4 drawn and encoded in two halves at once: by this process and by a forked copy of it.

Drawing a frame costs about as much CPU as x264's encoding of it, and each ran in one process: the
encoder, the slowest of the two, set the pace. Here the renderer, once built, is forked (`os.fork`: the
copy starts at once, with the renderer, its fonts and its background as they are): the copy draws the
second half of the frames and encodes it with an encoder of its own while this process draws and
encodes the first half. The two H.264 streams (the same settings, each starting on a key frame) are
joined and put into the .mp4 by a third ffmpeg that copies them, re-encoding nothing (about 20 ms of
CPU). The frames are the same pictures; only x264's losses differ, the second half starting on a key frame.

Off by default (HALVES): on this project's 2-core machine it measured slower than one process both idle
and beside other work (use_halves). Where asked, the copy is made before any encoder starts (it holds no
pipe of this process's encoder) and only where a fork is safe: on Linux, with no Python thread in this
process but the caller's and idle watchers (the studio's render workers, the CLI, a script). Elsewhere
this process draws and encodes every frame, straight into the .mp4. A copy that fails leaves its half to
this process.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import sys
import tempfile
import threading
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from keytween.render.encode import join_h264, write_yuv420p, yuv420p

if TYPE_CHECKING:
    from keytween.render.panels import FrameRenderer

HALVES = False  # True: draw in two halves where a copy may be forked (benchmarks/instant.py measures both)


# Threads that only sleep and look at something (no lock the copy needs): keytween.parallel's watch of its
# parent (the studio's render workers run one) and tqdm's monitor of its progress bars (the CLI's).
IDLE_THREADS = frozenset({"keytween-parent-watch", "tqdm_monitor"})


def can_fork() -> bool:
    """Whether a copy of this process may draw: Linux (macOS's system libraries do not survive a fork), and
    no Python thread but this one and IDLE_THREADS (another might hold a lock the copy would need)."""
    if not (sys.platform.startswith("linux") and hasattr(os, "fork")):
        return False
    me = threading.current_thread()
    return all(thread is me or thread.name in IDLE_THREADS for thread in threading.enumerate())


def use_halves(frames: int) -> bool:
    """Whether to draw and encode a video of that many frames in two halves at once: only where asked
    (HALVES True: benchmarks/instant.py) and a copy may be forked. Off by default: measured slower than one
    process both on an idle 2-core machine (196 frames, following camera: 0.81 s against 0.74 s wall) and
    beside other work (2.51 s against 2.49 s), the fork, second encoder and join costing more than the
    drawing they share (docs/performance.md)."""
    return bool(HALVES) and can_fork()


def planes(renderer: FrameRenderer, frames: range) -> Iterator[tuple[bytes, bytes, bytes]]:
    """The yuv420p planes of the renderer's frames, in order."""
    for k in frames:
        yield yuv420p(renderer.draw(k))


def write_mp4(renderer: FrameRenderer, path: Path, halves: bool | None = None) -> None:
    """Draw and encode the renderer's frames as an H.264 .mp4 at path, in two halves at once where it can
    (halves: None to decide, True or False to say). OSError as keytween.render.encode.write_yuv420p."""
    count = renderer.frames
    if halves is None:
        halves = use_halves(count)
    if not halves:
        write_yuv420p(planes(renderer, range(count)), renderer.size, renderer.fps, path)
        return
    renderer.draw(0)  # the renderer built and its background drawn once, for both processes
    temporary = tempfile.gettempdir()
    try:
        _write_halves(renderer, path, temporary)
    except OSError as failure:
        if not str(failure.filename or "").startswith(os.path.join(temporary, "keytween-mp4-")):
            raise
        # The halves' temporary folder failed (a full or missing /tmp): one process writes into path instead.
        write_yuv420p(planes(renderer, range(count)), renderer.size, renderer.fps, path)


def _write_halves(renderer: FrameRenderer, path: Path, temporary: str) -> None:
    count = renderer.frames
    half = count // 2
    with tempfile.TemporaryDirectory(prefix="keytween-mp4-", dir=temporary, ignore_cleanup_errors=True) as folder:
        first, second = Path(folder, "first.h264"), Path(folder, "second.h264")
        pid = _fork(renderer, range(half, count), second)
        whole = not pid  # this process encodes every frame (no copy, or a copy that failed)

        def frames() -> Iterator[tuple[bytes, bytes, bytes]]:
            nonlocal pid, whole
            yield from planes(renderer, range(half))
            if pid:
                _, status = os.waitpid(pid, 0)
                pid = 0
                whole = status != 0
            if whole:
                yield from planes(renderer, range(half, count))

        try:
            write_yuv420p(frames(), renderer.size, renderer.fps, first, container="h264")
        finally:
            if pid:  # this process failed first: stop the copy
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
        if not whole:
            with open(first, "ab") as joined, open(second, "rb") as rest:
                shutil.copyfileobj(rest, joined)
        join_h264(first, renderer.fps, path)


def _fork(renderer: FrameRenderer, frames: range, path: Path) -> int:
    """Fork the copy that encodes frames to path (raw H.264); its process id, or 0 where none could start."""
    try:
        with warnings.catch_warnings():  # Python 3.12 warns of forking beside native (OpenMP) threads:
            warnings.simplefilter("ignore", DeprecationWarning)  # the copy never calls into them
            pid = os.fork()
    except OSError:
        return 0
    if pid:
        return pid
    code = 1  # the copy: encode its half, then leave at once, never back into the caller's code
    try:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        _encode_half(renderer, frames, path)
        code = 0
    finally:
        os._exit(code)


def _encode_half(renderer: FrameRenderer, frames: range, path: Path) -> None:
    write_yuv420p(planes(renderer, frames), renderer.size, renderer.fps, path, container="h264")
