"""The studio's video renders: a small pool of worker processes, so that downloads never wait behind them.

A preview video takes seconds to draw (about 1 s for 2 s of motion here), a BVH or a JSON file
milliseconds. Rendering in the request's own thread, one video at a time, made a first BVH download
wait 13.2 s behind three renders. Here a render runs in one of a few worker processes: the server's
threads (and its GIL) stay free for every other request, a render's memory is its worker's, and
requests for the same video while it is drawn wait for that one render. At most `max_waiting` renders
wait for a worker; one more is refused (429), as a full job queue is.

The workers start from a fork server that has imported keytween.render once (spawn where there is
none): they start in milliseconds, and never inherit the web server's threads, which fork would. As with
spawn, a script that serves the app must guard its top level with `if __name__ == "__main__":`.
"""

from __future__ import annotations

import asyncio
import multiprocessing
import threading
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

from starlette.concurrency import run_in_threadpool

from keytween.motion import Motion
from keytween.parallel import exit_with_parent

RENDER_WORKERS = 2
MAX_WAITING_RENDERS = 16


class RendersBusy(Exception):
    """As many renders wait for a worker as may."""


class RenderFailed(Exception):
    """A render's worker process stopped (killed, out of memory) before it finished."""


def render_video(motion: Motion, path: Path) -> None:
    """Draw a motion's preview video to path (in a worker process)."""
    from keytween.render import render_motion

    render_motion(motion, path)


def _start_method() -> multiprocessing.context.BaseContext:
    if "forkserver" in multiprocessing.get_all_start_methods():
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(["keytween.render"])
        return context
    return multiprocessing.get_context("spawn")


class RenderPool:
    """Videos drawn by `workers` processes (started on the first render); one render per path at a time."""

    def __init__(self, workers: int = RENDER_WORKERS, max_waiting: int = MAX_WAITING_RENDERS) -> None:
        self.workers, self.max_waiting = workers, max_waiting
        self._pool: ProcessPoolExecutor | None = None
        self._rendering: dict[Path, Future] = {}
        self._lock = threading.Lock()  # guards _rendering
        self._pool_lock = threading.Lock()  # guards _pool

    @property
    def pending(self) -> int:
        """How many videos are being drawn or wait for a worker."""
        with self._lock:
            return len(self._rendering)

    async def render(self, motion: Motion, path: Path) -> None:
        """Draw motion to path in a worker and wait for it (for the render already under way, if any);
        raise RendersBusy when too many wait, RenderFailed when the worker died, and the render's errors."""
        # In a thread: the first submit starts the fork server and the workers, which takes seconds.
        future = await run_in_threadpool(self._submit, motion, path)
        try:
            # shield: a client that leaves must not cancel a render that others may be waiting for.
            await asyncio.shield(asyncio.wrap_future(future))
        except BrokenProcessPool:
            raise RenderFailed("the video's render stopped before it finished; try again") from None

    def _submit(self, motion: Motion, path: Path) -> Future:
        with self._lock:  # held only to count and look up: starting workers takes seconds the first time
            future = self._rendering.get(path)
            if future is not None:
                return future
            if len(self._rendering) >= self.workers + self.max_waiting:
                raise RendersBusy(f"{len(self._rendering)} videos are being rendered; try again later")
            future = self._rendering[path] = Future()
        future.add_done_callback(lambda _, path=path: self._done(path))
        try:
            work = self._pool_submit(motion, path)
        except Exception as error:
            future.set_exception(error)
        else:
            work.add_done_callback(lambda done: _pass_on(done, future))
        return future

    def _pool_submit(self, motion: Motion, path: Path, retry: bool = True) -> Future:
        with self._pool_lock:
            if self._pool is None:
                self._pool = ProcessPoolExecutor(self.workers, mp_context=_start_method(), initializer=exit_with_parent)
            pool = self._pool
        try:
            return pool.submit(render_video, motion, path)
        except BrokenProcessPool:  # a worker died: that pool takes no more work, a new one does
            with self._pool_lock:
                if self._pool is pool:
                    self._pool = None
            pool.shutdown(wait=False, cancel_futures=True)
            if not retry:
                raise
            return self._pool_submit(motion, path, retry=False)

    def _done(self, path: Path) -> None:
        with self._lock:
            self._rendering.pop(path, None)

    def close(self) -> None:
        """Drop the renders still waiting, finish those under way, stop the workers."""
        with self._pool_lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)


def _pass_on(done: Future, to: Future) -> None:
    """Give `to` the outcome of `done` (a cancelled render is one that stopped)."""
    if done.cancelled():
        to.set_exception(BrokenProcessPool("the render was cancelled"))
    elif done.exception() is not None:
        to.set_exception(done.exception())  # type: ignore[arg-type]
    else:
        to.set_result(done.result())
