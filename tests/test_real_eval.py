"""The real-data protocol: keys every 2 s from a capture, scored against it (keytween.evaluation.real)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import walking_clip
from keytween import cli
from keytween.bvh import save_bvh
from keytween.data import Caption, MotionItem
from keytween.evaluation.methods import linear_interpolation
from keytween.evaluation.real import RealConfig, evaluate_real, key_frames, measure, real_keyframes
from keytween.features import canonicalize, joints_to_features
from keytween.motion import Motion


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 400), st.integers(2, 80))
def test_key_frames_start_and_end_the_clip_and_keep_the_interval(length: int, interval: int) -> None:
    frames = key_frames(length, interval)
    assert frames[0] == 0 and frames[-1] == length - 1
    gaps = np.diff(frames)
    assert (gaps > 0).all() and gaps.max() <= interval * 1.25 + 1
    assert (gaps[:-1] == interval).all()  # only the last gap differs


def test_a_perfect_motion_scores_zero_and_linear_motion_is_linear_interpolations_best_case() -> None:
    real = walking_clip(frames=120)
    keys = real_keyframes(real, "full", 40)
    scores = measure(real, real, keys, 20.0)
    assert scores["gap_error_cm"] == 0.0 and scores["max_key_error_cm"] == 0.0
    assert scores["path_length_ratio"] == pytest.approx(1.0)
    # A body gliding in a straight line at constant speed: linear interpolation of its keys is exact.
    glide = np.repeat(real[:1], 120, axis=0) + np.linspace(0, 3, 120)[:, None, None] * np.array([0.0, 0.0, 1.0])
    keys = real_keyframes(glide, "full", 40)
    assert measure(linear_interpolation(keys, 120), glide, keys, 20.0)["gap_error_cm"] < 1e-9


def test_partial_keys_pin_the_pelvis_and_wrists_only() -> None:
    real = walking_clip(frames=90)
    keys = real_keyframes(real, "partial", 40)
    assert keys.joint_mask.sum(axis=1).tolist() == [3] * len(keys.frames)
    scores = measure(linear_interpolation(keys, 90), real, keys, 20.0)
    assert scores["max_key_error_cm"] < 1e-9 and scores["other_gap_error_cm"] > scores["pinned_gap_error_cm"]


def _items(count: int) -> list[MotionItem]:
    items = []
    for i in range(count):
        joints = canonicalize(walking_clip(frames=70, seed=i, turn=0.5 * i), fps=20.0)
        items.append(
            MotionItem(f"walk{i}", joints_to_features(joints, "absolute"), (Caption("a person walks"),), 20.0, "test")
        )
    return items


def test_every_row_sees_the_same_clips_and_keys_and_models_meet_them(tiny_model: Path) -> None:
    from keytween.pipeline import MotionGenerator

    results = evaluate_real(_items(3), {"main": MotionGenerator(tiny_model)}, RealConfig(samples=2, steps=2))
    assert len(results["clips"]) == 2
    for setting in ("full", "partial"):
        table = results["tables"][setting]
        assert set(table) == {"real", "linear", "main"}
        assert table["main"]["max_key_error_cm"]["mean"] < 0.01  # exact to 1e-4 m on its skeleton
        assert table["linear"]["gap_error_cm"]["n"] == 2
    again = evaluate_real(_items(3), {"main": MotionGenerator(tiny_model)}, RealConfig(samples=2, steps=2))
    assert again["per_clip"] == results["per_clip"]  # seeded


def test_cli_real_protocol_reads_a_bvh_folder(tmp_path: Path, tiny_model: Path, capsys, monkeypatch) -> None:
    monkeypatch.setenv("KEYTWEEN_CACHE", str(tmp_path / "cache"))
    folder = tmp_path / "mocap"
    folder.mkdir()
    captions = {}
    for i in range(12):
        save_bvh(Motion(walking_clip(frames=100, seed=i, fps=30.0), 30.0), folder / f"walk{i}.bvh")
        captions[f"walk{i}.bvh"] = {"captions": ["a person walks"], "split": "test"}
    (folder / "captions.json").write_text(json.dumps(captions))
    out = tmp_path / "real"
    argv = [
        "eval",
        "--protocol",
        "real",
        "--data",
        f"bvh:{folder}",
        "--model",
        str(tiny_model),
        "--samples",
        "2",
        "--steps",
        "2",
        "--out",
        str(out),
        "--quiet",
    ]
    assert cli.main(argv) == 0
    text = (out / "results.md").read_text()
    assert "Linear interpolation" in text and "Full keys" in text and "Partial keys" in text
    saved = json.loads((out / "results.json").read_text())
    assert len(saved["clips"]) == 2 and saved["fps"] == 20.0
    assert cli.main(["eval", "--protocol", "real", "--out", str(tmp_path / "x")]) == 2
    assert "bvh:PATH" in capsys.readouterr().err
