"""Long and large inputs stay linear: a BVH's values parsed into one array (the same numbers, the same errors,
memory of the array and not of a Python object a value), forward kinematics in chunks of frames (identical),
contact steps measured in a window (identical to measuring every frame), preview videos and .gifs bounded
before any drawing, a studio upload's length checked from its headers before it is decoded, and a run's
earlier run_config.json and metrics.jsonl kept when a new run fails before its first checkpoint."""

from __future__ import annotations

import errno
import json
import tracemalloc

import numpy as np
import pytest
import torch

from conftest import walking_clip
from keytween.bvh import format_bvh, parse_bvh, retarget
from keytween.bvh import parse as bvh_parse
from keytween.bvh.parse import bvh_stated_length, bvh_world_positions
from keytween.bvh.presets import choose_mapping
from keytween.cli import main
from keytween.errors import InputError
from keytween.io import stated_length
from keytween.limits import MAX_GIF_PIXELS, MAX_VIDEO_FRAMES, check_video
from keytween.motion import Motion
from keytween.solve import contacts


def bvh_text(frames: int = 60, seed: int = 0) -> str:
    return format_bvh(Motion(walking_clip(frames=frames, seed=seed), 20.0))


def with_frames(text: str, frame_lines: list[str], stated: int | None = None) -> str:
    head, _, rest = text.partition("MOTION")
    frame_time = rest.strip().splitlines()[1]
    count = len(frame_lines) if stated is None else stated
    return head + f"MOTION\nFrames: {count}\n{frame_time}\n" + "\n".join(frame_lines) + "\n"


def frame_lines(text: str) -> list[str]:
    return text.partition("MOTION")[2].strip().splitlines()[2:]


# ---------------------------------------------------------------------------------------------- BVH values
def test_bvh_values_are_the_numbers_of_the_frame_lines_whatever_the_spacing():
    text = bvh_text()
    lines = frame_lines(text)
    expected = np.array([[float(token) for token in line.split()] for line in lines])
    spaced = ["\t".join(line.split()) + "  " if index % 2 else "  " + "   ".join(line.split()) for index, line in
              enumerate(lines)]  # fmt: skip
    for variant in (
        text,
        with_frames(text, spaced),
        with_frames(text, spaced).replace("\n", "\r\n"),
        with_frames(text, [line + "\n" for line in lines]),
    ):  # fmt: skip  (blank lines between frames)
        np.testing.assert_array_equal(parse_bvh(variant).motion, expected)


def token_set(line: str, index: int, value: str) -> str:
    tokens = line.split()
    tokens[index] = value
    return " ".join(tokens)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda line: token_set(line, 7, "abc"), "'abc' is not a number"),
        (lambda line: line + " 1.0", "frame 5 has 70 values; the hierarchy has 69 channels"),
        (lambda line: " ".join(line.split()[:-1]), "frame 5 has 68 values"),
        (lambda line: token_set(line, 3, "nan"), "frame 5 contains NaN or infinite values"),
        (lambda line: token_set(line, 3, "1e400"), "frame 5 contains NaN or infinite values"),
    ],
)
def test_a_bad_frame_line_is_named_with_its_line(change, message):
    text = bvh_text(frames=10)
    lines = frame_lines(text)
    bad = with_frames(text, lines[:4] + [change(lines[4])] + lines[5:])
    motion_line = bad.splitlines().index("MOTION") + 1
    with pytest.raises(InputError, match=f"line {motion_line + 2 + 5}: .*{message}"):
        parse_bvh(bad)


def test_frame_counts_that_disagree_with_the_lines_are_refused():
    text = bvh_text(frames=10)
    lines = frame_lines(text)
    with pytest.raises(InputError, match="more frame lines than the 9"):
        parse_bvh(with_frames(text, lines, stated=9))
    with pytest.raises(InputError, match="ends after 10 of 11 frames"):
        parse_bvh(with_frames(text, lines, stated=11))


def test_bvh_parsing_holds_the_values_as_one_array_not_as_python_objects():
    # 5,000 frames of 69 channels: 345,000 values, 2.8 MB as float64. As Python strings and floats (the
    # earlier parser) they were over 20 MB; what is left is the text, its lines and the array.
    text = with_frames(bvh_text(), frame_lines(bvh_text()) * 84)
    tracemalloc.start()
    try:
        bvh = parse_bvh(text)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert bvh.motion.shape == (5040, 69)
    assert peak < 1.5 * len(text) + 2 * bvh.motion.nbytes, (peak, len(text), bvh.motion.nbytes)


def test_forward_kinematics_in_chunks_is_the_same_as_in_one_piece(monkeypatch):
    bvh = parse_bvh(bvh_text(frames=50, seed=3))
    groups = choose_mapping(bvh, None, None)[1]
    whole = bvh_world_positions(bvh)
    pose = retarget._keytween_pose(bvh, groups, 1.0)
    for module in (bvh_parse, retarget):
        monkeypatch.setattr(module, "FK_CHUNK_FRAMES", 7)
    torch.testing.assert_close(bvh_world_positions(bvh), whole, rtol=0, atol=0)
    chunked = retarget._keytween_pose(bvh, groups, 1.0)
    assert pose is not None and chunked is not None
    for one, other in zip(pose[:2], chunked[:2], strict=True):
        np.testing.assert_array_equal(one, other)


# ---------------------------------------------------------------------------------------------- contact steps
def steps_measured_against_every_frame(feet, height, speed, limit, slowest, radius):
    """The contact steps as they were first written: each candidate's distance to every frame of the clip."""
    frames = len(feet)
    steps = np.zeros((frames, 4), dtype=bool)
    for k in range(4):
        low = height[:, k] < limit[k]
        for t in range(frames):
            before = speed[t - 1, k] if t > 0 else np.inf
            after = speed[t + 1, k] if t + 1 < frames else np.inf
            if not (low[t] and speed[t, k] <= slowest[t] and speed[t, k] <= before and speed[t, k] < after):
                continue
            near = low & (np.linalg.norm((feet[:, k] - feet[t, k])[:, [0, 2]], axis=-1) < radius)
            near[max(0, t - 1) : t + 2] = low[max(0, t - 1) : t + 2]
            start, end = t, t + 1
            while start > 0 and near[start - 1]:
                start -= 1
            while end < frames and near[end]:
                end += 1
            steps[start:end, k] = True
    for ankle, toe in ((0, 1), (2, 3)):
        steps[:, ankle] = steps[:, toe] = steps[:, ankle] | steps[:, toe]
    return steps


RADIUS = contacts.ContactConfig().step_radius


@pytest.mark.parametrize("seed", range(40))
def test_contact_steps_in_a_window_are_those_measured_against_every_frame(seed):
    rng = np.random.default_rng(seed)
    frames = int(rng.integers(1, 700))
    # Feet that wander slowly (long steps: the window grows past its first 64 frames) or fast (short ones).
    feet = np.cumsum(rng.normal(scale=rng.choice([0.0005, 0.005, 0.05]), size=(frames, 4, 3)), axis=0)
    height = rng.uniform(0, 0.2, size=(frames, 4))
    speed = rng.uniform(0, 2, size=(frames, 4))
    if seed % 3 == 0:
        speed = np.round(speed, 1)  # ties between neighbours
    limit, slowest = rng.uniform(0.05, 0.25, size=4), rng.uniform(0, 2, size=frames)
    np.testing.assert_array_equal(
        contacts._steps(feet, height, speed, limit, slowest, RADIUS),
        steps_measured_against_every_frame(feet, height, speed, limit, slowest, RADIUS),
    )


# ---------------------------------------------------------------------------------------------- videos
def long_motion(frames: int) -> Motion:
    clip = walking_clip(frames=100)
    return Motion(np.concatenate([clip] * (frames // 100 + 1))[:frames], 20.0, "a long walk")


def test_a_video_past_the_frame_limit_is_refused_before_any_drawing(tmp_path, capsys):
    from keytween.render import render_motion

    motion = long_motion(MAX_VIDEO_FRAMES + 1)
    with pytest.raises(InputError, match=f"{MAX_VIDEO_FRAMES + 1:,} frames .* the limit is {MAX_VIDEO_FRAMES:,}"):
        render_motion(motion, tmp_path / "long.mp4")
    motion.save(tmp_path / "long.npz")
    assert main(["render", str(tmp_path / "long.npz"), "--out", str(tmp_path / "long.mp4")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "render it at 19.9 fps or less" in error[0], error
    # At a tenth of the rate the same motion is a video of 1,800 frames: not refused by the limit.
    check_video(MAX_VIDEO_FRAMES // 10, 2.0, 640, 480, gif=False)
    # The CLI reads the length a file states before loading it: a BVH that says it has 18,001 frames but
    # holds 60 is refused for its length, not found truncated.
    text = bvh_text()
    (tmp_path / "claims.bvh").write_text(with_frames(text, frame_lines(text), stated=MAX_VIDEO_FRAMES + 1))
    assert main(["render", str(tmp_path / "claims.bvh"), "--out", str(tmp_path / "long.mp4")]) == 2
    assert "the video would have 18,001 frames" in capsys.readouterr().err
    assert sorted(path.name for path in tmp_path.iterdir()) == ["claims.bvh", "long.npz"]


def test_a_gif_is_bounded_by_the_pixels_it_holds_until_written():
    most = MAX_GIF_PIXELS // (640 * 480)
    check_video(most, 20.0, 640, 480, gif=True)
    with pytest.raises(InputError, match=f"at most {most:,} frames at this size"):
        check_video(most + 1, 20.0, 640, 480, gif=True)
    check_video(most + 1, 20.0, 640, 480, gif=False)


def test_generate_refuses_a_length_no_preview_video_may_have_before_sampling(tiny_model, tmp_path, capsys):
    import shutil

    from keytween.checkpoint import resolve

    # A model that may make 20,000 frames (its length limit is a setting, not a shape of its weights).
    model = shutil.copytree(resolve(tiny_model), tmp_path / "long-model")
    config = json.loads((model / "config.json").read_text())
    config["model"]["max_frames"] = 20_000
    (model / "config.json").write_text(json.dumps(config))
    argv = ["generate", "--text", "a person walks", "--length", str(MAX_VIDEO_FRAMES + 1), "--steps", "2"]
    assert main(argv + ["--model", str(model), "--quiet", "--out", str(tmp_path / "o")]) == 2
    assert "pass --video none" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    # Past the model's own maximum, that is what is said.
    assert main(argv[:4] + ["20001", "--model", str(model), "--quiet", "--out", str(tmp_path / "o")]) == 2
    assert "exceeds this model's maximum" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------- uploads
def test_a_motion_file_states_its_length_in_its_headers(tmp_path):
    text = bvh_text(frames=30)
    (tmp_path / "m.bvh").write_text(text)
    assert bvh_stated_length(tmp_path / "m.bvh") == (30, 0.05)
    assert stated_length(tmp_path / "m.bvh") == (30, 20.0)
    Motion(walking_clip(frames=30), 25.0).save(tmp_path / "m.npz")
    assert stated_length(tmp_path / "m.npz") == (30, 25.0)
    (tmp_path / "bad.bvh").write_text(text.replace("Frame Time", "Frame Tim"))
    assert stated_length(tmp_path / "bad.bvh") is None


def test_a_long_upload_is_refused_from_its_headers_before_it_is_decoded(tmp_path):
    from keytween.studio.store import MAX_UPLOAD_FRAMES, Library

    library = Library(lambda: [], tmp_path / "uploads")
    text = bvh_text()
    # A file that says it has more frames than the library keeps, but holds 60: the length is refused first
    # (a decoder would have found the missing frames).
    claims = with_frames(text, frame_lines(text), stated=MAX_UPLOAD_FRAMES + 1).encode()
    with pytest.raises(InputError, match=f"{MAX_UPLOAD_FRAMES + 1:,} frames at 20 fps .* at most"):
        library.add("claims.bvh", claims, 20.0)
    # A real long one (30,000 frames, 20 MB of text): refused with next to no memory (decoded, its values alone
    # were 16.6 MB as float64).
    real = with_frames(text, frame_lines(text) * 500).encode()
    tracemalloc.start()
    try:
        with pytest.raises(InputError, match="30,000 frames at 20 fps"):
            library.add("long.bvh", real, 20.0)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 1_000_000, peak
    long_npz = tmp_path / "long.npz"
    long_motion(MAX_UPLOAD_FRAMES + 1).save(long_npz)
    with pytest.raises(InputError, match=f"{MAX_UPLOAD_FRAMES + 1:,} frames"):
        library.add("long.npz", long_npz.read_bytes(), 20.0)
    assert sorted(path.name for path in (tmp_path / "uploads").iterdir()) == []


# ---------------------------------------------------------------------------------------------- training
def test_an_earlier_run_config_survives_a_forced_run_that_fails_before_its_first_checkpoint(tmp_path, monkeypatch):
    import keytween.checkpoint
    from keytween.data import Caption, MotionItem
    from keytween.features import canonicalize, joints_to_features
    from keytween.model import ModelConfig
    from keytween.training import METRICS_FILE, RUN_CONFIG_FILE, TrainConfig, Trainer

    monkeypatch.setenv("KEYTWEEN_CACHE", str(tmp_path / "cache"))
    clips = [canonicalize(walking_clip(frames=40, seed=seed)) for seed in range(4)]
    items = [
        MotionItem(f"c{i}", joints_to_features(clip, "absolute"), (Caption("a person walks"),), 20.0)
        for i, clip in enumerate(clips)
    ]
    run = tmp_path / "run"
    run.mkdir()
    earlier = '{"a user\'s": "earlier run config"}\n'
    (run / RUN_CONFIG_FILE).write_text(earlier)
    (run / METRICS_FILE).write_text('{"step": 0, "loss": 1.0}\n')
    config = TrainConfig(steps=2, batch_size=2, checkpoint_every=2, val_every=2, val_batches=1, warmup_steps=1)

    def trainer() -> Trainer:
        return Trainer(
            run, config, ModelConfig.of_size("tiny"), items={"train": items}, tensorboard=False, progress=False,
            force=True,
        )  # fmt: skip

    def full_disk(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    with monkeypatch.context() as patch:
        patch.setattr(keytween.checkpoint, "save_tensors", full_disk)  # the first checkpoint's weights
        with pytest.raises(OSError, match="No space"):
            trainer().run()
    assert sorted(path.name for path in run.iterdir()) == [METRICS_FILE, RUN_CONFIG_FILE]
    assert (run / RUN_CONFIG_FILE).read_text() == earlier
    assert (run / METRICS_FILE).read_text() == '{"step": 0, "loss": 1.0}\n'
    trainer().run()
    assert json.loads((run / RUN_CONFIG_FILE).read_text())["train"]["steps"] == 2
    logged = [json.loads(line) for line in (run / METRICS_FILE).read_text().splitlines()]
    assert [record["step"] for record in logged if "loss" in record] == [0, 1] and "grad_norm" in logged[0]
