"""The studio under hostile input and a hostile machine: a full disk, a tight quota, a restart with jobs
queued, hostile Host headers, cross-site requests, streamed oversized bodies and hostile uploads. Each
answers 4xx/507 with nothing kept, never 500."""

from __future__ import annotations

import errno
import io
import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fastapi")
from fastapi.testclient import TestClient  # noqa: E402

from conftest import walking_clip  # noqa: E402
from keytween.bvh import format_bvh  # noqa: E402
from keytween.motion import Motion  # noqa: E402
from keytween.pipeline import MotionGenerator  # noqa: E402
from keytween.studio.app import LibraryClip, StudioLimits, create_app  # noqa: E402

BASE_URL = "http://127.0.0.1:8000"


@pytest.fixture(scope="module")
def generator(tiny_model) -> MotionGenerator:
    return MotionGenerator(tiny_model)


def small_library() -> list[LibraryClip]:
    return [LibraryClip("c0", "a person walks", walking_clip(frames=40), 20.0)]


def studio(generator, folder: Path, **limits) -> TestClient:
    return TestClient(create_app(lambda: generator, folder, StudioLimits(**limits), small_library), base_url=BASE_URL)


def npz_bytes(motion: Motion) -> bytes:
    buffer = io.BytesIO()
    arrays = {"joints": motion.joints, "fps": np.array(motion.fps)}
    if motion.text is not None:
        arrays["text"] = np.array(motion.text)
    np.savez_compressed(buffer, **arrays)
    return buffer.getvalue()


def stored_bytes(folder: Path) -> int:
    return sum(path.stat().st_size for path in folder.rglob("*") if path.is_file() and path.parent.name != "jobs")


def leftovers(folder: Path) -> list[str]:
    """What is in uploads/ besides finished uploads (u<id>.npz with its u<id>.json)."""
    names = sorted(path.name for path in (folder / "uploads").iterdir())
    return [name for name in names if not (name.startswith("u") and name.endswith((".npz", ".json")))]


def test_a_host_with_junk_after_the_brackets_is_refused(generator, tmp_path):
    with studio(generator, tmp_path) as client:
        for host in ("[::1]evil.com", "[::1]:80evil", "[::1]x:8000"):
            answer = client.get("/api/jobs/" + "0" * 32, headers={"host": host})
            assert answer.status_code == 400 and "Host" in answer.json()["detail"], host
        assert client.get("/api/jobs/" + "0" * 32, headers={"host": "[::1]:8000"}).status_code == 404


def test_a_cross_site_read_of_the_api_starts_no_work(generator, tmp_path):
    built = []

    def library() -> list[LibraryClip]:
        built.append(True)
        return small_library()

    app = create_app(lambda: generator, tmp_path, StudioLimits(), library)
    with TestClient(app, base_url=BASE_URL) as client:
        answer = client.get("/api/library", headers={"sec-fetch-site": "cross-site"})
        assert answer.status_code == 403
        time.sleep(0.2)
        assert not built  # the corpus build was not started
        assert client.get("/", headers={"sec-fetch-site": "cross-site"}).status_code == 200  # a link to the page
        assert client.get("/api/library", headers={"sec-fetch-site": "same-origin"}).status_code == 200


def test_a_streamed_body_over_the_limit_is_413(generator, tmp_path):
    chunk = b"x" * 65536
    with studio(generator, tmp_path, max_body_bytes=1024 * 1024) as client:
        boundary = "b0undary"
        head = f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="a.bvh"\r\n\r\n'.encode()

        def body():
            yield head
            for _ in range(48):  # 3 MiB, no Content-Length: sent chunked
                yield chunk

        answer = client.post(
            "/api/upload", content=body(), headers={"content-type": f"multipart/form-data; boundary={boundary}"}
        )
        assert answer.status_code == 413, answer.text
        assert leftovers(tmp_path) == []


def test_hostile_bvh_uploads_are_400(generator, tmp_path):
    text = format_bvh(Motion(walking_clip(frames=20), 20.0))
    tiny_frame = text.replace("Frame Time: 0.05", "Frame Time: 1e-320")
    deep_mapping = '{"pelvis": ' + '{"a": ' * 5000 + '"Hips"' + "}" * 5000 + "}"
    with studio(generator, tmp_path) as client:
        answer = client.post("/api/upload", files={"file": ("t.bvh", tiny_frame.encode())})
        assert answer.status_code == 400 and "Frame Time" in answer.json()["detail"], answer.text
        answer = client.post(
            "/api/upload", files={"file": ("t.bvh", text.encode())}, data={"bvh_mapping": deep_mapping}
        )
        assert answer.status_code in (400, 422), answer.text  # longer than the form field takes
        answer = client.post(
            "/api/upload",
            files={"file": ("t.bvh", text.encode())},
            data={"bvh_mapping": '{"a": ' * 70 + "1" + "}" * 70},
        )
        assert answer.status_code == 400 and "nested 70 deep" in answer.json()["detail"], answer.text
        assert leftovers(tmp_path) == []


def test_an_upload_that_would_be_stored_many_times_larger_is_refused(generator, tmp_path):
    # 2.5 fps for 16 minutes: resampled to the model's 20 fps it would be stored 8 times as many frames.
    slow = Motion(walking_clip(frames=2400, fps=2.5), 2.5, "a slow walk")
    with studio(generator, tmp_path) as client:
        answer = client.post("/api/upload", files={"file": ("slow.bvh", format_bvh(slow).encode())})
        assert answer.status_code == 400 and "2,400 frames at 2.5 fps (16.0 minutes)" in answer.json()["detail"]
        assert leftovers(tmp_path) == [] and not list((tmp_path / "uploads").glob("u*"))


def test_an_npz_with_a_huge_text_never_reaches_the_library(generator, tmp_path):
    motion = Motion(walking_clip(frames=20), 20.0, "walk " * 400_000)
    with studio(generator, tmp_path) as client:
        answer = client.post("/api/upload", files={"file": ("big.npz", npz_bytes(motion))})
        assert answer.status_code == 400 and "2,000,000 characters" in answer.json()["detail"], answer.text
        assert len(client.get("/api/library").content) < 10_000


def test_the_quota_is_held_to_the_byte(generator, tmp_path):
    quota = 200_000
    with studio(generator, tmp_path, max_disk_bytes=quota) as client:
        for seed in range(8):
            motion = Motion(walking_clip(frames=200, seed=seed), 20.0, f"walk {seed}")
            answer = client.post("/api/upload", files={"file": (f"w{seed}.npz", npz_bytes(motion))})
            assert answer.status_code == 201, answer.text
            assert stored_bytes(tmp_path) <= quota, seed
        too_big = Motion(walking_clip(frames=4000), 20.0, "longer than the quota holds")
        answer = client.post("/api/upload", files={"file": ("big.npz", npz_bytes(too_big))})
        assert answer.status_code == 507 and "quota" in answer.json()["detail"], answer.text
        assert stored_bytes(tmp_path) <= quota and leftovers(tmp_path) == []


def test_a_full_disk_is_507_and_keeps_nothing(generator, tmp_path, monkeypatch):
    import keytween.studio.state as state

    motion = Motion(walking_clip(frames=40), 20.0, "a walk")
    with studio(generator, tmp_path) as client:
        real = state.shutil.disk_usage
        monkeypatch.setattr(state.shutil, "disk_usage", lambda path: real(path)._replace(free=1024))
        answer = client.post("/api/upload", files={"file": ("w.npz", npz_bytes(motion))})
        assert answer.status_code == 507 and "MB free" in answer.json()["detail"], answer.text
        monkeypatch.setattr(state.shutil, "disk_usage", real)

        def no_space(self, path):
            Path(path).write_bytes(b"half a file")
            raise OSError(errno.ENOSPC, "No space left on device", str(path))

        monkeypatch.setattr(Motion, "save", no_space)
        answer = client.post("/api/upload", files={"file": ("w.npz", npz_bytes(motion))})
        assert answer.status_code == 507 and "full" in answer.json()["detail"], answer.text
        assert leftovers(tmp_path) == [] and not list((tmp_path / "uploads").glob("u*"))
        job = client.post("/api/generate", json={"text": "a person walks", "length": 40, "steps": 2}).json()
        for _ in range(600):
            job = client.get(f"/api/jobs/{job['id']}").json()
            if job["state"] in ("done", "failed"):
                break
            time.sleep(0.05)
        assert job["state"] == "failed" and "full" in job["error"] and "internal" not in job["error"], job
        assert not [path for path in tmp_path.iterdir() if len(path.name) == 32]  # no half-written result


def test_a_job_queued_at_a_restart_answers_that_it_was_lost(generator, tmp_path):
    release = threading.Event()

    class Held:
        """The generator, held until released: the first job runs for as long as the test wants."""

        def __getattr__(self, name):
            if name == "generate":
                release.wait(30)
            return getattr(generator, name)

    body = {"text": "a person walks", "length": 40, "steps": 2}
    first = create_app(lambda: Held(), tmp_path, StudioLimits(), small_library)
    with TestClient(first, base_url=BASE_URL) as client:
        running = client.post("/api/generate", json=body).json()["id"]
        queued = client.post("/api/generate", json=body).json()["id"]
        restarted = create_app(lambda: generator, tmp_path, StudioLimits(), small_library)  # the folder as killed
        with TestClient(restarted, base_url=BASE_URL) as later:
            for job_id in (running, queued):
                answer = later.get(f"/api/jobs/{job_id}")
                assert answer.status_code == 200, answer.text
                assert answer.json()["state"] == "failed" and "lost in a restart" in answer.json()["error"]
            assert later.get("/api/jobs/" + "0" * 32).status_code == 404
        release.set()


def test_serve_refuses_a_broken_model_at_start(monkeypatch, tmp_path, tiny_model, capsys):
    import shutil

    import uvicorn

    from keytween.checkpoint import resolve
    from keytween.cli import main
    from studio_server import free_port

    model = resolve(tiny_model)  # the run's latest checkpoint: config.json and model.safetensors
    monkeypatch.setattr(uvicorn, "run", lambda app, **options: pytest.fail("the server started"))
    for name, change in (("heads", 0), ("channels", "abc"), ("channels", 200_000), ("fps", "abc")):
        broken = tmp_path / f"{name}-{change}"
        shutil.copytree(model, broken)
        config = json.loads((broken / "config.json").read_text())
        section = config["model"] if name in config["model"] else config
        section[name] = change
        (broken / "config.json").write_text(json.dumps(config))
        argv = ["serve", "--model", str(broken), "--port", str(free_port()), "--results", str(tmp_path / "r")]
        assert main(argv) == 2, (name, change)
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and ("config.json" in err or "model.safetensors" in err), err
    (tmp_path / "digits").mkdir()
    shutil.copy(model / "model.safetensors", tmp_path / "digits")
    (tmp_path / "digits" / "config.json").write_text('{"format": 2, "x": ' + "9" * 5000 + "}")
    argv = ["serve", "--model", str(tmp_path / "digits"), "--port", str(free_port()), "--results", str(tmp_path / "r")]
    assert main(argv) == 2 and "5,000 digits" in capsys.readouterr().err


def test_the_video_of_a_prompt_with_matplotlib_math_is_made(generator, tmp_path):
    with studio(generator, tmp_path) as client:
        answer = client.post("/api/generate", json={"text": "a $x^$ walk $\\foo$", "length": 40, "steps": 2})
        job_id = answer.json()["id"]
        for _ in range(1200):
            job = client.get(f"/api/jobs/{job_id}").json()
            if job["state"] in ("done", "failed"):
                break
            time.sleep(0.05)
        assert job["state"] == "done", job
        video = client.get(f"/api/results/{job['result_id']}/files/sample_0.mp4")
        assert video.status_code == 200 and video.content[4:8] == b"ftyp", video.text[:200]
