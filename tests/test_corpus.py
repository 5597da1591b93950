"""The built-in corpus, measured: planted feet, rigid bones, captions, lengths, families, determinism,
caching, and whether its actions can be told apart."""

from __future__ import annotations

import os
from collections import Counter

import numpy as np
import pytest

from keytween.cli import main
from keytween.data import SPLITS
from keytween.data import corpus as corpus_module
from keytween.data.captions import FAMILY_KEYWORDS, mentions_in_order
from keytween.data.corpus import (
    NearestCentroid,
    build_corpus,
    cache_path,
    clip_rng,
    clip_statistics,
    generate_clip,
    item_joints,
    load_builtin,
    read_corpus,
    save_corpus,
)
from keytween.data.procedural import ACTION_FAMILIES
from keytween.errors import InputError
from keytween.metrics import skating_ratio
from keytween.motion import Motion
from keytween.skeleton import PARENTS, TOE_JOINTS, bone_lengths

# Slow as a whole: its fixtures train, build a corpus or start a server (make test-fast leaves it out).
pytestmark = pytest.mark.slow

SMALL = 240


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory):
    """A private cache folder for the whole module."""
    with pytest.MonkeyPatch.context() as patch:
        folder = tmp_path_factory.mktemp("keytween-cache")
        patch.setenv("KEYTWEEN_CACHE", str(folder))
        yield folder


@pytest.fixture(scope="module")
def corpus(cache):
    return load_builtin(num_clips=SMALL, seed=0, workers=1)


@pytest.fixture(scope="module")
def joints(corpus):
    return [item_joints(item) for item in corpus]


def test_cache_is_keyed_by_version_seed_and_size_and_reloads_without_building(cache, corpus, monkeypatch):
    path = cache_path(SMALL, 0)
    assert path.parent == cache and path.is_file()
    assert corpus_module.CORPUS_VERSION in path.name and "seed0" in path.name and f"n{SMALL}" in path.name

    def no_build(*args, **kwargs):
        raise AssertionError("the corpus was built again instead of read from its cache")

    monkeypatch.setattr(corpus_module, "build_corpus", no_build)
    monkeypatch.setattr(corpus_module, "generate_clip", no_build)
    again = load_builtin(num_clips=SMALL, seed=0)
    assert [i.name for i in again] == [i.name for i in corpus]
    for a, b in zip(again, corpus, strict=True):
        assert np.array_equal(a.features, b.features) and a.captions == b.captions and a.actions == b.actions
    test = load_builtin(split="test", num_clips=SMALL, seed=0)
    assert [i.name for i in test] == [i.name for i in corpus if i.split == "test"]


def test_cache_folder_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv("KEYTWEEN_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert corpus_module.cache_dir() == tmp_path / "xdg" / "keytween"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert corpus_module.cache_dir() == tmp_path / "home" / ".cache" / "keytween"
    monkeypatch.setenv("KEYTWEEN_CACHE", str(tmp_path / "mine"))
    assert corpus_module.cache_dir() == tmp_path / "mine"


def test_items_are_20_fps_clips_of_2_to_10_seconds_with_contiguous_action_spans(corpus):
    assert len(corpus) == SMALL
    for item in corpus:
        assert item.fps == 20.0 and item.features.shape[1] == 263
        assert 2.0 <= item.num_frames / item.fps <= 10.0
        assert 1 <= len(item.actions) <= 3
        assert item.actions[0].start == 0 and item.actions[-1].end == item.num_frames
        for a, b in zip(item.actions[:-1], item.actions[1:], strict=True):
            assert a.end == b.start and a.label != b.label
        assert all(a.end - a.start >= 20 for a in item.actions)  # every action lasts at least a second
    assert Counter(len(i.actions) for i in corpus).keys() == {1, 2, 3}


def test_all_families_appear(corpus):
    assert len(ACTION_FAMILIES) >= 15
    seen = Counter(span.label for item in corpus for span in item.actions)
    assert set(seen) == set(ACTION_FAMILIES)


def test_every_clip_has_three_or_more_distinct_captions_naming_its_actions_in_order(corpus):
    texts = []
    for item in corpus:
        families = [a.label for a in item.actions]
        captions = [c.text for c in item.captions]
        assert len(captions) >= 3 and len({c.lower().strip(".") for c in captions}) == len(captions)
        for text in captions:
            assert text.strip() and mentions_in_order(text, families), (families, text)
        texts += captions
    # Varied wording: many different sentences and openings, not one template.
    assert len(set(texts)) > 0.9 * len(texts)
    assert len({" ".join(t.lower().split()[:2]) for t in texts}) > 20


def test_caption_check_rejects_wrong_order():
    assert mentions_in_order("a person walks forward, then turns left", ["walk", "turn"])
    assert not mentions_in_order("a person turns left, then stands still", ["walk", "turn"])
    assert not mentions_in_order("someone turns to the left after squatting", ["squat", "turn"])
    assert set(FAMILY_KEYWORDS) == set(ACTION_FAMILIES)


def test_splits_are_80_10_10(corpus):
    counts = Counter(item.split for item in corpus)
    assert set(counts) == set(SPLITS)
    assert counts["train"] == 0.8 * SMALL and counts["val"] == counts["test"] == 0.1 * SMALL


def test_skating_metric_flags_a_sliding_foot():
    frames = 40
    slide = np.zeros((frames, 22, 3))
    slide[:, 0, 1] = 0.9
    slide[:, TOE_JOINTS[0], 0] = np.arange(frames) * 0.05  # 1 m/s along the floor
    slide[:, TOE_JOINTS[1], 1] = 0.2  # the other foot in the air
    assert skating_ratio(slide, 20.0, window_s=0) == 1.0
    assert skating_ratio(slide, 20.0) == 1.0
    slide[:, TOE_JOINTS[0], 0] = np.arange(frames) * 0.02  # 0.4 m/s: below the threshold
    assert skating_ratio(slide, 20.0, window_s=0) == 0.0


def test_foot_skating_ratio_over_the_corpus_is_below_2_percent(corpus, joints):
    steps = np.array([len(j) - 1 for j in joints])
    for window_s in (0.0, 0.25):  # instantaneous and the 5-frame average at 20 fps
        ratios = np.array([skating_ratio(j, i.fps, window_s=window_s) for j, i in zip(joints, corpus, strict=True)])
        assert (ratios * steps).sum() / steps.sum() < 0.02
        assert np.median(ratios) == 0.0


def test_planted_toes_do_not_move(joints):
    """A toe on the floor at two successive frames stays where it is (to float32 decoding noise)."""
    moved = []
    for clip in joints:
        toes = clip[:, list(TOE_JOINTS)]
        planted = (toes[:-1, :, 1] < 0.005) & (toes[1:, :, 1] < 0.005)
        step = np.linalg.norm(toes[1:, :, [0, 2]] - toes[:-1, :, [0, 2]], axis=-1)
        moved.append(step[planted])
    moved = np.concatenate(moved)
    assert len(moved) > 10000
    assert moved.max() < 2e-3


def test_bones_keep_their_length(joints):
    rest = bone_lengths().numpy()[1:]
    for clip in joints:
        lengths = np.linalg.norm(clip[:, 1:] - clip[:, list(PARENTS[1:])], axis=-1)
        assert np.abs(lengths - rest).max() < 1e-3


def test_clips_are_canonicalised_on_the_floor(joints):
    for clip in joints:
        assert abs(clip[..., 1].min()) < 1e-5
        assert np.allclose(clip[0, 0, [0, 2]], 0.0, atol=1e-5)


def test_generation_is_deterministic_and_seeded():
    a, b = generate_clip(clip_rng(0, 7)), generate_clip(clip_rng(0, 7))
    assert np.array_equal(a.joints, b.joints) and a.captions == b.captions and a.actions == b.actions
    c = generate_clip(clip_rng(1, 7))
    assert a.joints.shape != c.joints.shape or not np.allclose(a.joints, c.joints)
    serial = build_corpus(12, seed=3, workers=1)
    parallel = build_corpus(12, seed=3, workers=2)
    for x, y in zip(serial, parallel, strict=True):
        assert x.name == y.name and x.split == y.split and np.array_equal(x.features, y.features)
        assert x.captions == y.captions and x.actions == y.actions
    other = build_corpus(12, seed=4, workers=1)
    assert not all(np.array_equal(x.features, y.features) for x, y in zip(serial, other, strict=True))


def test_generate_clip_with_chosen_families():
    clip = generate_clip(np.random.default_rng(5), ["walk", "turn", "wave"])
    assert [a.label for a in clip.actions] == ["walk", "turn", "wave"]
    assert all(mentions_in_order(text, ["walk", "turn", "wave"]) for text in clip.captions)
    with pytest.raises(InputError, match="unknown action families"):
        generate_clip(np.random.default_rng(5), ["moonwalk"])


def _count_builds(monkeypatch) -> list[int]:
    calls: list[int] = []
    real = corpus_module.build_corpus

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(corpus_module, "build_corpus", counting)
    return calls


def test_changing_the_version_rebuilds(monkeypatch, tmp_path):
    monkeypatch.setenv("KEYTWEEN_CACHE", str(tmp_path))
    calls = _count_builds(monkeypatch)
    first = load_builtin(num_clips=6, seed=2)
    load_builtin(num_clips=6, seed=2)
    assert len(calls) == 1
    old_path = cache_path(6, 2)
    monkeypatch.setattr(corpus_module, "CORPUS_VERSION", "test-bump")
    assert cache_path(6, 2) != old_path
    rebuilt = load_builtin(num_clips=6, seed=2)
    assert len(calls) == 2 and cache_path(6, 2).is_file()
    assert [i.name for i in rebuilt] == [i.name for i in first]
    # A file under the right name but written by another version is not trusted either.
    os.replace(old_path, cache_path(6, 2))
    load_builtin(num_clips=6, seed=2)
    assert len(calls) == 3
    _, meta = read_corpus(cache_path(6, 2))
    assert meta["version"] == "test-bump"


def test_an_interrupted_write_leaves_nothing_behind(monkeypatch, tmp_path):
    items = build_corpus(3, seed=0, workers=1)
    target = tmp_path / "corpus.npz"

    def interrupted(handle, **arrays):
        handle.write(b"PK\x03\x04 half a zip")
        raise KeyboardInterrupt

    monkeypatch.setattr(corpus_module.np, "savez", interrupted)
    with pytest.raises(KeyboardInterrupt):
        save_corpus(items, target, seed=0)
    assert list(tmp_path.iterdir()) == []


def _dead_pid() -> int:
    pid = 4_000_000
    while True:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return pid
        except PermissionError:
            pass
        pid += 1


def test_a_leftover_temp_file_is_never_loaded_and_is_cleaned(monkeypatch, tmp_path):
    monkeypatch.setenv("KEYTWEEN_CACHE", str(tmp_path))
    calls = _count_builds(monkeypatch)
    final = cache_path(5, 1)
    # A complete-looking file from a build that died before renaming it, holding the wrong clips.
    leftover = final.parent / f".{final.name}.{_dead_pid()}.deadbeef.tmp"
    save_corpus(build_corpus(5, seed=9, workers=1), tmp_path / "other.npz", seed=1)
    os.replace(tmp_path / "other.npz", leftover)
    garbage = final.parent / f".{final.name}.{_dead_pid()}.cafe.tmp"
    garbage.write_bytes(b"PK\x03\x04 truncated")
    live = final.parent / f".{final.name}.{os.getpid()}.0000.tmp"  # a build in progress is left alone
    live.write_bytes(b"")
    items = load_builtin(num_clips=5, seed=1)
    assert len(calls) == 1 and final.is_file()
    assert [i.name for i in items] == [f"builtin-1-{k:05d}" for k in range(5)]
    assert not leftover.exists() and not garbage.exists() and live.exists()


def test_a_corrupt_cache_is_rebuilt(monkeypatch, tmp_path):
    monkeypatch.setenv("KEYTWEEN_CACHE", str(tmp_path))
    calls = _count_builds(monkeypatch)
    load_builtin(num_clips=4, seed=0)
    path = cache_path(4, 0)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(InputError, match="not a readable corpus file"):
        read_corpus(path)
    assert len(load_builtin(num_clips=4, seed=0)) == 4 and len(calls) == 2


def test_single_action_clips_can_be_told_apart(corpus):
    """Leave-one-out nearest-centroid classification of single-action clips beats chance threefold."""
    single = [item for item in corpus if len(item.actions) == 1]
    labels = np.array([item.actions[0].label for item in single])
    x = np.stack([clip_statistics(item.features, item.fps) for item in single])
    correct = 0
    for k in range(len(single)):
        train = np.arange(len(single)) != k
        classifier = NearestCentroid().fit(x[train], labels[train])
        correct += classifier.predict(x[k : k + 1])[0] == labels[k]
    chance = 1.0 / len(set(labels))
    assert len(single) > 50
    assert correct / len(single) > 3 * chance


def test_cli_build_info_and_export(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("KEYTWEEN_CACHE", str(tmp_path / "cache"))
    assert main(["corpus", "info", "--clips", "100"]) == 2
    assert "keytween corpus build" in capsys.readouterr().err
    assert main(["corpus", "build", "--clips", "100"]) == 0
    out = capsys.readouterr().out
    assert "built 100 clips" in out and "train 80" in out and "val 10" in out and "test 10" in out
    assert "walk" in out and "time:" in out and str(cache_path(100, 0)) in out
    assert main(["corpus", "build", "--clips", "100"]) == 0
    assert "already cached" in capsys.readouterr().out
    assert main(["corpus", "info", "--clips", "100"]) == 0
    info = capsys.readouterr().out
    assert "train 80" in info and "build time" in info and str(cache_path(100, 0)) in info
    assert main(["corpus", "export", "--clips", "100", "--out", str(tmp_path / "clips"), "--count", "3"]) == 0
    written = sorted((tmp_path / "clips").glob("*.npz"))
    assert len(written) == 3
    motion = Motion.load(written[0])
    assert motion.fps == 20.0 and motion.text and motion.joints.shape[1:] == (22, 3)
    # Without a cache the same clips are generated on their own.
    cached = [i for i in load_builtin(num_clips=100) if i.split == "test"][:2]
    monkeypatch.setenv("KEYTWEEN_CACHE", str(tmp_path / "empty"))
    assert (
        main(
            [
                "corpus",
                "export",
                "--clips",
                "100",
                "--seed",
                "0",
                "--split",
                "test",
                "--out",
                str(tmp_path / "fresh"),
                "--count",
                "2",
            ]
        )
        == 0
    )
    assert not cache_path(100, 0).exists()
    for item in cached:
        fresh = Motion.load(tmp_path / "fresh" / f"{item.name}.npz")
        assert np.allclose(fresh.joints, item_joints(item), atol=1e-6)


def test_export_into_a_folder_that_is_not_empty_needs_force(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("KEYTWEEN_CACHE", str(tmp_path / "empty"))
    out = tmp_path / "clips"
    args = ["corpus", "export", "--clips", "100", "--out", str(out), "--count", "2"]
    assert main(args) == 0
    capsys.readouterr()
    first = sorted(out.glob("*.npz"))[0]
    first.write_bytes(b"the user's own file")
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "not empty" in err and "--force" in err and "Traceback" not in err
    assert first.read_bytes() == b"the user's own file"
    assert main([*args, "--force"]) == 0
    assert Motion.load(first).joints.shape[1:] == (22, 3)
