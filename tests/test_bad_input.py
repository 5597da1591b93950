"""Hostile and mistyped input: one line on stderr, exit code 2, nothing written, before any work.

The cases of issue #16 run in-process (fast); the fuzz test runs malformed .npz, .bvh and keyframe
files through the CLI in a subprocess under a memory and a time limit (tests/cli_driver.py), as a user's
shell would; test_bad_arguments.py fuzzes the arguments.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cli_driver import run_batch
from conftest import walking_clip
from keytween.bvh import format_bvh
from keytween.cli import main
from keytween.errors import InputError
from keytween.limits import MAX_FRAMES, check_float, check_int
from keytween.motion import Motion
from malformed import edit_member as _edit_member
from malformed import npz as _npz

GOOD_MOTION = Motion(walking_clip(frames=40), 20.0, "a person walks")


def _corrupt_deflate() -> bytes:
    """A compressed .npz whose joints member's deflate stream is garbled (zipfile raises zlib.error)."""
    buffer = io.BytesIO()
    np.savez_compressed(buffer, joints=JOINTS, fps=np.array(20.0))
    data = bytearray(buffer.getvalue())
    start = data.find(b"joints.npy") + 50
    data[start : start + 30] = bytes(byte ^ 0x55 for byte in data[start : start + 30])
    return bytes(data)


JOINTS = GOOD_MOTION.joints
FILES: dict[str, bytes | None] = {
    "fps_text.npz": _npz(joints=JOINTS, fps=np.array("20")),
    "fps_array.npz": _npz(joints=JOINTS, fps=np.array([20.0, 30.0])),
    "joints_text.npz": _npz(joints=np.full((40, 22, 3), "a"), fps=np.array(20.0)),
    "complex.npz": _npz(joints=JOINTS * (1 + 1j), fps=np.array(20.0)),
    "fps_1e12.npz": _npz(joints=JOINTS, fps=np.array(1e12)),
    "huge_shape.npz": _edit_member(
        _npz(joints=JOINTS, fps=np.array(20.0)), "joints.npy", b"(40, 22, 3)", b"(10000000000, 22, 3)"
    ),
    "garbled_header.npz": _edit_member(
        _npz(joints=JOINTS, fps=np.array(20.0)), "joints.npy", b"(40, 22, 3)", b"(40, 22, 3\xd6"
    ),  # numpy's header parser raised tokenize.TokenError
    "corrupt_deflate.npz": _corrupt_deflate(),
    "frame_1e30.json": json.dumps({"keyframes": [{"frame": 10**30, "joints": {"pelvis": [0, 1, 0]}}]}).encode(),
    "nested.json": b"[" * 100_000,
    "million_frames.bvh": format_bvh(GOOD_MOTION.skeletal()).replace("Frames: 40", "Frames: 1000000").encode(),
    "good.npz": None,  # written from GOOD_MOTION
    "afile": b"not a folder",
}
TEXT = ["--text", "a person walks"]
GENERATE = ["generate", *TEXT, "--video", "none", "--quiet"]


@pytest.fixture
def files(tmp_path) -> Path:
    for name, content in FILES.items():
        if content is None:
            GOOD_MOTION.save(tmp_path / name)
        else:
            (tmp_path / name).write_bytes(content)
    return tmp_path


CASES = [
    (["convert", "fps_text.npz", "OUT.bvh"], "'fps' must hold real numbers"),
    (["convert", "fps_array.npz", "OUT.bvh"], "'fps' must be one number"),
    (["convert", "joints_text.npz", "OUT.bvh"], "'joints' must hold real numbers"),
    (["convert", "complex.npz", "OUT.bvh"], "complex"),
    (["convert", "fps_1e12.npz", "OUT.bvh"], "from 0.5 to 1000"),
    (["convert", "huge_shape.npz", "OUT.bvh"], "claims shape"),
    (["convert", "garbled_header.npz", "OUT.bvh"], "not a readable .npz file"),
    (["convert", "corrupt_deflate.npz", "OUT.bvh"], "not a readable .npz file"),
    (["convert", "good.npz", "/proc/keytween/OUT.bvh"], "cannot be written"),
    (["convert", "million_frames.bvh", "OUT.npz"], "the limit is 100,000"),
    (["convert", "good.npz", "afile/OUT.bvh"], "is a file, not a folder"),
    ([*GENERATE, "--keyframes", "frame_1e30.json", "--out", "OUT"], "maximum of 100000"),
    ([*GENERATE, "--keyframes", "nested.json", "--out", "OUT"], "nested 100,000 deep; the limit is 64"),
    ([*GENERATE, "--length", "40", "--seed", str(2**70), "--out", "OUT"], "--seed must be"),
    ([*GENERATE, "--length", "-1", "--out", "OUT"], "--length must be at least 2"),
    ([*GENERATE, "--length", "40", "--device", "tpu", "--out", "OUT"], "not a torch device"),
    ([*GENERATE, "--length", "40", "--samples", "0", "--out", "OUT"], "--samples"),
    ([*GENERATE, "--length", "40", "--out", "/proc/keytween/OUT"], "cannot be written"),
    ([*GENERATE, "--length", "40", "--out", "afile/OUT"], "is a file, not a folder"),
    (["render", "good.npz", "--out", "OUT.mp4", "--size", "100000x100000"], "pixels"),
    (["render", "good.npz", "--out", "/proc/keytween/OUT.mp4"], "cannot be written"),
    (["edit", "--motion", "good.npz", "--out", "OUT", "--fixed-point-iters", "1000000000"], "at most 10"),
    (["edit", "--motion", "good.npz", "--out", "OUT", "--fixed-point-iters", "0"], "at least 1"),
    (["edit", "--motion", "good.npz", "--out", "OUT", "--lock", "10:5"], "reversed"),
    (["edit", "--motion", "good.npz", "--out", "OUT", "--falloff", "nan"], "--falloff"),
    (["train", "--out", "OUT", "--batch-size", "100000000", "--steps", "1"], "--batch-size must be"),
    (["train", "--out", "OUT", "--time-limit", "-1", "--steps", "1"], "--time-limit must be above 0"),
    (["train", "--out", "OUT", "--device", "tpu", "--steps", "1"], "not a torch device"),
    (["train", "--out", "afile", "--steps", "1"], "not a folder"),
    (["serve", "--results", "/proc/keytween/OUT"], "cannot be written"),
    (["serve", "--quota-mb", "nan"], "--quota-mb"),
    # found by the fuzz test of arguments (test_bad_arguments.py)
    (["corpus", "export", "--clips", "0", "--out", "OUT"], "--clips must be at least 1"),
    (["corpus", "export", "--clips", str(10**12), "--out", "OUT"], "--clips must be at least 1 and at most"),
    (["corpus", "export", "--out", "afile/OUT"], "is a file, not a folder"),
    ([*GENERATE, "--length", "40", "--bvh-scale", "furlong", "--out", "OUT"], "'furlong' is not one of"),
    (["serve", "--device", "tpu", "--results", "OUT"], "not a torch device"),
    (["serve", "--host", "no such host.example", "--results", "OUT"], "cannot listen on --host"),
    (["serve", "--host", "", "--results", "OUT"], "empty"),
    (["train-evaluator", "--device", "cpu:x", "--out", "OUT"], "not a torch device"),
    (["train-evaluator", "--seed", str(10**30), "--out", "OUT"], "--seed must be"),
    (["train-evaluator", "--out", "afile/OUT"], "is a file, not a folder"),
    (["eval", "--device", "tpu", "--out", "OUT"], "not a torch device"),
    (["convert", "good.npz", "OUT.bvh", "--workers", "0"], "--workers must be at least 1"),
    ([*GENERATE, "--keyframes-from", "good.npz", "--frames", "0:100000000", "--out", "OUT"], "more than 100,000"),
    ([*GENERATE, "--keyframes-from", "good.npz", "--frames", str(2**70), "--out", "OUT"], "counted from 0"),
    ([*GENERATE, "--keyframes", "", "--out", "OUT"], "--keyframes: the value is empty"),
    (["demo", "--model", "", "--out", "OUT"], "--model: the value is empty"),
    (["train-evaluator", "--device", "a\nb", "--out", "OUT"], "'a\\nb' is not a torch device"),
    (["train", "--out", "OUT", "--steps", "x"], "invalid int value: 'x' (see keytween train --help)"),
]  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize(("argv", "words"), CASES, ids=[" ".join(argv)[:60] for argv, _ in CASES])
def test_bad_input_is_one_line_and_exit_2_before_any_work(files, capsys, monkeypatch, argv, words):
    monkeypatch.chdir(files)
    before = sorted(p.name for p in files.iterdir())
    try:
        code = main([arg.replace("OUT", str(files / "OUT")) if arg.startswith("OUT") else arg for arg in argv])
    except SystemExit as exit:  # argparse's errors (a value of the wrong type) exit at once
        code = exit.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and words in err and "Traceback" not in err, err
    assert sorted(p.name for p in files.iterdir()) == before  # nothing written


def test_a_bvh_with_too_many_values_is_refused_before_they_are_parsed():
    from keytween.bvh import parse_bvh

    children = "".join(
        f"JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation "
        f"Xrotation Yrotation\nEnd Site\n{{\nOFFSET 0 1 0\n}}\n}}\n"
        for i in range(400)
    )
    text = f"HIERARCHY\nROOT r\n{{\nOFFSET 0 0 0\n{children}}}\nMOTION\nFrames: 5000\nFrame Time: 0.05\n"
    with pytest.raises(InputError, match="2400 channels; the limit is 10,000,000 values"):
        parse_bvh(text, "wide.bvh")


def test_cuda_on_a_machine_without_one_is_one_line(files, capsys, monkeypatch):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert main([*GENERATE, "--length", "40", "--device", "cuda", "--out", str(files / "OUT")]) == 2
    assert "no CUDA GPU" in capsys.readouterr().err and not (files / "OUT").exists()


def test_generate_refuses_a_bad_length_before_loading_the_model(files, monkeypatch):
    import keytween.commands.generate as generate

    def fail(args):
        raise AssertionError("the model was loaded")

    monkeypatch.setattr(generate, "load_generator", fail)
    assert main([*GENERATE, "--length", "-1", "--out", str(files / "OUT")]) == 2


@pytest.mark.slow
@given(st.integers(), st.integers(min_value=-5, max_value=5), st.integers(min_value=-5, max_value=5))
def test_check_int_accepts_exactly_its_range(value, low, span):
    high = low + span
    if low <= value <= high:
        assert check_int(value, "x", low, high) == value
    else:
        with pytest.raises(InputError, match="x must be"):
            check_int(value, "x", low, high)


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_check_float_refuses_what_is_not_finite_or_out_of_range(value):
    if np.isfinite(value) and 0 < value <= 1000:
        assert check_float(value, "fps", 0, 1000, low_open=True) == value
    else:
        with pytest.raises(InputError, match="fps must be"):
            check_float(value, "fps", 0, 1000, low_open=True)


# ------------------------------------------------------------------------------------------ fuzzing
GOOD_BVH = format_bvh(GOOD_MOTION.skeletal())
GOOD_KEYFRAMES = {"length": 40, "text": "walk", "keyframes": [
    {"frame": 0, "joints": {"pelvis": [0, 0.9, 0]}}, {"frame": 39, "joints": {"pelvis": [1, 0.9, 0]}}]}  # fmt: skip
NOT_NUMBERS = st.sampled_from(["nan", "inf", "-inf", "1e400", "x", "0x10", "", "[]", "{", "}", "None"])
BAD_JSON_VALUES = st.sampled_from([None, "1", -1, 10**30, 2**63, 1.5, [], {}, [[[[]]]], True, "nan", 1e308])


@st.composite
def malformed_npz(draw) -> bytes:
    """A keytween .npz broken in one way: truncated, bytes flipped, a bad header, or bad arrays."""
    good = _npz(joints=JOINTS, fps=np.array(20.0))
    way = draw(st.sampled_from(["truncate", "flip", "header", "fps", "joints"]))
    if way == "truncate":
        return good[: draw(st.integers(0, len(good) - 1))]
    if way == "flip":
        data = bytearray(good)
        start = good.find(b"\x93NUMPY")  # inside joints.npy, whose CRC then fails
        for position in draw(st.lists(st.integers(start, start + 1000), min_size=1, max_size=8, unique=True)):
            data[position] ^= 0xFF
        return bytes(data)
    if way == "header":
        frames = draw(st.integers(41, 10**12))
        return _edit_member(good, "joints.npy", b"(40, 22, 3)", f"({frames}, 22, 3)".encode())
    if way == "fps":
        fps = draw(
            st.sampled_from(
                [
                    np.array("20"),
                    np.array([20.0, 1.0]),
                    np.array(np.nan),
                    np.array(-1.0),
                    np.array(1e12),
                    np.array(20 + 1j),
                    np.zeros((0,)),
                ]
            )
        )
        return _npz(joints=JOINTS, fps=fps)
    shape = draw(st.sampled_from([(40, 21, 3), (40, 22), (0, 22, 3), (22, 3), (40, 22, 3, 1)]))
    dtype = draw(st.sampled_from(["f4", "U1", "c16", "f8"]))
    joints = np.zeros(shape, dtype) if dtype != "f8" else np.full((40, 22, 3), np.nan)
    return _npz(joints=joints, fps=np.array(20.0))


@st.composite
def malformed_bvh(draw) -> bytes:
    """A BVH broken in one way: truncated, a token replaced, nested too deep, or a false frame count."""
    lines = GOOD_BVH.splitlines()
    motion_line = lines.index("MOTION")
    way = draw(st.sampled_from(["truncate", "token", "deep", "frames"]))
    if way == "truncate":
        return "\n".join(lines[: draw(st.integers(0, len(lines) - 2))]).encode()
    if way == "token":
        row = draw(st.integers(motion_line + 3, len(lines) - 1))
        words = lines[row].split()
        words[draw(st.integers(0, len(words) - 1))] = draw(NOT_NUMBERS)
        lines[row] = " ".join(words)
        return "\n".join(lines).encode()
    if way == "deep":
        depth = draw(st.integers(101, 3000))
        head = "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\n"
        body = "".join(f"JOINT j{i}\n{{\nOFFSET 0 1 0\n" for i in range(depth))
        return (head + body + "}\n" * (depth + 1) + "MOTION\nFrames: 1\nFrame Time: 0.05\n0 0 0\n").encode()
    count = draw(st.sampled_from([MAX_FRAMES + 1, 10**30, 41, -1]))
    lines[motion_line + 1] = f"Frames: {count}"
    return "\n".join(lines).encode()


@st.composite
def malformed_keyframes(draw) -> bytes:
    """A keyframe file broken in one way: a field with a bad value, truncated text, or deep nesting."""
    way = draw(st.sampled_from(["value", "truncate", "nest"]))
    text = json.dumps(GOOD_KEYFRAMES)
    if way == "truncate":
        return text[: draw(st.integers(0, len(text) - 1))].encode()
    if way == "nest":
        depth = draw(st.integers(2_000, 200_000))
        return ("[" * depth + "]" * draw(st.sampled_from([0, depth]))).encode()
    data = json.loads(text)
    field = draw(st.sampled_from(["length", "frame", "joint", "keyframes", "units", "fps"]))
    value = draw(BAD_JSON_VALUES)
    if field == "frame":
        value = draw(st.sampled_from([-1, 40, 10**30, 2**63, 1.5, "0", None]))
        data["keyframes"][1]["frame"] = value
    elif field == "joint":
        data["keyframes"][0]["joints"]["pelvis"] = draw(st.sampled_from([[0, 1], "up", [None, 0, 0], [0, 0, 0, 0]]))
    elif field == "length":
        data["length"] = draw(st.sampled_from([0, 1, 10**30, "40", 39, None, 2.5]))
    elif field == "fps":
        data["fps"] = draw(st.sampled_from([0, -1, 1e12, "20", None]))
    else:
        data[field] = value if field == "keyframes" and not isinstance(value, list) else "furlong"
    return json.dumps(data).encode()


@pytest.mark.slow
@settings(max_examples=3, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
@given(
    npz=st.lists(malformed_npz(), min_size=6, max_size=6),
    bvh=st.lists(malformed_bvh(), min_size=6, max_size=6),
    keyframes=st.lists(malformed_keyframes(), min_size=6, max_size=6),
)
def test_fuzzed_files_exit_2_with_one_line_under_a_memory_limit(tmp_path_factory, npz, bvh, keyframes):
    folder = tmp_path_factory.mktemp("fuzz")
    runs = []
    for index, (suffix, content) in enumerate([(".npz", c) for c in npz] + [(".bvh", c) for c in bvh]):
        (folder / f"in{index}{suffix}").write_bytes(content)
        runs.append(["convert", str(folder / f"in{index}{suffix}"), str(folder / f"out{index}.npz")])
    for index, content in enumerate(keyframes):
        (folder / f"k{index}.json").write_text(content.decode())
        runs.append([*GENERATE, "--keyframes", str(folder / f"k{index}.json"), "--out", str(folder / f"gen{index}")])
    for result in run_batch([{"argv": argv} for argv in runs], folder, timeout=120):
        stderr, argv = result["stderr"], result["argv"]
        assert result["code"] == 2 and "Traceback" not in stderr, (argv, stderr[-2000:])
        assert stderr.count("error:") == 1, (argv, stderr)
    written = sorted(p.name for p in folder.iterdir() if p.name.startswith(("out", "gen")))
    assert written == []


def test_serve_refuses_a_port_in_use_in_one_line(files, capsys):
    import socket

    with socket.create_server(("127.0.0.1", 0)) as busy:
        port = busy.getsockname()[1]
        code = main(["serve", "--port", str(port), "--results", str(files / "OUT")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and f"cannot listen on --host '127.0.0.1' --port {port}" in err, err
    assert not (files / "OUT").exists()
