"""The studio's job queue: a bounded queue of model work run by one worker thread, with progress.

Model work never runs on the web server's event loop: requests only enqueue a job and read its state,
so pages stay responsive while the worker generates. The worker starts jobs in the order they came
(first in, first out). Generations (jobs submitted with `rows`) run together: each in a thread of its
own, their network calls shared, one call per step for all of them (keytween.pipeline.batch), while the
rows they put in a call stay within `batch_rows`; a job that would exceed it waits for room, and so do
the jobs behind it. Other work (edits) runs alone, once the generations before it have finished.
Each job is written to a journal folder (`<id>.json`) when it is submitted and again when it finishes, so
after the server restarts a client still finds a finished job's result by its id, and a job that was
queued or running then answers that it was lost in the restart (not "no such job").
"""

from __future__ import annotations

import collections
import json
import logging
import re
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

from keytween.errors import InputError
from keytween.files import atomic_write_text, read_json
from keytween.pipeline.batch import NetworkBatcher

logger = logging.getLogger(__name__)
JobState = Literal["queued", "running", "done", "failed"]
# A job's work: given a progress callback (fraction done, 0..1), returns the id of the result it wrote.
Work = Callable[[Callable[[float], None]], str]
# Finished jobs kept for polling; older ones are forgotten first.
KEPT_FINISHED_JOBS = 500
JOB_ID = re.compile(r"[0-9a-f]{32}")


_RECORDED = ("id", "kind", "state", "progress", "error", "result_id", "created")
LOST_IN_RESTART = "lost in a restart: the server stopped before this job finished; submit it again"


class QueueFull(Exception):
    """The job queue holds as many waiting jobs as it may."""


@dataclass
class Job:
    """One unit of model work and where it stands."""

    id: str
    kind: str
    state: JobState = "queued"
    progress: float = 0.0
    error: str | None = None
    result_id: str | None = None
    created: float = field(default_factory=time.time)
    work: Work | None = field(default=None, repr=False)
    rows: int | None = None  # network rows a step of it takes, when it may share network calls (a generation)


class JobQueue:
    """Jobs start in order; generations run together, sharing network calls of at most `batch_rows` rows,
    other jobs alone; at most `max_waiting` wait. Finished jobs are recorded in `journal` (a folder) when
    one is given."""

    def __init__(self, max_waiting: int = 8, journal: Path | None = None, batch_rows: int = 16) -> None:
        self.max_waiting = max_waiting
        self.journal = journal
        self.batch_rows = batch_rows
        self.batcher = NetworkBatcher(batch_rows)
        self._room = threading.Condition()  # guards the two counts below, notified when a generation ends
        self._running = 0  # generations running
        self._running_rows = 0
        if journal is not None:
            journal.mkdir(parents=True, exist_ok=True)
        self._waiting: collections.deque[Job | None] = collections.deque()  # None: stop
        self._held = 0  # 1 while the worker holds the next job, waiting for room to start it (counts as waiting)
        self._jobs: dict[str, Job] = {}
        self._lock = threading.Lock()
        self._arrived = threading.Condition(self._lock)  # notified when a job is queued
        self._finished = threading.Condition()  # notified each time a job finishes
        self._worker = threading.Thread(target=self._run, name="keytween-studio-worker", daemon=True)
        self._worker.start()

    def submit(self, kind: str, work: Work, rows: int | None = None) -> Job:
        """Queue work; raise QueueFull when the queue is full. `rows`: the network rows a step of the work
        takes, when its network calls may be shared with other jobs' (see the module)."""
        job = Job(uuid.uuid4().hex, kind, work=work, rows=rows)
        with self._lock:
            if self.waiting() >= self.max_waiting:
                raise QueueFull(f"the job queue is full ({self.max_waiting} jobs waiting); try again later")
            self._record(job)  # before the worker can see it, so "queued" never overwrites "done"
            self._waiting.append(job)
            self._arrived.notify()
            self._jobs[job.id] = job
            self._forget_old()
        return job

    def _forget_record(self, job_id: str) -> None:
        if self.journal is not None:
            (self.journal / f"{job_id}.json").unlink(missing_ok=True)

    def get(self, job_id: str) -> Job | None:
        """The job with this id (running, or finished now or before a restart), or None."""
        with self._lock:
            job = self._jobs.get(job_id)
        return job if job is not None else self._recorded(job_id)

    def wait(self, job_id: str, seconds: float) -> Job | None:
        """The job with this id once it has finished, or as it stands after `seconds`; None if unknown."""
        deadline = time.monotonic() + seconds
        with self._finished:
            while True:
                job = self.get(job_id)
                left = deadline - time.monotonic()
                if job is None or job.state in ("done", "failed") or left <= 0:
                    return job
                self._finished.wait(left)

    def _recorded(self, job_id: str) -> Job | None:
        if self.journal is None or not JOB_ID.fullmatch(job_id):
            return None
        path = self.journal / f"{job_id}.json"
        try:
            record = read_json(path, 64 * 1024) if path.is_file() and not path.is_symlink() else None
            if record is None:
                return None
            job = Job(**{key: record[key] for key in _RECORDED})  # type: ignore[index]
        except (OSError, ValueError, KeyError, TypeError):
            logger.warning("studio: job record %s cannot be read", path.name)
            return None
        if job.state in ("queued", "running"):  # not in this process: the server stopped before it finished
            job.state, job.error = "failed", LOST_IN_RESTART
        return job

    def _record(self, job: Job) -> None:
        if self.journal is None:
            return
        record = {key: value for key, value in asdict(job).items() if key in _RECORDED}
        try:
            atomic_write_text(self.journal / f"{job.id}.json", json.dumps(record) + "\n")
        except OSError as error:
            logger.warning("studio: job %s not recorded (%s)", job.id, error.strerror)

    def waiting(self) -> int:
        """How many jobs wait to start."""
        return len(self._waiting) + self._held

    def close(self, timeout: float = 5.0) -> None:
        """Stop the worker after the jobs it is running (jobs still waiting are dropped)."""
        with self._lock:
            self._waiting.clear()
            self._waiting.append(None)
            self._arrived.notify()
        deadline = time.monotonic() + timeout
        self._worker.join(timeout)
        with self._room:
            while self._running and deadline > time.monotonic():
                self._room.wait(deadline - time.monotonic())

    def _forget_old(self) -> None:
        finished = [job for job in self._jobs.values() if job.state in ("done", "failed")]
        for job in sorted(finished, key=lambda j: j.created)[: max(0, len(finished) - KEPT_FINISHED_JOBS)]:
            del self._jobs[job.id]

    def _run(self) -> None:
        while True:
            with self._lock:
                while not self._waiting:
                    self._arrived.wait()
                job = self._waiting.popleft()
                if job is None:
                    return
                self._held = 1
            with self._room:
                if job.rows is None:  # alone: once the generations before it are over
                    while self._running:
                        self._room.wait()
                else:  # with the running generations, if their rows leave room
                    while self._running and self._running_rows + job.rows > self.batch_rows:
                        self._room.wait()
                    self._running += 1
                    self._running_rows += job.rows
                self._held = 0
            job.state = "running"
            if job.rows is None:
                self._execute(job)
            else:
                threading.Thread(
                    target=self._execute_shared, args=(job,), name=f"keytween-job-{job.id[:8]}", daemon=True
                ).start()

    def _execute_shared(self, job: Job) -> None:
        """A generation in its own thread, its network calls shared with the other running generations'."""
        try:
            with self.batcher.member():
                self._execute(job)
        finally:
            with self._room:
                self._running -= 1
                self._running_rows -= job.rows or 0
                self._room.notify_all()

    def _execute(self, job: Job) -> None:
        def report(fraction: float, job: Job = job) -> None:
            job.progress = min(1.0, max(job.progress, float(fraction)))

        result_id, state, error = None, "failed", "internal error: the job was interrupted"
        try:
            assert job.work is not None
            result_id = job.work(report)
            state, error = "done", None
        except InputError as failure:
            state, error = "failed", str(failure)
        except Exception as failure:  # a job's failure must never stop the worker
            logger.exception("studio job %s failed", job.id)
            state, error = "failed", f"internal error: {type(failure).__name__}: {failure}"
        finally:
            job.work = None
            # The journal first, then the job clients poll: a client that has seen "done" finds it recorded,
            # even when the server is killed the moment after.
            progress = 1.0 if state == "done" else job.progress
            finished = Job(job.id, job.kind, state, progress, error, result_id, job.created)
            self._record(finished)
            job.result_id, job.error, job.progress, job.state = result_id, error, finished.progress, state
            with self._finished:
                self._finished.notify_all()
