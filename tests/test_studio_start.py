"""The studio listens before its app is built (studio.lazy): nothing heavy is imported on the way to the
socket, early requests wait for the app instead of failing, a failed build is a one-line 503."""

from __future__ import annotations

import json
import subprocess
import sys
import threading

import pytest

pytest.importorskip("fastapi")

from keytween.studio.lazy import LazyApp  # noqa: E402
from studio_server import fetch, serving  # noqa: E402


def test_the_way_to_the_socket_imports_no_torch_numpy_or_fastapi():
    code = (
        "import sys, uvicorn, keytween.cli, keytween.commands.serve, keytween.studio.lazy, keytween.outputs, "
        "keytween.limits; print([m for m in ('torch', 'numpy', 'fastapi', 'keytween.motion') if m in sys.modules])"
    )
    found = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert json.loads(found.replace("'", '"')) == []


def test_requests_made_before_the_app_is_built_wait_for_it(tiny_model, tmp_path):
    from keytween.pipeline import MotionGenerator
    from keytween.studio.app import StudioLimits, create_app

    entered, release = threading.Event(), threading.Event()
    generator = MotionGenerator(tiny_model)

    def build():
        entered.set()
        release.wait(60)
        return create_app(lambda: generator, tmp_path, StudioLimits(), lambda: [])

    lazy = LazyApp(build, warm=lambda app: app.state.studio.warm())
    with serving(lazy) as url:  # returns once the server accepts connections
        assert entered.wait(30) and lazy.app is None  # listening while the app is still being built
        answers: list[tuple[int, bytes]] = []
        early = threading.Thread(target=lambda: answers.append(fetch(url + "/api/info")))
        early.start()
        early.join(0.5)
        assert early.is_alive() and not answers  # waiting, not refused
        release.set()
        early.join(60)
        status, body = answers[0]
        assert status == 200 and json.loads(body)["fps"] == generator.fps
        studio = lazy.app.state.studio
        job = json.loads(fetch(url + "/api/generate", {"text": "a person walks", "length": 30, "steps": 2})[1])
        assert studio.jobs.wait(job["id"], 60).state == "done"
    assert studio._loaded == [generator]  # made once: by the warm-up or the first request, never twice


def test_a_build_that_fails_is_answered_503_with_its_reason(tmp_path):
    def build():
        raise OSError("no space left on device")

    with serving(LazyApp(build)) as url:
        status, body = fetch(url + "/api/info")
    assert status == 503 and json.loads(body) == {"detail": "the studio could not start: no space left on device"}
