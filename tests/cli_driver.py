"""Running many `keytween` command lines in one child process under a memory and a time limit.

A child process per command line would spend most of its time starting (importing keytween takes
seconds), so one child runs a batch of them in-process through keytween.cli.main, each with its own
environment variables and time limit, and answers each one's exit code, stderr, seconds and the work
it did (network evaluations, training runs) as JSON.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
from pathlib import Path

SOURCE = Path(__file__).resolve().parents[1] / "src"
MEMORY_LIMIT = 3 * 1024**3  # bytes of address space the child may use
CASE_SECONDS = 30  # one command line's time limit in the child

DRIVER = """
import contextlib, io, json, logging, os, signal, sys, time, traceback
from keytween.cli import main


class TooLong(BaseException):
    pass


def alarm(signum, frame):
    raise TooLong


signal.signal(signal.SIGALRM, alarm)
# The work each case did, counted (a refusal must do none): network evaluations and training runs.
work = {"denoise": 0, "train": 0}


def counted(name, function):
    def wrapper(*args, **kwargs):
        work[name] += 1
        return function(*args, **kwargs)

    return wrapper


import keytween.model, keytween.training  # noqa: E401,E402
keytween.model.MotionUNet.denoise = counted("denoise", keytween.model.MotionUNet.denoise)
keytween.training.Trainer.run = counted("train", keytween.training.Trainer.run)
results = []
for case in json.load(sys.stdin):
    saved = {key: os.environ.get(key) for key in case["env"]}
    os.environ.update(case["env"])
    logging.getLogger().handlers.clear()  # main's logging.basicConfig then writes to this case's stderr
    err = io.StringIO()
    work.update(denoise=0, train=0)
    start = time.monotonic()
    signal.alarm(case["seconds"])
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(case["argv"])
        except SystemExit as exit:
            code = exit.code
        except TooLong:
            code = "timed out"
        except BaseException:
            code = "raised"
            traceback.print_exc()
    signal.alarm(0)
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value
    results.append({"argv": case["argv"], "env": case["env"], "code": code, "stderr": err.getvalue(),
                    "seconds": round(time.monotonic() - start, 3), "work": dict(work)})
print(json.dumps(results))
"""


def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def run_batch(cases: list[dict], cwd: Path, timeout: float = 180.0) -> list[dict]:
    """Run each case ({"argv": [...], "env": {...}}) through keytween.cli.main in one child process
    (working folder cwd, address space limited to MEMORY_LIMIT); each result adds code, stderr, seconds, work."""
    cases = [{"env": {}, "seconds": CASE_SECONDS} | case for case in cases]
    environment = {**os.environ, "PYTHONPATH": str(SOURCE), "OMP_NUM_THREADS": "1", "KEYTWEEN_THREADS": "1"}
    answer = subprocess.run(
        [sys.executable, "-c", DRIVER],
        input=json.dumps(cases),
        capture_output=True,
        text=True,
        timeout=timeout,
        env=environment,
        cwd=cwd,
        preexec_fn=_limit_memory,
    )
    assert answer.returncode == 0, answer.stderr[-3000:]
    return json.loads(answer.stdout)
