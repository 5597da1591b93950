"""The real-data protocol: keys every 2 s from a capture, scored against it (keytween.evaluation.real)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import roma
import torch
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy import stats

from conftest import walking_clip
from keytween import cli
from keytween.bvh import save_bvh
from keytween.data import Caption, MotionItem
from keytween.data.humanml3d import FEATURE_DIR, TEXT_DIR
from keytween.errors import InputError
from keytween.evaluation.methods import linear_interpolation
from keytween.evaluation.real import (
    RealClip,
    RealConfig,
    all_windows,
    clip_group,
    draw,
    evaluate_real,
    key_frames,
    markdown,
    measure,
    real_clips,
    real_keyframes,
    windows,
)
from keytween.features import canonicalize, features_to_joints, joints_to_features
from keytween.interpolation import slerp_interpolation
from keytween.motion import Keyframes, Motion
from keytween.sampling import SamplingConfig
from keytween.skeleton import JOINT_NAMES, REST_OFFSETS_LIST, forward_kinematics, inverse_kinematics, standing_height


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


@pytest.mark.slow
def test_every_row_sees_the_same_clips_and_keys_and_models_meet_them(tiny_model: Path) -> None:
    from keytween.pipeline import MotionGenerator

    results = evaluate_real(_items(3), {"main": MotionGenerator(tiny_model)}, RealConfig(samples=2, steps=2))
    assert len(results["clips"]) == 2
    for setting, rows in (("full", {"real", "linear", "interp", "main"}), ("partial", {"real", "linear", "main"})):
        table = results["tables"][setting]
        assert set(table) == rows
        assert table["linear"]["gap_error_cm"]["n"] == 2
    assert results["tables"]["full"]["main"]["max_key_error_cm"]["mean"] < 0.01  # exact to 1e-4 m on its skeleton
    # The synthetic walk's pelvis rides 3.8-3.9 cm over the skeleton's straight legs, and pelvis keys with no leg
    # key are 0.8-0.9 cm above what a body with its feet flat reaches on tiptoe: generation's key policy lowers
    # them (missed, with the reason) and meets every other key exactly.
    assert results["tables"]["partial"]["main"]["max_key_error_cm"]["mean"] < 1.0
    clip = real_clips(_items(3), RealConfig(samples=2, steps=2))[0]
    keys = real_keyframes(clip.joints, "partial", results["key_interval_frames"])
    checked = MotionGenerator(tiny_model).generate(
        clip.text, keys, len(clip.joints), seed=0, sampling=SamplingConfig(steps=2)
    )
    missed = {(miss.frame, miss.joint) for miss in checked.info.misses[0]}
    assert all("above what the body reaches" in miss.reason for miss in checked.info.misses[0])
    error = np.linalg.norm(checked.motions[0].joints[keys.frames] - keys.positions, axis=-1)
    for row, joint in zip(*np.nonzero(keys.joint_mask), strict=True):
        assert (int(keys.frames[row]), JOINT_NAMES[joint]) in missed or error[row, joint] < 1e-4
    assert results["tables"]["full"]["interp"]["max_key_error_cm"]["mean"] < 1e-4  # 1 µm: float32 features
    again = evaluate_real(_items(3), {"main": MotionGenerator(tiny_model)}, RealConfig(samples=2, steps=2))
    assert again["per_clip"] == results["per_clip"]  # seeded
    # The paired differences are those of the per-clip values, clip by clip.
    per_clip = results["per_clip"]
    compared = [("full", "linear", "gap_error_cm"), ("full", "interp", "gap_error_cm"),
                ("partial", "linear", "gap_error_cm"), ("partial", "linear", "pinned_gap_error_cm")]  # fmt: skip
    for setting, baseline, key in compared:
        model, other = np.array(per_clip[setting]["main"][key]), np.array(per_clip[setting][baseline][key])
        paired = results["paired"][setting]["main"][baseline][key]
        assert paired["mean"] == pytest.approx((model - other).mean())
        assert paired["ci95"] == pytest.approx(stats.t.ppf(0.975, 1) * (model - other).std(ddof=1) / np.sqrt(2))
        assert paired["wins"] == int((model < other).sum()) and paired["n"] == 2
        assert paired["relative_pct"] == pytest.approx(100 * (model - other).mean() / other.mean())
    assert "interp" not in results["paired"]["partial"]["main"]
    # The first model row is also compared with the others: the same model and seeds differ by nothing.
    twice = evaluate_real(_items(2), {"main": MotionGenerator(tiny_model), "again": MotionGenerator(tiny_model)},
                          RealConfig(samples=1, steps=2))  # fmt: skip
    same = twice["paired"]["full"]["main"]["again"]["gap_error_cm"]
    assert (same["mean"], same["wins"], same["n"]) == (0.0, 0, 1) and "main" not in twice["paired"]["full"]["again"]
    text = markdown(results)
    assert "Interp (slerp of local rotations, linear root)" in text and "### Paired differences per clip" in text
    assert "| full | Gap error (cm) | main | Interp" in text and "with pelvis and wrist keys it has no values" in text


@pytest.mark.slow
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


# ------------------------------------------------------------------------------------- windows and clips
@pytest.mark.slow
@settings(max_examples=120, deadline=None)
@given(st.integers(1, 900), st.integers(2, 200), st.integers(1, 300), st.integers(1, 60))
def test_windows_start_every_stride_and_the_last_ends_the_clip(length, window, stride, min_frames) -> None:
    assume(window >= min_frames)  # as in the protocol (196 frames against 20)
    spans = windows(length, window, stride, min_frames)
    assert all(start % stride == 0 and min_frames <= end - start <= window for start, end in spans)
    assert all(end == start + window for start, end in spans[:-1])  # only the last may be short
    assert [start for start, _ in spans] == sorted({start for start, _ in spans})
    if spans:
        assert all(end < length for _, end in spans[:-1])  # nothing after a window that reaches the end
    first_too_short = length < min_frames
    assert bool(spans) != first_too_short
    if stride <= window and spans:  # the windows cover the clip but for a last piece shorter than min_frames
        assert all(b[0] <= a[1] for a, b in zip(spans, spans[1:], strict=False))
        assert length - spans[-1][1] < min_frames
    if stride == window:  # the default: no overlap
        assert all(a[1] == b[0] for a, b in zip(spans, spans[1:], strict=False))


def _item(name: str, frames: int, seed: int = 0, split: str = "test") -> MotionItem:
    """A clip of `frames` frames at 20 fps (its features: one row fewer than its joints)."""
    joints = canonicalize(walking_clip(frames=frames + 1, seed=seed, turn=2.0), fps=20.0)
    return MotionItem(name, joints_to_features(joints, "absolute"), (Caption("a person walks"),), 20.0, split)


def _same_motion_placed_elsewhere(window: np.ndarray, original: np.ndarray) -> bool:
    """True when window is original turned about +Y and moved along the floor (heights kept)."""
    relative = np.linalg.norm(window - window[:, :1], axis=-1)
    same_shape = np.allclose(relative, np.linalg.norm(original - original[:, :1], axis=-1), atol=1e-5)
    steps = np.linalg.norm(np.diff(window[:, 0], axis=0), axis=-1)
    same_path = np.allclose(steps, np.linalg.norm(np.diff(original[:, 0], axis=0), axis=-1), atol=1e-5)
    return same_shape and same_path and np.allclose(window[..., 1], original[..., 1], atol=1e-5)


@pytest.mark.slow
def test_a_long_clip_is_scored_as_windows_with_the_stated_stride() -> None:
    items = [_item("take", 500), _item("short", 120, seed=1), _item("tail", 400, seed=2)]
    results = evaluate_real(items, {}, RealConfig(samples=None))  # default stride: the window, no overlap
    assert results["clips"] == ["take@0", "take@196", "take@392", "short", "tail@0", "tail@196"]  # tail 392-400: 8
    assert [w["frames"] for w in results["windows"]] == [196, 196, 108, 120, 196, 196]
    assert results["stride_frames"] == 196 and results["tables"]["full"]["linear"]["gap_error_cm"]["n"] == 6
    strided = all_windows(items[:1], RealConfig(window_stride_s=5.0))
    assert [(clip.name, clip.start, len(clip.joints)) for clip in strided] == [
        ("take@0", 0, 196), ("take@100", 100, 196), ("take@200", 200, 196), ("take@300", 300, 196),
        ("take@400", 400, 100),
    ]  # fmt: skip
    whole = features_to_joints(items[0].features, "absolute")
    for clip in strided:
        assert np.abs(clip.joints[0, 0, [0, 2]]).max() < 1e-6  # placed as a clip of its own
        assert _same_motion_placed_elsewhere(clip.joints, whole[clip.start : clip.start + len(clip.joints)])
    text = markdown(results)
    assert "all 6 windows; windows of at most 196 frames (9.8 s), one every 196 frames (9.8 s)" in text


def test_a_window_takes_the_caption_of_its_time() -> None:
    item = _item("take", 500)
    item.captions = (Caption("a person walks", 0.0, 8.0), Caption("a person runs", 8.0, 25.0))
    texts = [clip.text for clip in all_windows([item], RealConfig())]  # windows 0-9.8, 9.8-19.6, 19.6-24.95 s
    assert texts == ["a person walks", "a person runs", "a person runs"]
    item.captions = (Caption("a person runs", 8.0, 25.0), Caption("a person moves"))
    assert {clip.text for clip in all_windows([item], RealConfig())} == {"a person moves"}


def test_clips_from_one_second_are_scored() -> None:
    items = [_item(f"c{frames}", frames, seed=frames) for frames in (19, 20, 30, 59)]
    results = evaluate_real(items, {}, RealConfig(samples=None))
    assert results["clips"] == ["c20", "c30", "c59"]  # 19 frames: 0.95 s
    assert results["tables"]["full"]["interp"]["max_key_error_cm"]["mean"] < 1e-4  # 1 µm: float32 features
    with pytest.raises(InputError, match="no clip lasts 1 s or more"):
        evaluate_real(items[:1], {}, RealConfig())


def test_clips_group_by_content_or_folder() -> None:
    assert clip_group("dataset-1_walk-back_normal_003") == "walk-back"
    assert clip_group("dataset-1_walk_not-confident_002") == "walk"
    assert clip_group("bandai/dataset-2_raise-up-both-hands_active_001") == "raise-up-both-hands"
    assert clip_group("lafan/aiming1_subject1") == "lafan"
    assert clip_group("000123") == "all"


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(1, 6), min_size=1, max_size=5), st.integers(1, 40), st.integers(0, 1000))
def test_windows_are_drawn_evenly_across_groups(sizes: list[int], samples: int, seed: int) -> None:
    joints = np.zeros((20, 22, 3))
    clips = [
        RealClip(f"g{g}_{i}", f"g{g}_{i}", 0, joints, f"g{g}", "x") for g, size in enumerate(sizes) for i in range(size)
    ]
    chosen = draw(clips, samples, seed)
    assert len(chosen) == min(samples, len(clips)) and draw(clips, samples, seed) == chosen
    assert [clips.index(c) for c in chosen] == sorted({clips.index(c) for c in chosen})  # in order, no repeats
    counts = {f"g{g}": sum(c.group == f"g{g}" for c in chosen) for g in range(len(sizes))}
    open_groups = [counts[f"g{g}"] for g, size in enumerate(sizes) if counts[f"g{g}"] < size]
    if open_groups:  # a group with windows left holds at most one fewer than any other
        assert max(counts.values()) - min(open_groups) <= 1
    if len(sizes) == 1:  # one group: a plain draw without replacement
        expected = sorted(np.random.default_rng(seed).permutation(len(clips))[:samples])
        assert chosen == [clips[i] for i in expected]


# ------------------------------------------------------------------------------------- the Interp baseline
def _scaled_walk(frames: int, scale: float) -> np.ndarray:
    """walking_clip's motion posed on a skeleton whose bones are `scale` times keytween's."""
    walk = torch.as_tensor(walking_clip(frames=frames, seed=3))
    local, root = inverse_kinematics(walk)
    offsets = torch.tensor(REST_OFFSETS_LIST, dtype=torch.float64) * scale
    return forward_kinematics(local, root, offsets).numpy()


@pytest.mark.parametrize("scale", [1.0, 1.15])
def test_interp_meets_full_keys_exactly_and_moves_the_root_as_linear_does(scale: float) -> None:
    real = _scaled_walk(130, scale)
    keys = real_keyframes(real, "full", 40)
    interp, linear = slerp_interpolation(keys, 130), linear_interpolation(keys, 130)
    assert np.abs(interp[keys.frames] - real[keys.frames]).max() < 1e-9
    assert np.abs(interp[:, 0] - linear[:, 0]).max() < 1e-12
    bones = np.linalg.norm(interp[:, 4] - interp[:, 1], axis=-1)  # the left thigh keeps its length
    assert np.ptp(bones) < 1e-9 and bones[0] == pytest.approx(0.38 * scale)
    with pytest.raises(InputError, match="pin every joint"):
        slerp_interpolation(real_keyframes(real, "partial", 40), 130)


def test_interp_turns_each_joint_at_a_constant_rate_between_keys() -> None:
    """A body whose pelvis turns and whose elbow bends at constant angular speeds, its root moving at a
    constant velocity: Interp of two keys is that motion on every frame (linear interpolation of the
    positions is not: it cuts the arcs)."""
    frames = 21
    t = torch.linspace(0, 1, frames, dtype=torch.float64)
    local = torch.eye(3, dtype=torch.float64).repeat(frames, 22, 1, 1)
    local[:, 0] = roma.rotvec_to_rotmat(t[:, None] * torch.tensor([0.0, 1.4, 0.0], dtype=torch.float64))
    local[:, 18] = roma.rotvec_to_rotmat(t[:, None] * torch.tensor([0.0, 0.0, 1.2], dtype=torch.float64))
    root = torch.tensor([0.0, standing_height(), 0.0], dtype=torch.float64) + t[:, None] * torch.tensor([1.0, 0, 0.5])
    truth = forward_kinematics(local, root).numpy()
    for frames_keyed in ([0, frames - 1], [0, 3, 11, 12, frames - 1]):
        keys = Keyframes.from_joints(truth, frames_keyed)
        assert np.abs(slerp_interpolation(keys, frames) - truth).max() < 1e-9
    assert np.abs(linear_interpolation(Keyframes.from_joints(truth, [0, frames - 1]), frames) - truth).max() > 0.05
    # Beyond the first and the last key the nearest key pose is held.
    held = slerp_interpolation(Keyframes.from_joints(truth, [5, 15]), frames)
    assert np.abs(held[:5] - truth[5]).max() < 1e-9 and np.abs(held[15:] - truth[15]).max() < 1e-9
    assert np.abs(held[5:16] - truth[5:16]).max() < 1e-9


# ------------------------------------------------------------------------------------- real files, the CLI
def _real_argv(data: str, model: Path, out: Path, *extra: str) -> list[str]:
    return ["eval", "--protocol", "real", "--data", data, "--model", str(model), "--steps", "2", "--out", str(out),
            "--quiet", *extra]  # fmt: skip


@pytest.mark.slow
def test_cli_scores_every_clip_of_a_bvh_folder_in_windows(tmp_path: Path, tiny_model: Path, capsys, monkeypatch):
    monkeypatch.setenv("KEYTWEEN_CACHE", str(tmp_path / "cache"))
    folder = tmp_path / "mocap"
    (folder / "lafan").mkdir(parents=True)
    files = {  # name: (frames at 30 fps, split)
        "lafan/aiming1_subject1.bvh": (330, "test"),  # 11 s: windows at 0 and 9.8 s (1.2 s)
        "dataset-1_bow_active_001.bvh": (45, "train"),  # 1.5 s
        "dataset-1_bow_angry_001.bvh": (75, "test"),  # 2.5 s
    }
    captions = {}
    for i, (name, (frames, split)) in enumerate(files.items()):
        save_bvh(Motion(walking_clip(frames=frames, seed=i, fps=30.0), 30.0), folder / name)
        captions[name] = {"captions": ["a person walks"], "split": split}
    (folder / "captions.json").write_text(json.dumps(captions))
    out = tmp_path / "real"
    assert cli.main(_real_argv(f"bvh:{folder}", tiny_model, out, "--split", "all", "--samples", "all")) == 0
    saved = json.loads((out / "results.json").read_text())
    assert saved["clips"] == ["lafan/aiming1_subject1@0", "lafan/aiming1_subject1@196", "dataset-1_bow_active_001",
                              "dataset-1_bow_angry_001"]  # fmt: skip
    assert [w["frames"] for w in saved["windows"]] == [196, 23, 29, 49] and saved["split"] == "all"
    assert saved["groups"] == ["lafan", "lafan", "bow", "bow"]
    assert set(saved["by_group"]["full"]) == {"bow", "lafan"} and saved["by_group"]["full"]["bow"]["clips"] == 2
    bow = saved["by_group"]["full"]["bow"]["interp"]["gap_error_cm"]["mean"]
    assert bow == pytest.approx(np.mean(saved["per_clip"]["full"]["interp"]["gap_error_cm"][2:]))
    assert saved["tables"]["full"]["main"]["max_key_error_cm"]["mean"] < 0.01
    text = (out / "results.md").read_text()
    assert "### Full-key gap error by content (cm)" in text and "| bow | 2 |" in text and "--split all" in text
    # The test split only, every window 5 s after the last.
    out = tmp_path / "strided"
    argv = _real_argv(f"bvh:{folder}", tiny_model, out, "--window-stride", "5", "--samples", "all")
    assert cli.main(argv) == 0
    saved = json.loads((out / "results.json").read_text())
    assert saved["clips"] == ["lafan/aiming1_subject1@0", "lafan/aiming1_subject1@100", "dataset-1_bow_angry_001"]
    assert saved["config"]["window_stride_s"] == 5.0 and saved["stride_frames"] == 100
    capsys.readouterr()
    for name in captions:
        captions[name]["split"] = "train"
    (folder / "captions.json").write_text(json.dumps(captions))
    assert cli.main(_real_argv(f"bvh:{folder}", tiny_model, tmp_path / "none", "--samples", "all")) == 2
    assert "no test clips (--split all scores every clip)" in capsys.readouterr().err
    for bad, message in ((["--window-stride", "0"], "--window-stride must be a positive number"),
                         (["--window-stride", "nan"], "--window-stride must be a positive number"),
                         (["--samples", "lots"], "--samples must be a whole number or all, got 'lots'")):  # fmt: skip
        assert cli.main(_real_argv(f"bvh:{folder}", tiny_model, tmp_path / "bad", *bad)) == 2
        assert message in capsys.readouterr().err
    assert cli.main(["eval", "--protocol", "inbetween", "--split", "all", "--out", str(tmp_path / "other")]) == 2
    assert "--split applies to --protocol real only" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_reads_a_humanml3d_folder_without_split_files(tmp_path: Path, tiny_model: Path) -> None:
    folder = tmp_path / "HumanML3D"
    for sub in (FEATURE_DIR, TEXT_DIR):
        (folder / sub).mkdir(parents=True)
    for i, (name, frames) in enumerate((("000001", 250), ("000002", 25))):  # 12.5 s and 1.25 s
        joints = canonicalize(walking_clip(frames=frames, seed=i), floor=True)
        np.save(folder / FEATURE_DIR / f"{name}.npy", joints_to_features(joints, "humanml3d"))
        (folder / TEXT_DIR / f"{name}.txt").write_text("a person walks.#a/DET person/NOUN walk/VERB#0.0#0.0\n")
    out = tmp_path / "real"
    assert cli.main(_real_argv(f"humanml3d:{folder}", tiny_model, out, "--samples", "all")) == 0
    saved = json.loads((out / "results.json").read_text())
    assert saved["clips"] == ["000001@0", "000001@196", "000002"]  # 249 and 24 feature rows
    assert [w["frames"] for w in saved["windows"]] == [196, 53, 24] and saved["groups"] == ["all"] * 3
