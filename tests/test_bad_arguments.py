"""Fuzzing the command line's arguments: every bad value gives one line on stderr and exit code 2.

Hypothesis draws command lines of every command with one or two arguments made bad (numbers out of
range or not numbers at all, non-finite floats, devices torch has not, unwritable or clashing outputs,
missing or wrong inputs, bad ranges, sizes and choices, bad environment variables), the others good.
Each batch runs in one child process under a 3 GB address-space limit and a per-command time limit
(tests/cli_driver.py). Each must exit 2 with one line on stderr, no traceback, before any network
evaluation or training step, and write nothing.
"""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cli_driver import run_batch
from conftest import walking_clip
from keytween.bvh import format_bvh
from keytween.limits import MAX_BATCH_SIZE, MAX_FRAMES, MAX_SAMPLES, MAX_SEED, MAX_STEPS
from keytween.motion import Motion
from studio_server import free_port

GOOD_MOTION = Motion(walking_clip(frames=40), 20.0, "a person walks")
KEYFRAMES = {"length": 40, "text": "walk", "keyframes": [{"frame": 0, "joints": {"pelvis": [0, 0.9, 0]}}]}


# --------------------------------------------------------------------------------------- bad values
def _whole(text: str) -> int | None:
    try:
        return int(text)
    except ValueError:
        return None


def _real(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


# Text no int() or float() reads (int() reads "١٢" and " +1_0 ", so random text is filtered by them). Not "--":
# Python 3.11's argparse drops a value "--" (`--format=--` gives --format's default).
ODD_TEXT = st.sampled_from(["", " ", "x", "1,5", "0x10", "1e", "---", "=", "\n", "1\n2", "ü", "\udcff", "[]", "None"])
NOT_A_NUMBER = ODD_TEXT | st.text(max_size=12).filter(lambda t: "\x00" not in t and t != "--" and _real(t) is None)
NOT_FINITE = st.sampled_from(["nan", "inf", "-inf", "1e400", "-1e400", "NaN", "Infinity"])


def bad_int(low: int, high: int | None = None) -> st.SearchStrategy[str]:
    """Text an int option in [low, high] refuses: numbers outside the range, fractions, not numbers."""
    outside = st.integers(max_value=low - 1) | st.sampled_from([low - 1, -(2**63), -(10**30)])
    if high is not None:
        outside |= st.integers(min_value=high + 1) | st.sampled_from([high + 1, 2**63, 10**30])
    fractions = st.floats(allow_nan=False, allow_infinity=False).filter(lambda x: not x.is_integer()).map(repr)
    return outside.map(str) | fractions | NOT_A_NUMBER.filter(lambda t: _whole(t) is None) | NOT_FINITE


def bad_float(
    low: float | None, high: float | None = None, low_open: bool = False, infinity: bool = False
) -> st.SearchStrategy[str]:
    """Text a float option in [low, high] ((low, high] when low_open) refuses; infinity: +inf is good."""
    below = (
        []
        if low is None
        else [st.floats(max_value=low, exclude_max=not low_open, allow_nan=False, allow_infinity=False)]
    )
    above = [] if high is None else [st.floats(min_value=high, exclude_min=True, allow_nan=False, allow_infinity=False)]
    numbers = [strategy.filter(math.isfinite).map(repr) for strategy in below + above]
    infinite = NOT_FINITE.filter(lambda t: not (infinity and float(t) == math.inf))
    return st.one_of(*numbers, NOT_A_NUMBER.filter(lambda t: _real(t) is None), infinite)


def bad_choice(choices: tuple[str, ...]) -> st.SearchStrategy[str]:
    """Text that is none of the choices."""
    near = [c.upper() for c in choices] + [c + " " for c in choices] + [c[:-1] for c in choices if len(c) > 1]
    return (st.sampled_from(near) | NOT_A_NUMBER).filter(lambda t: t not in choices)


# Devices: none of them is this machine's (cuda:99 would need 100 GPUs).
BAD_DEVICE = st.sampled_from(
    [
        "tpu",
        "gpu",
        "cuda:99",
        "cuda:-1",
        "mps:3",
        "cpu:x",
        "CPU",
        "",
        "meta",
        "xla",
        "\n",
        "cuda:0:0",
        "cpu,cuda",
        "vulkan",
        "cuda:99999999999999999999",
    ]
)
# Output folders: unwritable, under a file, a file, a non-empty folder that is no run, the empty name.
BAD_OUT_FOLDER = st.sampled_from(["/proc/keytween/out", "afile/out", "afile", "afolder", "", "/"])
BAD_OUT_FILE = st.sampled_from(["/proc/keytween/o{}", "afile/o{}", "afolder", "good{}", "", "o.txt", "o", "/"])
BAD_IN_FILE = st.sampled_from(
    [
        "missing.npz",
        "missing.bvh",
        "afolder",
        "afile",
        "",
        "bad.npz",
        "bad.bvh",
        "/dev/null",
        "/dev/zero",
        "/proc/self/mem",
        "keys.json",
        "good.mp4",
    ]
)
BAD_KEYFRAMES = st.sampled_from(["missing.json", "afolder", "afile", "", "bad.json", "/dev/zero", "good.npz"])
BAD_LOCK = st.sampled_from(
    [
        "10:5",
        "5:5",
        "a:b",
        "5",
        "-1:3",
        "0:100000000",
        "1:2:3",
        "",
        ":",
        "0:41",
        "3:",
        ":3",
        "1.5:3",
        f"0:{2**70}",
        "nan:3",
    ]
)
BAD_SIZE = st.sampled_from(
    ["0x0", "axb", "100000x100000", "-640x480", "641x480", "640", "1e9x1", "x", "96x94", "640x480x2", "", f"{2**70}x2"]
)
BAD_PATH_ARGUMENT = st.sampled_from(["missing", "afile", "/proc/keytween", ""])


@st.composite
def threads(draw) -> tuple[list[str], dict[str, str]]:
    """A bad --threads or $KEYTWEEN_THREADS (what is too large is used as 4 per core, with a note: not bad)."""
    value = draw(bad_int(1).filter(lambda t: _whole(t) is None or int(t) < 1))
    if draw(st.booleans()):
        return ["--threads", value], {}
    return [], {"KEYTWEEN_THREADS": value or "x"}  # an empty value is as good as none


# ------------------------------------------------------------------------------------- the commands
# Each command: a good command line (with OUT for its output), and what may be made bad in it:
# option -> strategy of bad values (a `{}` in a file name takes the output's suffix).
GENERATE_OPTIONS = {"--length": bad_int(2, MAX_FRAMES), "--samples": bad_int(1, MAX_SAMPLES),
                    "--seed": bad_int(0, MAX_SEED), "--steps": bad_int(1, MAX_STEPS),
                    "--guidance-scale": bad_float(0, 100), "--device": BAD_DEVICE,
                    "--preset": bad_choice(("default", "fast")), "--precision": bad_choice(("float32", "bfloat16")),
                    "--video": bad_choice(("mp4", "gif", "none")), "--bvh-units": bad_choice(("m", "cm")),
                    "--keyframes": BAD_KEYFRAMES, "--skeleton": BAD_IN_FILE, "--model": BAD_PATH_ARGUMENT,
                    "--bvh-scale": st.sampled_from(["furlong", "-1", "0", "nan", "inf", ""]),
                    "--out": BAD_OUT_FOLDER}  # fmt: skip
COMMANDS = {
    "generate": (["generate", "--text", "a person walks", "--length", "40", "--preset", "fast", "--video", "none",
                  "--quiet", "--out", "OUT"], GENERATE_OPTIONS),
    "generate-from": (["generate", "--keyframes-from", "good.npz", "--length", "40", "--preset", "fast", "--video",
                       "none", "--quiet", "--out", "OUT"],
                      {"--frames": st.sampled_from(["0,40", "-1", "a", "0:40:0", "5:1", "0:100000000:1", "", ",",
                                                    "0,,3", f"{2**70}", "nan"]),
                       "--joints": st.sampled_from(["nose", "pelvis,", "", ",", "PELVIS", "pelvis,pelvis,tail"]),
                       "--keyframes-from": BAD_IN_FILE, "--seed": bad_int(0, MAX_SEED)}),
    "edit": (["edit", "--motion", "good.npz", "--steps", "2", "--video", "none", "--quiet", "--out", "OUT"],
             {"--motion": BAD_IN_FILE, "--lock": BAD_LOCK, "--steps": bad_int(1, MAX_STEPS),
              "--fixed-point-iters": bad_int(1, 10), "--falloff": bad_float(0, 60),
              "--guidance-scale": bad_float(0, 100), "--device": BAD_DEVICE, "--keyframes": BAD_KEYFRAMES,
              "--refinement": bad_choice(("none", "imputation", "uniform", "velocity-ratio", "gradient")),
              "--mode": bad_choice(("local", "resample", "inversion")), "--window": bad_float(0, 60),
              "--text-range": BAD_LOCK, "--drop-key": st.sampled_from(["x", "-1", "7", "", "1e3", "all,3"]),
              "--out": BAD_OUT_FOLDER}),
    "convert": (["convert", "good.npz", "OUT.bvh"],
                {"input": BAD_IN_FILE, "output": BAD_OUT_FILE, "--fps": bad_float(0, 1000, low_open=True),
                 "--workers": bad_int(1), "--format": bad_choice(("npz", "bvh", "npy")),
                 "--layout": bad_choice(("humanml3d", "absolute")), "--units": bad_choice(("m", "cm")),
                 "--bvh-scale": st.sampled_from(["furlong", "-1", "0", "nan", ""]),
                 "--bvh-mapping": st.sampled_from(["missing.json", "bad.json", "keys.json", "afolder", ""])}),
    "convert-bvh": (["convert", "good.bvh", "OUT.npz"],
                    {"--fps": bad_float(0, 1000, low_open=True), "--bvh-preset": bad_choice(("cmu", "keytween")),
                     "--bvh-scale": st.sampled_from(["furlong", "-1", "0", "nan", "inf", "1e400", ""])}),
    "render": (["render", "good.npz", "--out", "OUT.mp4"],
               {"motions": BAD_IN_FILE, "--out": BAD_OUT_FILE, "--fps": bad_float(0, 1000, low_open=True),
                "--input-fps": bad_float(0, 1000, low_open=True), "--size": BAD_SIZE,
                "--camera": bad_choice(("auto", "follow", "fixed"))}),
    "render-gif": (["render", "good.npz", "--out", "OUT.gif"], {"--fps": bad_float(0, 50, low_open=True)}),
    "cleanup": (["cleanup", "good.npz", "OUT.npz"],
                {"input": BAD_IN_FILE, "output": BAD_OUT_FILE, "--smoothing": bad_float(0),
                 "--max-jerk": bad_float(0, infinity=True), "--floor": NOT_FINITE, "--keyframes": BAD_KEYFRAMES,
                 "--skeleton": BAD_IN_FILE, "--units": bad_choice(("m", "cm"))}),
    "train": (["train", "--out", "OUT", "--steps", "1", "--batch-size", "2", "--size", "tiny", "--no-tensorboard"],
              {"--steps": bad_int(1), "--batch-size": bad_int(1, MAX_BATCH_SIZE), "--lr": bad_float(0, low_open=True),
               "--seed": bad_int(0, MAX_SEED), "--checkpoint-every": bad_int(1), "--val-every": bad_int(1),
               "--time-limit": bad_float(0, low_open=True), "--velocity-weight": bad_float(0),
               "--keep-checkpoints": bad_int(1), "--ema-decay": bad_float(0, 0.999999), "--warmup-steps": bad_int(0),
               "--device": BAD_DEVICE, "--size": bad_choice(("tiny", "small", "default")),
               "--data": st.sampled_from(["nonsense", "humanml3d:missing", "bvh:missing", "", "builtin:x", ":"]),
               "--init-from": BAD_PATH_ARGUMENT, "--out": BAD_OUT_FOLDER}),
    "serve": (["serve", "--results", "OUT", "--port", "PORT"],
              {"--port": bad_int(1, 65535), "--queue": bad_int(1, 1000), "--quota-mb": bad_float(0, low_open=True),
               "--keep-days": bad_float(0), "--device": BAD_DEVICE,
               "--results": st.sampled_from(["/proc/keytween/out", "afile/out", "afile", ""]),
               "--host": st.sampled_from(["999.1.1.1", "", "no such host.example", "::g", "[::1"])}),
    "eval": (["eval", "--out", "OUT", "--samples", "1", "--repeats", "1", "--steps", "1", "--quiet"],
             {"--samples": bad_int(1), "--repeats": bad_int(1), "--steps": bad_int(1, MAX_STEPS),
              "--seed": bad_int(0, MAX_SEED), "--workers": bad_int(1).filter(lambda t: t != "auto"),
              "--protocol": st.sampled_from(["nonsense", "", ",", "inbetween,,partial"]),
              "--methods": st.sampled_from(["nonsense", "", ","]), "--device": BAD_DEVICE, "--out": BAD_OUT_FOLDER}),
    "demo": (["demo", "--out", "OUT"], {"--samples": bad_int(1, MAX_SAMPLES), "--model": BAD_PATH_ARGUMENT}),
    "plot": (["plot", "refinement", "--before", "good.npz", "--after", "good.npz", "--out", "OUT.png"],
             {"--before": BAD_IN_FILE, "--out": BAD_OUT_FILE, "--input-fps": bad_float(0, 1000, low_open=True)}),
    "train-evaluator": (["train-evaluator", "--out", "OUT", "--steps", "1"],
                        {"--steps": bad_int(1), "--batch-size": bad_int(1, MAX_BATCH_SIZE),
                         "--seed": bad_int(0, MAX_SEED), "--device": BAD_DEVICE}),
    "corpus": (["corpus", "export", "--out", "OUT", "--count", "1"],
               {"--count": bad_int(1), "--clips": bad_int(1), "--seed": bad_int(0)}),
}  # fmt: skip
OUTPUT_SUFFIX = {"convert": ".bvh", "convert-bvh": ".npz", "render": ".mp4", "render-gif": ".gif", "cleanup": ".npz",
                 "plot": ".png"}  # fmt: skip
POSITIONAL = ("input", "output", "motions")


def _set(argv: list[str], option: str, value: str, command: str) -> list[str]:
    """argv with option (or a positional) given value; a new option is put before the others."""
    value = value.format(OUTPUT_SUFFIX.get(command, "")) if "{}" in value else value
    if option in POSITIONAL:
        positions = [i for i, arg in enumerate(argv[1:], 1) if not arg.startswith("-") and argv[i - 1][:2] != "--"]
        where = positions[0] if option in ("input", "motions") else positions[1]
        return argv[:where] + [value] + argv[where + 1 :]
    if option in argv:
        where = argv.index(option)
        return argv[: where + 1] + [value] + argv[where + 2 :]
    head = 2 if argv[0] in ("plot", "corpus") else 1
    # --option=value keeps a value that starts with '-' a value.
    return argv[:head] + [f"{option}={value}"] + argv[head:]


@st.composite
def bad_command_line(draw) -> dict:
    """A command line of one command with one or two of its arguments bad, or a bad --threads."""
    command = draw(st.sampled_from(sorted(COMMANDS)))
    argv, options = COMMANDS[command]
    argv = [arg.replace("OUT", f"out-{command}") for arg in argv]
    env: dict[str, str] = {}
    chosen = draw(st.lists(st.sampled_from(sorted(options)), min_size=1, max_size=2, unique=True))
    for option in sorted(chosen, key=lambda option: option not in POSITIONAL):  # positionals first: found by place
        argv = _set(argv, option, draw(options[option]), command)
    if draw(st.integers(0, 9)) == 0:
        prefix, env = draw(threads())
        argv = prefix + argv
    return {"argv": argv, "env": env}


def _folder_contents(folder) -> list[str]:
    return sorted(str(path.relative_to(folder)) for path in folder.rglob("*"))


def _inputs(folder) -> None:
    GOOD_MOTION.save(folder / "good.npz")
    (folder / "good.bvh").write_text(format_bvh(GOOD_MOTION.skeletal()))
    (folder / "keys.json").write_text(json.dumps(KEYFRAMES))
    (folder / "bad.json").write_text('{"keyframes": [')
    (folder / "bad.npz").write_bytes(b"PK\x03\x04 not a zip")
    (folder / "bad.bvh").write_text("HIERARCHY\nROOT\n")
    (folder / "good.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42")
    (folder / "good.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    (folder / "afile").write_text("a file, not a folder")
    (folder / "afolder").mkdir()
    (folder / "afolder" / "notes.txt").write_text("a folder that is no run and no output")


@pytest.mark.slow
@settings(max_examples=4, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
@given(st.lists(bad_command_line(), min_size=50, max_size=50))
def test_fuzzed_arguments_exit_2_with_one_line_under_a_memory_limit(tmp_path_factory, cases):
    folder = tmp_path_factory.mktemp("arguments")
    _inputs(folder)
    before = _folder_contents(folder)
    port = str(free_port())  # so that serve's only bad arguments are the ones drawn
    cases = [case | {"argv": [port if arg == "PORT" else arg for arg in case["argv"]]} for case in cases]
    for result in run_batch(cases, folder):
        stderr, argv = result["stderr"], result["argv"]
        where = (argv, result["env"], stderr[-2000:])
        assert result["code"] == 2 and "Traceback" not in stderr, where
        lines = stderr.split("\n")
        assert len(lines) == 2 and lines[1] == "" and "error:" in lines[0], where
        # Refused before any work: no network evaluation, no training (a hang is the driver's time limit).
        assert result["work"] == {"denoise": 0, "train": 0}, (where, result["work"])
    assert _folder_contents(folder) == before
