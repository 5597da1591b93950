"""Network calls shared by several sampling loops: `NetworkBatcher`.

Each request's sampling loop (MotionGenerator._sample) runs in a thread of its own, as it would alone:
its refinement, imputation, scheduler step and, after sampling, its skeleton solve stay per request, so
its keys are met exactly as alone. Only the network call is shared: a thread that is a member of a
batcher hands its call (x_t, timesteps, condition encoding) to the batcher, which waits until every
member has handed one in (or left), then runs them as one call per group of equal frame counts (the
U-Net's convolutions would see padding, so lengths that differ are not padded together), at most
`max_rows` rows a call, and gives each thread its rows back. Requests at different steps share calls
(timesteps are per row); caption token counts that differ are padded with hidden tokens.

A thread joins with `with batcher.member():` and leaves when its loop no longer calls the network
(`leave_network()`, which MotionGenerator.generate calls after sampling, before its solve) or at the end
of the block; outside a member thread `shared_call` is a plain call.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, fields, replace

import torch

from keytween.model import ConditionEncoding

Network = Callable[[torch.Tensor, torch.Tensor, ConditionEncoding], torch.Tensor]
_current = threading.local()  # .batcher: the NetworkBatcher this thread is a member of


def shared_call(network: Network, sample: torch.Tensor, timesteps: torch.Tensor, encoding: ConditionEncoding):
    """network(sample, timesteps, encoding), shared with the other members' calls when this thread is a
    member of a NetworkBatcher."""
    batcher = getattr(_current, "batcher", None)
    if batcher is None:
        return network(sample, timesteps, encoding)
    return batcher.call(network, sample, timesteps, encoding)


def leave_network() -> None:
    """This thread makes no more network calls in its batcher (if it is a member): the others stop waiting for it."""
    batcher = getattr(_current, "batcher", None)
    if batcher is not None:
        batcher.leave()


def concat_encodings(encodings: list[ConditionEncoding]) -> ConditionEncoding:
    """One encoding of the rows of several (equal frame counts): condition tokens padded to the longest with
    hidden tokens (zeros the attention never sees); the text part left out (denoise does not read it)."""
    width = max(e.tokens.shape[1] for e in encodings)

    def padded(e: ConditionEncoding) -> tuple[torch.Tensor, torch.Tensor]:
        extra = width - e.tokens.shape[1]
        if not extra:
            return e.tokens, e.padding
        tokens = torch.cat([e.tokens, e.tokens.new_zeros(e.tokens.shape[0], extra, e.tokens.shape[2])], 1)
        return tokens, torch.cat([e.padding, e.padding.new_ones(e.padding.shape[0], extra)], 1)

    pairs = [padded(e) for e in encodings]
    joined = {}
    for field in fields(ConditionEncoding):
        values = [getattr(e, field.name) for e in encodings]
        if field.name == "tokens":
            joined[field.name] = torch.cat([p[0] for p in pairs])
        elif field.name == "padding":
            joined[field.name] = torch.cat([p[1] for p in pairs])
        elif field.name == "text" or any(v is None for v in values):
            joined[field.name] = None
        else:
            joined[field.name] = torch.cat(values)
    return replace(encodings[0], **joined)


@dataclass
class _Call:
    network: Network
    sample: torch.Tensor
    timesteps: torch.Tensor
    encoding: ConditionEncoding
    output: torch.Tensor | None = None
    error: BaseException | None = None

    @property
    def done(self) -> bool:
        return self.output is not None or self.error is not None


class NetworkBatcher:
    """Runs the network calls of its member threads together (see the module); `calls` and `rows_run`
    count what it ran (a call per group and chunk), for tests and benchmarks."""

    def __init__(self, max_rows: int = 16) -> None:
        if max_rows < 1:
            raise ValueError(f"max_rows must be at least 1, got {max_rows}")
        self.max_rows = max_rows
        self._lock = threading.Condition()
        self._members: set[int] = set()
        self._pending: list[_Call] = []
        self._running = False
        self.calls = 0
        self.rows_run: list[int] = []  # rows of each network call run

    @contextlib.contextmanager
    def member(self) -> Iterator[None]:
        """This thread's network calls go through the batcher until it leaves or the block ends."""
        me = threading.get_ident()
        with self._lock:
            self._members.add(me)
        _current.batcher = self
        try:
            yield
        finally:
            self.leave()

    def members(self) -> int:
        """Threads that may still hand in a call."""
        with self._lock:
            return len(self._members)

    def leave(self) -> None:
        """The calling thread hands in no more calls."""
        if getattr(_current, "batcher", None) is self:
            _current.batcher = None
        with self._lock:
            self._members.discard(threading.get_ident())
            self._lock.notify_all()

    def call(self, network: Network, sample: torch.Tensor, timesteps: torch.Tensor, encoding: ConditionEncoding):
        """Hand in a call and wait for its rows (run by whichever member finds the round complete)."""
        call = _Call(network, sample, timesteps, encoding)
        with self._lock:
            self._pending.append(call)
            while not call.done:
                if not self._running and self._pending and len(self._pending) >= len(self._members):
                    self._run_round()
                else:
                    self._lock.wait()
        if call.error is not None:
            raise call.error
        return call.output

    def _run_round(self) -> None:
        """Run every pending call (the lock held on entry and exit, released while the network runs)."""
        round_, self._pending = self._pending, []
        self._running = True
        self._lock.release()
        try:
            groups: dict[tuple, list[_Call]] = {}
            for call in round_:  # FIFO within a group: calls are taken in the order they came
                key = (call.network, call.sample.shape[1:], call.sample.dtype, call.sample.device)
                groups.setdefault(key, []).append(call)
            for group in groups.values():
                for chunk in _chunks(group, self.max_rows):
                    self._run(chunk)
        finally:
            self._lock.acquire()
            self._running = False
            self._lock.notify_all()

    def _run(self, chunk: list[_Call]) -> None:
        try:
            with torch.inference_mode():
                if len(chunk) == 1:
                    only = chunk[0]
                    outputs = [only.network(only.sample, only.timesteps, only.encoding)]
                else:
                    sample = torch.cat([c.sample for c in chunk])
                    timesteps = torch.cat([c.timesteps for c in chunk])
                    joined = chunk[0].network(sample, timesteps, concat_encodings([c.encoding for c in chunk]))
                    outputs = list(joined.split([len(c.sample) for c in chunk]))
            self.calls += 1
            self.rows_run.append(sum(len(c.sample) for c in chunk))
            for call, output in zip(chunk, outputs, strict=True):
                call.output = output
        except BaseException as error:  # every waiting thread gets it, none hangs
            for call in chunk:
                call.error = error


def _chunks(calls: list[_Call], max_rows: int) -> Iterator[list[_Call]]:
    """Consecutive calls in chunks of at most max_rows rows (a call larger than that alone)."""
    chunk: list[_Call] = []
    rows = 0
    for call in calls:
        if chunk and rows + len(call.sample) > max_rows:
            yield chunk
            chunk, rows = [], 0
        chunk.append(call)
        rows += len(call.sample)
    if chunk:
        yield chunk
