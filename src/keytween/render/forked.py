"""An MP4's frames drawn by two processes: this one and a forked copy of it, blocks of frames in turn.

Drawing a frame costs about as much CPU as encoding it, and both were one process each. Here the
renderer, once built, is forked (`os.fork`: the copy starts at once, with the renderer, its fonts and
its background as they are): the copy draws every other block of `BLOCK` frames, cuts them into
yuv420p planes (keytween.render.encode) and leaves them in shared memory, two blocks ahead at most;
this process draws the other blocks and hands every frame to the encoder in order. The frames are the
same bytes as drawn by one process (tests/test_render.py).

The copy is made before the encoder starts (it holds no pipe of the encoder's) and only where a fork
is safe: on Linux, with this process running one Python thread (the studio's render workers, the CLI,
a script), and for a video of at least two blocks. Elsewhere, or when the copy cannot be made, this
process draws every frame. A copy that fails or is killed leaves its blocks to this process.
"""

from __future__ import annotations

import contextlib
import mmap
import os
import select
import signal
import sys
import threading
import warnings
from collections.abc import Iterator
from typing import TYPE_CHECKING

from keytween.render.encode import yuv420p

if TYPE_CHECKING:
    from keytween.render.panels import FrameRenderer

BLOCK = 8  # frames a process draws in turn
SLOTS = 2  # blocks the copy may draw ahead of the encoder
WAIT_S = 60.0  # a copy that has not drawn a block in this long is stopped, and its blocks drawn here


def can_fork() -> bool:
    """Whether a copy of this process may draw: Linux (macOS's system libraries do not survive a fork), and
    one Python thread (another thread might hold a lock the copy would need)."""
    return sys.platform.startswith("linux") and hasattr(os, "fork") and threading.active_count() == 1


class FramePlanes:
    """The yuv420p planes of every video frame of a renderer, in order (`frames()`), drawn by this process and,
    where it can be, a forked copy. A context manager: leaving it stops the copy."""

    def __init__(self, renderer: FrameRenderer, helper: bool | None = None) -> None:
        self.renderer = renderer
        width, height = renderer.size
        self.frame_bytes = width * height * 3 // 2
        self.plane_bytes = (width * height, width * height // 4, width * height // 4)
        self.blocks = -(-renderer.frames // BLOCK)
        use = (can_fork() and self.blocks >= 2) if helper is None else helper
        self.pid = 0
        self.memory: mmap.mmap | None = None
        self.ready = self.free = -1  # this process's ends: the copy says a slot is ready, this one that it is free
        if use:
            self._start()

    def _start(self) -> None:
        """Fork the copy (renderer built and its background drawn first, so that the copy has them)."""
        self.renderer.draw(0)
        memory = mmap.mmap(-1, SLOTS * BLOCK * self.frame_bytes)  # anonymous and shared with the copy
        ready_r, ready_w = os.pipe()
        free_r, free_w = os.pipe()
        try:
            with warnings.catch_warnings():  # Python 3.12 warns of forking beside native (OpenMP) threads:
                warnings.simplefilter("ignore", DeprecationWarning)  # the copy never calls into them
                pid = os.fork()
        except OSError:
            for fd in (ready_r, ready_w, free_r, free_w):
                os.close(fd)
            memory.close()
            return
        if pid == 0:  # the copy: draw the odd blocks, then leave at once (never back into the caller's code)
            code = 1
            try:
                signal.signal(signal.SIGINT, signal.SIG_DFL)
                os.close(ready_r)
                os.close(free_w)
                self._draw_copy(memory, ready_w, free_r)
                code = 0
            finally:
                os._exit(code)
        os.close(ready_w)
        os.close(free_r)
        self.pid, self.memory, self.ready, self.free = pid, memory, ready_r, free_w

    def _draw_copy(self, memory: mmap.mmap, ready: int, free: int) -> None:
        for turn, block in enumerate(range(1, self.blocks, 2)):
            if turn >= SLOTS and os.read(free, 1) != b"\x01":  # the parent has stopped
                return
            at = (turn % SLOTS) * BLOCK * self.frame_bytes
            for k in range(block * BLOCK, min((block + 1) * BLOCK, self.renderer.frames)):
                for plane in yuv420p(self.renderer.draw(k)):
                    memory[at : at + len(plane)] = plane
                    at += len(plane)
            os.write(ready, b"\x01")

    def frames(self) -> Iterator[tuple[bytes | memoryview, ...]]:
        """Every frame's (Y', Cb, Cr) planes in order, each valid until the next is asked for."""
        copy_blocks = 0  # the copy's blocks taken so far
        for block in range(self.blocks):
            frames = range(block * BLOCK, min((block + 1) * BLOCK, self.renderer.frames))
            if block % 2 == 1 and self.pid:
                view = self._take(copy_blocks)
                copy_blocks += 1
                if view is not None:
                    for index in range(len(frames)):
                        at = index * self.frame_bytes
                        y, u, _ = self.plane_bytes
                        yield view[at : at + y], view[at + y : at + y + u], view[at + y + u : at + self.frame_bytes]
                    view.release()
                    with contextlib.suppress(BrokenPipeError):  # the copy has drawn its last block and left
                        os.write(self.free, b"\x01")
                    continue
            for k in frames:
                yield yuv420p(self.renderer.draw(k))

    def _take(self, turn: int) -> memoryview | None:
        """The copy's next block, once drawn; None when the copy has stopped (this process draws the rest)."""
        assert self.memory is not None
        waited, _, _ = select.select([self.ready], [], [], WAIT_S)
        if not waited or os.read(self.ready, 1) != b"\x01":
            self._stop()
            return None
        start = (turn % SLOTS) * BLOCK * self.frame_bytes
        return memoryview(self.memory)[start : start + BLOCK * self.frame_bytes]

    def _stop(self) -> None:
        if self.pid:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, signal.SIGKILL)
            with contextlib.suppress(ChildProcessError):
                os.waitpid(self.pid, 0)
            self.pid = 0
        for fd in (self.ready, self.free):
            if fd >= 0:
                os.close(fd)
        self.ready = self.free = -1

    def __enter__(self) -> FramePlanes:
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop()
        if self.memory is not None:
            with contextlib.suppress(BufferError):  # a frame still held by the caller: freed with it
                self.memory.close()
            self.memory = None
