"""The learned evaluator: a tiny one trained on a slice of the built-in corpus, its files, its inputs,
SS Similarity; and the embedding metrics FID, R-precision and MM-Dist on inputs with known answers."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from keytween.cli import main
from keytween.data.corpus import item_joints, load_builtin
from keytween.errors import InputError
from keytween.evaluator import (
    CONFIG_FILE,
    FEATURE_GROUPS,
    METRICS_FILE,
    MIN_MOTION_FRAMES,
    NORMALIZER_FILE,
    WEIGHTS_FILE,
    Evaluator,
    EvaluatorConfig,
    default_evaluator_path,
    false_negatives,
    retrieval_check,
    segment_bounds,
    ss_similarity,
    train_evaluator,
)
from keytween.metrics_embedding import fid, mm_dist, r_precision, retrieval_ranks
from keytween.resample import resample_joints

# Slow as a whole: its fixtures train, build a corpus or start a server (make test-fast leaves it out).
pytestmark = pytest.mark.slow

TINY = dict(
    width=64,
    latent_dim=64,
    motion_layers=1,
    text_layers=1,
    heads=2,
    ff_dim=128,
    batch_size=32,
    learning_rate=2e-3,
    warmup_steps=10,
    dropout=0.0,
)


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    """200 clips of the built-in corpus, in a private cache."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("KEYTWEEN_CACHE", str(tmp_path_factory.mktemp("cache")))
        items = load_builtin(num_clips=200, seed=0, workers=1)
        yield {"train": [i for i in items if i.split == "train"], "val": [i for i in items if i.split != "train"]}


@pytest.fixture(scope="module")
def trained(corpus, tmp_path_factory):
    """A tiny evaluator trained for 100 steps on the slice's 160 training clips."""
    out = tmp_path_factory.mktemp("evaluator")
    return train_evaluator(corpus, out, EvaluatorConfig(**TINY, steps=100), progress=False)


@pytest.fixture(scope="module")
def evaluator(trained) -> Evaluator:
    return trained.evaluator


@pytest.fixture(scope="module")
def clips(corpus) -> list[np.ndarray]:
    return [item_joints(item) for item in corpus["val"][:4]]


# ------------------------------------------------------------------------------- the trained evaluator
def test_it_ranks_clips_own_captions_far_above_shuffled_ones(evaluator, corpus):
    # Seeds 0-3 give top-3 0.96-1.0 (own) and 0.10-0.14 (shuffled) on the training clips, 0.88-0.94 on
    # the 40 held-out clips; chance is 3/32.
    check = retrieval_check(evaluator, corpus["train"])
    assert check.clips == 160 and np.allclose(check.chance, [1 / 32, 2 / 32, 3 / 32])
    assert check.own[2] > 0.8 and check.shuffled[2] < 0.25, (check.own, check.shuffled)
    assert np.all(np.diff(check.own) >= 0)
    held_out = retrieval_check(evaluator, corpus["val"])
    assert held_out.own[2] > 0.6 and held_out.own[2] > held_out.shuffled[2] + 0.4, (held_out.own, held_out.shuffled)


def test_training_logs_a_validation_score_per_epoch_and_is_deterministic(trained, corpus, tmp_path):
    records = [json.loads(line) for line in (trained.path / METRICS_FILE).read_text().splitlines()]
    assert len(records) == 100 // 5 and [r["epoch"] for r in records] == list(range(20))  # 160 clips, batches of 32
    assert all(len(r["val_r_precision"]) == 3 for r in records) and records[-1]["step"] == 99
    assert records[-1]["loss"] < records[0]["loss"]
    config = EvaluatorConfig(**TINY, steps=3)
    small = {"train": corpus["train"][:64], "val": corpus["val"][:8]}
    first = train_evaluator(small, tmp_path / "a", config, progress=False).evaluator.state_dict()
    second = train_evaluator(small, tmp_path / "b", config, progress=False).evaluator.state_dict()
    assert first.keys() == second.keys() and all(torch.equal(first[k], second[k]) for k in first)


def test_save_and_load_give_identical_embeddings(evaluator, trained, clips):
    loaded = Evaluator.load(trained.path)
    assert loaded.config == evaluator.config and loaded.fps == 20.0
    assert np.array_equal(loaded.encode_motions(clips, 20.0), evaluator.encode_motions(clips, 20.0))
    texts = ["a person walks forward", "someone jumps twice"]
    assert np.array_equal(loaded.encode_texts(texts), evaluator.encode_texts(texts))
    assert json.loads((trained.path / CONFIG_FILE).read_text())["width"] == 64
    assert not list(trained.path.glob("*.tmp"))


def test_embeddings_are_unit_vectors_and_do_not_depend_on_batching(evaluator, clips):
    together = evaluator.encode_motions(clips, 20.0)
    assert together.shape == (4, 64) and together.dtype == np.float64
    assert np.allclose(np.linalg.norm(together, axis=1), 1.0)
    alone = np.concatenate([evaluator.encode_motions([clip], 20.0) for clip in clips])
    assert np.allclose(together, alone, atol=1e-5)
    texts = evaluator.encode_texts(["a person waves", "a person waves", "someone sits down"])
    assert texts.shape == (3, 64) and np.allclose(texts[0], texts[1])


def test_each_feature_group_shares_one_std_so_still_channels_do_not_amplify_noise(evaluator, clips):
    std = evaluator.normalizer.std
    for group in FEATURE_GROUPS:
        assert np.all(std[group] == std[group][0])
    noisy = [clip + np.random.default_rng(0).normal(0, 0.003, clip.shape) for clip in clips]
    assert np.all((evaluator.encode_motions(noisy, 20.0) * evaluator.encode_motions(clips, 20.0)).sum(1) > 0.95)


def test_joints_and_stored_features_give_the_same_embedding(evaluator, corpus):
    items = corpus["val"][:3]
    from_joints = evaluator.encode_motions([item_joints(item) for item in items], 20.0)
    from_features = evaluator.encode_features([item.features for item in items], layout="absolute")
    assert np.all((from_joints * from_features).sum(1) > 0.99)


def test_motions_at_other_frame_rates_are_resampled(evaluator, clips):
    at_20 = evaluator.encode_motions(clips, 20.0)
    # 20 -> 60 fps by linear interpolation keeps every original frame, so going back to 20 fps is exact.
    at_60 = evaluator.encode_motions([resample_joints(clip, 20.0, 60.0) for clip in clips], 60.0)
    assert np.allclose(at_20, at_60, atol=1e-5)
    at_30 = evaluator.encode_motions([resample_joints(clip, 20.0, 30.0) for clip in clips], 30.0)
    assert np.all((at_20 * at_30).sum(1) > 0.95)


def test_clips_too_short_to_embed_are_refused(evaluator, clips):
    assert evaluator.encode_motions([clips[0][:MIN_MOTION_FRAMES]], 20.0).shape == (1, 64)
    with pytest.raises(InputError, match=r"motions\[1\] is too short to embed: 7 frame"):
        evaluator.encode_motions([clips[0], clips[0][:7]], 20.0)
    with pytest.raises(InputError, match="at 60 fps are 7 at the evaluator's 20 fps"):
        evaluator.encode_motions([resample_joints(clips[0][:7], 20.0, 60.0)], 60.0)
    with pytest.raises(InputError, match="pass a list of clips"):
        evaluator.encode_motions(clips[0], 20.0)
    with pytest.raises(InputError, match="shape"):
        evaluator.encode_motions([clips[0][:, :10]], 20.0)
    with pytest.raises(InputError, match="fps"):
        evaluator.encode_motions(clips, 0)


# ------------------------------------------------------------------------------------- broken folders
def _copy(trained, tmp_path):
    folder = tmp_path / "copy"
    shutil.copytree(trained.path, folder)
    return folder


@pytest.mark.parametrize("name", [WEIGHTS_FILE, NORMALIZER_FILE])
def test_truncated_or_missing_weights_name_the_file(trained, tmp_path, name):
    folder = _copy(trained, tmp_path)
    data = (folder / name).read_bytes()
    (folder / name).write_bytes(data[:-1] + bytes([data[-1] ^ 1]))  # one bit of a weight: still readable
    with pytest.raises(InputError, match=f"{folder / name}: does not match {CONFIG_FILE}"):
        Evaluator.load(folder)
    (folder / name).write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match=str(folder / name)):
        Evaluator.load(folder)
    (folder / name).unlink()
    with pytest.raises(InputError, match=f"{folder / name}: missing"):
        Evaluator.load(folder)


def test_a_corrupt_or_mismatched_config_names_the_file(trained, tmp_path):
    folder = _copy(trained, tmp_path)
    config = json.loads((folder / CONFIG_FILE).read_text())
    (folder / CONFIG_FILE).write_text(json.dumps({**config, "width": 32}))
    with pytest.raises(InputError, match=f"{folder / WEIGHTS_FILE}: weights do not match"):
        Evaluator.load(folder)
    (folder / CONFIG_FILE).write_text(json.dumps({**config, "colour": "red"}))
    with pytest.raises(InputError, match=f"{folder / CONFIG_FILE}: bad evaluator settings"):
        Evaluator.load(folder)
    (folder / CONFIG_FILE).write_text('{"format": 1, "width": ')
    with pytest.raises(InputError, match=f"{folder / CONFIG_FILE}: unreadable"):
        Evaluator.load(folder)
    with pytest.raises(InputError, match="not an evaluator folder"):
        Evaluator.load(tmp_path / "nothing")


def test_the_shipped_evaluator_loads_or_says_how_to_make_one():
    if (default_evaluator_path() / CONFIG_FILE).is_file():
        assert Evaluator.load().encode_texts(["a person walks"]).shape[0] == 1
    else:
        with pytest.raises(InputError, match="train-evaluator"):
            Evaluator.load()


# ------------------------------------------------------------------------------------- SS Similarity
def test_segments_lie_between_adjacent_keyframes_and_short_ones_are_widened_to_a_second():
    assert segment_bounds(np.array([0, 30, 99]), 100, 20.0) == [(0, 30), (30, 99)]
    # 1 s at 20 fps is 21 frames: widened about the middle, shifted inwards at the clip ends.
    assert segment_bounds(np.array([50, 52]), 100, 20.0) == [(41, 61)]
    assert segment_bounds(np.array([0, 2, 98, 99]), 100, 20.0) == [(0, 20), (2, 98), (79, 99)]
    assert segment_bounds(np.array([3, 3, 1]), 10, 20.0) == [(0, 9)]  # clip shorter than 1 s: all of it
    assert segment_bounds(np.array([5]), 100, 20.0) == [(0, 99)]  # fewer than two keyframes: the whole clip
    assert segment_bounds(np.array([0, 3]), 100, 60.0) == [(0, 60)]
    with pytest.raises(InputError, match="0..99"):
        segment_bounds(np.array([0, 100]), 100, 20.0)
    with pytest.raises(InputError, match="whole frame numbers"):
        segment_bounds(np.array([0.5, 10]), 100, 20.0)


def test_ss_similarity_of_a_motion_with_itself_is_one(evaluator, clips):
    keys = [np.array([0, 2, 40, len(c) - 1]) for c in clips]
    assert ss_similarity(evaluator, clips, clips, keys, 20.0) == pytest.approx(1.0, abs=1e-9)
    frames = min(60, *(len(clip) for clip in clips))  # corpus clips last 2 s (41 frames) or more
    starts = [clip[:frames] for clip in clips]
    keys = [np.array([0, frames // 2, frames - 1])] * 4
    other = ss_similarity(evaluator, starts, starts[1:] + starts[:1], keys, 20.0)
    assert other < 0.99


def test_ss_similarity_checks_its_inputs(evaluator, clips):
    with pytest.raises(InputError, match="one real clip"):
        ss_similarity(evaluator, clips, clips[:2], [np.array([0, 10])] * 4, 20.0)
    with pytest.raises(InputError, match=r"generated\[0\] has"):
        ss_similarity(evaluator, [clips[0][:30]], [clips[0][:40]], [np.array([0, 10])], 20.0)


# ------------------------------------------------------------------------------------------ negatives
def test_repeated_or_near_identical_captions_and_the_same_clip_are_no_negatives():
    captions = ["A person walks.", "a person walks", "someone jumps", "someone jumps high", "a man waves"]
    pooled = torch.eye(5)
    pooled[3] = torch.tensor([0.0, 0.0, 0.9, 0.1, 0.0])  # close to caption 2's sentence vector
    excluded = false_negatives(captions, pooled, [0, 1, 2, 3, 0], threshold=0.8)
    expected = {(0, 1), (1, 0), (2, 3), (3, 2), (0, 4), (4, 0)}
    assert {tuple(ij) for ij in excluded.nonzero().tolist()} == expected


# ------------------------------------------------------------------------------------------ the CLI
def test_train_evaluator_cli_refuses_bad_input(tmp_path, capsys):
    assert main(["train-evaluator", "--data", "nowhere", "--out", str(tmp_path / "a")]) == 2
    assert "unknown data source" in capsys.readouterr().err
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / CONFIG_FILE).write_text("{}")
    assert main(["train-evaluator", "--out", str(tmp_path / "b")]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["train-evaluator", "--out", str(tmp_path / "c"), "--steps", "0"]) == 2


# ------------------------------------------------------------------------------------------ metrics
def test_fid_of_a_set_with_itself_is_zero_and_of_a_shifted_or_scaled_set_is_known():
    points = np.random.default_rng(0).normal(size=(500, 6)) @ np.diag([1.0, 2.0, 0.5, 1.0, 3.0, 1.0])
    shift = np.array([1.0, -2.0, 0.0, 0.5, 0.0, 0.0])
    assert fid(points, points) == pytest.approx(0.0, abs=1e-8)
    assert fid(points, points + shift) == pytest.approx(shift @ shift, rel=1e-8)
    # Scaling by 2: means 2 mu, covariances 4 S, so FID = |mu|^2 + tr(S + 4S - 2 * 2S) = |mu|^2 + tr(S).
    expected = points.mean(0) @ points.mean(0) + np.trace(np.cov(points, rowvar=False))
    assert fid(points, 2 * points) == pytest.approx(expected, rel=1e-8)
    assert fid(points[:3], points[:4]) >= 0.0  # fewer rows than dims: rank-deficient, still finite
    with pytest.raises(InputError, match="dims"):
        fid(points, points[:, :3])
    with pytest.raises(InputError, match="at least 2"):
        fid(points[:1], points)


def test_r_precision_is_one_for_identical_pairs_and_chance_for_random_ones():
    rng = np.random.default_rng(1)
    texts = rng.normal(size=(320, 16))
    assert np.array_equal(r_precision(texts, texts), [1.0, 1.0, 1.0])
    random = np.mean([r_precision(texts, rng.normal(size=(320, 16)), rng=seed) for seed in range(20)], axis=0)
    assert np.allclose(random, [1 / 32, 2 / 32, 3 / 32], atol=0.01)
    # A text nearer to another motion than to its own ranks it second.
    texts, motions = np.eye(3), np.eye(3)
    motions[0] = [0.0, 1.0, 0.1]  # text 0 is nearer motions 1 and 2 than its own
    assert np.allclose(r_precision(texts, motions, batch_size=3), [2 / 3, 2 / 3, 1.0])
    assert r_precision(texts, motions, batch_size=2, top_k=1).shape == (1,)  # one batch, the third pair dropped
    with pytest.raises(InputError, match="batch_size"):
        r_precision(texts, motions)
    with pytest.raises(InputError, match="pair row by row"):
        r_precision(texts, motions[:2], batch_size=2)


def test_retrieval_ranks_are_r_precisions_clip_by_clip_in_the_same_batches_for_any_motions():
    texts, motions = np.eye(3), np.eye(3)
    motions[0] = [0.0, 1.0, 0.1]  # text 0 is nearer motions 1 and 2 than its own
    assert retrieval_ranks(texts, motions, batch_size=3).tolist() == [2, 0, 0]
    ranks = retrieval_ranks(texts, motions, batch_size=2)
    assert sorted(ranks.tolist()).count(-1) == 1  # the dropped third pair
    rng = np.random.default_rng(2)
    texts = rng.normal(size=(100, 8))
    first, second = rng.normal(size=(100, 8)), rng.normal(size=(100, 8))
    for motions in (first, second):
        rank = retrieval_ranks(texts, motions, rng=5)
        assert np.allclose(r_precision(texts, motions, rng=5), [(rank[rank >= 0] < k).mean() for k in (1, 2, 3)])
    # The dropped pairs (and so the batches) do not depend on the motions: two models pair up clip by clip.
    assert np.array_equal(retrieval_ranks(texts, first, rng=5) < 0, retrieval_ranks(texts, second, rng=5) < 0)


def test_mm_dist_is_the_mean_distance_of_paired_rows():
    texts = np.zeros((2, 3))
    motions = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 1.0]])
    assert mm_dist(texts, motions) == pytest.approx(3.0)
    with pytest.raises(InputError, match="NaN"):
        mm_dist(texts, motions * np.nan)


def test_shipped_evaluators_by_name():
    from keytween.errors import InputError
    from keytween.evaluator import Evaluator, default_evaluator_path

    assert Evaluator.load("procedural").config == Evaluator.load().config
    mix = Evaluator.load("mix")
    assert "bvh:" in mix.config.data and "builtin" in mix.config.data
    with pytest.raises(InputError, match="unknown shipped evaluator"):
        default_evaluator_path("nope")
