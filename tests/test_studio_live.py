"""keytween studio served by uvicorn on a localhost port, driven over real HTTP connections."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("uvicorn")

from conftest import walking_clip  # noqa: E402
from keytween.motion import Keyframes, Motion  # noqa: E402
from keytween.studio.app import StudioLimits, create_app  # noqa: E402
from studio_server import fetch, free_port, serving  # noqa: E402

# Slow as a whole: its fixtures train, build a corpus or start a server (make test-fast leaves it out).
pytestmark = pytest.mark.slow

SOURCE = Path(__file__).resolve().parents[1] / "src"


def no_model():
    raise AssertionError("downloads must not load the model")


def test_a_bvh_download_does_not_wait_behind_video_renders(tmp_path):
    # Two render workers and one render waiting: three videos of 5 s of motion (seconds each to draw).
    app = create_app(no_model, tmp_path, StudioLimits(render_workers=2, max_waiting_renders=1), library=list)
    motions = [Motion(walking_clip(frames=100, seed=i), 20.0, "a person walks") for i in range(4)]
    result_id = app.state.store.save("generate", motions, Keyframes.empty(), "a person walks", {})
    with serving(app) as url:
        files = f"{url}/api/results/{result_id}/files"
        videos: dict[str, tuple[int, bytes, float]] = {}

        def download(name: str, key: str) -> None:
            start = time.monotonic()
            status, content = fetch(f"{files}/{name}")
            videos[key] = (status, content, time.monotonic() - start)

        threads = [threading.Thread(target=download, args=(f"sample_{i}.mp4", str(i))) for i in range(3)]
        for thread in threads:
            thread.start()
        # All three admitted (two drawn, one waiting), however slowly a loaded machine serves them.
        deadline = time.monotonic() + 30
        while app.state.studio.renders.pending < 3:
            assert time.monotonic() < deadline, f"{app.state.studio.renders.pending} of 3 renders admitted"
            time.sleep(0.02)
        # A fourth video would wait beyond the limit: refused at once, with the published error body.
        status, content = fetch(f"{files}/sample_3.mp4")
        assert status == 429 and "being rendered" in json.loads(content)["detail"]
        # The same video again waits for the render under way (it is not a new one, so not refused).
        threads.append(threading.Thread(target=download, args=("sample_0.mp4", "0 again")))
        threads[-1].start()

        start = time.monotonic()
        status, content = fetch(f"{files}/sample_0.bvh")
        bvh_seconds = time.monotonic() - start
        rendered_by_then = len(videos)
        assert status == 200 and content.startswith(b"HIERARCHY")
        assert fetch(f"{files}/report.json")[0] == 200
        for thread in threads:
            thread.join(120)
    assert rendered_by_then == 0, f"the BVH came after {rendered_by_then} video(s)"
    assert bvh_seconds < 2.0, f"the BVH took {bvh_seconds:.2f} s"
    assert all(status == 200 and content[4:8] == b"ftyp" for status, content, _ in videos.values()), videos.keys()
    assert videos["0"][1] == videos["0 again"][1]
    slowest = max(seconds for _, _, seconds in videos.values())
    assert slowest > 4 * bvh_seconds, (slowest, bvh_seconds)


def test_a_render_whose_worker_dies_is_503_and_the_next_one_renders(tmp_path):
    import multiprocessing
    import os
    import signal

    app = create_app(no_model, tmp_path, StudioLimits(render_workers=1), library=list)
    # Sample 0 long enough (2.5 min of video) that its render is still running when its worker is killed;
    # a 100-frame video renders in well under the time the test waits before the kill.
    clips = [walking_clip(frames=frames, seed=i) for i, frames in enumerate((3000, 100))]
    motions = [Motion(clip, 20.0, "a person walks") for clip in clips]
    result_id = app.state.store.save("generate", motions, Keyframes.empty(), "a person walks", {})
    with serving(app) as url:
        files = f"{url}/api/results/{result_id}/files"
        answers: list[tuple[int, bytes]] = []
        thread = threading.Thread(target=lambda: answers.append(fetch(f"{files}/sample_0.mp4")))
        thread.start()
        deadline = time.monotonic() + 30
        while not (workers := [p for p in multiprocessing.active_children() if p.name.startswith("ForkServer")]):
            assert time.monotonic() < deadline, "no render worker started"
            time.sleep(0.05)
        time.sleep(0.3)
        for worker in workers:
            os.kill(worker.pid, signal.SIGKILL)  # as the kernel's out-of-memory killer would
        thread.join(60)
        status, content = answers[0]
        assert status == 503 and "stopped before it finished" in json.loads(content)["detail"]
        assert fetch(f"{files}/sample_0.bvh")[0] == 200
        status, content = fetch(f"{files}/sample_1.mp4")
        assert status == 200 and content[4:8] == b"ftyp"
    assert not (tmp_path / result_id / "sample_0.mp4").exists()


@contextlib.contextmanager
def studio_process(model, results, port: int, queue: int):
    """`keytween serve` in a child process until the block ends (then killed, as a crash would)."""
    environment = {**os.environ, "PYTHONPATH": str(SOURCE), "OMP_NUM_THREADS": "1", "KEYTWEEN_THREADS": "1"}
    command = [
        sys.executable,
        "-m",
        "keytween",
        "serve",
        "--model",
        str(model),
        "--results",
        str(results),
        "--port",
        str(port),
        "--queue",
        str(queue),
    ]
    # Its output goes to a file (a pipe no one reads would fill and stall the server): read it on failure.
    log = Path(results) / f"studio-{port}.log"
    with log.open("w") as output:
        process = subprocess.Popen(command, env=environment, stdout=output, stderr=subprocess.STDOUT, text=True)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            with contextlib.suppress(OSError):  # refused until it listens
                if fetch(f"{url}/api/jobs/{'0' * 32}", timeout=2)[0] == 404:
                    break
            assert process.poll() is None, log.read_text()[-4000:]
            assert time.monotonic() < deadline, "the studio did not start"
            time.sleep(0.2)
        yield url
    finally:
        process.kill()
        process.wait(10)


def test_twenty_concurrent_jobs_survive_a_crash_and_restart(tiny_model, tmp_path):
    body = {"text": "a person walks", "length": 40, "steps": 2, "samples": 1}
    with studio_process(tiny_model, tmp_path, free_port(), queue=20) as url:
        answers: list[tuple[int, bytes]] = []
        threads = [
            threading.Thread(
                target=lambda seed=seed: answers.append(fetch(f"{url}/api/generate", body | {"seed": seed}))
            )
            for seed in range(20)
        ]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(60)
        assert sorted(status for status, _ in answers) == [202] * 20, answers
        job_ids = [json.loads(content)["id"] for _, content in answers]
        finished: dict[str, dict] = {}
        deadline = time.monotonic() + 120
        while len(finished) < 20:
            assert time.monotonic() < deadline, f"{len(finished)} of 20 jobs finished"
            for job_id in set(job_ids) - set(finished):
                job = json.loads(fetch(f"{url}/api/jobs/{job_id}")[1])
                if job["state"] in ("done", "failed"):
                    finished[job_id] = job
            time.sleep(0.1)
        failed = [job["error"] for job in finished.values() if job["state"] != "done"]
        assert not failed, failed
    # The server was killed (SIGKILL: nothing flushed on the way out); a new one serves the same folder.
    with studio_process(tiny_model, tmp_path, free_port(), queue=20) as url:
        for job_id, job in finished.items():
            status, content = fetch(f"{url}/api/jobs/{job_id}")
            assert status == 200 and json.loads(content) == job
            status, content = fetch(f"{url}/api/results/{job['result_id']}")
            assert status == 200 and json.loads(content)["samples"][0]["frames"] == 40
            assert fetch(f"{url}/api/results/{job['result_id']}/files/sample_0.npz")[0] == 200
        assert len({job["result_id"] for job in finished.values()}) == 20
