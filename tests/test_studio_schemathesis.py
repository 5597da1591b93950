"""schemathesis against a running studio: every operation fuzzed from the published OpenAPI document.

All of schemathesis' checks, up to 50 examples an operation in its coverage, fuzzing and stateful
phases, with a fixed seed: no response may be a 5xx or differ from the schema (status, content type,
headers, body). One setting is ours: a request that fits the schema may still be refused with 400,
which every operation declares for what a schema cannot say (a keyframe beyond the motion's length,
a length beyond the model's maximum, a pose whose joints cannot reach). About 20-30 s.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

pytest.importorskip("schemathesis")
pytest.importorskip("uvicorn")

from conftest import walking_clip  # noqa: E402
from keytween.motion import Keyframes, Motion  # noqa: E402
from keytween.pipeline import MotionGenerator  # noqa: E402
from keytween.studio.app import LibraryClip, StudioLimits, create_app  # noqa: E402
from studio_server import serving  # noqa: E402

# Slow as a whole: its fixtures train, build a corpus or start a server (make test-fast leaves it out).
pytestmark = pytest.mark.slow

CONFIG = """
[checks.positive_data_acceptance]
expected-statuses = ["2xx", "400", "404", "409", "429"]

[parameters]
result_id = "{result_id}"
clip_id = "c0"
"""
RUN = "import sys; from schemathesis.cli import schemathesis; sys.exit(schemathesis())"


def test_schemathesis_finds_no_server_error_and_no_schema_violation(tiny_model, tmp_path):
    generator = MotionGenerator(tiny_model)
    library = [LibraryClip(f"c{i}", f"a person walks ({i})", walking_clip(frames=60, seed=i), 20.0) for i in range(2)]
    app = create_app(lambda: generator, tmp_path / "results", StudioLimits(max_queue=4), lambda: library)
    # A result to read, so that the result and file operations are tested beyond 404.
    motion = Motion(walking_clip(frames=40), 20.0, "a person walks")
    result_id = app.state.store.save("generate", [motion], Keyframes.empty(), "a person walks", {})
    (tmp_path / "schemathesis.toml").write_text(CONFIG.format(result_id=result_id))
    with serving(app) as url:
        answer = subprocess.run(
            [
                sys.executable,
                "-c",
                RUN,
                "--config-file",
                str(tmp_path / "schemathesis.toml"),
                "--no-color",
                "run",
                f"{url}/openapi.json",
                "--checks",
                "all",
                "--max-examples",
                "50",
                "--seed",
                "1",
                "--workers",
                "1",
                "--report-dir",
                str(tmp_path / "report"),
            ],
            capture_output=True,
            text=True,
            timeout=240,
            cwd=tmp_path,
        )
    summary = answer.stdout[-6000:]
    assert answer.returncode == 0, summary
    assert " passed" in summary and "failure" not in summary.split("SUMMARY")[-1], summary
