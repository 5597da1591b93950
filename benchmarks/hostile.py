"""Hostile command lines for every `keytween` subcommand, each run under a memory and a time limit and classified.

    PYTHONPATH=src python benchmarks/hostile.py [--only GROUP] [--workers 2] [--json results.json]
    PYTHONPATH=src python benchmarks/hostile.py --make-files DIR   # only the input files (e.g. a 100k-frame BVH)

The cases are made, not listed: every numeric option of every subcommand gets out-of-range, non-finite,
overflowing and malformed values; every file-taking option gets hostile files (JSON with 5000-digit
integers or nested 100k deep, .npz/.npy headers that claim 10^10 frames, BVH frame times of 1e-320, text of
20 M characters, non-UTF-8 bytes, matplotlib math); outputs go to paths that cannot be written, onto an
existing output with --force, and onto a "full disk" (a file-size limit, RLIMIT_FSIZE, so every write past
it fails as on a full disk).

Each case runs in a process forked from one that has imported keytween (a fresh `python -m keytween`
spends seconds starting), with `ulimit -v` as RLIMIT_AS, and is classified:

- ok: exit 0 with valid output, or exit 2 with a last stderr line naming the problem;
- traceback, crash (killed by a signal), hang (past its time limit), bad-exit (another exit code);
- accepted-bad: exit 0 on input that should be refused, or inf/NaN/out-of-range values in what it wrote;
- file-lost: a file that existed before the case was changed or removed by a failing one;
- partial: a failing case left new files, or a succeeding one left temporary files;
- memory: a peak resident size over 1 GB (counted apart: a case can be ok and over it).
"""
# Long: the hostile files, the case makers of every kind and the forking runner belong together (one
# command regenerates the whole table; the suite's tests/test_hostile_round2.py imports its parts).

from __future__ import annotations

import argparse
import dataclasses
import io
import json
import os
import re
import resource
import shutil
import signal
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from malformed import edit_member, npz  # noqa: E402  (the suite's makers of these files, as tools/hostile_cases.py uses)

ADDRESS_SPACE = 4_000_000 * 1024  # bytes: `ulimit -v 4000000`
PEAK_LIMIT_KB = 1024 * 1024  # 1 GB of resident memory
CASE_SECONDS = 60
FULL_DISK_BYTES = 2048  # RLIMIT_FSIZE of the "full disk" cases
SENTINEL = b"an earlier output that must survive\n"
TEXT = "a person walks"
CLASSES = ("ok", "traceback", "crash", "hang", "bad-exit", "accepted-bad", "file-lost", "partial")


@dataclasses.dataclass
class Case:
    """One command line: its group, words after `keytween`, whether it must be refused, files made first."""

    group: str
    argv: list[str]
    refuse: bool = False  # True: exit 0 is accepted-bad
    existing: tuple[str, ...] = ()  # files (relative to the case folder) made with SENTINEL before it runs
    env: dict[str, str] = dataclasses.field(default_factory=dict)
    full_disk: bool = False
    seconds: int = CASE_SECONDS

    @property
    def line(self) -> str:
        """The command line, shortened for a table."""
        words = [word if len(word) <= 40 else f"{word[:20]}...({len(word):,} chars)" for word in self.argv]
        shown = " ".join(repr(word) if (" " in word or not word) else word for word in words)
        return "".join(f"{key}={value} " for key, value in self.env.items()) + "keytween " + shown


# ---------------------------------------------------------------------------------------------- the files


def _nested(depth: int) -> str:
    return "[" * depth + "]" * depth


def make_files(folder: Path) -> None:
    """Every input the cases read, in folder."""
    # One piece: a flat list of files, each made in a line or two; split up it would only be harder to scan.
    from keytween.bvh import format_bvh
    from keytween.data.corpus import clip_item, clip_rng, generate_clip, item_joints
    from keytween.motion import Motion

    folder.mkdir(parents=True, exist_ok=True)
    joints = item_joints(clip_item(generate_clip(clip_rng(0, 0)), "c0", "test"))[:60].astype(np.float32)
    good = Motion(joints, 20.0, TEXT)
    good.save(folder / "good.npz")
    bvh = format_bvh(good.skeletal())
    (folder / "good.bvh").write_text(bvh)
    head, _, motion_part = bvh.partition("MOTION")
    frame_lines = motion_part.strip().splitlines()[2:]

    def bvh_with(frame_time: str = "0.05", lines: list[str] | None = None, frames: int | None = None) -> str:
        lines = frame_lines if lines is None else lines
        count = len(lines) if frames is None else frames
        return head + f"MOTION\nFrames: {count}\nFrame Time: {frame_time}\n" + "\n".join(lines) + "\n"

    bvhs = folder / "bvh"
    bvhs.mkdir()
    for name, frame_time in [("ft_1e-320", "1e-320"), ("ft_0", "0"), ("ft_neg", "-0.05"), ("ft_nan", "nan"),
                             ("ft_inf", "inf"), ("ft_1e300", "1e300"), ("ft_2.5fps", "0.4")]:  # fmt: skip
        (bvhs / f"{name}.bvh").write_text(bvh_with(frame_time))
    first = frame_lines[0].split()
    (bvhs / "pos_1e300.bvh").write_text(bvh_with(lines=[" ".join(["1e300"] + first[1:])] + frame_lines[1:]))
    (bvhs / "pos_nan.bvh").write_text(bvh_with(lines=[" ".join(["nan"] + first[1:])] + frame_lines[1:]))
    (bvhs / "frames_lie.bvh").write_text(bvh_with(frames=10**12))
    (bvhs / "non_utf8.bvh").write_bytes(bvh_with().replace("Hips", "H\xffps").encode("latin-1"))
    (bvhs / "binary.bvh").write_bytes(bytes(range(256)) * 64)
    (bvhs / "empty.bvh").write_text("")
    cycle = frame_lines * (100_000 // len(frame_lines))
    (bvhs / "frames_100k.bvh").write_text(bvh_with(lines=cycle))
    data = folder / "bvhdata"
    data.mkdir()
    splits = ["train"] * 8 + ["val"] * 2 + ["test"] * 4
    for index in range(len(splits)):
        (data / f"clip{index}.bvh").write_text(bvh)
    sidecar = {f"clip{index}.bvh": {"captions": [TEXT], "split": split} for index, split in enumerate(splits)}
    (data / "captions.json").write_text(json.dumps(sidecar))

    npzs = folder / "npz"
    npzs.mkdir()
    base = npz(joints=joints, fps=np.array(20.0), text=np.array(TEXT))
    (npzs / "huge_shape.npz").write_bytes(
        edit_member(base, "joints.npy", f"({len(joints)}, 22, 3)".encode(), b"(10000000000, 22, 3)")
    )
    variants = {
        "text_20M": {"text": np.array("a person walks " * 1_400_000)},
        "text_dollar": {"text": np.array("a person walks $\\foo$ and $x^$")},
        "text_bytes": {"text": np.frombuffer(b"\xff\xfe walks", dtype="S8")},
        "fps_1e-300": {"fps": np.array(1e-300)},
        "fps_nan": {"fps": np.array(np.nan)},
        "fps_0": {"fps": np.array(0.0)},
        "joints_1e39": {"joints": np.full(joints.shape, 1e39)},
        "joints_inf": {"joints": np.where(np.arange(joints.size).reshape(joints.shape) == 7, np.inf, joints)},
        "joints_nan": {"joints": np.where(np.arange(joints.size).reshape(joints.shape) == 7, np.nan, joints)},
        "joints_1e30": {"joints": joints + 1e30},
        "frames_1M": {"joints": np.zeros((1_000_000, 22, 3), np.float32)},
        "frames_1": {"joints": joints[:1]},
        "joints_0": {"joints": np.zeros((0, 22, 3), np.float32)},
        "joints_wrong": {"joints": np.zeros((60, 5, 3), np.float32)},
    }
    for name, change in variants.items():
        arrays = {"joints": joints, "fps": np.array(20.0), "text": np.array(TEXT)} | change
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays)
        (npzs / f"{name}.npz").write_bytes(buffer.getvalue())
    (npzs / "not_zip.npz").write_bytes(b"PK\x03\x04" + bytes(1000))

    npys = folder / "npy"
    npys.mkdir()
    for name in ("good", "1e39", "nan", "frames_1M", "huge_header", "garbage"):
        (npys / name).mkdir()
    np.save(npys / "good" / "clip.npy", joints)
    for name in ("good", "1e39", "nan", "frames_1M", "huge_header", "garbage"):
        (npys / name / "texts").mkdir()
        (npys / name / "texts" / "clip.txt").write_text(TEXT + "\n")
    np.save(npys / "1e39" / "clip.npy", np.full(joints.shape, 1e39))
    np.save(npys / "nan" / "clip.npy", np.full(joints.shape, np.nan))
    header = (npys / "good" / "clip.npy").read_bytes()
    shape = f"({len(joints)}, 22, 3)".encode()
    (npys / "huge_header" / "clip.npy").write_bytes(header.replace(shape, b"(10000000000, 22, 3)"))
    (npys / "frames_1M" / "clip.npy").write_bytes(header.replace(shape, b"(1000000, 22, 3)  "))
    (npys / "garbage" / "clip.npy").write_bytes(b"\x93NUMPY\x01\x00\x40\x00" + b"{'descr': __import__('os')}".ljust(64))

    jsons = folder / "json"
    jsons.mkdir()
    hostile_json = {
        "digits_5000": '{"keyframes": [{"frame": ' + "9" * 5000 + ', "joints": {"pelvis": [0, 1, 0]}}]}',
        "nested_100k": _nested(100_000),
        "nested_5000": '{"a": ' + _nested(5000) + "}",
        "binary": bytes(range(256)).decode("latin-1"),
        "empty": "",
        "list": "[1, 2, 3]",
        "nan_literal": '{"fps": NaN, "keyframes": []}',
        "huge_string": '{"text": "' + "a" * 30_000_000 + '"}',
        "float_1e400": '{"keyframes": [{"frame": 1e400, "joints": {"pelvis": [0, 1, 0]}}]}',
    }
    for name, text in hostile_json.items():
        (jsons / f"{name}.json").write_text(text, encoding="latin-1" if name == "binary" else "utf-8")
    (jsons / "non_utf8.json").write_bytes(b'{"keyframes": [], "text": "\xff\xfe"}')

    def keys(entries, **top) -> str:
        return json.dumps({"fps": 20, "length": 40} | top | {"keyframes": entries})

    pelvis = {"frame": 0, "joints": {"pelvis": [0.0, 0.9, 0.0]}}
    keyframe_files = {
        "kf_frame_1e30": keys([{"frame": 10**30, "joints": {"pelvis": [0, 1, 0]}}]),
        "kf_pelvis_1e30": keys([{"frame": 5, "joints": {"pelvis": [1e30, 0.9, 0]}}]),
        "kf_pelvis_nan": '{"fps": 20, "keyframes": [{"frame": 5, "joints": {"pelvis": [NaN, 0.9, 0]}}]}',
        "kf_fps_nan": '{"fps": NaN, "keyframes": [{"frame": 5, "joints": {"pelvis": [0, 0.9, 0]}}]}',
        "kf_fps_30": keys([pelvis], fps=30),
        "kf_fps_1e-300": keys([pelvis], fps=1e-300),
        "kf_text_20k": keys([pelvis], text="walk " * 4000),
        "kf_text_dollar": keys([pelvis], text="a person walks $\\foo$ $x^$"),
        "kf_length_1e9": keys([pelvis], length=10**9),
        "kf_frame_neg": keys([{"frame": -5, "joints": {"pelvis": [0, 0.9, 0]}}]),
        "kf_joint_unknown": keys([{"frame": 5, "joints": {"tail": [0, 0.9, 0]}}]),
        "kf_joint_str": keys([{"frame": 5, "joints": {"pelvis": ["a", "b", "c"]}}]),
        "kf_many": keys([{"frame": i % 40, "joints": {"pelvis": [0, 0.9, 0]}} for i in range(200_000)]),
        "kf_facing_1e308": keys([{"frame": 5, "joints": {"pelvis": [0, 0.9, 0]}, "facing_deg": 1e308}]),
    }
    for name, text in keyframe_files.items():
        (jsons / f"{name}.json").write_text(text)
    mappings = {
        "map_deep": '{"pelvis": ' + '{"a": ' * 5000 + '"Hips"' + "}" * 5000 + "}",
        "map_number": '{"pelvis": 1e400}',
        "map_many": json.dumps({f"j{i}": f"b{i}" for i in range(300_000)}),
    }
    for name, text in mappings.items():
        (jsons / f"{name}.json").write_text(text)
    captions = {"cap_digits": '{"clip0": ' + "9" * 5000 + "}", "cap_long": json.dumps({"clip0": "walk " * 2_000_000})}
    for name, text in captions.items():
        (jsons / f"{name}.json").write_text(text)

    models = folder / "models"
    models.mkdir()
    shipped = Path(__import__("keytween").__file__).parent / "assets" / "model"
    config = json.loads((shipped / "config.json").read_text())
    bad_configs = {
        "cfg_digits": None,
        "cfg_nested": None,
        "cfg_binary": None,
        "cfg_heads_0": ("heads", 0),
        "cfg_channels_abc": ("channels", "abc"),
        "cfg_channels_0": ("channels", 0),
        "cfg_channels_200000": ("channels", 200_000),
        "cfg_fps_abc": ("fps", "abc"),
        "cfg_fps_nan": ("fps", float("nan")),
        "cfg_layers_1e9": ("keyframe_layers", 10**9),
    }
    for name, change in bad_configs.items():
        target = models / name
        target.mkdir()
        os.symlink(shipped / "model.safetensors", target / "model.safetensors")
        if name == "cfg_digits":
            text = json.dumps(config)[:-1] + ', "extra": ' + "9" * 5000 + "}"
        elif name == "cfg_nested":
            text = json.dumps(config)[:-1] + ', "extra": ' + _nested(100_000) + "}"
        elif name == "cfg_binary":
            text = bytes(range(256)).decode("latin-1")
        else:
            key, value = change
            text = json.dumps(_set_key(config, key, value))
        (target / "config.json").write_text(text, encoding="latin-1")

    runs = folder / "runs"
    runs.mkdir()
    for name in ("latest_binary", "metrics_junk", "config_digits"):
        (runs / name).mkdir()
    (runs / "latest_binary" / "latest").write_bytes(bytes(range(256)))
    (runs / "metrics_junk" / "metrics.jsonl").write_text('{"step": 1}\n' + "9" * 5000 + "\n\xff garbage {\n")
    (runs / "config_digits" / "run_config.json").write_text('{"steps": ' + "9" * 5000 + "}")
    (folder / "afile").write_text("a file, not a folder")


def _set_key(config: dict, key: str, value: object) -> dict:
    """config with `key` set to value wherever it is (top level or one level down); added at the top if absent."""
    changed, found = json.loads(json.dumps(config)), False
    for holder in [changed] + [v for v in changed.values() if isinstance(v, dict)]:
        if key in holder:
            holder[key], found = value, True
    if not found:
        changed[key] = value
    return changed


# ---------------------------------------------------------------------------------------------- the cases

GEN = ["generate", "--text", TEXT, "--length", "20", "--steps", "2", "--video", "none", "--quiet", "--out", "out"]
EDIT = ["edit", "--motion", "in/good.npz", "--steps", "2", "--video", "none", "--quiet", "--out", "out"]
BASES: dict[str, list[str]] = {
    "demo": ["demo", "--out", "out", "--samples", "1"],
    "generate": GEN,
    "edit": EDIT,
    "cleanup": ["cleanup", "in/good.bvh", "out.bvh"],
    "eval": ["eval", "--protocol", "inbetween", "--samples", "4", "--repeats", "1", "--mm-texts", "0", "--steps", "2",
             "--methods", "linear", "--data", "bvh:in/bvhdata", "--out", "out", "--quiet"],
    "train": ["train", "--data", "bvh:in/bvhdata", "--out", "out", "--steps", "1", "--size", "tiny",
              "--batch-size", "4", "--no-tensorboard"],
    "train-evaluator": ["train-evaluator", "--data", "bvh:in/bvhdata", "--out", "out", "--steps", "1",
                        "--batch-size", "4"],
    "convert": ["convert", "in/good.npz", "out.bvh"],
    "import-joints": ["import-joints", "in/npy/good", "out", "--fps", "20"],
    "render": ["render", "in/good.npz", "--out", "out.mp4", "--size", "96x96"],
    "serve": ["serve", "--port", "47311", "--results", "res"],
    "corpus": ["corpus", "export", "--clips", "20", "--out", "out", "--count", "2"],
}  # fmt: skip
INT_VALUES = [("-1", False), ("0", False), ("1000000000", False), ("99999999999999999999999", False),
              ("abc", True), ("1e3", True), ("", True)]  # fmt: skip
FLOAT_VALUES = [("-1", False), ("0", False), ("nan", True), ("inf", False), ("-inf", True), ("1e308", False),
                ("1e-320", False), ("1e400", True), ("abc", True)]  # fmt: skip


def numeric_cases() -> list[Case]:
    """Every int and float option of every subcommand (from its parser), each hostile value in turn."""
    from keytween.cli import build_parser

    parser = build_parser()
    commands = next(action for action in parser._actions if isinstance(action, argparse._SubParsersAction))
    cases = []
    for name, base in BASES.items():
        sub = commands.choices[name]
        if name == "corpus":
            sub = next(a for a in sub._actions if isinstance(a, argparse._SubParsersAction)).choices["export"]
        for action in sub._actions:
            if not action.option_strings or action.type not in (int, float):
                continue
            option = action.option_strings[-1]
            unbounded = option == "--max-jerk"  # inf means "no limit" there
            for value, refuse in INT_VALUES if action.type is int else FLOAT_VALUES:
                refuse = refuse and not (unbounded and value == "1e400")
                cases.append(Case(f"number:{name}", _with(base, option, value), refuse=refuse))
    return cases


def _with(base: list[str], option: str, value: str) -> list[str]:
    """base with option set to value (replaced where base gives it)."""
    words = list(base)
    if option in words:
        words[words.index(option) + 1] = value
        return words
    return words + [option, value]


def _swap(base: list[str], old: str, new: str) -> list[str]:
    return [new if word == old else word for word in base]


def file_cases() -> list[Case]:
    """Hostile files to every option that reads one."""
    # One piece: one block per kind of file, each the same loop over its readers.
    jsons = ["digits_5000", "nested_100k", "nested_5000", "binary", "empty", "list", "nan_literal", "huge_string",
             "float_1e400", "non_utf8"]  # fmt: skip
    keyframe_files = ["kf_frame_1e30", "kf_pelvis_1e30", "kf_pelvis_nan", "kf_fps_nan", "kf_fps_30", "kf_fps_1e-300",
                      "kf_text_20k", "kf_text_dollar", "kf_length_1e9", "kf_frame_neg", "kf_joint_unknown",
                      "kf_joint_str", "kf_many", "kf_facing_1e308"]  # fmt: skip
    refused_keys = set(keyframe_files) - {"kf_text_dollar", "kf_many", "kf_length_1e9"}
    cases = []
    keyed = {"generate": GEN, "edit": EDIT, "cleanup": BASES["cleanup"]}
    for command, base in keyed.items():
        for name in jsons:
            cases.append(Case(f"json:{command} --keyframes", base + ["--keyframes", f"in/json/{name}.json"], True))
        for name in keyframe_files:
            refuse = name in refused_keys or (name == "kf_text_dollar" and command == "cleanup" and False)
            cases.append(Case(f"keys:{command}", base + ["--keyframes", f"in/json/{name}.json"], refuse))
    on_bvh = GEN + ["--skeleton", "in/good.bvh"]  # a mapping is read where a BVH is
    mapped = {"generate": (on_bvh, "--bvh-mapping"),
              "edit": (_swap(EDIT, "in/good.npz", "in/good.bvh"), "--bvh-mapping"),
              "cleanup": (BASES["cleanup"], "--mapping"),
              "convert": (["convert", "in/good.bvh", "out.npz"], "--mapping"),
              "train": (BASES["train"], "--bvh-mapping")}  # fmt: skip
    for command, (base, option) in mapped.items():
        for name in jsons + ["map_deep", "map_number", "map_many"]:
            cases.append(Case(f"json:{command} {option}", base + [option, f"in/json/{name}.json"], True))
    for name in jsons + ["cap_digits", "cap_long"]:
        captions = BASES["import-joints"] + ["--captions", f"in/json/{name}.json"]
        cases.append(Case("json:import-joints --captions", captions, True))
    npzs = [
        "huge_shape",
        "text_20M",
        "text_dollar",
        "text_bytes",
        "fps_1e-300",
        "fps_nan",
        "fps_0",
        "joints_1e39",
        "joints_inf",
        "joints_nan",
        "joints_1e30",
        "frames_1M",
        "frames_1",
        "joints_0",
        "joints_wrong",
        "not_zip",
    ]
    accepted_npz = {"text_dollar", "frames_1"}  # a one-frame motion may be converted, cleaned or rendered
    motion_users = {
        "edit": lambda path: _swap(EDIT, "in/good.npz", path),
        "convert": lambda path: ["convert", path, "out.bvh"],
        "render": lambda path: _swap(BASES["render"], "in/good.npz", path),
        "cleanup": lambda path: ["cleanup", path, "out.npz"],
        "generate --skeleton": lambda path: GEN + ["--skeleton", path],
    }
    for command, make in motion_users.items():
        for name in npzs:
            refuse = name not in accepted_npz
            cases.append(Case(f"npz:{command}", make(f"in/npz/{name}.npz"), refuse))
    bvhs = ["ft_1e-320", "ft_0", "ft_neg", "ft_nan", "ft_inf", "ft_1e300", "ft_2.5fps", "pos_1e300", "pos_nan",
            "frames_lie", "non_utf8", "binary", "empty", "frames_100k"]  # fmt: skip
    bvh_users = {
        "convert": lambda path: ["convert", path, "out.npz"],
        "cleanup": lambda path: ["cleanup", path, "out.bvh"],
        "edit": lambda path: _swap(EDIT, "in/good.npz", path),
        "render": lambda path: _swap(BASES["render"], "in/good.npz", path),
        "generate --skeleton": lambda path: GEN + ["--skeleton", path],
        "generate --keyframes-from": lambda path: GEN + ["--keyframes-from", path, "--frames", "0,10"],
    }
    for command, make in bvh_users.items():
        for name in bvhs:
            refuse = name not in ("ft_2.5fps", "frames_100k", "non_utf8")  # a Latin-1 joint name is only a label
            seconds = 240 if name == "frames_100k" else CASE_SECONDS
            cases.append(Case(f"bvh:{command}", make(f"in/bvh/{name}.bvh"), refuse, seconds=seconds))
    for name in ["huge_header", "1e39", "nan", "frames_1M", "garbage"]:
        cases.append(Case("npy:import-joints", _swap(BASES["import-joints"], "in/npy/good", f"in/npy/{name}"),
                          True))  # fmt: skip
    model_users = {
        "generate": lambda path: GEN + ["--model", path],
        "edit": lambda path: EDIT + ["--model", path],
        "serve": lambda path: BASES["serve"] + ["--model", path],
        "export-model": lambda path: ["export-model", path, "--out", "out"],
        "train --init-from": lambda path: BASES["train"] + ["--init-from", path],
    }
    configs = ["cfg_digits", "cfg_nested", "cfg_binary", "cfg_heads_0", "cfg_channels_abc", "cfg_channels_0",
               "cfg_channels_200000", "cfg_fps_abc", "cfg_fps_nan", "cfg_layers_1e9"]  # fmt: skip
    for command, make in model_users.items():
        for name in configs:
            cases.append(Case(f"model:{command}", make(f"in/models/{name}"), True))
    for name in ("latest_binary", "metrics_junk", "config_digits"):
        cases.append(Case("run:train --resume", _swap(BASES["train"], "out", f"in/runs/{name}") + ["--resume"], True))
        cases.append(Case("run:export-model", ["export-model", f"in/runs/{name}", "--out", "out"], True))
    return cases


def text_cases() -> list[Case]:
    """Long, math-laden, control-character and non-UTF-8 text to every text option."""
    texts = [("a person walks $\\foo$", False), ("$x^$", False), ("walk " * 4000, False),
             ("walk " * 200_000, True), ("a person \udcff\udcfe walks", False), ("a\x00b", False),
             ("line\nbreak\rwalk", False), ("\u202etxet", False), ("$" * 1000, False),
             ("\\" * 5000, False)]  # fmt: skip
    users = {
        "generate --text": lambda text: _with(GEN, "--text", text),
        "edit --text": lambda text: EDIT + ["--text", text, "--text-range", "0:20"],
        "render --title": lambda text: BASES["render"] + ["--title", text],
        "generate --text (mp4)": lambda text: _with(_with(GEN, "--text", text), "--video", "mp4"),
    }
    cases = []
    for command, make in users.items():
        for text, refuse in texts:
            cases.append(Case(f"text:{command}", make(text), refuse))
    return cases


def output_cases() -> list[Case]:
    """Outputs that cannot be written, onto an earlier output with --force, and onto a full disk."""
    outputs = {
        "generate": (GEN, "out", "folder"),
        "edit": (EDIT, "out", "folder"),
        "cleanup": (BASES["cleanup"], "out.bvh", "file"),
        "convert": (BASES["convert"], "out.bvh", "file"),
        "import-joints": (BASES["import-joints"], "out", "folder"),
        "render": (BASES["render"], "out.mp4", "file"),
        "train": (BASES["train"], "out", "folder"),
        "demo": (BASES["demo"], "out", "folder"),
        "corpus": (BASES["corpus"], "out", "folder"),
        "export-model": (["export-model", "in/models/good", "--out", "out"], "out", "folder"),
    }
    # Every path inside the case's folder or unwritable (/proc): a case never writes outside its folder.
    bad_paths = [("/proc/m", True), ("x" * 300, True), ("afile_here/x", True), ("user_dir", True), (".", True),
                 ("new/deep/x", False)]  # fmt: skip
    cases = []
    for command, (base, out, kind) in outputs.items():
        for path, refuse in bad_paths:
            suffix = Path(out).suffix if kind == "file" and path not in ("user_dir", ".") else ""
            words = _swap(base, out, path + suffix)
            cases.append(Case(f"output:{command}", words, refuse, existing=("afile_here", "user_dir/notes.txt")))
        existing = (f"{out}/sample_0.npz", f"{out}/report.json") if kind == "folder" else (out,)
        if command == "train":
            existing = (f"{out}/run_config.json",)
        if command == "export-model":
            existing = (f"{out}/config.json",)
        if command == "corpus":
            existing = (f"{out}/clip_0.npz",)
        failing = _failing(command, base)
        cases.append(Case(f"lost:{command} --force", failing + ["--force"], True,
                          existing=existing))  # fmt: skip
        cases.append(Case(f"disk:{command}", base + ["--force"], True,
                          existing=existing, full_disk=True))  # fmt: skip
    cases.append(Case("disk:generate (mp4)", _with(GEN, "--video", "mp4"), True, full_disk=True))
    cases.append(Case("disk:render (gif)", _swap(BASES["render"], "out.mp4", "out.gif"), True, full_disk=True))
    return cases


def _failing(command: str, base: list[str]) -> list[str]:
    """base made to fail part-way (after its outputs were checked): an input that is refused only when read."""
    if command in ("generate", "demo"):
        return base + ["--model", "in/models/cfg_heads_0"]
    if command == "edit":
        return _swap(base, "in/good.npz", "in/npz/huge_shape.npz")
    if command in ("cleanup", "convert"):
        return _swap(_swap(base, "in/good.bvh", "in/bvh/ft_1e-320.bvh"), "in/good.npz", "in/bvh/ft_1e-320.bvh")
    if command == "import-joints":
        return _swap(base, "in/npy/good", "in/npy/huge_header")
    if command == "render":
        return _swap(base, "in/good.npz", "in/npz/joints_1e39.npz")
    if command == "train":
        return _with(base, "--lr", "1e308")
    if command == "export-model":
        return ["export-model", "in/models/cfg_heads_0", "--out", "out"]
    return _with(base, "--clips", "-5")


def semantic_cases() -> list[Case]:
    """Values of the right type whose meaning is wrong: they must be refused."""
    return [
        Case("semantic", GEN + ["--joints", ",,,", "--keyframes-from", "in/good.npz", "--frames", "0,10"], True),
        Case("semantic", GEN + ["--joints", "tail", "--keyframes-from", "in/good.npz", "--frames", "0,10"], True),
        Case("semantic", GEN + ["--frames", ",,,", "--keyframes-from", "in/good.npz"], True),
        Case("semantic", GEN + ["--frames", "0,99999999999999999999", "--keyframes-from", "in/good.npz"], True),
        Case("semantic", EDIT + ["--lock", "0:50", "--lock", "20:60"], True),
        Case("semantic", EDIT + ["--lock", "0:99999999999999999999"], True),
        Case("semantic", EDIT + ["--lock", "a:b"], True),
        Case("semantic", EDIT + ["--text", "run", "--text-range", "50:10"], True),
        Case("semantic", EDIT + ["--drop-key", "99999999999999999999"], True),
        Case("semantic", BASES["render"][:-2] + ["--size", "400x80000"], True),
        Case("semantic", BASES["render"][:-2] + ["--size", "0x0"], True),
        Case("semantic", BASES["render"][:-2] + ["--size", "99999999999999999999x2"], True),
        # 8K, the limit, is rendered: 60 frames of 27 times the default's pixels take 35 s alone here.
        Case("semantic", BASES["render"][:-2] + ["--size", "7680x4320"], False, seconds=240),
        Case("semantic", BASES["render"][:-2] + ["--size", "97x33"], False),
        Case("semantic", ["convert", "in/good.npz", "out.bvh", "--fps", "1e-300"], True),
        Case("semantic", ["convert", "in/good.bvh", "out.npz", "--bvh-scale", "1e308"], True),
        Case("semantic", ["convert", "in/good.bvh", "out.npz", "--bvh-scale", "0"], True),
        Case("semantic", ["convert", "in/good.bvh", "out.npz", "--bvh-scale", "nan"], True),
        Case("semantic", ["cleanup", "in/good.bvh", "out.bvh", "--units", "parsec"], True),
        Case("semantic", ["eval", "--samples", "99999999999999999999", "--out", "out", "--quiet"], True),
        Case("semantic", ["eval", "--workers", "99999999999999999999", "--out", "out", "--quiet"], True),
        Case("semantic", ["eval", "--window-stride", "1e308", "--protocol", "real", "--out", "out"], True),
        Case("semantic", ["eval", "--out", "out", "--doc", "in/afile", "--quick", "--methods", "nosuch"], True),
        Case("semantic", ["serve", "--port", "99999"], True),
        Case("semantic", ["serve", "--host", "[::1]evil.com", "--port", "47312"], True),
        Case("semantic", ["serve", "--allow-host", "x" * 10_000, "--port", "47313", "--results", "res"]),
        # Thread counts past the cores are clamped with a note (OpenMP cannot start them): done, not refused.
        Case("semantic", ["--threads", "99999999999999999999", "convert", "in/good.npz", "out.bvh"]),
        Case("semantic", ["convert", "in/good.npz", "out.bvh"], env={"KEYTWEEN_THREADS": "9" * 30}),
        Case("semantic", ["train", "--data", "bvh:in/bvhdata@1e308", "--out", "out", "--steps", "1"], True),
        Case("semantic", ["train", "--data", "bvh:in/bvhdata@nan", "--out", "out", "--steps", "1"], True),
        Case("semantic", ["train", "--data", "humanml3d:/nonexistent", "--out", "out", "--steps", "1"], True),
        Case("semantic", ["corpus", "build", "--clips", "99999999999999999999"], True),
    ]


def all_cases() -> list[Case]:
    """Every case, in a fixed order."""
    bases = [Case(f"base:{name}", list(words)) for name, words in BASES.items()]
    return bases + numeric_cases() + file_cases() + text_cases() + output_cases() + semantic_cases()


# ---------------------------------------------------------------------------------------------- running


def _prepare(case: Case, folder: Path, inputs: Path) -> set[str]:
    folder.mkdir(parents=True)
    os.symlink(inputs, folder / "in")
    for name in case.existing:
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(SENTINEL)
    return _listing(folder)


def _listing(folder: Path) -> set[str]:
    found = set()
    for root, dirs, files in os.walk(folder):
        dirs[:] = [name for name in dirs if not (root == str(folder) and name == "in")]
        for name in files + dirs:
            found.add(os.path.relpath(os.path.join(root, name), folder))
    return found


def _child(case: Case, folder: Path, cache: Path) -> None:
    """In the forked process: limits, output to files, the command line through keytween.cli.main."""
    os.setpgid(0, 0)
    os.chdir(folder)
    descriptor = os.open(folder / ".stderr", os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    os.dup2(descriptor, 2)
    os.dup2(os.open(os.devnull, os.O_WRONLY), 1)
    os.environ.update({"KEYTWEEN_CACHE": str(cache), "OMP_NUM_THREADS": "1", "KEYTWEEN_THREADS": "1"} | case.env)
    if "--threads" in case.argv:
        os.environ.pop("KEYTWEEN_THREADS")
    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE, ADDRESS_SPACE))
    if case.full_disk:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (FULL_DISK_BYTES, FULL_DISK_BYTES))
    sys.stdout = open(os.devnull, "w")  # noqa: SIM115
    sys.stderr = io.TextIOWrapper(open(2, "wb", closefd=False), write_through=True)
    import uvicorn

    def serve(app, **options) -> None:  # the server would start here: the case has passed every check before
        print("the studio would serve now", file=sys.stderr)
        raise SystemExit(0)

    uvicorn.run = serve
    from keytween.cli import main

    code: int = 1
    try:
        code = main(case.argv)
    except SystemExit as stop:
        code = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
    except BaseException:
        import traceback

        traceback.print_exc()
        code = 1
    sys.stderr.flush()
    os._exit(code)


def _bad_values(folder: Path, before: set[str]) -> str | None:
    """What is wrong with the files a successful case wrote: non-finite or out-of-range numbers, or None."""
    for name in sorted(_listing(folder) - before):
        path = folder / name
        if not path.is_file() or path.name == ".stderr":
            continue
        try:
            if path.suffix == ".npz":
                with np.load(path, allow_pickle=False) as arrays:
                    for key in arrays.files:
                        array = arrays[key]
                        if array.dtype.kind == "f" and not np.isfinite(array).all():
                            return f"{name}: non-finite {key}"
                        if key == "fps" and not 0.5 <= float(array) <= 1000:
                            return f"{name}: fps {float(array):g}"
                        if key == "joints" and np.abs(array).max(initial=0) > 1e4:
                            return f"{name}: joints at {np.abs(array).max():g} m"
            elif path.suffix == ".bvh":
                text = path.read_text(errors="replace")
                lowered = text.lower()
                if "inf" in lowered.split("motion")[-1] or "nan" in lowered.split("motion")[-1]:
                    return f"{name}: inf/nan in the motion"
                for line in text.splitlines()[:2000]:
                    if line.startswith("Frame Time:") and not 0.001 <= float(line.split(":")[1]) <= 2:
                        return f"{name}: {line}"
            elif path.suffix in (".json", ".jsonl"):
                text = path.read_text(errors="replace")
                if "NaN" in text or "Infinity" in text:
                    return f"{name}: NaN/Infinity"
            elif path.suffix == ".safetensors":
                from safetensors.numpy import load_file

                for key, array in load_file(path).items():
                    if array.dtype.kind == "f" and not np.isfinite(array).all():
                        return f"{name}: non-finite tensor {key}"
        except Exception as error:  # noqa: BLE001  (an unreadable output is as bad as a wrong one)
            return f"{name}: unreadable ({type(error).__name__})"
    return None


def classify(case: Case, folder: Path, before: set[str], status: int | str, stderr: str) -> tuple[str, str]:
    """(class, detail) of a finished case."""
    lines = [line for line in re.split(r"[\r\n]", stderr) if line.strip()]  # a progress bar ends in \r
    last = lines[-1] if lines else ""
    after = _listing(folder) - {".stderr"}
    new = sorted(after - before)
    lost = [name for name in case.existing if not (folder / name).is_file() or (folder / name).read_bytes() != SENTINEL]
    temporaries = [name for name in new if Path(name).name.startswith(".") and name.endswith((".tmp", ".partial"))]
    if status == "hang":
        return "hang", last
    if isinstance(status, str):
        return "crash", status
    if "Traceback (most recent call last)" in stderr:
        return "traceback", last
    if status == 0:
        if case.refuse:
            return "accepted-bad", last or "exit 0"
        problem = _bad_values(folder, before)
        if problem:
            return "accepted-bad", problem
        if temporaries:
            return "partial", f"left {temporaries[0]}"
        return "ok", last
    if status == 2:
        if lost:
            return "file-lost", f"{lost[0]}: {last}"
        if new:
            return "partial", f"left {new[0]} ({len(new)} new): {last}"
        if not last.startswith("keytween") or ": error:" not in last:
            return "bad-exit", f"exit 2 without a one-line error: {last}"
        return "ok", last
    if lost:
        return "file-lost", f"{lost[0]}: exit {status}: {last}"
    return "bad-exit", f"exit {status}: {last}"


@dataclasses.dataclass
class Result:
    """A finished case."""

    case: Case
    kind: str
    detail: str
    seconds: float
    peak_mb: float


def run_cases(cases: list[Case], workers: int = 2, scratch: Path | None = None, progress: bool = True) -> list[Result]:
    """Run the cases, `workers` at a time, each forked from this process; return their results in order."""
    import keytween.cli

    keytween.cli.build_parser()  # every subcommand's module imported once, before the forks
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: F401
    import torch  # noqa: F401
    import uvicorn  # noqa: F401

    owned = scratch is None
    root = Path(tempfile.mkdtemp(prefix="keytween-hostile-")) if owned else scratch
    inputs, cache = root / "inputs", root / "cache"
    if not inputs.exists():
        make_files(inputs)
        (inputs / "models" / "good").symlink_to(Path(keytween.__file__).parent / "assets" / "model")
    cache.mkdir(exist_ok=True)
    results: list[Result | None] = [None] * len(cases)
    running: dict[int, tuple[int, float, set[str], Path]] = {}
    pending = list(range(len(cases)))
    try:
        while pending or running:
            while pending and len(running) < workers:
                index = pending.pop(0)
                folder = root / f"case{index:04d}"
                before = _prepare(cases[index], folder, inputs)
                pid = os.fork()
                if pid == 0:
                    try:
                        _child(cases[index], folder, cache)
                    finally:
                        os._exit(70)
                running[pid] = (index, time.monotonic(), before, folder)
            time.sleep(0.02)
            for pid, (index, start, before, folder) in list(running.items()):
                case = cases[index]
                done, wait_status, usage = os.wait4(pid, os.WNOHANG)
                status: int | str
                if done == 0:
                    if time.monotonic() - start < case.seconds:
                        continue
                    _kill_group(pid)
                    _, wait_status, usage = os.wait4(pid, 0)
                    status = "hang"
                elif os.WIFSIGNALED(wait_status):
                    status = f"killed by {signal.Signals(os.WTERMSIG(wait_status)).name}"
                else:
                    status = os.WEXITSTATUS(wait_status)
                _kill_group(pid)  # what the case started (ffmpeg, workers) goes with it
                seconds = time.monotonic() - start
                del running[pid]
                stderr = (folder / ".stderr").read_text(errors="replace")
                kind, detail = classify(case, folder, before, status, stderr)
                results[index] = Result(case, kind, detail[:300], seconds, usage.ru_maxrss / 1024)
                if progress:
                    print(f"[{index + 1}/{len(cases)}] {kind:12s} {seconds:5.1f}s {usage.ru_maxrss / 1024:6.0f}MB "
                          f"{case.line[:110]} | {detail[:120]}", file=sys.stderr, flush=True)  # fmt: skip
                shutil.rmtree(folder, ignore_errors=True)
    finally:
        for pid in running:
            _kill_group(pid)
        if owned:
            shutil.rmtree(root, ignore_errors=True)
    return [result for result in results if result is not None]


def _kill_group(pid: int) -> None:
    try:
        os.killpg(pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def report(results: list[Result]) -> str:
    """Counts by class and the table of every case that is not ok (or over 1 GB), as Markdown."""
    counts = Counter(result.kind for result in results)
    heavy = [result for result in results if result.peak_mb * 1024 > PEAK_LIMIT_KB]
    lines = [
        f"{len(results)} cases: "
        + ", ".join(f"{counts.get(kind, 0)} {kind}" for kind in CLASSES)
        + f"; {len(heavy)} over 1 GB peak (largest {max((r.peak_mb for r in results), default=0):.0f} MB)",
        "",
    ]
    groups = Counter(result.case.group.split(":")[0] for result in results)
    lines.append("| group | cases | not ok |")
    lines.append("|---|---|---|")
    for group, total in sorted(groups.items()):
        bad = sum(1 for r in results if r.case.group.split(":")[0] == group and r.kind != "ok")
        lines.append(f"| {group} | {total} | {bad} |")
    lines += ["", "| class | case | seconds | peak MB | last stderr line or finding |", "|---|---|---|---|---|"]
    for result in results:
        if result.kind != "ok" or result.peak_mb * 1024 > PEAK_LIMIT_KB:
            detail = result.detail.replace("|", "\\|")[:160]
            line = result.case.line.replace("|", "\\|")[:140]
            lines.append(f"| {result.kind} | `{line}` | {result.seconds:.1f} | {result.peak_mb:.0f} | {detail} |")
    return "\n".join(lines)  # fmt: skip


def main() -> int:
    """Run the cases (or those of one group) and print the counts and the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", help="run only the groups starting with this (e.g. number:, json, disk:render)")
    parser.add_argument("--workers", type=int, default=2, help="cases run at a time (default 2)")
    parser.add_argument("--json", type=Path, help="also write every result to this JSON file")
    parser.add_argument("--list", action="store_true", help="print the cases' count by group and exit")
    parser.add_argument("--not-ok-in", type=Path, help="run only the cases that were not ok in this --json output")
    parser.add_argument("--make-files", type=Path, metavar="DIR", help="only write the hostile input files to DIR")
    args = parser.parse_args()
    if args.make_files:
        make_files(args.make_files)
        print(f"wrote the inputs to {args.make_files}")
        return 0
    cases = all_cases()
    if args.only:
        cases = [case for case in cases if case.group.startswith(args.only)]
    if args.not_ok_in:
        earlier = json.loads(args.not_ok_in.read_text())
        failed = {(row["group"], tuple(row["argv"])) for row in earlier if row["kind"] != "ok"}
        cases = [case for case in cases if (case.group, tuple(case.argv)) in failed]
    if args.list:
        for group, total in sorted(Counter(case.group for case in cases).items()):
            print(f"{total:4d} {group}")
        print(f"{len(cases)} cases")
        return 0
    start = time.monotonic()
    results = run_cases(cases, workers=args.workers)
    print(report(results))
    print(f"\n{len(results)} cases in {time.monotonic() - start:.0f} s, {args.workers} at a time")
    if args.json:
        rows = [{"group": r.case.group, "argv": r.case.argv, "kind": r.kind, "detail": r.detail,
                 "seconds": round(r.seconds, 2), "peak_mb": round(r.peak_mb)} for r in results]  # fmt: skip
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
