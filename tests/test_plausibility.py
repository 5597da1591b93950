"""keytween.plausibility: the check of a key set before sampling, by kind, and over random key sets."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import random_rotations, walking_clip
from keytween.errors import InputError
from keytween.motion import Keyframes
from keytween.plausibility import HUMAN_LIMITS, LEG_JOINTS, chain_lengths, check_keyframes, height_bounds, rigid_pairs
from keytween.skeleton import JOINT_INDEX, NUM_JOINTS, Skeleton, forward_kinematics

FPS = 20.0
SKELETON = Skeleton.default()


def keys(*frames: tuple[int, dict[str, list[float]]]) -> Keyframes:
    """Keyframes from (frame, {joint: [x, y, z]}) pairs."""
    positions = np.zeros((len(frames), NUM_JOINTS, 3))
    mask = np.zeros((len(frames), NUM_JOINTS), bool)
    for row, (_, joints) in enumerate(frames):
        for name, value in joints.items():
            positions[row, JOINT_INDEX[name]] = value
            mask[row, JOINT_INDEX[name]] = True
    return Keyframes(np.array([f for f, _ in frames]), positions, mask)


def standing() -> np.ndarray:
    """The rest pose with its toes on the floor."""
    rest = SKELETON.rest_pose()
    return rest - [0.0, rest[:, 1].min(), 0.0]


def test_real_looking_keys_are_not_warned_about():
    # A walk made by FK, keyed every 10 frames in full and by its pelvis and wrists every 5.
    clip = walking_clip(120)
    clip[..., 1] -= clip[:, [10, 11], 1].min()
    skeleton = Skeleton.from_joints(clip)
    assert check_keyframes(Keyframes.from_joints(clip, list(range(0, 120, 10))), skeleton, FPS, 120) == []
    # Its pelvis rises to 4 cm above straight legs (the FK walk's toes leave the floor); lowered below that,
    # the pelvis and wrists keyed every 5 frames are plausible; as they are, only the pelvis height is said.
    partial = Keyframes.from_joints(clip, list(range(0, 120, 5)), [0, 20, 21])
    assert {(w.kind, w.joint) for w in check_keyframes(partial, skeleton, FPS, 120)} == {("height", "pelvis")}
    lowered = Keyframes.from_joints(clip - [0.0, 0.05, 0.0], list(range(0, 120, 5)), [0, 20, 21])
    assert check_keyframes(lowered, skeleton, FPS, 120) == []
    assert check_keyframes(None, skeleton, FPS) == [] and check_keyframes(Keyframes.empty(), skeleton, FPS) == []


def test_a_wrist_beyond_the_arm_and_spine_from_a_keyed_pelvis_names_both_keys_and_the_distance():
    reach = chain_lengths(SKELETON)[0, JOINT_INDEX["right_wrist"]]
    pelvis = [0.0, 0.9, 0.0]
    (warning,) = check_keyframes(keys((5, {"pelvis": pelvis, "right_wrist": [reach + 0.2, 0.9, 0.0]})), SKELETON, FPS)
    assert (warning.kind, warning.joint, warning.frame, warning.other_joint, warning.other_frame) == (
        "reach",
        "right_wrist",
        5,
        "pelvis",
        5,
    )
    assert warning.excess == pytest.approx(0.2) and warning.unit == "m"
    assert "right_wrist" in warning.message and "pelvis" in warning.message and "20.0 cm farther" in warning.message
    # Within reach (1 cm short of the arm and spine in line): nothing.
    assert check_keyframes(keys((5, {"pelvis": pelvis, "right_wrist": [reach - 0.01, 0.9, 0.0]})), SKELETON, FPS) == []


def test_chain_lengths_are_the_farthest_a_pose_holds_two_joints():
    # No random pose puts two joints farther apart than chain_lengths says, and a rigid pair is always
    # at its own distance.
    lengths = chain_lengths(SKELETON)
    generator = torch.Generator().manual_seed(3)
    poses = forward_kinematics(
        random_rotations(generator, (500, NUM_JOINTS), 3.0), torch.zeros(500, 3, dtype=torch.float64), SKELETON.tensor()
    ).numpy()
    apart = np.linalg.norm(poses[:, :, None] - poses[:, None], axis=-1)
    assert (apart <= lengths + 1e-9).all()
    for a, b, width in rigid_pairs(SKELETON):
        assert np.allclose(apart[:, a, b], width)
    # The left hand's path to the right one crosses spine3 (a rigid piece): shorter than both collars in line.
    bones = SKELETON.bone_lengths()
    left, right = JOINT_INDEX["left_wrist"], JOINT_INDEX["right_wrist"]
    assert lengths[left, right] < sum(bones[[20, 18, 16, 13, 14, 17, 19, 21]])


def test_a_wrist_above_a_standing_reach_is_a_jump_and_above_a_flat_footed_reach_is_tiptoe():
    flat, on_toe = height_bounds(SKELETON)
    wrist = JOINT_INDEX["right_wrist"]
    assert flat[wrist] < on_toe[wrist] < 2.2
    (air,) = check_keyframes(keys((10, {"right_wrist": [0.0, 3.0, 0.0]})), SKELETON, FPS)
    assert (air.kind, air.joint, air.frame) == ("height", "right_wrist", 10) and "in the air" in air.message
    assert air.excess == pytest.approx(3.0 - on_toe[wrist])
    (tiptoe,) = check_keyframes(keys((10, {"right_wrist": [0.0, flat[wrist] + 0.05, 0.0]})), SKELETON, FPS)
    assert tiptoe.kind == "height" and "tiptoe" in tiptoe.message and tiptoe.limit == pytest.approx(flat[wrist])
    assert check_keyframes(keys((10, {"right_wrist": [0.0, flat[wrist] - 0.01, 0.0]})), SKELETON, FPS) == []
    # A keyed foot says where the feet are: the pair of keys is checked instead (the arm and body reach).
    assert (
        check_keyframes(keys((10, {"right_wrist": [0.0, 2.0, 0.0], "left_foot": [0.0, 0.3, 0.0]})), SKELETON, FPS) == []
    )


def test_the_pelvis_above_straight_legs_is_on_tiptoe_as_the_solve_stands_it():
    standing_height = SKELETON.pelvis_height()
    (warning,) = check_keyframes(keys((3, {"pelvis": [0.0, standing_height + 0.03, 0.0]})), SKELETON, FPS)
    assert warning.joint == "pelvis" and "tiptoe or in the air" in warning.message
    assert check_keyframes(keys((3, {"pelvis": [0.0, standing_height + 0.004, 0.0]})), SKELETON, FPS) == []


def test_keys_under_the_floor():
    (warning,) = check_keyframes(keys((3, {"left_foot": [0.0, -0.1, 0.0], "pelvis": [0, 0.8, 0]})), SKELETON, FPS)
    assert (warning.kind, warning.joint, warning.frame) == ("floor", "left_foot", 3)
    assert "10.0 cm under the floor" in warning.message
    assert check_keyframes(keys((3, {"left_foot": [0.0, -0.005, 0.0], "pelvis": [0, 0.8, 0]})), SKELETON, FPS) == []


def test_a_teleporting_pelvis_is_too_fast_and_both_frames_are_named():
    (warning,) = check_keyframes(keys((22, {"pelvis": [0, 0.9, 0]}), (23, {"pelvis": [0, 0.9, 5.0]})), SKELETON, FPS)
    assert (warning.kind, warning.joint, warning.frame, warning.other_frame) == ("speed", "pelvis", 23, 22)
    assert warning.value == pytest.approx(100.0) and warning.limit == HUMAN_LIMITS["pelvis"].speed
    assert "frames 22 and 23" in warning.message and "m/s" in warning.message
    # The same 5 m over 2 s is a walk.
    assert check_keyframes(keys((0, {"pelvis": [0, 0.9, 0]}), (40, {"pelvis": [0, 0.9, 5.0]})), SKELETON, FPS) == []


def test_a_hand_allowed_more_speed_than_the_pelvis():
    hand, pelvis = HUMAN_LIMITS["hands"].speed, HUMAN_LIMITS["pelvis"].speed
    assert hand > pelvis
    step = (hand + pelvis) / 2 / FPS  # between the two limits in one frame
    wrist = [(0, {"right_wrist": [0, 1.0, 0]}), (1, {"right_wrist": [0, 1.0, step]})]
    assert check_keyframes(keys(*wrist), SKELETON, FPS) == []
    (warning,) = check_keyframes(keys((0, {"pelvis": [0, 0.9, 0]}), (1, {"pelvis": [0, 0.9, step]})), SKELETON, FPS)
    assert warning.kind == "speed"


def test_a_turn_back_faster_than_human_acceleration():
    # 0.5 m out in 0.1 s and straight back: 10 m/s of velocity to turn in three frames.
    there_and_back = keys((0, {"pelvis": [0, 0.9, 0]}), (2, {"pelvis": [0, 0.9, 0.5]}), (4, {"pelvis": [0, 0.9, 0]}))
    (warning,) = check_keyframes(there_and_back, SKELETON, FPS)
    assert (warning.kind, warning.frame, warning.other_frame) == ("acceleration", 2, 0)
    assert warning.value == pytest.approx(10.0 * FPS / 3) and warning.unit == "m/s^2"
    slow = keys((0, {"pelvis": [0, 0.9, 0]}), (20, {"pelvis": [0, 0.9, 0.5]}), (40, {"pelvis": [0, 0.9, 0]}))
    assert check_keyframes(slow, SKELETON, FPS) == []


def test_a_wrist_keyed_far_from_the_pelvis_key_of_the_frame_before_is_a_conflict():
    conflict = keys((0, {"pelvis": [0, 0.9, 0]}), (2, {"right_wrist": [0, 0.9, 3.0]}))
    (warning,) = check_keyframes(conflict, SKELETON, FPS)
    assert (warning.kind, warning.joint, warning.frame, warning.other_joint, warning.other_frame) == (
        "reach",
        "right_wrist",
        2,
        "pelvis",
        0,
    )
    assert (
        check_keyframes(keys((0, {"pelvis": [0, 0.9, 0]}), (40, {"right_wrist": [0, 0.9, 3.0]})), SKELETON, FPS) == []
    )


def test_a_bone_keyed_short_is_a_conflict_of_its_two_ends():
    pose = standing()
    elbow, wrist = JOINT_INDEX["right_elbow"], JOINT_INDEX["right_wrist"]
    near = pose[elbow] + (pose[wrist] - pose[elbow]) * 0.5  # half the forearm
    (warning,) = check_keyframes(keys((0, {"right_elbow": pose[elbow].tolist(), "right_wrist": near.tolist()})),
                                 SKELETON, FPS)  # fmt: skip
    assert warning.kind == "reach" and {warning.joint, warning.other_joint} == {"right_elbow", "right_wrist"}
    assert "nearer" in warning.message


def test_frames_past_the_length_and_a_bad_fps_are_refused():
    one = keys((50, {"pelvis": [0, 0.9, 0]}))
    with pytest.raises(InputError, match="50"):
        check_keyframes(one, SKELETON, FPS, length=40)
    with pytest.raises(InputError, match="fps"):
        check_keyframes(one, SKELETON, float("nan"))


def test_warnings_are_json():
    (warning,) = check_keyframes(keys((0, {"pelvis": [0, 0.9, 0]}), (1, {"pelvis": [5, 0.9, 0]})), SKELETON, FPS)
    data = warning.to_dict()
    assert data["kind"] == "speed" and data["joint"] == "pelvis" and data["frame"] == 1 and data["other_frame"] == 0
    assert data["excess"] == pytest.approx(data["value"] - data["limit"]) and data["message"] == warning.describe()


@st.composite
def key_sets(draw):
    """(keyframes, the (frame, joint) keys moved out of reach): random FK poses one second apart, their
    toes no lower than the floor, each frame keying a random subset with a joint of the legs (so the
    floor under the feet is known) and a second joint; some frames get one joint moved beyond the bones'
    reach from another one keyed there."""
    count = draw(st.integers(1, 5))
    seed = draw(st.integers(0, 2**31 - 1))
    generator = torch.Generator().manual_seed(seed)
    local = random_rotations(generator, (count, NUM_JOINTS), 1.2)
    root = torch.zeros(count, 3, dtype=torch.float64)
    root[:, 0] = torch.arange(count, dtype=torch.float64) * 0.8  # walking pace
    poses = forward_kinematics(local, root, SKELETON.tensor()).numpy()
    poses[..., 1] -= poses[..., 1].min(axis=1, keepdims=True)
    rng = np.random.default_rng(seed)
    lengths = chain_lengths(SKELETON)
    mask = rng.random((count, NUM_JOINTS)) < draw(st.floats(0.1, 0.9))
    mask[np.arange(count), rng.choice(LEG_JOINTS, count)] = True
    moved = set()
    for row in range(count):
        keyed = np.flatnonzero(mask[row])
        if len(keyed) < 2:
            mask[row, (keyed[0] + 1 + rng.integers(NUM_JOINTS - 1)) % NUM_JOINTS] = True
            keyed = np.flatnonzero(mask[row])
        if draw(st.booleans()):
            joint, anchor = rng.choice(keyed, 2, replace=False)
            direction = np.array([rng.normal(), abs(rng.normal()) + 0.1, rng.normal()])
            direction /= np.linalg.norm(direction)
            extra = draw(st.floats(0.05, 0.8))
            poses[row, joint] = poses[row, anchor] + direction * (lengths[joint, anchor] + extra)
            moved.add((20 * row, int(joint)))
    frames = 20 * np.arange(count)
    return Keyframes(frames, poses, mask), moved


@pytest.mark.slow
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(key_sets())
def test_the_check_warns_exactly_about_the_keys_moved_out_of_reach(case):
    keyframes, moved = case
    warnings = check_keyframes(keyframes, SKELETON, FPS, int(keyframes.frames.max()) + 1)
    joint_index = JOINT_INDEX
    for warning in warnings:
        assert warning.kind == "reach", warning.message
        named = {(warning.frame, joint_index[warning.joint]), (warning.other_frame, joint_index[warning.other_joint])}
        assert named & moved, warning.message
    assert {frame for frame, _ in moved} == {warning.frame for warning in warnings}


@pytest.mark.slow
def test_generate_warns_then_strict_refuses_in_one_line(tmp_path, tiny_model, capsys):
    import json

    from keytween.cli import main

    data = {"fps": 20, "length": 30, "text": "a person walks",
            "keyframes": [{"frame": 10, "joints": {"pelvis": [0, 0.9, 0]}},
                          {"frame": 11, "joints": {"pelvis": [0, 0.9, 5.0]}}]}  # fmt: skip
    path = tmp_path / "k.json"
    path.write_text(json.dumps(data))
    common = ["generate", "--keyframes", str(path), "--model", str(tiny_model), "--steps", "2", "--video", "none"]
    assert main([*common, "--quiet", "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert "warning: keyframes at frames 10 and 11: pelvis" in err
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    (warning,) = report["keyframe_warnings"]
    assert (warning["kind"], warning["joint"], warning["frame"], warning["other_frame"]) == ("speed", "pelvis", 11, 10)
    assert main([*common, "--quiet", "--strict", "--out", str(tmp_path / "strict")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "implausible keys (--strict)" in err[0] and "pelvis" in err[0]
    assert not (tmp_path / "strict").exists()


def test_a_key_kilometres_away_is_refused_in_one_line():
    from keytween.keyframe_file import parse_keyframes

    with pytest.raises(InputError, match="beyond the limit"):
        parse_keyframes({"keyframes": [{"frame": 0, "joints": {"pelvis": [0, 1e300, 0]}}]})
    with pytest.raises(InputError, match="beyond"):
        check_keyframes(keys((0, {"pelvis": [0, 0.9, 0]}), (1, {"pelvis": [1e200, 0.9, 0]})), SKELETON, FPS)


@pytest.mark.slow  # 60 solves of drawn key sets: about 18 s
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(key_sets())
def test_the_policy_misses_the_lower_ranked_key_of_each_conflict_and_keeps_the_rest(case):
    """keytween.solve.plausible over random key sets with keys moved out of reach: the keys of no conflict
    are kept exactly; of each conflict the key in conflict with the most others, else the lower-ranked one
    (pelvis > feet > hands > others; of one rank the later joint), is moved, into reach; every warning
    says which key is missed and by how much; the plan is a function of the keys alone."""
    from keytween.solve.plausible import PRIORITY, check_keys, plausible_keys

    keyframes, _ = case
    plan = plausible_keys(keyframes, SKELETON, FPS)
    again = plausible_keys(keyframes, SKELETON, FPS)
    assert np.array_equal(plan.keyframes.positions, again.keyframes.positions) and plan.moves == again.moves
    moved = {(m.frame, m.joint) for m in plan.moves}
    warnings = check_keys(keyframes, SKELETON, FPS, int(keyframes.frames.max()) + 1, policy=True)
    named = set()
    for warning in warnings:
        pair = {(warning.frame, JOINT_INDEX[warning.joint]), (warning.other_frame, JOINT_INDEX[warning.other_joint])}
        named |= pair
        missed = (warning.missed_frame, JOINT_INDEX[warning.missed_joint])
        assert missed in moved and missed in pair, warning.message
        (kept,) = pair - {missed}
        move = plan.move_at(missed[1], missed[0])
        if (move.other_frame, move.other_joint) == kept:  # moved for this conflict (not another of its joint's)
            ranked = (PRIORITY[missed[1]], missed[1]) > (PRIORITY[kept[1]], kept[1])
            assert ranked or "in conflict with" in warning.message, warning.message
        assert warning.missed_by == pytest.approx(move.distance) and f"missed by {100 * move.distance:.1f} cm" in (
            warning.message
        )
    assert moved <= named
    for row, frame in enumerate(keyframes.frames):
        for joint in np.flatnonzero(keyframes.joint_mask[row]):
            if (int(frame), int(joint)) not in moved:
                assert np.array_equal(plan.keyframes.positions[row, joint], keyframes.positions[row, joint])
    assert [w for w in check_keyframes(plan.keyframes, SKELETON, FPS) if w.kind == "reach"] == []


def test_each_kind_of_implausible_key_is_moved_to_where_a_grounded_body_meets_it():
    from keytween.solve.plausible import KeysConfig, check_keys, plausible_keys

    TIPTOE, REACH_SHARE = KeysConfig().tiptoe, KeysConfig().reach_share

    flat, _ = height_bounds(SKELETON)
    pelvis = [0.0, 0.9, 0.0]
    reach = chain_lengths(SKELETON)[0, JOINT_INDEX["right_wrist"]]
    cases = {
        # A wrist at 3 m: lowered onto what a body on the balls of its feet reaches; kept for a jump.
        "height": (keys((10, {"right_wrist": [0.0, 3.0, 0.0]})), ("right_wrist", 10), [0.0, flat[21] + TIPTOE, 0.0]),
        "floor": (keys((10, {"left_foot": [0.1, -0.15, 0.5]})), ("left_foot", 10), [0.1, 0.0, 0.5]),
        # The pelvis 5 m in a frame: the later key, to what 6 m/s covers in 0.05 s (a margin under it).
        "speed": (keys((10, {"pelvis": pelvis}), (11, {"pelvis": [0.0, 0.9, 5.0]})), ("pelvis", 11),
                  [0.0, 0.9, 6.0 * 0.05 * 0.98]),
        # A wrist beyond the arm from the pelvis at its frame: the wrist, onto the arm's reach.
        "reach": (keys((10, {"pelvis": pelvis, "right_wrist": [-1.5, 0.9, 0.0]})), ("right_wrist", 10),
                  [-reach * (1 - REACH_SHARE), 0.9, 0.0]),
    }  # fmt: skip
    for kind, (keyframes, (joint, frame), where) in cases.items():
        plan = plausible_keys(keyframes, SKELETON, FPS)
        (move,) = plan.moves
        assert (move.joint, move.frame, move.kind) == (JOINT_INDEX[joint], frame, kind)
        assert np.allclose(move.met, where, atol=1e-9), (kind, move.met)
        # Left: at most a key on the balls of the feet (the check says tiptoe from its flat-footed reach).
        left = check_keyframes(plan.keyframes, SKELETON, FPS)
        assert all(w.kind == "height" and w.value <= w.limit + TIPTOE + 1e-9 for w in left), kind
        (warning,) = [w for w in check_keys(keyframes, SKELETON, FPS, policy=True) if w.kind == kind]
        assert (warning.missed_joint, warning.missed_frame) == (joint, frame)
        assert f"{joint} at frame {frame} is missed by {100 * move.distance:.1f} cm" in warning.message
    jumping = cases["height"][0]
    assert plausible_keys(jumping, SKELETON, FPS, jump=True).moves == ()
    (warning,) = check_keys(jumping, SKELETON, FPS, text="a person jumps up", policy=True)
    assert warning.missed_joint is None and "kept: the prompt asks for a jump" in warning.message
    (warning,) = check_keys(jumping, SKELETON, FPS, text="a person jumps up", policy=False)
    assert warning.missed_joint is None and "missed" not in warning.message


def test_a_pelvis_and_a_wrist_out_of_each_others_reach_miss_the_wrist_whatever_the_order():
    """The issue's conflict: an unreachable wrist and pelvis; the pelvis is kept, keyed first or second."""
    from keytween.solve.plausible import check_keys, plausible_keys

    wrist_first = keys((10, {"right_wrist": [0.0, 1.0, 3.0]}), (11, {"pelvis": [0.0, 0.9, 0.0]}))
    pelvis_first = keys((10, {"pelvis": [0.0, 0.9, 0.0]}), (11, {"right_wrist": [0.0, 1.0, 3.0]}))
    for keyframes, frame in ((wrist_first, 10), (pelvis_first, 11)):
        (move,) = plausible_keys(keyframes, SKELETON, FPS).moves
        assert (move.joint, move.frame) == (JOINT_INDEX["right_wrist"], frame)
        (warning,) = check_keys(keyframes, SKELETON, FPS, policy=True)
        assert {warning.joint, warning.other_joint} == {"pelvis", "right_wrist"}
        assert warning.missed_joint == "right_wrist" and "the key kept: pelvis" in warning.message
