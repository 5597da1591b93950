import json
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from conftest import walking_clip
from keytween.cli import main
from keytween.data import Caption
from keytween.data.humanml3d import (
    available_splits,
    import_joints_folder,
    load_humanml3d,
    load_humanml3d_normalizer,
    simple_tokens,
    split_of,
)
from keytween.data.sources import load_source
from keytween.errors import InputError
from keytween.features import Normalizer, canonicalize, features_to_joints, joints_to_features

# Source clips, joint frames: A and B have captions with spans, C is too short (29 rows), D too long
# for the reference loader (249 rows >= 200), E is kept but cut at max_frames (198 rows -> 196).
CLIP_FRAMES = {"000001": 120, "000002": 90, "000003": 30, "000004": 250, "000005": 199}
TEXTS = {
    "000001": [
        "a person walks forward.#a/DET person/NOUN walk/VERB forward/ADV#0.0#0.0",
        "a person walks and turns.#a/DET person/NOUN walk/VERB and/CCONJ turn/VERB#1.0#4.0",  # rows 20:80
        "a person takes a step.#a/DET person/NOUN take/VERB a/DET step/NOUN#0.0#1.5",  # 30 rows: too short
        "someone strolls.#someone/PRON stroll/VERB#nan#nan",  # NaN span: the whole clip
    ],
    "000002": ["a person walks slowly.#a/DET person/NOUN walk/VERB slowly/ADV#0.5#3.0"],  # rows 10:60 only
    "000003": ["a short walk.#a/DET short/ADJ walk/NOUN#0.0#0.0"],
    "000004": ["a long walk.#a/DET long/ADJ walk/NOUN#0.0#0.0", "part of it.#part/NOUN of/ADP it/PRON#1.0#5.0"],
    "000005": ["a person walks in a curve.#a/DET person/NOUN walk/VERB in/ADP a/DET curve/NOUN#0.0#0.0"],
}


@lru_cache(maxsize=1)
def source_clips() -> dict[str, np.ndarray]:
    """Canonicalised joints of the source clips, as HumanML3D's new_joints holds them."""
    return {
        name: canonicalize(walking_clip(frames, seed=i), floor=True)
        for i, (name, frames) in enumerate(CLIP_FRAMES.items())
    }


def write_folder(root: Path) -> Path:
    """A folder in exactly HumanML3D's layout: new_joints/, new_joint_vecs/, texts/, splits, Mean/Std."""
    for sub in ("new_joints", "new_joint_vecs", "texts"):
        (root / sub).mkdir(parents=True)
    features = {}
    for name, joints in source_clips().items():
        features[name] = joints_to_features(joints, "humanml3d")
        np.save(root / "new_joints" / f"{name}.npy", joints.astype(np.float32))
        np.save(root / "new_joint_vecs" / f"{name}.npy", features[name])
        (root / "texts" / f"{name}.txt").write_text("\n".join(TEXTS[name]) + "\n")
    (root / "train.txt").write_text("\n".join(CLIP_FRAMES) + "\n")
    (root / "test.txt").write_text("")
    stats = Normalizer.fit(np.concatenate(list(features.values())))
    np.save(root / "Mean.npy", stats.mean)
    np.save(root / "Std.npy", stats.std)
    return root


@pytest.fixture
def folder(tmp_path) -> Path:
    return write_folder(tmp_path / "HumanML3D")


def rigid_yaw_residual(moved: np.ndarray, original: np.ndarray) -> float:
    """Largest joint distance left after the best yaw rotation + translation of `original` onto `moved`
    (heights must agree as they are: only the ground plane may turn and shift)."""
    a, b = moved[..., [0, 2]].reshape(-1, 2), original[..., [0, 2]].reshape(-1, 2)
    a_mean, b_mean = a.mean(0), b.mean(0)
    u, _, vt = np.linalg.svd((b - b_mean).T @ (a - a_mean))
    rotation = (u @ vt).T
    assert np.linalg.det(rotation) > 0, "a mirror is not a rigid motion"
    planar = np.abs((b - b_mean) @ rotation.T + a_mean - a).max()
    return max(planar, np.abs(moved[..., 1] - original[..., 1]).max())


# ------------------------------------------------------------------------------------------ loading
def test_loading_gives_whole_clips_and_caption_crops(folder):
    items = {item.name: item for item in load_humanml3d(folder, "train")}
    # 000001 (whole, 2 captions) and its 20:80 crop; 000002 has only a crop; 000005 is cut to 196 rows.
    assert sorted(items) == ["000001", "000005", "A_000001", "A_000002"]
    whole = items["000001"]
    assert [c.text for c in whole.captions] == ["a person walks forward.", "someone strolls."]
    assert whole.captions[0].tokens == "a/DET person/NOUN walk/VERB forward/ADV"
    assert whole.num_frames == 119 and whole.fps == 20.0 and whole.split == "train"
    assert items["A_000001"].num_frames == 60 and items["A_000002"].num_frames == 50
    assert items["A_000001"].captions == (
        Caption("a person walks and turns.", 0.0, 0.0, "a/DET person/NOUN walk/VERB and/CCONJ turn/VERB"),
    )
    assert items["000005"].num_frames == 196
    assert load_humanml3d(folder, "test") == []


def test_length_limits_are_parameters(folder):
    names = {item.name for item in load_humanml3d(folder, min_frames=20, max_frames=None, drop_from=None)}
    # 000003 (29 rows), 000004 (249 rows) and its 20:100 crop, the 30-row crop of 000001 all come in.
    assert names == {"000001", "A_000001", "B_000001", "A_000002", "000003", "000004", "A_000004", "000005"}


def test_whole_clips_decode_to_the_source_joints(folder):
    items = {item.name: item for item in load_humanml3d(folder)}
    clips = source_clips()
    decoded = features_to_joints(items["000001"].features, "absolute")
    assert np.abs(decoded - clips["000001"][:-1]).max() < 1e-4
    decoded = features_to_joints(items["000005"].features, "absolute")
    assert np.abs(decoded - clips["000005"][:196]).max() < 1e-4


def test_crops_decode_to_their_frames_of_the_source_up_to_yaw_and_translation(folder):
    items = {item.name: item for item in load_humanml3d(folder)}
    clips = source_clips()
    for name, source, (start, end) in (("A_000001", "000001", (20, 80)), ("A_000002", "000002", (10, 60))):
        decoded = features_to_joints(items[name].features, "absolute")
        assert decoded.shape == (end - start, 22, 3)
        assert np.abs(decoded[0, 0, [0, 2]]).max() < 1e-6  # each crop starts at x = z = 0
        assert rigid_yaw_residual(decoded, clips[source][start:end]) < 1e-4
        # The wrong frames are far off: the check can tell.
        assert rigid_yaw_residual(decoded, clips[source][start + 5 : end + 5]) > 1e-2


def test_the_folders_normalizer(folder):
    normalizer = load_humanml3d_normalizer(folder)
    np.testing.assert_array_equal(normalizer.mean, np.load(folder / "Mean.npy"))
    (folder / "Std.npy").unlink()
    with pytest.raises(InputError, match="Std.npy"):
        load_humanml3d_normalizer(folder)
    (folder / "Mean.npy").unlink()
    assert load_humanml3d_normalizer(folder) is None


# ------------------------------------------------------------------------------------------ bad input
def replace_line(folder: Path, name: str, number: int, line: str) -> None:
    path = folder / "texts" / f"{name}.txt"
    lines = path.read_text().splitlines()
    lines[number - 1] = line
    path.write_text("\n".join(lines) + "\n")


BAD_TEXT_LINES = [
    ("#a/DET#0.0#0.0", "caption is empty"),
    ("", "line is empty"),
    ("a person walks#0.0#0.0", "4 '#'-separated fields"),
    ("a person walks#a/DET#0.0#0.0#extra", "4 '#'-separated fields"),
    ("a person walks#a/DET#one#2.0", "not a number"),
    ("a person walks#a/DET#10.0#12.0", "outside the clip"),  # the clip lasts 6 s
    ("a person walks#a/DET#1.0#6.5", "outside the clip"),
    ("a person walks#a/DET#3.0#1.0", "bad time span"),
    ("a person walks#a/DET#2.0#0.0", "no end"),
]


@pytest.mark.slow
@pytest.mark.parametrize("line,problem", BAD_TEXT_LINES)
def test_bad_caption_lines_name_the_file_and_line(folder, line, problem):
    replace_line(folder, "000001", 2, line)
    with pytest.raises(InputError) as error:
        load_humanml3d(folder)
    assert "000001.txt:2" in str(error.value) and problem in str(error.value)


def test_lenient_loading_skips_bad_caption_lines(folder):
    replace_line(folder, "000001", 2, "a person walks#0.0#0.0")
    names = {item.name for item in load_humanml3d(folder, strict=False)}
    assert names == {"000001", "000005", "A_000002"}  # the bad line was the crop of 000001


@pytest.mark.slow
@pytest.mark.parametrize(
    "damage,file,problem",
    [
        (lambda root: (root / "train.txt").unlink(), "train.txt", "split file not found"),
        (lambda root: (root / "train.txt").write_text("000001\nghost\n"), "ghost.npy", "train.txt:2"),
        (lambda root: (root / "texts" / "000002.txt").unlink(), "000002.txt", "file not found"),
        (lambda root: (root / "train.txt").write_text("000001\n000002\n000001\n"), "train.txt:3", "listed again"),
        (lambda root: np.save(root / "new_joint_vecs" / "000002.npy", np.zeros((89, 262))), "000002.npy", "shape"),
        (lambda root: np.save(root / "new_joint_vecs" / "000002.npy", np.zeros((89, 22, 3))), "000002.npy", "shape"),
        (lambda root: np.save(root / "new_joint_vecs" / "000002.npy", np.full((89, 263), np.nan)), "000002.npy", "NaN"),
        (lambda root: (root / "new_joint_vecs" / "000002.npy").write_bytes(b"junk"), "000002.npy", "readable"),
        (lambda root: (root / "texts" / "000002.txt").write_text("\n"), "000002.txt", "no captions"),
    ],
)
def test_bad_folders_name_the_file_and_the_problem(folder, damage, file, problem):
    damage(folder)
    with pytest.raises(InputError) as error:
        load_humanml3d(folder)
    assert file in str(error.value) and problem in str(error.value)


def test_a_missing_split_file_is_named(folder):
    with pytest.raises(InputError, match="val.txt"):
        load_humanml3d(folder, "val")
    with pytest.raises(InputError, match="unknown split"):
        load_humanml3d(folder, "everything")


def test_a_folder_without_split_files_is_all_test_clips(folder):
    listed = {item.name for item in load_humanml3d(folder, "train")}
    for split in ("train", "test"):
        (folder / f"{split}.txt").unlink()
    assert available_splits(folder) == ("test",)
    assert {item.name for item in load_humanml3d(folder, "test")} == listed  # every clip of new_joint_vecs/
    with pytest.raises(InputError, match="train.txt: split file not found"):
        load_humanml3d(folder, "train")
    (folder / "texts" / "000002.txt").unlink()
    with pytest.raises(InputError, match="000002.txt: file not found.*no split files"):
        load_humanml3d(folder, "test")


def test_every_split_of_a_source_and_whole_clips(folder):
    (folder / "train.txt").write_text("000001\n000004\n")
    (folder / "test.txt").write_text("000005\n000003\n")
    assert available_splits(folder) == ("train", "test")
    items = load_source(f"humanml3d:{folder}", "all")
    assert [(item.name, item.split) for item in items] == [("000001", "train"), ("A_000001", "train"),
                                                           ("000005", "test")]  # fmt: skip
    # Whole clips: none cut at 196 rows or left out for its length (000003: 29 rows, 000004: 249).
    whole = {item.name: item.num_frames for item in load_source(f"humanml3d:{folder}", "all", whole_clips=True)}
    assert whole == {"000001": 119, "A_000001": 60, "B_000001": 30, "000004": 249, "A_000004": 80, "000005": 198,
                     "000003": 29}  # fmt: skip


# ------------------------------------------------------------------------------------------ import-joints
def world_clips(count: int = 8) -> dict[str, np.ndarray]:
    """Joint clips placed anywhere in the world (turned, shifted, lifted): import canonicalises them."""
    clips = {}
    for i in range(count):
        joints = walking_clip(60 + 5 * i, seed=10 + i, turn=0.5 * i)
        angle = 0.7 * i
        c, s = np.cos(angle), np.sin(angle)
        rotation = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        clips[f"clip_{i:02d}"] = joints @ rotation.T + np.array([3.0 * i, 0.25, -2.0])
    return clips


def write_joint_folder(root: Path, clips: dict[str, np.ndarray], texts: bool = True) -> Path:
    root.mkdir(parents=True)
    if texts:
        (root / "texts").mkdir()
    for name, joints in clips.items():
        np.save(root / f"{name}.npy", joints)
        if texts:
            (root / "texts" / f"{name}.txt").write_text(f"A person walks, number {name}!\n\nthen stops.\n")
    return root


@pytest.mark.slow
def test_import_joints_round_trips_through_load_humanml3d(tmp_path, capsys):
    clips = world_clips()
    source = write_joint_folder(tmp_path / "joints", clips)
    out = tmp_path / "imported"
    assert main(["import-joints", str(source), str(out)]) == 0
    assert "8 clips" in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == [
        "Mean.npy",
        "Std.npy",
        "new_joint_vecs",
        "new_joints",
        "test.txt",
        "texts",
        "train.txt",
        "val.txt",
    ]
    lines = (out / "texts" / "clip_03.txt").read_text().splitlines()
    assert lines == [
        "A person walks, number clip_03!#a/OTHER person/OTHER walks/OTHER number/OTHER clip/OTHER 03/OTHER#0.0#0.0",
        "then stops.#then/OTHER stops/OTHER#0.0#0.0",
    ]
    split_names = {s: (out / f"{s}.txt").read_text().split() for s in ("train", "val", "test")}
    assert sorted(sum(split_names.values(), [])) == sorted(clips)
    assert all(split_of(name) == s for s, names in split_names.items() for name in names)
    stored = np.load(out / "new_joints" / "clip_05.npy")
    assert np.abs(stored - canonicalize(clips["clip_05"], floor=True)).max() < 1e-5

    train_features = np.concatenate([np.load(out / "new_joint_vecs" / f"{n}.npy") for n in split_names["train"]])
    fitted = Normalizer.fit(train_features)
    normalizer = load_humanml3d_normalizer(out)
    np.testing.assert_allclose(normalizer.mean, fitted.mean, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(normalizer.std, fitted.std, rtol=1e-6, atol=1e-7)

    loaded = {}
    for split in ("train", "val", "test"):
        loaded |= {item.name: item for item in load_humanml3d(out, split)}
    assert sorted(loaded) == sorted(clips)
    for name, joints in clips.items():
        expected = canonicalize(joints, floor=True)[:-1]
        decoded = features_to_joints(loaded[name].features, "absolute")
        assert np.abs(decoded - expected).max() < 1e-4, name
        assert [c.text for c in loaded[name].captions][1] == "then stops."


def test_import_joints_with_a_json_sidecar_and_fps(tmp_path):
    clips = world_clips(3)
    source = write_joint_folder(tmp_path / "joints", clips, texts=False)
    sidecar = tmp_path / "captions.json"
    sidecar.write_text(json.dumps({name: ["a person walks", "someone strolls"] for name in clips}))
    out = tmp_path / "imported"
    assert main(["import-joints", str(source), str(out), "--captions", str(sidecar), "--fps", "30"]) == 0
    items = [item for split in ("train", "val", "test") for item in load_humanml3d(out, split, fps=30.0)]
    assert sorted(item.name for item in items) == sorted(clips)
    assert all(item.fps == 30.0 and len(item.captions) == 2 for item in items)


def test_import_joints_refuses_to_overwrite_without_force(tmp_path, capsys):
    source = write_joint_folder(tmp_path / "joints", world_clips(2))
    out = tmp_path / "imported"
    out.mkdir()
    (out / "precious.txt").write_text("keep me")
    assert main(["import-joints", str(source), str(out)]) == 2
    assert "--force" in capsys.readouterr().err and (out / "precious.txt").exists()
    assert main(["import-joints", str(source), str(out), "--force"]) == 0
    assert not (out / "precious.txt").exists() and (out / "train.txt").exists()
    assert main(["import-joints", str(source), str(source), "--force"]) == 2  # never replaces its own input


@pytest.mark.parametrize(
    "damage,message",
    [
        (lambda root: np.save(root / "clip_01.npy", np.zeros((40, 21, 3))), "clip_01.npy"),
        (lambda root: np.save(root / "clip_01.npy", np.full((40, 22, 3), np.nan)), "clip_01.npy"),
        (lambda root: (root / "texts" / "clip_01.txt").unlink(), "clip_01.txt"),
        (lambda root: (root / "texts" / "clip_01.txt").write_text("a walk#x/OTHER\n"), "clip_01.txt:1"),
        (lambda root: (root / "texts" / "clip_01.txt").write_text("\n \n"), "clip_01.txt: no captions"),
        (lambda root: (root / "texts" / "clip_01.txt").write_text("a walk#a/OTHER#1.0#60.0\n"), "outside"),
    ],
)
def test_import_joints_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, damage, message):
    source = write_joint_folder(tmp_path / "joints", world_clips(3))
    damage(source)
    out = tmp_path / "imported"
    assert main(["import-joints", str(source), str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["joints"], "no output and no staging folder is left"


def test_a_failed_import_leaves_the_old_output_untouched(tmp_path):
    clips = world_clips(3)
    source = write_joint_folder(tmp_path / "joints", clips)
    out = tmp_path / "imported"
    assert main(["import-joints", str(source), str(out)]) == 0
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    np.save(source / "clip_02.npy", np.zeros((5, 22, 2)))  # the last clip, after others were written
    assert main(["import-joints", str(source), str(out), "--force"]) == 2
    after = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["imported", "joints"]


def test_bad_json_sidecars_are_named(tmp_path):
    source = write_joint_folder(tmp_path / "joints", world_clips(2), texts=False)
    sidecar = tmp_path / "captions.json"
    for content, problem in (
        ('{"clip_00": ["a walk"],', "captions.json: line 1: not valid JSON"),
        ('["a walk"]', "JSON object"),
        ('{"clip_00": ["a walk"]}', "no captions for 'clip_01'"),
        ('{"clip_00": "a walk", "clip_01": [], "x": "y"}', "non-empty list"),
        ('{"clip_00": "a walk", "clip_01": "a #1 walk"}', "'#'"),
        ('{"clip_00": "a walk", "clip_01": "a walk", "clip_99": "a walk"}', "no joint file"),
    ):
        sidecar.write_text(content)
        with pytest.raises(InputError, match=problem):
            import_joints_folder(source, tmp_path / "out", captions_file=sidecar)
        assert not (tmp_path / "out").exists()


def test_splits_are_deterministic_and_about_80_10_10():
    names = [f"{i:06d}" for i in range(3000)]
    splits = [split_of(name) for name in names]
    assert splits == [split_of(name) for name in names]
    shares = {s: splits.count(s) / len(names) for s in ("train", "val", "test")}
    assert abs(shares["train"] - 0.8) < 0.03 and abs(shares["val"] - 0.1) < 0.02 and abs(shares["test"] - 0.1) < 0.02


def test_simple_tokens_are_lowercase_words_tagged_other():
    assert (
        simple_tokens("A person walks, then Turns left!") == "a/OTHER person/OTHER walks/OTHER then/OTHER "
        "turns/OTHER left/OTHER"
    )


def test_lenient_loading_skips_a_clip_whose_every_caption_line_is_bad(folder):
    (folder / "texts" / "000002.txt").write_text("a person walks\n")
    with pytest.raises(InputError, match="000002.txt:1"):
        load_humanml3d(folder)
    assert "A_000002" not in {item.name for item in load_humanml3d(folder, strict=False)}
