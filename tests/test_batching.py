"""Generations that share network calls (keytween.pipeline.batch) and the studio's job queue that runs
them together: the same motions as alone, one call per step, bounded rows, first in first out."""

from __future__ import annotations

import threading

import numpy as np
import pytest
import torch

from keytween.metrics import max_keyframe_error
from keytween.model import ConditionEncoding
from keytween.motion import Keyframes
from keytween.pipeline import MotionGenerator
from keytween.pipeline.batch import NetworkBatcher, concat_encodings, shared_call
from keytween.sampling import SamplingConfig
from keytween.studio.jobs import JobQueue

STEPS = 4


@pytest.fixture(scope="module")
def generator(tiny_model) -> MotionGenerator:
    return MotionGenerator(tiny_model)


def keys(length: int, shift: float) -> Keyframes:
    positions = np.zeros((2, 22, 3))
    positions[:, 0] = [[shift, 0.9, 0.0], [shift + 0.5, 0.9, 1.0]]
    mask = np.zeros((2, 22), bool)
    mask[:, 0] = True
    return Keyframes(np.array([0, length - 1]), positions, mask)


# (text, length, seed, samples, keyed, guidance): two lengths, so two groups of calls; captions of different
# token counts; one at guidance 1 (one branch: half the rows).
REQUESTS = [
    ("a person walks", 40, 1, 1, True, None),
    ("a person walks forward slowly and then turns around to the left", 40, 2, 2, False, None),
    ("a person jumps", 40, 3, 1, True, 1.0),
    ("a person waves", 24, 4, 1, True, None),
]


def run(generator: MotionGenerator, request: tuple) -> object:
    text, length, seed, samples, keyed, guidance = request
    return generator.generate(
        text,
        keys(length, 0.1 * seed) if keyed else None,
        length=length,
        num_samples=samples,
        seed=seed,
        sampling=SamplingConfig(steps=STEPS, guidance_scale=guidance),
    )


def test_shared_calls_give_the_motions_of_each_request_alone_and_one_call_per_step_and_length(generator):
    alone = [run(generator, request) for request in REQUESTS]
    batcher = NetworkBatcher(max_rows=64)
    together: list = [None] * len(REQUESTS)
    everyone_in = threading.Barrier(len(REQUESTS))

    def member(i: int) -> None:
        with batcher.member():
            everyone_in.wait()  # all are members before the first call: every step is one round
            together[i] = run(generator, REQUESTS[i])

    threads = [threading.Thread(target=member, args=(i,)) for i in range(len(REQUESTS))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(120)
    assert all(result is not None for result in together)
    # One call per step for each of the two lengths, not one per request and step.
    assert batcher.calls == 2 * STEPS
    assert sorted(set(batcher.rows_run)) == [2, 2 + 4 + 1]  # 24 frames: 2 rows; 40 frames: 2 + 2*2 + 1
    for request, a, b in zip(REQUESTS, alone, together, strict=True):
        for first, second in zip(a.motions, b.motions, strict=True):
            np.testing.assert_allclose(second.joints, first.joints, atol=1e-4)
            if request[4]:
                assert max_keyframe_error(second.joints, second.keyframes) < 1e-6


def test_shared_calls_pad_caption_tokens_without_changing_a_row():
    tokens = [torch.randn(2, n, 8) for n in (3, 5)]
    padding = [torch.zeros(2, n, dtype=torch.bool) for n in (3, 5)]
    padding[0][:, 2] = True
    encodings = [ConditionEncoding(torch.randn(2, 6, 4), t, p, torch.ones(2, 6, dtype=torch.bool)) for t, p in
                 zip(tokens, padding, strict=True)]  # fmt: skip
    joined = concat_encodings(encodings)
    assert joined.tokens.shape == (4, 5, 8) and joined.padding[:2, 3:].all() and not joined.padding[2:].any()
    assert torch.equal(joined.tokens[:2, :3], tokens[0]) and torch.equal(joined.padding[:2, :3], padding[0])
    assert torch.equal(joined.keyframe_embedding, torch.cat([e.keyframe_embedding for e in encodings]))


def test_a_call_outside_a_batcher_is_a_plain_call_and_errors_reach_every_member():
    encoding = ConditionEncoding(None, torch.zeros(1, 1, 2), torch.zeros(1, 1, dtype=torch.bool), torch.ones(1, 4))
    assert shared_call(lambda x, t, e: x + 1, torch.zeros(1, 4, 2), torch.zeros(1), encoding).sum() == 8
    batcher = NetworkBatcher()
    failures: list[str] = []
    everyone_in = threading.Barrier(2)

    def broken(x, t, e):
        raise RuntimeError("the network broke")

    def member() -> None:
        with batcher.member():
            everyone_in.wait()
            try:
                shared_call(broken, torch.zeros(1, 4, 2), torch.zeros(1), encoding)
            except RuntimeError as error:
                failures.append(str(error))

    threads = [threading.Thread(target=member) for _ in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(30)
    assert failures == ["the network broke"] * 2 and batcher.members() == 0


def test_the_queue_starts_jobs_in_order_bounds_the_shared_rows_and_runs_other_work_alone(tmp_path):
    queue = JobQueue(max_waiting=20, journal=tmp_path, batch_rows=4)
    lock = threading.Lock()
    running: dict[str, int] = {}
    started: list[tuple[str, int, int]] = []  # (job, rows running with it, jobs running with it)
    release = {name: threading.Event() for name in "abcdefg"}

    def work(name: str, rows: int | None):
        def body(report) -> str:
            with lock:
                running[name] = rows or 0
                started.append((name, sum(running.values()), len(running)))
            release[name].wait(30)
            with lock:
                del running[name]
            return name

        return body

    # a, b share (2 + 2 rows); c (2) waits for room, d (an edit) for every generation before it, e (8 rows,
    # over the bound) runs once none is left, f and g behind it keep their order.
    plan = [("a", 2), ("b", 2), ("c", 2), ("d", None), ("e", 8), ("f", 2), ("g", 2)]
    jobs = {name: queue.submit("generate" if rows else "edit", work(name, rows), rows) for name, rows in plan}

    def wait_started(count: int) -> None:
        while True:
            with lock:
                if len(started) >= count:
                    return
            queue.wait(jobs["a"].id, 0.01)  # a short wait on the queue's own state, not a sleep

    wait_started(2)
    assert [s[0] for s in started] == ["a", "b"]
    for name, count in (("a", 3), ("b", 3), ("c", 4), ("d", 5), ("e", 6), ("f", 7), ("g", 7)):
        release[name].set()
        wait_started(count)
    for name in "abcdefg":
        assert queue.wait(jobs[name].id, 30).state == "done"
    assert [s[0] for s in started] == list("abcdefg")  # first in, first out
    assert all(rows <= 4 or alone == 1 for _, rows, alone in started)  # within the bound, or alone
    assert dict((s[0], s[2]) for s in started)["d"] == 1  # the edit ran alone
    assert dict((s[0], s[2]) for s in started)["e"] == 1
    queue.close()


def test_a_job_seen_finished_is_already_in_the_journal(tmp_path):
    """A client that has seen a job finish must find it so after a crash the moment after: the journal is
    written before the job's state changes, for results and for failures."""
    import json
    import time

    from keytween.errors import InputError

    queue = JobQueue(max_waiting=64, journal=tmp_path)

    def refused(report):
        raise InputError("no such clip")

    try:
        for index in range(40):
            job = queue.submit("generate", (lambda report, i=index: f"r{i}") if index % 2 else refused, rows=1)
            deadline = time.monotonic() + 10
            while job.state not in ("done", "failed"):  # the poller's view, without wait()
                assert time.monotonic() < deadline
            recorded = json.loads((tmp_path / f"{job.id}.json").read_text())
            assert (recorded["state"], recorded["result_id"], recorded["error"]) == (
                job.state,
                job.result_id,
                job.error,
            )
            assert recorded["state"] == ("done" if index % 2 else "failed")
    finally:
        queue.close()
