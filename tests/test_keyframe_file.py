import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from keytween.errors import InputError
from keytween.keyframe_file import (
    keyframes_to_json,
    load_keyframes,
    parse_frame_list,
    parse_keyframes,
    save_keyframes,
    schema,
)
from keytween.motion import Keyframes
from keytween.skeleton import JOINT_NAMES, NUM_JOINTS


def write(tmp_path, data, name="k.json"):
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def test_example_file_shipped_with_the_package_is_valid():
    from keytween.commands.demo import example_path

    stated = load_keyframes(example_path())
    assert stated.length == 120 and stated.fps == 20 and "walks" in stated.text
    assert stated.keyframes.joint_mask[:, 0].all()  # every example keyframe pins the pelvis
    assert schema()["title"] == "keytween keyframes"
    from importlib import resources

    examples = sorted(p.name for p in resources.files("keytween").joinpath("examples").iterdir())
    assert len(examples) >= 3
    for name in examples:
        assert load_keyframes(resources.files("keytween").joinpath("examples", name)).keyframes.num_constraints


def test_a_full_file_is_read_in_world_space(tmp_path):
    data = {
        "fps": 30,
        "length": 90,
        "units": "cm",
        "text": "hello",
        "keyframes": [
            {"frame": 60, "joints": {"pelvis": [0, 93, 100]}, "facing_deg": 90},
            {"frame": 0, "joints": {"left_wrist": [0, 0, 0]}},
        ],
    }
    stated = load_keyframes(write(tmp_path, data))
    k = stated.keyframes
    assert list(k.frames) == [0, 60] and stated.length == 90 and stated.fps == 30
    assert k.joint_mask[0, JOINT_NAMES.index("left_wrist")] and k.joint_mask[0].sum() == 1
    assert np.allclose(k.positions[1, 0], [0, 0.93, 1.0])  # centimetres converted
    assert k.facing_mask[1] and np.isclose(k.facing[1], np.pi / 2)
    # The wrist pinned at the origin is a real target, not "free".
    assert k.num_constraints == 2


def test_agreeing_duplicates_merge_and_disagreeing_ones_are_refused(tmp_path):
    same = {
        "keyframes": [
            {"frame": 3, "joints": {"pelvis": [0, 1, 0]}},
            {"frame": 3, "joints": {"head": [0, 2, 0]}},
            {"frame": 3, "joints": {"pelvis": [0, 1, 0]}},
        ]
    }
    assert parse_keyframes(same).keyframes.num_constraints == 2
    clash = {
        "keyframes": [{"frame": 3, "joints": {"pelvis": [0, 1, 0]}}, {"frame": 3, "joints": {"pelvis": [0, 2, 0]}}]
    }
    with pytest.raises(InputError, match="disagree about pelvis"):
        parse_keyframes(clash, "k.json")


@pytest.mark.parametrize(
    "content,message",
    [
        ('{"keyframes": [', r"line 1: not valid JSON"),
        ({"keyframes": [{"frame": 0, "joints": {"left_wrsit": [0, 0, 0]}}]}, "did you mean 'left_wrist'"),
        ({"keyframes": [{"frame": -2, "joints": {"pelvis": [0, 0, 0]}}]}, "minimum"),
        ({"length": 50, "keyframes": [{"frame": 50, "joints": {"pelvis": [0, 0, 0]}}]}, "outside the motion's 50"),
        ({"keyframes": [{"frame": 0, "joints": {"pelvis": [0, 0]}}]}, "too short"),
        ('{"keyframes": [{"frame": 0, "joints": {"pelvis": [0, NaN, 0]}}]}', "NaN"),
        ('{"keyframes": [{"frame": 0, "facing_deg": Infinity}]}', "Infinity is not a JSON number"),
        ({"keyframes": [{"frame": 0}]}, "pins nothing"),
        ({"frames": []}, "keyframes"),
        ([1, 2], "JSON object"),
        ({"keyframes": [{"frame": 1.5, "joints": {"pelvis": [0, 0, 0]}}]}, "integer"),
    ],
)
def test_bad_files_name_the_problem(tmp_path, content, message):
    path = write(tmp_path, content)
    with pytest.raises(InputError, match=message) as error:
        load_keyframes(path)
    assert "k.json" in str(error.value)


def test_bone_length_warning_names_the_bones(caplog, walk):
    pose = walk[[10]].copy()
    pose[0, 20] += [0.2, 0.0, 0.0]  # stretch the left forearm by ~20 cm
    data = keyframes_to_json(Keyframes([10], pose, np.ones((1, NUM_JOINTS), bool)))
    with caplog.at_level("WARNING"):
        parse_keyframes(data, "pose.json")
    assert "left_elbow-left_wrist" in caplog.text and "still met exactly" in caplog.text


keyframe_sets = st.lists(
    st.tuples(
        st.integers(0, 299),
        st.lists(st.integers(0, NUM_JOINTS - 1), min_size=1, max_size=5, unique=True),
        st.one_of(st.none(), st.floats(-360, 360)),
    ),
    min_size=0,
    max_size=10,
    unique_by=lambda entry: entry[0],
)


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(entries=keyframe_sets, seed=st.integers(0, 1000))
def test_files_round_trip(entries, seed, tmp_path_factory):
    rng = np.random.default_rng(seed)
    frames = np.array([e[0] for e in entries], np.int64)
    mask = np.zeros((len(entries), NUM_JOINTS), bool)
    for row, (_, joints, _) in enumerate(entries):
        mask[row, joints] = True
    facing = np.array([np.radians(e[2]) if e[2] is not None else 0.0 for e in entries])
    facing_mask = np.array([e[2] is not None for e in entries], bool)
    keyframes = Keyframes(frames, rng.normal(size=(len(entries), NUM_JOINTS, 3)), mask, facing, facing_mask)
    path = save_keyframes(tmp_path_factory.mktemp("k") / "k.json", keyframes, length=300, fps=20, text="t")
    back = load_keyframes(path).keyframes
    assert np.array_equal(back.frames, keyframes.frames) and np.array_equal(back.joint_mask, keyframes.joint_mask)
    assert np.allclose(back.positions[back.joint_mask], keyframes.positions[keyframes.joint_mask], atol=1e-6)
    assert np.array_equal(back.facing_mask, keyframes.facing_mask)
    assert np.allclose(back.facing[back.facing_mask], keyframes.facing[keyframes.facing_mask], atol=1e-6)


def test_frame_lists():
    assert parse_frame_list("0,30, 60,119") == [0, 30, 60, 119]
    assert parse_frame_list("0:120:40") == [0, 40, 80]
    with pytest.raises(InputError, match="not a frame number"):
        parse_frame_list("0,a")
