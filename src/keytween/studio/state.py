"""What every route of the studio shares: its limits, the result store, the library, the job queue, the
video renders and the model (made once, on first need), as one object on `app.state.studio`."""

from __future__ import annotations

import re
import shutil
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

from fastapi import Depends, HTTPException, Request

from keytween.settings.run import ServeSettings
from keytween.studio.jobs import Job, JobQueue, QueueFull
from keytween.studio.renders import MAX_WAITING_RENDERS, RENDER_WORKERS, RenderPool
from keytween.studio.schemas import MAX_SAMPLES, MAX_STEPS, JobOut
from keytween.studio.store import MAX_UPLOAD_BYTES, MIN_FREE_BYTES, DiskFull, Library, LibraryClip, ResultStore

WARM_UP_FRAMES = 32  # the length of the motion Studio.warm generates


@dataclass(frozen=True)
class StudioLimits:
    """What one request may ask for."""

    max_samples: int = MAX_SAMPLES
    max_steps: int = MAX_STEPS
    max_body_bytes: int = 4 * 1024 * 1024
    max_upload_bytes: int = MAX_UPLOAD_BYTES  # an upload's size after decompression (a .npz's arrays)
    max_queue: int = ServeSettings().queue
    batch_rows: int = 16  # network rows that concurrent generations may share in one call (studio.jobs)
    render_workers: int = RENDER_WORKERS  # processes drawing preview videos
    max_waiting_renders: int = MAX_WAITING_RENDERS  # videos that may wait for a worker; more get 429
    max_disk_bytes: int = int(ServeSettings().quota_mb * 1024**2)  # results and uploads; the oldest go above it
    max_age_days: float = ServeSettings().keep_days  # results and uploads older than this are deleted (0: kept)


def without_paths(message: str, root: Path) -> str:
    """A message with the results folder's path (and any folders inside it) left out of file names."""
    return re.sub(re.escape(str(root)) + r"(/[^\s/:']*)*/", "", message).replace(str(root), "results")


class Studio:
    """The studio's parts; `generator_factory()` makes the Generator once, on first need."""

    def __init__(
        self,
        generator_factory: Callable[[], Any],
        results_dir: str | Path,
        limits: StudioLimits,
        library: Callable[[], Iterable[LibraryClip]],
    ) -> None:
        self.limits = limits
        self.store = ResultStore(Path(results_dir))
        self.library = Library(library, self.store.root / "uploads", limits.max_upload_bytes)
        self.jobs = JobQueue(limits.max_queue, self.store.root / "jobs", limits.batch_rows)
        self.renders = RenderPool(limits.render_workers, limits.max_waiting_renders)
        self.store.room = self.library.room = self.make_room
        self._generator_factory = generator_factory
        self._model_lock = threading.Lock()
        self._room_lock = threading.Lock()
        self._loaded: list[Any] = []

    def generator(self) -> Any:
        """The Generator, made by the first caller."""
        with self._model_lock:
            if not self._loaded:
                self._loaded.append(self._generator_factory())
            return self._loaded[0]

    def warm(self) -> None:
        """Make the Generator and run it once on a short motion (text encoder, network and solve loaded, their
        first-call costs paid), so that the first job takes as long as the next; `keytween serve` calls this
        in the background once it listens. Requests that need the model meanwhile wait for it."""
        with self._model_lock:
            if not self._loaded:
                self._loaded.append(self._generator_factory())
            model = self._loaded[0]
            from keytween.sampling import SamplingConfig

            model.generate("a person walks", length=WARM_UP_FRAMES, sampling=SamplingConfig(steps=1))

    def prune(self) -> None:
        """Delete results and uploads past their age or the disk quota."""
        self.store.prune(self.limits.max_disk_bytes, self.limits.max_age_days)

    def make_room(self, needed: int) -> None:
        """Room for `needed` more bytes: the oldest results and uploads deleted until they fit in the quota
        with them; DiskFull (507) when they could not, or when the disk has not that much free (and
        MIN_FREE_BYTES more)."""
        quota = self.limits.max_disk_bytes
        if needed > quota:
            raise DiskFull(f"this needs {needed:,} bytes, more than the studio's quota of {quota:,} (--quota-mb)")
        with self._room_lock:
            self.store.prune(quota - needed, self.limits.max_age_days)
            free = shutil.disk_usage(self.store.root).free
        if free < needed + MIN_FREE_BYTES:
            raise DiskFull(
                f"the disk holding the studio's results has {free / 1e6:.0f} MB free; this needs "
                f"{needed / 1e6:.1f} MB and {MIN_FREE_BYTES / 1e6:.0f} MB are kept free"
            )

    def job_out(self, job: Job) -> JobOut:
        """A job as the API shows it (no server paths in its error)."""
        error = None if job.error is None else without_paths(job.error, self.store.root)
        return JobOut(
            id=job.id,
            kind=job.kind,
            state=job.state,
            progress=round(job.progress, 4),
            error=error,
            result_id=job.result_id,
        )

    def submit(self, kind: str, work: Callable[[Callable[[float], None]], str], rows: int | None = None) -> JobOut:
        """Queue a job (429 when the queue is full); `rows`: see JobQueue.submit."""
        self.prune()
        try:
            return self.job_out(self.jobs.submit(kind, work, rows))
        except QueueFull as error:
            raise HTTPException(429, str(error)) from None

    def close(self) -> None:
        """Stop the job queue and the render workers."""
        self.jobs.close()
        self.renders.close()


async def _studio(request: Request) -> Studio:
    return request.app.state.studio


StudioDep = Annotated[Studio, Depends(_studio)]
