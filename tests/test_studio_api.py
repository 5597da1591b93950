"""keytween studio's HTTP API, through FastAPI's TestClient with the tiny model."""

from __future__ import annotations

import base64
import json
import threading
import time

import numpy as np
import pytest

pytest.importorskip("fastapi")
from fastapi.testclient import TestClient  # noqa: E402

from conftest import walking_clip  # noqa: E402
from keytween.bvh import load_bvh  # noqa: E402
from keytween.geometry import across_weights, body_headings  # noqa: E402
from keytween.motion import Keyframes, Motion  # noqa: E402
from keytween.pipeline import MotionGenerator  # noqa: E402
from keytween.studio.app import LibraryClip, StudioLimits, create_app  # noqa: E402

LENGTH = 40
BASE_URL = "http://127.0.0.1:8000"  # a Host the studio answers to (TestClient's default, testserver, is not)


@pytest.fixture(scope="module")
def generator(tiny_model) -> MotionGenerator:
    return MotionGenerator(tiny_model)


def small_library() -> list[LibraryClip]:
    return [LibraryClip(f"c{i}", f"a person walks ({i})", walking_clip(frames=60, seed=i), 20.0) for i in range(3)]


@pytest.fixture(scope="module")
def client(generator, tmp_path_factory):
    app = create_app(lambda: generator, tmp_path_factory.mktemp("studio"), StudioLimits(max_queue=4), small_library)
    with TestClient(app, base_url=BASE_URL) as client:
        yield client


def keyframe_file(**overrides) -> dict:
    data = {
        "fps": 20,
        "length": LENGTH,
        "keyframes": [
            {"frame": 0, "joints": {"pelvis": [0.0, 0.93, 0.0]}},
            {"frame": LENGTH - 1, "joints": {"pelvis": [0.4, 0.9, 1.2], "left_wrist": [0.6, 1.0, 1.3]}},
        ],
    }
    return data | overrides


def wait(client: TestClient, job_id: str, timeout: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/api/jobs/{job_id}").json()
        assert 0.0 <= job["progress"] <= 1.0
        if job["state"] in ("done", "failed"):
            return job
        time.sleep(0.05)
    raise AssertionError(f"job {job_id} did not finish in {timeout} s")


def generate(client: TestClient, samples: int = 2, **extra) -> str:
    body = {"text": "a person walks", "samples": samples, "steps": 3, "seed": 1, "keyframes": keyframe_file()} | extra
    answer = client.post("/api/generate", json=body)
    assert answer.status_code == 202, answer.text
    job = wait(client, answer.json()["id"])
    assert job["state"] == "done", job
    return job["result_id"]


def decode(array: dict) -> np.ndarray:
    return np.frombuffer(base64.b64decode(array["data"]), "<f4").reshape(array["shape"])


@pytest.fixture(scope="module")
def result_id(client) -> str:
    return generate(client)


@pytest.mark.slow
def test_generate_result_and_downloads(client, result_id, tmp_path):
    result = client.get(f"/api/results/{result_id}").json()
    assert result["length"] == LENGTH and len(result["samples"]) == 2
    for sample in result["samples"]:
        joints = decode(sample["joints"])
        assert joints.shape == (LENGTH, 22, 3)
        np.testing.assert_allclose(joints[LENGTH - 1, 0], [0.4, 0.9, 1.2], atol=1e-4)  # keyframes met exactly
        assert sample["report"]["keyframe_error_max_cm"] < 0.01
        assert sample["keyframes"]["keyframes"][1]["frame"] == LENGTH - 1
        # The body's heading per frame by the one heading rule, for the viewer's facing knob.
        np.testing.assert_allclose(
            decode(sample["headings_deg"]), np.degrees(body_headings(joints.astype(float))), atol=1e-4
        )
    assert [k["frame"] for k in result["keyframes"]["keyframes"]] == [0, LENGTH - 1]
    assert result["settings"]["seed"] == 1 and result["settings"]["steps"] == 3 and result["settings"]["created"] > 0

    npz = client.get(f"/api/results/{result_id}/files/sample_1.npz")
    assert npz.status_code == 200
    (tmp_path / "s.npz").write_bytes(npz.content)
    motion = Motion.load(tmp_path / "s.npz")
    np.testing.assert_allclose(motion.joints, decode(result["samples"][1]["joints"]))

    bvh = client.get(f"/api/results/{result_id}/files/sample_0.bvh")
    assert bvh.status_code == 200
    (tmp_path / "s.bvh").write_bytes(bvh.content)
    assert load_bvh(tmp_path / "s.bvh", preset="keytween", retarget=False).num_frames == LENGTH

    mp4 = client.get(f"/api/results/{result_id}/files/sample_0.mp4")
    assert mp4.status_code == 200 and mp4.headers["content-type"] == "video/mp4" and len(mp4.content) > 1000

    keyframes = client.get(f"/api/results/{result_id}/files/keyframes.json").json()
    assert keyframes["length"] == LENGTH and keyframes["keyframes"][0]["joints"]["pelvis"] == [0.0, 0.93, 0.0]


def test_info_library_and_openapi(client, generator):
    info = client.get("/api/info").json()
    assert info["limits"]["max_frames"] == generator.max_frames and info["joint_names"][0] == "pelvis"
    assert info["heading_weights"] == across_weights().tolist()
    entries = client.get("/api/library?wait=10").json()["clips"]
    assert [e["id"] for e in entries] == ["c0", "c1", "c2"] and entries[0]["frames"] == 60
    clip = client.get("/api/library/c1").json()
    np.testing.assert_allclose(decode(clip["joints"]), walking_clip(frames=60, seed=1), atol=1e-6)
    spec = client.get("/openapi.json").json()
    assert {
        "/api/generate",
        "/api/edit",
        "/api/jobs/{job_id}",
        "/api/results/{result_id}",
        "/api/results/{result_id}/files/{name}",
        "/api/library",
        "/api/library/{clip_id}",
        "/api/upload",
    } <= set(spec["paths"])
    schemas = set(spec["components"]["schemas"])
    assert {"GenerateRequest", "EditRequest", "JobOut", "ResultOut", "KeyframeFileIn"} <= schemas
    # The refinements /api/info offers are the ones a request may name.
    for request in ("GenerateRequest", "EditRequest"):
        field = spec["components"]["schemas"][request]["properties"]["refinement"]
        assert field["enum"] == info["refinements"], (request, field)
    assert client.get("/").status_code == 200 and "keytween studio" in client.get("/").text
    assert client.get("/static/app.js").status_code == 200


class GatedLibrary:
    """The corpus as a fresh machine builds it: it takes a while (there minutes; here until the test
    opens the gate, with a generous limit so that a studio that waits for it fails instead of hanging)."""

    def __init__(self) -> None:
        self.gate = threading.Event()
        self.started = threading.Event()

    def __call__(self) -> list[LibraryClip]:
        self.started.set()
        assert self.gate.wait(60.0), "the test never opened the gate"
        return slow_clips()


def slow_clips() -> list[LibraryClip]:
    return [
        LibraryClip(f"c{i}", caption, walking_clip(frames=60, seed=i), 20.0, "corpus", actions)
        for i, (caption, actions) in enumerate(
            [("a person walks, then waves", ("walk", "wave")), ("someone jumps", ("jump",))]
        )
    ]


def failing_library() -> list[LibraryClip]:
    raise OSError("no space left on device")


@pytest.mark.slow
def test_the_library_answers_at_once_while_the_corpus_is_built(generator, tmp_path):
    library = GatedLibrary()
    app = create_app(lambda: generator, tmp_path, library=library)
    upload = Motion(walking_clip(frames=30), 20.0, "an uploaded walk")
    upload.save(tmp_path / "walk.npz")
    with TestClient(app, base_url=BASE_URL) as client:
        building = client.get("/api/library")  # answered while the build is held at the gate
        assert building.status_code == 200
        empty = {"corpus": "building", "corpus_seconds": 0, "corpus_error": None, "actions": [], "clips": []}
        assert building.json() | {"corpus_seconds": 0} == empty
        refused = client.get("/api/library/c0")  # a corpus clip before the list has it
        assert refused.status_code == 409 and "being built" in refused.json()["detail"]
        # Uploads are listed and read meanwhile.
        added = client.post("/api/upload", files={"file": ("walk.npz", (tmp_path / "walk.npz").read_bytes())}).json()
        meanwhile = client.get("/api/library").json()
        assert meanwhile["corpus"] == "building" and [e["id"] for e in meanwhile["clips"]] == [added["id"]]
        assert client.get(f"/api/library/{added['id']}").status_code == 200
        early = client.get("/api/library?wait=0.05").json()  # the wait ends before the build does
        assert library.started.is_set() and early["corpus"] == "building" and early["corpus_seconds"] > 0
        library.gate.set()
        ready = client.get("/api/library?wait=10").json()
        assert ready["corpus"] == "ready" and ready["corpus_seconds"] >= early["corpus_seconds"]
        assert [e["id"] for e in ready["clips"]] == ["c0", "c1", added["id"]]
        assert ready["actions"] == ["jump", "walk", "wave"]
        assert ready["clips"][0]["actions"] == ["walk", "wave"] and ready["clips"][2]["actions"] == []
        clip = client.get("/api/library/c1").json()
        assert clip["actions"] == ["jump"] and clip["source"] == "corpus"
        spec = client.get("/openapi.json").json()
        answer = spec["paths"]["/api/library"]["get"]["responses"]["200"]["content"]["application/json"]["schema"]
        assert answer == {"$ref": "#/components/schemas/LibraryOut"}
        assert "409" in spec["paths"]["/api/library/{clip_id}"]["get"]["responses"]
    app = create_app(lambda: generator, tmp_path, library=failing_library)
    with TestClient(app, base_url=BASE_URL) as client:
        failed = client.get("/api/library?wait=10")
        assert failed.status_code == 200 and failed.json()["corpus"] == "failed"
        assert "could not be built" in failed.json()["corpus_error"] and "no space" not in failed.text
        assert [e["id"] for e in failed.json()["clips"]] == [added["id"]]  # the uploads are still there
        assert client.get("/api/library/c0").status_code == 404


def test_the_library_lists_each_corpus_clip_as_soon_as_it_is_built(generator, tmp_path):
    import threading

    release = threading.Event()

    def clip_by_clip():
        yield LibraryClip("c0", "a person walks", walking_clip(frames=40), 20.0, "corpus", ("walk",))
        release.wait(10)
        yield LibraryClip("c1", "someone jumps", walking_clip(frames=40, seed=1), 20.0, "corpus", ("jump",))

    app = create_app(lambda: generator, tmp_path, library=clip_by_clip)
    with TestClient(app, base_url=BASE_URL) as client:
        client.get("/api/library")
        listed = client.get("/api/library?wait=0.3").json()
        for _ in range(50):  # the build thread's first clip
            if listed["clips"]:
                break
            listed = client.get("/api/library?wait=0.1").json()
        assert listed["corpus"] == "building" and [e["id"] for e in listed["clips"]] == ["c0"]
        assert client.get("/api/library/c0").json()["caption"] == "a person walks"
        assert client.get("/api/library/c1").status_code == 409
        release.set()
        ready = client.get("/api/library?wait=10").json()
        assert ready["corpus"] == "ready" and [e["id"] for e in ready["clips"]] == ["c0", "c1"]


def test_the_built_in_library_generated_clip_by_clip_is_the_cached_corpus_test_split(tmp_path, monkeypatch):
    from keytween.data.corpus import load_builtin
    from keytween.studio.store import corpus_library

    monkeypatch.setenv("KEYTWEEN_CACHE", str(tmp_path / "fresh"))
    lazy = list(corpus_library(num_clips=30))  # no cache: each clip generated on its own
    monkeypatch.setenv("KEYTWEEN_CACHE", str(tmp_path / "built"))
    load_builtin(num_clips=30, workers=1)
    cached = list(corpus_library(num_clips=30))  # from the corpus' cache
    assert len(lazy) == 3 and [c.id for c in lazy] == [c.id for c in cached]
    assert [c.caption for c in lazy] == [c.caption for c in cached]
    assert [c.actions for c in lazy] == [c.actions for c in cached]
    assert all(np.allclose(a.joints, b.joints, atol=1e-5) for a, b in zip(lazy, cached, strict=True))


def test_upload_npz_and_bvh(client, tmp_path, result_id):
    motion = Motion(walking_clip(frames=30), 20.0, "an uploaded walk")
    motion.save(tmp_path / "walk.npz")
    answer = client.post("/api/upload", files={"file": ("walk.npz", (tmp_path / "walk.npz").read_bytes())})
    assert answer.status_code == 201, answer.text
    entry = answer.json()
    assert entry["caption"] == "an uploaded walk" and entry["frames"] == 30 and entry["source"] == "upload"
    assert entry["id"] in [e["id"] for e in client.get("/api/library").json()["clips"]]
    np.testing.assert_allclose(decode(client.get(f"/api/library/{entry['id']}").json()["joints"]), motion.joints)
    bvh = client.get(f"/api/results/{result_id}/files/sample_0.bvh").content
    answer = client.post("/api/upload", files={"file": ("mine.bvh", bvh)})
    assert answer.status_code == 201 and answer.json()["frames"] == LENGTH
    bad = client.post("/api/upload", files={"file": ("mine.bvh", b"HIERARCHY\nnonsense")})
    assert bad.status_code == 400 and "mine.bvh" in bad.json()["detail"]
    assert client.post("/api/upload", files={"file": ("a.txt", b"x")}).status_code == 400


def test_upload_resamples_other_frame_rates_and_takes_bvh_options(client, tmp_path):
    from keytween.bvh import format_bvh

    walk30 = walking_clip(frames=61, fps=30.0)  # 2 s at 30 fps
    Motion(walk30, 30.0, "a fast file").save(tmp_path / "walk30.npz")
    answer = client.post("/api/upload", files={"file": ("walk30.npz", (tmp_path / "walk30.npz").read_bytes())})
    assert answer.status_code == 201 and answer.json()["frames"] == 41 and answer.json()["fps"] == 20.0
    text = format_bvh(Motion(walk30, 30.0)).encode()
    answer = client.post("/api/upload", files={"file": ("w.bvh", text)}, data={"bvh_preset": "keytween"})
    assert answer.status_code == 201 and answer.json()["frames"] == 41
    mapping = {"spine2": ["spine1", "spine3"]}  # placed between its neighbours
    answer = client.post(
        "/api/upload",
        files={"file": ("w.bvh", text)},
        data={"bvh_preset": "keytween", "bvh_mapping": json.dumps(mapping)},
    )
    assert answer.status_code == 201, answer.text
    for data, status, words in (
        ({"bvh_preset": "nope"}, 422, "bvh_preset: Input should be 'cmu'"),
        ({"bvh_mapping": "{"}, 400, "not valid JSON"),
        ({"bvh_mapping": "[1]"}, 400, "JSON object"),
        ({"bvh_scale": "furlong"}, 400, "furlong"),
    ):
        bad = client.post("/api/upload", files={"file": ("w.bvh", text)}, data=data)
        assert bad.status_code == status and words in bad.json()["detail"], bad.text
    npz = client.post(
        "/api/upload",
        files={"file": ("walk30.npz", (tmp_path / "walk30.npz").read_bytes())},
        data={"bvh_preset": "cmu"},
    )
    assert npz.status_code == 400 and "only applies to .bvh" in npz.json()["detail"]


@pytest.mark.parametrize(
    ("body", "status", "words"),
    [
        (
            {"keyframes": keyframe_file(keyframes=[{"frame": 3, "joints": {"pelvsi": [0, 1, 0]}}])},
            422,
            ["pelvsi", "pelvis"],
        ),
        ({"length": 100_001}, 422, ["length", "less than or equal to 100000"]),
        ({"length": 5000}, 400, ["5000", "maximum"]),
        ({"seed": True}, 422, ["seed", "whole number"]),
        ({"guidance_scale": "2"}, 422, ["guidance_scale"]),
        ({"step": 3}, 422, ["step", "Extra inputs are not permitted"]),
        ({"samples": 9}, 422, ["samples"]),
        ({"steps": 201}, 422, ["steps"]),
        (
            {"keyframes": keyframe_file(length=None, keyframes=[{"frame": 45, "joints": {"pelvis": [0, 1, 0]}}])},
            400,
            ["45", "outside"],
        ),
        ({"keyframes": keyframe_file(keyframes=[{"frame": 3, "joints": {"pelvis": [0, 1]}}])}, 422, ["pelvis"]),
        ({"refinement": "magic"}, 422, ["refinement"]),
    ],
)
def test_bad_generate_requests(client, body, status, words):
    answer = client.post("/api/generate", json={"text": "a person walks", "length": LENGTH, "steps": 3} | body)
    assert answer.status_code == status, answer.text
    detail = answer.json()["detail"]
    assert isinstance(detail, str) and all(word in detail for word in words), detail


def test_bad_json_nan_and_oversized_bodies(client):
    answer = client.post("/api/generate", content=b'{"text": "a", ', headers={"content-type": "application/json"})
    assert answer.status_code == 422 and "not valid JSON" in answer.json()["detail"]
    nan = b'{"text": "a", "length": 40, "keyframes": {"keyframes": [{"frame": 1, "joints": {"pelvis": [NaN, 1, 0]}}]}}'
    answer = client.post("/api/generate", content=nan, headers={"content-type": "application/json"})
    assert answer.status_code in (400, 422) and "NaN" in answer.json()["detail"]
    huge = b'{"text": "' + b"a" * (5 * 1024 * 1024) + b'"}'
    answer = client.post("/api/generate", content=huge, headers={"content-type": "application/json"})
    assert answer.status_code == 413 and "larger" in answer.json()["detail"]
    answer = client.post("/api/upload", files={"file": ("big.npz", b"0" * (5 * 1024 * 1024))})
    assert answer.status_code == 413


@pytest.mark.parametrize(
    "path",
    [
        "/api/results/0123456789abcdef0123456789abcdef",
        "/api/results/nothex",
        "/api/jobs/nope",
        "/api/library/c999",
        "/api/library/..%2F..%2Fetc%2Fpasswd",
        "/api/results/..%2F..%2Fetc",
        "/api/library/u" + "0" * 32,
    ],
)
def test_unknown_ids_are_404(client, path):
    answer = client.get(path)
    assert answer.status_code == 404 and answer.json()["detail"]


@pytest.mark.parametrize(
    "name",
    [
        "../result.json",
        "..%2Fresult.json",
        "%2Fetc%2Fpasswd",
        "..%2F..%2F..%2Fetc%2Fpasswd",
        "result.json",
        "sample_7.npz",
        "sample_0.exe",
        "%2e%2e",
        "%2e%2e%2f%2e%2e%2fresult.json",
        "sample_0.npz%00.bvh",
    ],
)
def test_file_names_outside_the_allow_list(client, result_id, name):
    answer = client.get(f"/api/results/{result_id}/files/{name}")
    assert answer.status_code in (400, 404), (name, answer.status_code)
    answer = client.get(f"/api/results/..%2F{result_id}/files/keyframes.json")
    assert answer.status_code in (400, 404)


@pytest.mark.slow
def test_two_jobs_run_while_the_api_answers(client):
    body = {"text": "a person walks", "samples": 1, "steps": 12, "keyframes": keyframe_file()}
    first, second = (client.post("/api/generate", json=body | {"seed": s}).json()["id"] for s in (3, 4))
    answered = 0  # library answers that came back while the second job was still running
    deadline = time.monotonic() + 300  # a failure guard only: the job ends long before
    while client.get(f"/api/jobs/{second}").json()["state"] not in ("done", "failed"):
        assert client.get("/api/library").status_code == 200
        answered += client.get(f"/api/jobs/{second}").json()["state"] in ("queued", "running")
        assert time.monotonic() < deadline, "the job did not finish"
    assert answered > 0
    for job_id in (first, second):
        job = wait(client, job_id)
        assert job["state"] == "done" and job["progress"] == 1.0


@pytest.mark.slow
def test_a_poll_that_waits_is_answered_when_the_job_finishes(client):
    body = {"text": "a person walks", "samples": 1, "steps": 100, "keyframes": keyframe_file()}
    job_id = client.post("/api/generate", json=body).json()["id"]
    early = client.get(f"/api/jobs/{job_id}?wait=0.05").json()  # not finished yet: answered as it stands
    assert early["state"] in ("queued", "running")
    # Work, not time: a poll that waits is answered when the job ends, so a few polls see it done (a
    # poll answered at once would take hundreds); more than one only where the machine is slow.
    polls = 0
    while (job := client.get(f"/api/jobs/{job_id}?wait=10").json())["state"] in ("queued", "running"):
        polls += 1
        assert polls < 30, "the job did not finish in 30 polls of 10 s"
    assert job["state"] == "done" and polls <= 5, polls
    assert client.get(f"/api/jobs/{job_id}?wait=10").json()["state"] == "done"
    assert client.get(f"/api/jobs/{job_id}?wait=11").status_code == 422
    assert client.get(f"/api/jobs/{'0' * 32}?wait=1").status_code == 404


@pytest.mark.slow
def test_full_queue_is_429(generator, tmp_path):
    # batch_rows 2: the second generation cannot share the first one's network calls, so it waits in the queue.
    app = create_app(lambda: generator, tmp_path, StudioLimits(max_queue=1, batch_rows=2), small_library)
    with TestClient(app, base_url=BASE_URL) as client:
        body = {"text": "a", "length": LENGTH, "steps": 200}
        running = client.post("/api/generate", json=body).json()["id"]
        deadline = time.monotonic() + 120  # a failure guard only
        while client.get(f"/api/jobs/{running}").json()["state"] == "queued":
            assert time.monotonic() < deadline, "the job never started"
            time.sleep(0.01)
        assert client.post("/api/generate", json=body).status_code == 202  # waits
        refused = client.post("/api/generate", json=body)
        assert refused.status_code == 429 and "full" in refused.json()["detail"]


@pytest.mark.slow
def test_edit_keeps_the_locked_range(client, result_id):
    source = decode(client.get(f"/api/results/{result_id}").json()["samples"][1]["joints"])
    moved = keyframe_file(keyframes=[{"frame": 35, "joints": {"pelvis": [1.0, 0.9, 1.0]}}])
    body = {
        "result_id": result_id,
        "sample": 1,
        "keyframes": moved,
        "locked": [[0, 20]],
        "steps": 3,
        "fixed_point_iters": 1,
    }
    answer = client.post("/api/edit", json=body)
    assert answer.status_code == 202, answer.text
    job = wait(client, answer.json()["id"])
    assert job["state"] == "done", job
    edited = client.get(f"/api/results/{job['result_id']}").json()
    assert edited["kind"] == "edit" and edited["parent"] == {"result_id": result_id, "sample": 1}
    assert edited["locked"] == [[0, 20]]
    joints = decode(edited["samples"][0]["joints"])
    assert np.abs(joints[:20] - source[:20]).max() < 1e-4
    np.testing.assert_allclose(joints[35, 0], [1.0, 0.9, 1.0], atol=1e-4)
    # Only the key's window (0.75 s either side at 20 fps) changes; the result says what the edit kept.
    assert edited["edit"]["mode"] == "local" and edited["edit"]["windows"] == [[20, min(51, len(source))]]
    assert edited["edit"]["changed_keys"] == [35] and edited["edit"]["locked"] == [[0, 20]]
    # An edit that changes nothing gives the sample back.
    same = wait(client, client.post("/api/edit", json={"result_id": result_id, "sample": 1, "steps": 3}).json()["id"])
    unchanged = client.get(f"/api/results/{same['result_id']}").json()
    assert np.array_equal(decode(unchanged["samples"][0]["joints"]), source)
    assert unchanged["edit"]["windows"] == [] and unchanged["edit"]["changed_keys"] == []


@pytest.mark.parametrize(
    ("change", "status", "word"),
    [
        ({"locked": [[0, 50]]}, 400, "locked range"),
        ({"sample": 5}, 404, "sample 5"),
        ({"result_id": "f" * 32}, 404, "no result"),
        ({"locked": [[30, 38]]}, 400, "both locked"),
        ({"drop_keys": [7]}, 400, "no source keyframe at frame"),
        ({"window": -1.0}, 422, "window"),
        ({"mode": "magic"}, 422, "mode"),
        ({"text": "a person jumps", "text_range": [30, 500]}, 400, "text range"),
    ],
)
def test_bad_edit_requests(client, result_id, change, status, word):
    moved = keyframe_file(keyframes=[{"frame": 35, "joints": {"pelvis": [1.0, 0.9, 1.0]}}])
    answer = client.post("/api/edit", json={"result_id": result_id, "keyframes": moved, "steps": 3} | change)
    assert answer.status_code == status and word in answer.json()["detail"], answer.text


# ------------------------------------------------------------------------------ hostile requests
EVIL = "http://evil.example"


@pytest.mark.parametrize(
    ("host", "status"),
    [
        ("attacker.example", 400),
        ("127.0.0.1.evil.example:8000", 400),
        ("localhost:8000", 200),
        ("[::1]:8000", 200),
        ("127.0.0.1", 200),
        ("LOCALHOST", 200),
        ("", 400),
    ],
)
def test_hosts_outside_the_allow_list_are_refused(client, host, status):
    answer = client.get("/api/library", headers={"host": host})
    assert answer.status_code == status, answer.text
    if status == 400:
        assert "Host" in answer.json()["detail"]
        assert client.post("/api/generate", json={"length": LENGTH}, headers={"host": host}).status_code == 400


def test_allow_host_adds_names(generator, tmp_path):
    app = create_app(lambda: generator, tmp_path, library=small_library, host="0.0.0.0", allow_hosts=("studio.lan",))
    with TestClient(app, base_url="http://studio.lan:8000") as client:
        assert client.get("/api/library").status_code == 200
        assert client.get("/api/library", headers={"host": "other.lan"}).status_code == 400


@pytest.mark.parametrize(
    "headers",
    [
        {"origin": EVIL},
        {"origin": "null"},
        {"sec-fetch-site": "cross-site"},
        {"sec-fetch-site": "same-site", "origin": "http://127.0.0.1:9999"},
        {"origin": BASE_URL, "sec-fetch-site": "cross-site"},
        {"origin": "http://127.0.0.1:9999"},
    ],
)
def test_state_changes_from_other_sites_are_403(client, result_id, headers, tmp_path):
    Motion(walking_clip(frames=30), 20.0).save(tmp_path / "w.npz")
    upload = client.post("/api/upload", files={"file": ("w.npz", (tmp_path / "w.npz").read_bytes())}, headers=headers)
    generate = client.post("/api/generate", json={"length": LENGTH, "steps": 3}, headers=headers)
    edit = client.post("/api/edit", json={"result_id": result_id, "steps": 3}, headers=headers)
    for answer in (upload, generate, edit):
        assert answer.status_code == 403 and isinstance(answer.json()["detail"], str), answer.text
    # Reading: another site's page may not use the API even to read (its request would start work: the
    # library's corpus build, a video's render); a link followed to it (a navigation) may.
    cross = headers.get("sec-fetch-site", "same-origin") not in ("same-origin", "none")
    assert client.get(f"/api/results/{result_id}", headers=headers).status_code == (403 if cross else 200)
    followed = client.get(f"/api/results/{result_id}", headers={**headers, "sec-fetch-mode": "navigate"})
    assert followed.status_code == 200


@pytest.mark.parametrize(
    "headers", [{}, {"origin": BASE_URL, "sec-fetch-site": "same-origin"}, {"sec-fetch-site": "none"}]
)
def test_same_origin_and_non_browser_state_changes_pass(client, headers, tmp_path):
    Motion(walking_clip(frames=30), 20.0).save(tmp_path / "w.npz")
    answer = client.post("/api/upload", files={"file": ("w.npz", (tmp_path / "w.npz").read_bytes())}, headers=headers)
    assert answer.status_code == 201, answer.text


@pytest.mark.parametrize(
    "name",
    [
        "report.json%0a",
        "keyframes.json%0a",
        "sample_0.bvh%0a",
        "sample_0.mp4%0a",
        "sample_0.npz%0A",
        "sample_0.bvh%0d%0a",
    ],
)
def test_file_names_with_a_trailing_newline_are_404_and_write_nothing(client, generator, tmp_path, name):
    app = create_app(lambda: generator, tmp_path, library=small_library)
    result_id = app.state.store.save("generate", [Motion(walking_clip(frames=20), 20.0)], Keyframes.empty(), "", {})
    with TestClient(app, base_url=BASE_URL) as fresh:
        answer = fresh.get(f"/api/results/{result_id}/files/{name}")
    assert answer.status_code == 404 and str(tmp_path) not in answer.text
    assert sorted(p.name for p in (tmp_path / result_id).iterdir()) == [
        "keyframes.json",
        "report.json",
        "result.json",
        "sample_0.npz",
    ]


def test_symlinks_in_the_results_folder_are_not_followed(generator, tmp_path):
    app = create_app(lambda: generator, tmp_path / "results", library=small_library)
    store = app.state.store
    result_id = store.save("generate", [Motion(walking_clip(frames=20), 20.0)], Keyframes.empty(), "", {})
    secret = tmp_path / "secret.txt"
    secret.write_text("not for the web")
    (store.root / result_id / "sample_0.bvh").symlink_to(secret)
    (store.root / result_id / "report.json").unlink()
    (store.root / result_id / "report.json").symlink_to(secret)
    linked = "f" * 32
    (store.root / linked).symlink_to(store.root / result_id)
    with TestClient(app, base_url=BASE_URL) as client:
        for path in (
            f"{result_id}/files/sample_0.bvh",
            f"{result_id}/files/report.json",
            f"{linked}/files/sample_0.npz",
            linked,
        ):
            answer = client.get(f"/api/results/{path}")
            assert answer.status_code == 404 and "not for the web" not in answer.text, path


@pytest.mark.slow
def test_damaged_results_and_uploads_are_404_and_the_library_still_answers(generator, tmp_path):
    app = create_app(lambda: generator, tmp_path, library=small_library)
    store = app.state.store
    result_id = store.save("generate", [Motion(walking_clip(frames=20), 20.0)], Keyframes.empty(), "", {})
    truncated = store.save("generate", [Motion(walking_clip(frames=20), 20.0)], Keyframes.empty(), "", {})
    (tmp_path / truncated / "result.json").write_text('{"id": "')
    broken_sample = store.save("generate", [Motion(walking_clip(frames=20), 20.0)], Keyframes.empty(), "", {})
    (tmp_path / broken_sample / "sample_0.npz").write_bytes(b"PK\x03\x04 not a zip")
    (tmp_path / "uploads" / ("u" + "a" * 32 + ".json")).write_text("{}")  # no .npz beside it
    (tmp_path / "uploads" / ("u" + "b" * 32 + ".json")).write_text("not json")
    (tmp_path / "uploads" / ("u" + "b" * 32 + ".npz")).write_bytes(b"junk")
    with TestClient(app, base_url=BASE_URL) as client:
        assert client.get(f"/api/results/{result_id}").status_code == 200
        for bad in (truncated, broken_sample):
            answer = client.get(f"/api/results/{bad}")
            assert answer.status_code == 404 and "damaged" in answer.json()["detail"], answer.text
            assert str(tmp_path) not in answer.text
        answer = client.get(f"/api/results/{broken_sample}/files/sample_0.bvh")
        assert answer.status_code == 404 and str(tmp_path) not in answer.text
        library = client.get("/api/library?wait=10")
        assert library.status_code == 200 and [e["id"] for e in library.json()["clips"]] == ["c0", "c1", "c2"]
        assert client.get("/api/library/u" + "b" * 32).status_code == 404


def _npz_bytes(**arrays) -> bytes:
    import io

    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def _with_member(content: bytes, name: str, data: bytes, replace: tuple[bytes, bytes] | None = None) -> bytes:
    """A copy of a .npz (zip) with one member added or its header edited."""
    import io
    import zipfile

    source, out = zipfile.ZipFile(io.BytesIO(content)), io.BytesIO()
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as target:
        for member in source.namelist():
            payload = source.read(member)
            target.writestr(member, payload.replace(*replace) if replace and member == name else payload)
        if replace is None:
            target.writestr(name, data)
    return out.getvalue()


def _deep_bvh(depth: int) -> bytes:
    rotations = "Zrotation Xrotation Yrotation"
    text = f"HIERARCHY\nROOT j0\n{{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition {rotations}\n"
    text += "".join(f"JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 3 {rotations}\n" for i in range(1, depth))
    text += "End Site\n{\nOFFSET 0 1 0\n}\n" + "}\n" * depth
    return (text + "MOTION\nFrames: 1\nFrame Time: 0.05\n" + " ".join(["0"] * (3 + 3 * depth)) + "\n").encode()


GOOD_JOINTS = walking_clip(frames=30)
HOSTILE_UPLOADS = {
    "fps as text": ("a.npz", _npz_bytes(joints=GOOD_JOINTS, fps=np.array("twenty")), "real numbers"),
    "fps as an array": ("a.npz", _npz_bytes(joints=GOOD_JOINTS, fps=np.array([20.0, 30.0])), "one number"),
    "joints as text": ("a.npz", _npz_bytes(joints=np.full((30, 22, 3), "x"), fps=np.array(20.0)), "real numbers"),
    "complex joints": ("a.npz", _npz_bytes(joints=GOOD_JOINTS * (1 + 1j), fps=np.array(20.0)), "real numbers"),
    "huge header shape": ("a.npz", _with_member(_npz_bytes(joints=GOOD_JOINTS, fps=np.array(20.0)), "joints.npy", b"",
                                                (b"(30, 22, 3)", b"(10000000000, 22, 3)")), "claims shape"),
    "zip bomb": ("a.npz", _with_member(_npz_bytes(joints=GOOD_JOINTS, fps=np.array(20.0)), "bomb.npy",
                                       bytes(80 * 1024 * 1024)), "uncompressed"),
    "fps 1e12": ("a.npz", _npz_bytes(joints=GOOD_JOINTS, fps=np.array(1e12)), "fps"),
    "BVH 5,000 joints deep": ("deep.bvh", _deep_bvh(5000), "nested"),
}  # fmt: skip


@pytest.mark.parametrize("case", list(HOSTILE_UPLOADS))
def test_hostile_uploads_are_400_without_server_paths(client, case):
    name, content, words = HOSTILE_UPLOADS[case]
    answer = client.post("/api/upload", files={"file": (name, content)})
    assert answer.status_code == 400, answer.text
    detail = answer.json()["detail"]
    assert words in detail and name in detail and "/" not in detail.split(":")[0], detail
    assert str(client.app.state.store.root) not in detail


@pytest.mark.parametrize("frame", [2**63, 10**30, 100_000])
def test_keyframe_frames_beyond_the_limit_are_4xx(client, frame):
    body = {"length": LENGTH, "keyframes": {"keyframes": [{"frame": frame, "joints": {"pelvis": [0, 1, 0]}}]}}
    answer = client.post("/api/generate", json=body)
    assert answer.status_code == 422 and "frame" in answer.json()["detail"], answer.text


def test_error_responses_are_declared_and_bodies_match_them(client):
    import jsonschema

    spec = client.get("/openapi.json").json()
    for path, methods in spec["paths"].items():
        for operation in methods.values():
            declared = set(operation["responses"])
            assert {"400", "403", "404", "413", "422", "429"} <= declared, path
    error_schema = spec["components"]["schemas"]["ErrorOut"]
    answers = [
        client.post("/api/generate", json={"samples": "x"}),
        client.get("/api/jobs/nope"),
        client.get("/api/library", headers={"host": "evil.example"}),
        client.post("/api/generate", json={}, headers={"origin": EVIL}),
        client.post("/api/generate", content=b"[" * 100_000, headers={"content-type": "application/json"}),
    ]
    for answer in answers:
        assert 400 <= answer.status_code < 500
        jsonschema.validate(answer.json(), error_schema)


def test_job_ids_survive_a_restart(generator, tmp_path):
    app = create_app(lambda: generator, tmp_path, library=small_library)
    with TestClient(app, base_url=BASE_URL) as client:
        body = {"text": "a person walks", "length": LENGTH, "steps": 2}
        job_id = client.post("/api/generate", json=body).json()["id"]
        job = wait(client, job_id)
        assert job["state"] == "done"
    restarted = create_app(lambda: generator, tmp_path, library=small_library)
    with TestClient(restarted, base_url=BASE_URL) as client:
        again = client.get(f"/api/jobs/{job_id}")
        assert again.status_code == 200 and again.json()["result_id"] == job["result_id"]
        assert client.get(f"/api/results/{job['result_id']}").status_code == 200
        assert client.get("/api/jobs/" + "0" * 32).status_code == 404


def test_old_results_and_uploads_are_deleted_and_the_quota_is_kept(generator, tmp_path):
    import os

    app = create_app(lambda: generator, tmp_path, library=small_library)
    store = app.state.store
    motion = Motion(walking_clip(frames=20), 20.0)
    old, middle, new = (store.save("generate", [motion], Keyframes.empty(), "", {}) for _ in range(3))
    upload = app.state.library.add("w.npz", _npz_bytes(joints=GOOD_JOINTS, fps=np.array(20.0)), 20.0)
    for age, paths in (
        (40, [tmp_path / old]),
        (3, [tmp_path / middle]),
        (40, list((tmp_path / "uploads").glob(f"{upload.id}.*"))),
    ):
        for path in paths:
            os.utime(path, (time.time() - age * 86400, time.time() - age * 86400))
    size = sum(p.stat().st_size for p in (tmp_path / new).iterdir())
    assert store.prune(max_bytes=10 * 1024**3, max_age_days=30) == 2  # the 40-day-old result and upload
    assert not (tmp_path / old).exists() and not list((tmp_path / "uploads").glob(f"{upload.id}.*"))
    assert (tmp_path / middle).exists()
    assert store.prune(max_bytes=size, max_age_days=0) == 1  # over the quota: the oldest goes first
    assert not (tmp_path / middle).exists() and (tmp_path / new).exists()


def test_serve_passes_hosts_quota_and_age_to_the_app(monkeypatch, tmp_path):
    import uvicorn

    from keytween.cli import main

    served = {}
    monkeypatch.setattr(uvicorn, "run", lambda app, **options: served.update(app=app, **options))
    from studio_server import free_port

    argv = [
        "serve",
        "--results",
        str(tmp_path),
        "--host",
        "0.0.0.0",
        "--port",
        str(free_port()),
        "--allow-host",
        "studio.lan",
        "--quota-mb",
        "1",
        "--keep-days",
        "2",
    ]
    assert main(argv) == 0
    with TestClient(served["app"], base_url="http://studio.lan") as client:
        assert client.get("/api/jobs/" + "0" * 32).status_code == 404  # answered: the host is allowed
        assert client.get("/api/jobs/x", headers={"host": "evil.example"}).status_code == 400
    limits = served["app"].app.state.limits  # the studio's app, built behind the one that listened at once
    assert limits.max_disk_bytes == 1024 * 1024 and limits.max_age_days == 2


def test_keyframe_files_are_checked_as_generate_reads_them(client):
    data = {
        "format": "keytween-keyframes/1",
        "units": "cm",
        "length": LENGTH,
        "text": "a wave",
        "keyframes": [
            {"frame": 5, "joints": {"pelvis": [0, 93, 0]}},
            {"frame": 5, "facing_deg": 90},
            {"frame": 20, "joints": {"right_wrist": [30, 150, 10]}},
        ],
    }
    answer = client.post("/api/keyframes/check", json=data)
    assert answer.status_code == 200, answer.text
    checked = answer.json()
    assert checked["keyframes"]["length"] == LENGTH and checked["keyframes"]["text"] == "a wave"
    assert checked["keyframes"]["keyframes"] == [
        {"frame": 5, "joints": {"pelvis": [0.0, 0.93, 0.0]}, "facing_deg": 90.0},
        {"frame": 20, "joints": {"right_wrist": [0.3, 1.5, 0.1]}},
    ]
    # 0.93 m is above the 0.92 m the default skeleton stands on straight legs: said, as generate says it.
    assert len(checked["warnings"]) == 1 and checked["warnings"][0].startswith("keyframe at frame 5: the pelvis")
    for bad, words in (
        ({"keyframes": [{"frame": 50, "joints": {"pelvis": [0, 1, 0]}}], "length": 40}, "[50]"),
        ({"keyframes": [{"frame": 1, "joints": {"left_hnd": [0, 1, 0]}}]}, "left_hnd"),
        ({"keyframes": [{"frame": 1, "joints": {"pelvis": [0, 1]}}]}, "keyframes[0]"),
        ([1, 2], "JSON object"),
        ({"length": 10**6, "keyframes": []}, "maximum of 100000"),
    ):
        answer = client.post("/api/keyframes/check", json=bad)
        assert answer.status_code == 400 and words in answer.json()["detail"], answer.text
    other_site = client.post("/api/keyframes/check", json=data, headers={"origin": EVIL})
    assert other_site.status_code == 403


@pytest.mark.slow
def test_results_carry_contacts_and_structured_misses(client, result_id):
    sample = client.get(f"/api/results/{result_id}").json()["samples"][0]
    contacts = decode(sample["contacts"])
    assert contacts.shape == (LENGTH, 4) and set(np.unique(contacts)) <= {0.0, 1.0}
    assert sample["report"]["misses"] == [] and sample["report"]["warnings"] == []
    far = keyframe_file(keyframes=[{"frame": 0, "joints": {"pelvis": [0.0, 0.93, 0.0], "left_wrist": [3.0, 0.9, 0.0]}}])
    missed = generate(client, samples=1, keyframes=far)
    report = client.get(f"/api/results/{missed}").json()["samples"][0]["report"]
    assert [(m["frame"], m["joint"]) for m in report["misses"]] == [(0, "left_wrist")]
    assert report["misses"][0]["distance"] > 1.0 and "left_wrist" in report["warnings"][0]


def test_api_docs_load_nothing_from_other_sites(client):
    import re

    html = client.get("/docs")
    assert html.status_code == 200 and "keytween studio" in html.text
    urls = re.findall(r"""(?:src|href)=["']([^"']+)["']|url: ?["']([^"']+)["']""", html.text)
    urls = [a or b for a, b in urls]
    assert urls and all(url.startswith("/") for url in urls), urls
    for url in urls:
        assert client.get(url).status_code == 200, url


@pytest.mark.slow
def test_pose_reach_moves_a_hand_and_keeps_the_bones(client):
    from keytween.skeleton import JOINT_NAMES, PARENTS

    pose = walking_clip(frames=20)[10].astype(float)
    wrist, foot = JOINT_NAMES.index("right_wrist"), JOINT_NAMES.index("left_foot")
    target = (pose[wrist] + [0.1, 0.25, 0.1]).tolist()
    body = {
        "joints": pose.tolist(),
        "hard": {"right_wrist": target, "left_foot": pose[foot].tolist()},
        "soft": {"right_elbow": pose[JOINT_NAMES.index("right_elbow")].tolist()},
        "facing_deg": None,
    }
    answer = client.post("/api/pose/reach", json=body)
    assert answer.status_code == 200, answer.text
    reached = np.array(answer.json()["joints"])
    np.testing.assert_allclose(reached[wrist], target, atol=1e-4)
    np.testing.assert_allclose(reached[foot], pose[foot], atol=1e-4)
    bones = lambda joints: np.linalg.norm(joints[1:] - joints[list(PARENTS[1:])], axis=-1)  # noqa: E731
    np.testing.assert_allclose(bones(reached), bones(pose), atol=1e-4)
    assert answer.json()["missed"] == []
    far = client.post(
        "/api/pose/reach", json=body | {"hard": {"right_wrist": [5.0, 1.0, 0.0], "pelvis": pose[0].tolist()}}
    )
    assert far.status_code == 200 and far.json()["missed"] == ["right_wrist"]
    for bad, words in (
        ({"hard": {"right_hnd": target}}, "right_hnd"),
        ({"joints": pose[:5].tolist()}, "joints"),
        ({"joints": [[0, 1]] * 22}, "at least 3 items after validation, not 2; and 17 more"),
        ({"hard": {"pelvis": [0, 1]}}, "pelvis"),
    ):
        answer = client.post("/api/pose/reach", json=body | bad)
        assert answer.status_code in (400, 422) and words in answer.json()["detail"], answer.text


def test_pose_reach_previews_follow_a_drag_and_the_release_is_exact(client):
    """Previews (one step each from the last pose reached) follow a hand dragged 2 cm at a time; the
    full solve on release meets the target exactly whatever path the previews took."""
    from keytween.skeleton import JOINT_NAMES
    from keytween.studio.posing import reach

    pose = walking_clip(frames=20, seed=3)[12].astype(float)
    wrist, foot = JOINT_NAMES.index("left_wrist"), JOINT_NAMES.index("right_foot")
    held = {"right_foot": pose[foot].tolist()}
    misses = []
    for step in range(1, 16):
        target = (pose[wrist] + [0.0, 0.02 * step, 0.01 * step]).tolist()
        answer = client.post(
            "/api/pose/reach", json={"joints": pose.tolist(), "hard": {"left_wrist": target, **held}, "preview": True}
        )
        assert answer.status_code == 200 and "reach;dur=" in answer.headers["server-timing"], answer.text
        misses.append(np.linalg.norm(np.array(answer.json()["joints"])[wrist] - target))
    assert max(misses) < 0.01 and misses[-1] < 0.005, misses
    final = client.post("/api/pose/reach", json={"joints": pose.tolist(), "hard": {"left_wrist": target, **held}})
    reached = np.array(final.json()["joints"])
    np.testing.assert_allclose(reached[wrist], target, atol=1e-4)
    np.testing.assert_allclose(reached[foot], pose[foot], atol=1e-4)
    # The release does not depend on the previews: the same as a full solve asked for at once.
    np.testing.assert_allclose(reached, reach(pose, {"left_wrist": target, **held}).joints, atol=1e-5)


def test_pruning_while_other_jobs_write_their_results_never_fails(tmp_path):
    """Jobs finishing together each prune (to make room) while the others write: files appear and vanish
    under the walk. Every prune must count what is there and not fail on what has just gone."""
    from keytween.studio.store import ResultStore

    store = ResultStore(tmp_path)
    motion = Motion(walking_clip(frames=20), 20.0)
    errors: list[BaseException] = []

    def write_results() -> None:
        try:
            for _ in range(25):
                store.save("generate", [motion], Keyframes.empty(), "", {})
        except BaseException as error:  # noqa: BLE001 - reported below
            errors.append(error)

    writers = [threading.Thread(target=write_results) for _ in range(2)]
    for writer in writers:
        writer.start()
    try:
        while any(writer.is_alive() for writer in writers):
            store.prune(max_bytes=0, max_age_days=0)  # deletes every finished result: the most churn
    finally:
        for writer in writers:
            writer.join(60)
    assert not errors, errors


def test_a_result_says_which_samples_are_the_interpolation_of_full_pose_keys(client):
    from conftest import walking_clip as clip_of
    from keytween.keyframe_file import keyframes_to_json

    joints = clip_of(frames=LENGTH, seed=2, turn=0.5)
    full = keyframes_to_json(Keyframes.from_joints(joints, [0, LENGTH // 3, 2 * LENGTH // 3, LENGTH - 1]), LENGTH, 20)
    result = client.get(f"/api/results/{generate(client, samples=2, keyframes=full)}").json()
    checks = result["interpolation_floor"]
    assert [check["held_frames"] for check in checks] == [[LENGTH // 3]] * 2
    assert all(check["chosen"] in ("model", "interpolation") for check in checks)
    off = client.get(f"/api/results/{generate(client, samples=1, keyframes=full, interpolation_floor=False)}").json()
    assert off["interpolation_floor"] == []
    partial = client.get(f"/api/results/{generate(client, samples=1)}").json()  # two keyed frames: no check
    assert partial["interpolation_floor"] == []
