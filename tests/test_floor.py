"""The interpolation floor (keytween.pipeline.floor): with full-pose keys, each sample is the model's take
or, where that met the keys held out of a second pass less closely, the interpolation of the keys, made
skeletal and planted where the take stood its feet; keys exact either way, the choice the same for the
same seed."""

from __future__ import annotations

import json

import numpy as np
import pytest
import roma
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import walking_clip
from keytween.interpolation import slerp_interpolation
from keytween.metrics import bone_length_deviation, foot_glide, max_keyframe_error
from keytween.motion import Keyframes
from keytween.pipeline import MotionGenerator
from keytween.pipeline.floor import (
    FLOOR_GLIDE_CM_S,
    WRISTS,
    FloorCheck,
    WristCheck,
    held_out,
    interpolation_fallback,
    pose_error_cm,
    reach_wrists,
    wrist_paths,
    wrist_plan,
)
from keytween.sampling import SamplingConfig
from keytween.skeleton import JOINT_INDEX, NUM_JOINTS, Skeleton, forward_kinematics, inverse_kinematics, standing_height
from keytween.solve import SolveConfig, solve

LENGTH = 60
CLIP = walking_clip(frames=LENGTH, seed=3, turn=1.0)


def gesture() -> np.ndarray:
    """Both arms raised sideways over the clip while the body stands: the interpolation of its end poses, so
    interpolation meets any of its poses (a model only roughly)."""
    local = torch.eye(3, dtype=torch.float64).repeat(2, NUM_JOINTS, 1, 1)
    raised = roma.rotvec_to_rotmat(torch.tensor([[0.0, 0.0, -1.2], [0.0, 0.0, 1.2]], dtype=torch.float64))
    local[1, JOINT_INDEX["left_shoulder"]], local[1, JOINT_INDEX["right_shoulder"]] = raised[0], raised[1]
    root = torch.tensor([[0.0, standing_height(), 0.0]] * 2, dtype=torch.float64)
    poses = forward_kinematics(local, root).numpy()
    ends = np.repeat(poses[:1], LENGTH, axis=0)
    ends[-1] = poses[1]
    return slerp_interpolation(Keyframes.from_joints(ends, [0, LENGTH - 1]), LENGTH)


@pytest.fixture(scope="module")
def generator(tiny_model):
    return MotionGenerator(tiny_model)


@settings(max_examples=60, deadline=None)
@given(frames=st.sets(st.integers(0, LENGTH - 1), min_size=1, max_size=10), partial=st.booleans())
def test_the_check_holds_out_every_other_key_between_the_first_and_the_last(frames, partial):
    keys = Keyframes.from_joints(CLIP, sorted(frames))
    if partial:
        keys.joint_mask[len(keys) // 2, 5] = False
    plan = held_out(keys)
    if partial or len(frames) < 3:
        assert plan is None
        return
    kept, held = plan
    ordered = sorted(frames)
    assert list(held) == ordered[1:-1][0::2]
    assert sorted(kept.frames.tolist() + held.tolist()) == ordered
    assert kept.frames.min() == ordered[0] and kept.frames.max() == ordered[-1]  # the ends stay keyed
    assert np.array_equal(kept.positions, CLIP[kept.frames])


def test_a_fallback_whose_feet_glide_is_never_chosen():
    closer = FloorCheck((20,), model_cm=9.0, interpolation_cm=2.0, interpolation_glide_cm_s=1.0)
    gliding = FloorCheck((20,), model_cm=9.0, interpolation_cm=2.0, interpolation_glide_cm_s=FLOOR_GLIDE_CM_S + 0.1)
    farther = FloorCheck((20,), model_cm=2.0, interpolation_cm=9.0, interpolation_glide_cm_s=0.0)
    assert [c.chosen for c in (closer, gliding, farther)] == ["interpolation", "model", "model"]


def test_the_pose_error_is_zero_on_the_keys_wherever_the_body_stands():
    keys = Keyframes.from_joints(CLIP, [0, 20, 40, 59])
    frames = np.array([20, 40])
    moved = CLIP + np.array([1.5, 0.2, -3.0])
    assert pose_error_cm(np.stack([CLIP, moved]), keys, frames) == pytest.approx([0.0, 0.0], abs=1e-9)
    bent = CLIP.copy()
    bent[20, 20] += [0.0, 0.22, 0.0]  # one wrist 22 cm up at one held frame: 1 cm over 22 joints and 2 frames
    assert pose_error_cm(bent[None], keys, frames)[0] == pytest.approx(22.0 / 44, rel=1e-6)


def test_a_gesture_the_model_misses_is_given_the_interpolation_of_its_keys(generator):
    keys = Keyframes.from_joints(gesture(), [0, 20, 40, 59])
    sampling = SamplingConfig(steps=4)
    result = generator.generate("a person walks", keys, LENGTH, num_samples=3, seed=5, sampling=sampling)
    alone = generator.generate(
        "a person walks", keys, LENGTH, num_samples=3, seed=5, sampling=sampling, interpolation_floor=False
    )
    assert alone.info.floor == ()
    assert [check.held_frames for check in result.info.floor] == [(20,)] * 3
    skeleton = alone.motions[0].skeleton
    assert all(check.interpolation_cm < 1.0 < check.model_cm for check in result.info.floor)
    assert any(check.chosen == "interpolation" for check in result.info.floor)
    for motion, own, check in zip(result.motions, alone.motions, result.info.floor, strict=True):
        # The fallback is planted where this sample's own take stood its feet.
        interpolated = interpolation_fallback(keys, LENGTH, 20.0, skeleton, own.contacts[None]).joints[0]
        expected = own.joints if check.chosen == "model" else interpolated
        np.testing.assert_allclose(motion.joints, expected, atol=1e-9)
        assert max_keyframe_error(motion.joints, keys) < 1e-4
        assert bone_length_deviation(motion.joints) < 1e-6
        assert motion.skeleton is not None and motion.text == "a person walks"


def test_a_model_that_meets_the_held_out_keys_keeps_its_take(generator):
    """The floor keeps every sample whose check pass met the held-out keys more closely than interpolation."""
    keys = Keyframes.from_joints(CLIP, [0, 20, 40, 59])
    plan = held_out(keys)
    result = generator.generate("a person walks", keys, LENGTH, num_samples=2, seed=1, interpolation_floor=False)
    perfect = [type(m)(CLIP, m.fps, m.text, keys) for m in result.motions]  # met the held-out key exactly
    before = list(result.motions)
    motions, misses, checks = generator._interpolation_floor(before, result.info.misses, perfect, keys, plan)
    assert [check.chosen for check in checks] == ["model", "model"]
    assert all(check.model_cm < 1e-3 < check.interpolation_cm for check in checks)
    assert motions == list(result.motions) and misses == result.info.misses


def test_partial_keys_without_a_wrist_and_the_raw_output_skip_the_check(generator):
    partial = Keyframes.from_joints(CLIP, [0, 20, 40, 59], joint_ids=[0, 7, 8])
    assert generator.generate("a person walks", partial, LENGTH, sampling=SamplingConfig(steps=2)).info.floor == ()
    full = Keyframes.from_joints(CLIP, [0, 20, 40, 59])
    raw = generator.generate("a person walks", full, LENGTH, sampling=SamplingConfig(steps=2), skeleton_solve=None)
    assert raw.info.floor == ()


def test_the_report_and_the_command_line_say_what_each_sample_got(tiny_model, tmp_path, capsys):
    from keytween.cli import main
    from keytween.keyframe_file import save_keyframes

    keys = Keyframes.from_joints(CLIP, [0, 20, 40, 59])
    path = save_keyframes(tmp_path / "keys.json", keys, LENGTH, 20.0, "a person walks")
    common = ["generate", "--keyframes", str(path), "--model", str(tiny_model), "--steps", "2", "--video", "none"]
    assert main([*common, "--samples", "2", "--out", str(tmp_path / "on")]) == 0
    said = capsys.readouterr().out
    report = json.loads((tmp_path / "on" / "report.json").read_text())
    checks = report["interpolation_floor"]
    assert [check["held_frames"] for check in checks] == [[20], [20]]
    for number, check in enumerate(checks):
        again = FloorCheck((20,), check["model_cm"], check["interpolation_cm"], check["interpolation_glide_cm_s"])
        assert check["chosen"] == again.chosen
        assert (f"interpolation floor: sample {number}:" in said) == (check["chosen"] == "interpolation")
    assert main([*common, "--no-interpolation-floor", "--out", str(tmp_path / "off")]) == 0
    assert json.loads((tmp_path / "off" / "report.json").read_text())["interpolation_floor"] == []


def test_the_same_seed_makes_the_same_choice_and_the_same_motions(generator):
    keys = Keyframes.from_joints(gesture(), [0, 20, 40, 59])
    sampling = SamplingConfig(steps=3)
    runs = [generator.generate("a person waves", keys, LENGTH, num_samples=2, seed=11, sampling=sampling) for _ in "ab"]
    assert runs[0].info.floor == runs[1].info.floor
    for first, second in zip(runs[0].motions, runs[1].motions, strict=True):
        np.testing.assert_array_equal(first.joints, second.joints)
        assert max_keyframe_error(first.joints, keys) < 1e-4


def test_the_fallback_steps_where_the_take_stood_its_feet():
    """Interpolating a walk's keys 2 s apart slides the feet along the floor; planted where a take (here the
    clip's own solve) stood them, with the swings between re-timed, they slide far less, every key met."""
    clip = walking_clip(frames=121, seed=2, turn=0.5)
    keys = Keyframes.from_joints(clip, [0, 40, 80, 120])
    take = solve(clip, 20.0, None, None, None, SolveConfig()).contacts
    assert take.any(axis=0).all()
    stepping = interpolation_fallback(keys, 121, 20.0, None, take[None])
    alone = interpolation_fallback(keys, 121, 20.0, None, np.zeros((1, 121, 4), bool))
    raw = foot_glide(slerp_interpolation(keys, 121), 20.0)
    assert foot_glide(stepping.joints[0], 20.0) < 0.5 * min(raw, foot_glide(alone.joints[0], 20.0))
    for result in (stepping, alone):
        assert max_keyframe_error(result.joints[0], keys) < 1e-4
        assert bone_length_deviation(result.joints[0]) < 1e-6


@settings(max_examples=12, deadline=None)
@given(
    frames=st.sets(st.integers(0, LENGTH - 1), min_size=2, max_size=6),
    contacts=st.lists(st.booleans(), min_size=4 * LENGTH, max_size=4 * LENGTH),
)
def test_the_fallback_meets_every_key_whatever_the_take_stood_on(frames, contacts):
    keys = Keyframes.from_joints(CLIP, sorted(frames))
    stood = np.asarray(contacts, bool).reshape(1, LENGTH, 4)
    result = interpolation_fallback(keys, LENGTH, 20.0, None, np.concatenate([stood, ~stood]))
    for joints in result.joints:
        assert max_keyframe_error(joints, keys) < 1e-4
        assert bone_length_deviation(joints) < 1e-6


def test_partial_keys_check_the_wrists_keyed_on_every_keyed_frame():
    wrists = Keyframes.from_joints(CLIP, [0, 20, 40, 59], joint_ids=[0, 20, 21])
    kept, held, named = wrist_plan(wrists)
    assert list(held) == [20] and list(kept.frames) == [0, 40, 59] and named == WRISTS
    assert np.array_equal(kept.joint_mask, wrists.joint_mask[[0, 2, 3]])
    one = Keyframes.from_joints(CLIP, [0, 20, 40, 59], joint_ids=[0, 21])
    assert wrist_plan(one)[2] == ("right_wrist",)
    assert wrist_plan(Keyframes.from_joints(CLIP, [0, 20, 40, 59], joint_ids=[0, 10])) is None  # no wrist
    assert wrist_plan(Keyframes.from_joints(CLIP, [0, 59], joint_ids=[0, 20, 21])) is None  # nothing to hold out
    assert wrist_plan(Keyframes.from_joints(CLIP, [0, 20, 40, 59])) is None  # full poses: held_out's


@settings(max_examples=40, deadline=None)
@given(
    direction=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 0.1),
    share=st.floats(0.05, 0.98),
)
def test_a_wrist_is_led_onto_any_point_its_arm_reaches_and_nothing_else_moves(direction, share):
    skeleton = Skeleton.from_joints(CLIP)
    offsets = torch.as_tensor(np.array(skeleton.offsets))
    local, root = inverse_kinematics(torch.as_tensor(CLIP, dtype=torch.float64), offsets)
    shoulder, elbow, wrist = (JOINT_INDEX[name] for name in ("left_shoulder", "left_elbow", "left_wrist"))
    lengths = skeleton.bone_lengths()
    arm = lengths[elbow] + lengths[wrist]
    toward = np.asarray(direction) / np.linalg.norm(direction)
    shortest = abs(lengths[elbow] - lengths[wrist])
    path = CLIP[:, shoulder] + (shortest + share * (arm - shortest)) * toward
    led = reach_wrists(local.numpy(), root.numpy(), skeleton, path[None], ("left_wrist",))
    joints = forward_kinematics(torch.as_tensor(led), root, offsets).numpy()
    np.testing.assert_allclose(joints[:, wrist], path, atol=1e-9)
    still = [j for j in range(NUM_JOINTS) if j not in (elbow, wrist)]
    np.testing.assert_allclose(joints[:, still], CLIP[:, still], atol=1e-9)
    # Where the path passes through the wrist already, the arm stays as it was.
    same = reach_wrists(local.numpy(), root.numpy(), skeleton, CLIP[None, :, wrist], ("left_wrist",))
    np.testing.assert_allclose(forward_kinematics(torch.as_tensor(same), root, offsets).numpy(), CLIP, atol=1e-9)


def test_wrists_the_line_meets_more_closely_are_led_along_it_and_every_key_is_met(generator):
    keys = Keyframes.from_joints(gesture(), [0, 20, 40, 59], joint_ids=[0, 20, 21])
    sampling = SamplingConfig(steps=4)
    result = generator.generate("a person waves", keys, LENGTH, num_samples=3, seed=5, sampling=sampling)
    alone = generator.generate(
        "a person waves", keys, LENGTH, num_samples=3, seed=5, sampling=sampling, interpolation_floor=False
    )
    assert alone.info.floor == () and len(result.info.floor) == 3
    paths = wrist_paths(keys, LENGTH, WRISTS)
    arms = [JOINT_INDEX[name] for name in ("left_elbow", "right_elbow", "left_wrist", "right_wrist")]
    body = [j for j in range(NUM_JOINTS) if j not in arms]
    led_any = False
    for motion, own, check in zip(result.motions, alone.motions, result.info.floor, strict=True):
        assert isinstance(check, WristCheck) and check.held_frames == (20,) and check.wrists == WRISTS
        assert max_keyframe_error(motion.joints, keys) < 1e-4
        assert bone_length_deviation(motion.joints) < 1e-5
        np.testing.assert_allclose(motion.joints[:, body], own.joints[:, body], atol=1e-5)
        for row, name in enumerate(WRISTS):
            wrist = JOINT_INDEX[name]
            if name in check.led:
                led_any = True
                reach = np.linalg.norm(
                    paths[row] - motion.joints[:, JOINT_INDEX[name.replace("wrist", "shoulder")]], axis=-1
                )
                within = reach < 0.95 * sum(motion.skeleton.bone_lengths()[[wrist, wrist - 2]])
                np.testing.assert_allclose(motion.joints[within, wrist], paths[row][within], atol=1e-4)
            else:
                np.testing.assert_allclose(motion.joints[:, wrist], own.joints[:, wrist], atol=1e-5)
    assert led_any  # the gesture's wrists: the tiny model misses them, the line between keys much less
