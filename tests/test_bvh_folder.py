"""The BVH folder data source (captions sidecars, splits, the parse cache, floor calibration), label
captions, mixed data sources and weighted batches. Fixture files are written here by save_bvh from
clips made with keytween's FK."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import walking_clip
from keytween import cli
from keytween.bvh import BvhOptions, load_bvh, save_bvh
from keytween.data import Caption, MotionItem, bvh_folder
from keytween.data.batching import TrainingBatcher
from keytween.data.bvh_folder import default_split, load_bvh_folder
from keytween.data.label_captions import CONTENTS, STYLES, bandai_captions, phrasings
from keytween.data.sources import load_sources, parse_source
from keytween.errors import InputError
from keytween.features import (
    FEATURE_DIM,
    Normalizer,
    canonicalize,
    features_to_joints,
    joints_to_features,
    stance_floor,
)
from keytween.motion import Motion
from keytween.text import TextEmbedding


@pytest.fixture(autouse=True)
def _cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("KEYTWEEN_CACHE", str(tmp_path / "cache"))


# ------------------------------------------------------------------------------------- folder source
def write_folder(tmp_path: Path) -> Path:
    folder = tmp_path / "mocap"
    (folder / "sub").mkdir(parents=True)
    for name, seed, frames in (("walk.bvh", 0, 60), ("run.bvh", 1, 40), ("sub/jump.bvh", 2, 30), ("extra.bvh", 3, 20)):
        save_bvh(Motion(walking_clip(frames=frames, seed=seed, fps=40.0), 40.0), folder / name)
    return folder


@pytest.mark.slow
def test_bvh_folder_with_json_captions(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    folder = write_folder(tmp_path)
    (folder / "captions.json").write_text(
        json.dumps(
            {
                "walk.bvh": ["a person walks", {"text": "a person walks forward", "start": 0.25, "end": 1.0}],
                "run.bvh": {"captions": ["someone runs"], "split": "test"},
                "sub/jump.bvh": "a person jumps",
            }
        )
    )
    items = load_bvh_folder(folder)
    assert [item.name for item in items] == ["walk", "run", "sub/jump"]
    assert "extra.bvh" in caplog.text
    walk = items[0]
    assert walk.fps == 20.0 and walk.features.shape == (29, 263)  # 60 frames at 40 fps -> 30 at 20 fps
    assert [c.text for c in walk.captions] == ["a person walks", "a person walks forward"]
    assert (walk.captions[1].start, walk.captions[1].end) == (0.25, 1.0) and walk.captions[0].whole_clip
    assert items[1].split == "test" and walk.split == default_split("walk")
    assert [item.split for item in load_bvh_folder(folder)] == [item.split for item in items]
    decoded = features_to_joints(walk.features, "absolute")
    expected = canonicalize(load_bvh(folder / "walk.bvh", fps=20).joints, fps=20.0)[:-1]
    assert np.abs(decoded - expected).max() < 1e-3


@pytest.mark.slow
def test_bvh_folder_with_csv_captions(tmp_path: Path) -> None:
    folder = write_folder(tmp_path)
    rows = [
        "file,caption,start,end,split",
        "walk.bvh,a person walks,,,val",
        'walk.bvh,"walks, then stops",0.5,1.25,',
        "run.bvh,someone runs,0,0,",
    ]
    (folder / "captions.csv").write_text("\n".join(rows) + "\n")
    items = load_bvh_folder(folder, captions="captions.csv")
    assert [item.name for item in items] == ["walk", "run"]
    assert items[0].split == "val" and items[0].captions[1].text == "walks, then stops"
    assert (items[0].captions[1].start, items[0].captions[1].end) == (0.5, 1.25)


SIDECAR_ERRORS = [
    ("captions.json", json.dumps({"walk.bvh": ["fine", "  "]}),
     r"captions.json: entry 'walk.bvh', caption 2: a caption is empty"),
    ("captions.json", json.dumps({"walk.bvh": [{"text": "late", "start": 1.0, "end": 9.0}]}),
     r"captions.json: entry 'walk.bvh', caption 1: the span 1..9 s lies outside the clip 'walk.bvh', "
     r"which lasts 1.500 s"),
    ("captions.json", json.dumps({"wlak.bvh": ["a person walks"]}),
     r"captions.json: entry 'wlak.bvh': no BVH file 'wlak.bvh' in .* \(did you mean 'walk.bvh'\?\)"),
    ("captions.json", json.dumps({"walk.bvh": {"captions": ["x"], "split": "dev"}}),
     r"captions.json: entry 'walk.bvh': unknown split 'dev'"),
    ("captions.json", '{"walk.bvh": [\n"x",\n]}', r"captions.json: line 3: not valid JSON"),
    ("captions.csv", "file,caption\nwalk.bvh,a person walks\nrun.bvh,\n", r"captions.csv: line 3: a caption is empty"),
    ("captions.csv", "file,caption,start,end\nwalk.bvh,walks,0.5,soon\n",
     r"captions.csv: line 2: end 'soon' is not a number"),
    ("captions.csv", "file,caption,start,end\nwalk.bvh,walks,2.0,1.0\n",
     r"captions.csv: line 2: caption 'walks' has a bad time span"),
    ("captions.csv", "name,text\nwalk.bvh,walks\n",
     r"captions.csv: line 1: the header needs the columns file and caption"),
    ("captions.csv", "file,caption\nnope.bvh,walks\n", r"captions.csv: line 2: no BVH file 'nope.bvh'"),
]  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize(("sidecar", "content", "message"), SIDECAR_ERRORS)
def test_bad_sidecars_name_the_file_and_entry(tmp_path: Path, sidecar: str, content: str, message: str) -> None:
    folder = write_folder(tmp_path)
    (folder / sidecar).write_text(content)
    with pytest.raises(InputError, match=message):
        load_bvh_folder(folder, captions=sidecar)


def test_default_split_is_deterministic_and_roughly_80_10_10() -> None:
    splits = [default_split(f"clip_{i:04d}") for i in range(2000)]
    assert splits == [default_split(f"clip_{i:04d}") for i in range(2000)]
    counts = {split: splits.count(split) / len(splits) for split in ("train", "val", "test")}
    assert abs(counts["train"] - 0.8) < 0.04 and abs(counts["val"] - 0.1) < 0.03 and abs(counts["test"] - 0.1) < 0.03


# ------------------------------------------------------------------------------------------ the cache
def _no_parsing(*args, **kwargs):
    raise AssertionError("parsed a file that the cache holds")


@pytest.mark.slow
def test_a_second_load_reads_the_cache_and_a_changed_file_is_parsed_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = write_folder(tmp_path)
    (folder / "captions.json").write_text(json.dumps({"walk.bvh": ["a person walks"], "run.bvh": ["someone runs"]}))
    first = load_bvh_folder(folder, workers=1)
    assert len(list((tmp_path / "cache").glob("bvh-folder-*.npz"))) == 1
    with monkeypatch.context() as patch:
        patch.setattr(bvh_folder, "_encode_file", _no_parsing)
        again = load_bvh_folder(folder, workers=1)
    assert [item.name for item in again] == ["walk", "run"]
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a.features, b.features)
        assert (a.captions, a.split, a.fps) == (b.captions, b.split, b.fps)
    # Another clip in a file (other size and time), or other captions: parsed again, not served stale.
    save_bvh(Motion(walking_clip(frames=44, seed=9, fps=40.0), 40.0), folder / "run.bvh")
    changed = load_bvh_folder(folder, workers=1)
    assert changed[1].num_frames != first[1].num_frames
    (folder / "captions.json").write_text(json.dumps({"walk.bvh": ["a person strolls"]}))
    assert [c.text for c in load_bvh_folder(folder, workers=1)[0].captions] == ["a person strolls"]
    with monkeypatch.context() as patch:
        patch.setattr(bvh_folder, "_encode_file", _no_parsing)
        with pytest.raises(AssertionError, match="cache holds"):
            load_bvh_folder(folder, options=BvhOptions(preset="keytween"), workers=1)  # another mapping


@pytest.mark.slow
def test_worker_processes_give_the_same_items(tmp_path: Path) -> None:
    folder = write_folder(tmp_path)
    names = ("walk.bvh", "run.bvh", "sub/jump.bvh", "extra.bvh")
    (folder / "captions.json").write_text(json.dumps({name: ["a clip"] for name in names}))
    one = load_bvh_folder(folder, workers=1, cache=False)
    two = load_bvh_folder(folder, workers=2, cache=False)
    assert [item.name for item in one] == [item.name for item in two]
    for a, b in zip(one, two, strict=True):
        np.testing.assert_array_equal(a.features, b.features)


# ------------------------------------------------------------------------------------------- the floor
def _standing(frames: int = 40) -> np.ndarray:
    clip = walking_clip(frames=frames, speed=0.0, turn=0.0)
    return np.repeat(clip[:1], frames, axis=0)  # one pose held: both feet planted


def test_the_floor_is_where_planted_feet_stand_not_the_lowest_glitch() -> None:
    clip = _standing()
    planted = clip[:, [7, 8, 10, 11], 1].min()
    glitched = clip.copy()
    glitched[20:22, 10, 1] -= 0.06  # a toe marker dips 6 cm for two frames
    assert stance_floor(glitched, 20.0) == pytest.approx(planted, abs=1e-9)
    placed = canonicalize(glitched, floor=True, fps=20.0)
    assert np.median(placed[:, [7, 8, 10, 11], 1].min(axis=1)) == pytest.approx(0.0, abs=1e-9)
    # HumanML3D's rule (fps not given) puts the glitch on the floor and lifts the standing feet by 6 cm.
    assert canonicalize(glitched, floor=True)[0, [7, 8, 10, 11], 1].min() == pytest.approx(0.06, abs=1e-6)


def test_a_clip_that_never_plants_a_foot_gets_its_lowest_foot() -> None:
    clip = walking_clip(frames=30, speed=8.0)  # every foot joint moves faster than 0.2 m/s
    assert stance_floor(clip, 20.0) == pytest.approx(clip[:, [7, 8, 10, 11], 1].min())


@pytest.mark.slow
@settings(max_examples=25, deadline=None)
@given(st.floats(-1.0, 1.0), st.integers(0, 5))
def test_the_stance_floor_moves_with_the_clip(height: float, seed: int) -> None:
    clip = walking_clip(frames=40, seed=seed)
    lifted = clip + np.array([0.0, height, 0.0])
    assert stance_floor(lifted, 20.0) == pytest.approx(stance_floor(clip, 20.0) + height, abs=1e-9)


# ---------------------------------------------------------------------------------------- label captions
def write_bandai_like(root: Path) -> Path:
    data = root / "data"
    (root / "cfg").mkdir(parents=True)
    data.mkdir()
    (root / "cfg" / "content_label.txt").write_text("\n".join(f"dataset-2_{c}" for c in CONTENTS) + "\n")
    (root / "cfg" / "style_label.txt").write_text("\n".join(f"dataset-2_{s}" for s in STYLES) + "\n")
    contents, styles = list(CONTENTS), list(STYLES)
    for name, content, style in (
        ("dataset-2_walk_elderly_001", "walk", "elderly"),
        ("dataset-2_run_youthful_002", "run", "youthful"),
        ("dataset-2_wave-left-hand_normal_003", "wave-left-hand", "normal"),
    ):
        save_bvh(Motion(walking_clip(frames=30, fps=30.0), 30.0), data / f"{name}.bvh")
        (data / f"{name}.json").write_text(
            json.dumps({"content": contents.index(content), "style": styles.index(style)})
        )
    return data


def test_bandai_captions_phrase_content_and_style_several_ways(tmp_path: Path) -> None:
    data = write_bandai_like(tmp_path)
    sidecar = bandai_captions(data, per_clip=4)
    assert sorted(sidecar) == sorted(p.name for p in data.glob("*.bvh"))
    elderly = sidecar["dataset-2_walk_elderly_001.bvh"]
    assert len(elderly) == len(set(elderly)) == 4
    assert all(any(word in text for word in ("walk", "steps")) for text in elderly)
    assert all(any(word in text for word in ("elderly", "old", "slowly", "carefully")) for text in elderly)
    assert all("left hand" in text for text in sidecar["dataset-2_wave-left-hand_normal_003.bvh"])
    assert bandai_captions(data, per_clip=4) == sidecar  # the same on every run
    # Without the JSON and cfg/, the file name says the same.
    for annotation in data.glob("*.json"):
        annotation.unlink()
    assert bandai_captions(data, per_clip=4) == sidecar


def test_every_content_and_style_has_phrasings() -> None:
    for content in CONTENTS:
        for style in STYLES:
            sentences = phrasings(content, style)
            assert len(set(sentences)) >= 4
    with pytest.raises(InputError, match="unknown style 'sleepy'"):
        phrasings("walk", "sleepy")


@pytest.mark.slow
def test_cli_corpus_captions_then_train_reads_the_folder(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    data = write_bandai_like(tmp_path)
    assert cli.main(["corpus", "captions", str(data)]) == 0
    assert "3 clips, 12 captions" in capsys.readouterr().out
    assert cli.main(["corpus", "captions", str(data)]) == 2  # refuses to overwrite without --force
    assert "already exists" in capsys.readouterr().err
    items, probabilities, by_source = load_sources([f"bvh:{data}"], "train")
    everything = sum((load_sources([f"bvh:{data}"], split)[0] for split in ("train", "val", "test")), [])
    assert probabilities is None and len(everything) == 3
    assert all(item.fps == 20.0 for item in everything)  # 30 fps files resampled to the model's rate


# ------------------------------------------------------------------------------------------- sources
def test_parse_source_reads_weights_and_keeps_at_signs_in_paths() -> None:
    assert parse_source("builtin").weight == 1.0
    assert parse_source("bvh:/data/mocap@2.5") == parse_source("bvh:/data/mocap@2.5")
    source = parse_source("bvh:/data/mocap@2.5")
    assert (source.kind, source.path, source.weight) == ("bvh", "/data/mocap", 2.5)
    assert parse_source("bvh:/home/me@work/mocap").path == "/home/me@work/mocap"
    for bad, message in (
        ("builtin@0", "positive"),
        ("builtin@-1", "positive"),
        ("builtin@nan", "positive"),
        ("builtin@1e308", "up to 1e\\+06"),
        ("bvh", "unknown data source"),
        ("lafan:/x", "unknown data source"),
        ("builtin:/x", "unknown data source"),
    ):
        with pytest.raises(InputError, match=message):
            parse_source(bad)


@pytest.mark.slow
def test_mixed_sources_share_batches_by_weight(tmp_path: Path) -> None:
    data = write_bandai_like(tmp_path / "a")
    (data / "captions.json").write_text(json.dumps(bandai_captions(data)))
    other = write_folder(tmp_path / "b")
    (other / "captions.json").write_text(json.dumps({name: ["a clip"] for name in ("walk.bvh", "run.bvh")}))
    specs = [f"bvh:{data}@3", f"bvh:{other}@1"]
    items, probabilities, by_source = load_sources(specs, "train")
    assert probabilities is not None and probabilities.sum() == pytest.approx(1.0)
    first = len(by_source[f"bvh:{data}"])
    assert probabilities[:first].sum() == pytest.approx(0.75)
    with pytest.raises(InputError, match="given twice"):
        load_sources([f"bvh:{data}", f"bvh:{data}@2"], "train")


def _items(count: int, prefix: str) -> list[MotionItem]:
    features = joints_to_features(canonicalize(walking_clip(frames=40)), "absolute")
    return [MotionItem(f"{prefix}{i}", features, (Caption(prefix),), 20.0) for i in range(count)]


@pytest.mark.slow
def test_weighted_batches_draw_each_source_as_often_as_its_weight() -> None:
    rare, common = _items(30, "rare"), _items(3, "common")
    items = rare + common
    probabilities = np.array([0.2 / 30] * 30 + [0.8 / 3] * 3)
    normalizer = Normalizer(np.zeros(FEATURE_DIM, np.float32), np.ones(FEATURE_DIM, np.float32))
    table = {
        text: TextEmbedding(torch.zeros(1, 2, 8), torch.ones(1, 2, dtype=torch.bool), torch.zeros(1, 8))
        for text in ("rare", "common")
    }
    batcher = TrainingBatcher(items, normalizer, table, 40, 4, probabilities=probabilities)
    drawn = [caption for step in range(40) for caption in batcher.batch(16, 0, step).captions]
    assert abs(drawn.count("common") / len(drawn) - 0.8) < 0.05
    again = [caption for step in range(40) for caption in batcher.batch(16, 0, step).captions]
    assert drawn == again  # still a pure function of (seed, step, rank)
