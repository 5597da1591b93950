"""Kinematic metrics on hand-made motions whose answers are known."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from keytween.errors import InputError
from keytween.metrics import (
    foot_contact_trace,
    jitter,
    keyframe_distances,
    keyframe_error,
    kpe,
    kre,
    max_keyframe_error,
    skating_ratio,
    window_frames,
)
from keytween.metrics_embedding import diversity, multimodality
from keytween.motion import Keyframes
from keytween.skeleton import NUM_JOINTS, TOE_JOINTS

LEFT_TOE, RIGHT_TOE = TOE_JOINTS


def standing(frames: int) -> np.ndarray:
    """A still pose (frames, 22, 3): body joints 1 m up, both toes on the ground 0.2 m apart."""
    pose = np.zeros((NUM_JOINTS, 3))
    pose[:, 1] = 1.0
    pose[:, 0] = np.linspace(-0.2, 0.2, NUM_JOINTS)
    pose[LEFT_TOE] = (0.1, 0.0, 0.0)
    pose[RIGHT_TOE] = (-0.1, 0.0, 0.0)
    return np.repeat(pose[None], frames, axis=0)


def sliding(frames: int, fps: float, speed: float, height: float = 0.0, both: bool = False) -> np.ndarray:
    """The standing pose with the left toe (or both toes) gliding along +Z at `speed` m/s, `height` m up."""
    joints = standing(frames)
    times = np.arange(frames) / fps
    for toe in TOE_JOINTS if both else (LEFT_TOE,):
        joints[:, toe, 2] = speed * times
        joints[:, toe, 1] = height
    return joints


# ------------------------------------------------------------------------------------ foot skating
@pytest.mark.parametrize("window_s", [0.0, 0.25])
def test_standing_still_has_no_skating_and_no_jitter(window_s):
    joints = standing(40)
    assert skating_ratio(joints, 20, window_s=window_s) == 0.0
    assert jitter(joints, 20) == 0.0


@pytest.mark.parametrize("edges", ["shrink", "zeros"])
@pytest.mark.parametrize("window_s", [0.0, 0.25])
def test_a_toe_sliding_on_the_ground_at_1_m_s_skates_every_step(window_s, edges):
    assert skating_ratio(sliding(40, 20, 1.0), 20, window_s=window_s, edges=edges) == 1.0
    assert skating_ratio(sliding(40, 20, 1.0, both=True), 20, window_s=window_s, edges=edges) == 1.0


def test_a_lifted_toe_or_a_slow_toe_does_not_skate():
    assert skating_ratio(sliding(40, 20, 1.0, height=0.1), 20) == 0.0
    assert skating_ratio(sliding(40, 20, 0.3), 20) == 0.0
    assert skating_ratio(sliding(40, 20, 0.3), 20, window_s=0) == 0.0


def test_height_must_be_below_the_threshold_in_both_frames_of_a_step():
    joints = sliding(21, 20, 1.0)
    joints[10:, LEFT_TOE, 1] = 0.1  # lifted from frame 10: steps 0..8 stay on the ground
    trace = foot_contact_trace(joints, 20, window_s=0)
    assert trace.contact[:, 0].tolist() == [True] * 9 + [False] * 11
    assert skating_ratio(joints, 20, window_s=0) == pytest.approx(9 / 20)


def test_either_foot_skating_counts_a_step_once():
    joints = sliding(21, 20, 1.0, both=True)
    joints[11:, RIGHT_TOE, 1] = 0.1  # right toe leaves at frame 11: the left one still skates
    trace = foot_contact_trace(joints, 20)
    assert trace.skating[:, 1].sum() == 10 and trace.skating[:, 0].all()
    assert trace.ratio == 1.0 == skating_ratio(joints, 20)


def test_the_averaged_variant_ignores_a_one_frame_slip():
    joints = standing(41)
    joints[20, LEFT_TOE, 0] += 0.05  # out and back in one frame: two steps of 1 m/s
    assert skating_ratio(joints, 20, window_s=0) == pytest.approx(2 / 40)
    trace = foot_contact_trace(joints, 20)
    assert trace.mean_speeds[19:21, 0] == pytest.approx([0.4, 0.4])  # 2 m/s over 5 steps
    assert skating_ratio(joints, 20) == 0.0


def test_the_window_is_a_duration():
    assert [window_frames(fps) for fps in (20, 30, 40, 60)] == [5, 7, 11, 15]
    assert window_frames(20, 0) == 1 and window_frames(1, 0.25) == 1


def test_zero_padded_edges_reproduce_the_field_and_shrinking_edges_do_not_bias_the_ends():
    joints = sliding(41, 20, 0.6)  # 40 steps at 0.6 m/s
    assert skating_ratio(joints, 20) == 1.0
    # Zero padding: the end steps average 3/5 and 4/5 of 0.6 m/s, below 0.5 m/s: 2 steps at each end.
    assert skating_ratio(joints, 20, edges="zeros") == pytest.approx(36 / 40)
    trace = foot_contact_trace(joints, 20, edges="zeros")
    assert trace.mean_speeds[:3, 0] == pytest.approx([0.36, 0.48, 0.6])


def test_skating_is_the_same_at_20_and_40_fps():
    def half_slide(fps: float) -> np.ndarray:
        joints = sliding(int(2 * fps) + 1, fps, 1.0)  # 2 s, lifted after 1 s
        joints[int(fps) + 1 :, LEFT_TOE, 1] = 0.1
        return joints

    for window_s in (0.0, 0.25):
        assert skating_ratio(half_slide(20), 20, window_s=window_s) == pytest.approx(0.5)
        assert skating_ratio(half_slide(40), 40, window_s=window_s) == pytest.approx(0.5)


def test_foot_contact_trace_shapes_and_units():
    trace = foot_contact_trace(sliding(30, 30, 0.9, height=0.02), 30)
    assert trace.heights.shape == (30, 2) and trace.speeds.shape == (29, 2)
    assert trace.mean_speeds.shape == trace.contact.shape == trace.skating.shape == (29, 2)
    assert trace.times[-1] == pytest.approx(29 / 30) and trace.window_frames == 7
    assert trace.heights[:, 0] == pytest.approx(0.02) and trace.speeds[:, 0] == pytest.approx(0.9)
    assert trace.speeds[:, 1] == pytest.approx(0.0) and trace.skating_steps.all()


def test_skating_per_clip_for_batches_lists_and_tensors():
    batch = np.stack([standing(40), sliding(40, 20, 1.0)])
    assert skating_ratio(batch, 20).tolist() == [0.0, 1.0]
    assert skating_ratio([standing(10), sliding(50, 20, 1.0)], 20).tolist() == [0.0, 1.0]
    assert skating_ratio(torch.from_numpy(batch).float().requires_grad_(), 20).tolist() == [0.0, 1.0]
    assert isinstance(skating_ratio(batch[1], 20), float)


# ------------------------------------------------------------------------------------------ jitter
@pytest.mark.parametrize("fps", [20, 40])
def test_jitter_of_a_cubic_is_its_third_derivative(fps):
    a = 0.7  # p(t) = a t^3 along x for every joint: p''' = 6a
    times = np.arange(int(2 * fps)) / fps
    joints = standing(len(times))
    joints[:, :, 0] += a * times[:, None] ** 3
    assert jitter(joints, fps) == pytest.approx(6 * a, rel=1e-6)


def test_jitter_of_a_straight_line_or_a_parabola_is_zero_and_is_per_clip():
    times = np.arange(30) / 20
    line, parabola = standing(30), standing(30)
    line[:, :, 2] += 1.3 * times[:, None]
    parabola[:, :, 1] += 2.0 * times[:, None] ** 2
    assert jitter(line, 20) == pytest.approx(0.0, abs=1e-9)
    assert jitter(np.stack([line, parabola]), 20) == pytest.approx([0.0, 0.0], abs=1e-9)


def test_jitter_of_one_spike():
    joints = standing(10)
    joints[5, 3, 0] += 0.01  # one joint jumps 1 cm for one frame: differences 1, -3, 3, -1
    expected = 0.01 * (1 + 3 + 3 + 1) * 20**3 / (7 * NUM_JOINTS)
    assert jitter(joints, 20) == pytest.approx(expected)


# --------------------------------------------------------------------------------- keyframe errors
def full_keyframes(joints: np.ndarray, frames: list[int], offset=(0.0, 0.0, 0.0), joint_ids=None) -> Keyframes:
    """Keyframes pinning the given joints of the clip at the frames, moved by offset."""
    kf = Keyframes.from_joints(joints, frames, joint_ids)
    return Keyframes(kf.frames, kf.positions + np.asarray(offset), kf.joint_mask)


def test_exactly_met_keyframes_have_zero_error():
    joints = sliding(40, 20, 1.0)
    kf = full_keyframes(joints, [0, 10, 39])
    for metric in (keyframe_error, max_keyframe_error, kpe, kre):
        assert metric(joints, kf) == 0.0
    assert keyframe_distances(joints, kf).shape == (3 * NUM_JOINTS,)


def test_keyframes_offset_by_3_4_0_cm_have_an_error_of_5_cm():
    joints = sliding(40, 20, 1.0)
    kf = full_keyframes(joints, [0, 10, 39], offset=(0.03, 0.04, 0.0))
    assert keyframe_error(joints, kf) == pytest.approx(0.05)
    assert max_keyframe_error(joints, kf) == pytest.approx(0.05)
    assert keyframe_distances(joints, kf) == pytest.approx(np.full(3 * NUM_JOINTS, 0.05))


def test_kpe_removes_a_root_translation_that_kre_reports():
    joints = sliding(40, 20, 1.0)
    kf = full_keyframes(joints, [5, 25], offset=(0.03, 0.0, -0.04))
    assert kpe(joints, kf) == pytest.approx(0.0, abs=1e-12)
    assert kre(joints, kf) == pytest.approx(0.05)
    assert keyframe_error(joints, kf) == pytest.approx(0.05)


def test_kpe_measures_the_pose_once_the_root_is_aligned():
    joints = standing(20)
    target = joints.copy()
    target[:, 0] += (0.0, 0.0, 0.1)  # root off by 10 cm
    target[:, 20] += (0.0, 0.05, 0.0)  # left wrist off by 5 cm in world space
    kf = Keyframes.from_joints(target, [3], [0, 20])
    assert kre(joints, kf) == pytest.approx(0.1)
    assert kpe(joints, kf) == pytest.approx(math.hypot(0.05, 0.1))  # the wrist relative to the root
    assert keyframe_error(joints, kf) == pytest.approx((0.1 + 0.05) / 2)


def test_kpe_uses_world_positions_where_the_pelvis_is_not_pinned():
    joints = standing(20)
    target = joints + (0.03, 0.04, 0.0)
    kf = Keyframes.from_joints(target, [2, 8], [15, 20, 21])  # head and wrists, no pelvis
    assert kpe(joints, kf) == pytest.approx(0.05)
    assert kre(joints, kf) == 0.0  # no keyframe pins the pelvis


def test_no_constraints_give_zero():
    joints = standing(10)
    for metric in (keyframe_error, max_keyframe_error, kpe, kre):
        assert metric(joints, Keyframes.empty()) == 0.0
    assert keyframe_distances(joints, Keyframes.empty()).shape == (0,)


def test_keyframe_metrics_per_clip():
    clips = np.stack([standing(20), standing(20) + (0.0, 0.0, 0.05)])
    kf = Keyframes.from_joints(standing(20), [0, 19])
    assert keyframe_error(clips, kf) == pytest.approx([0.0, 0.05])
    assert keyframe_error(clips, [kf, Keyframes.empty()]) == pytest.approx([0.0, 0.0])
    assert kre([clips[1], standing(30)], kf) == pytest.approx([0.05, 0.0])
    assert keyframe_error(torch.from_numpy(clips[1]), kf) == pytest.approx(0.05)


@settings(max_examples=50, deadline=None)
@given(
    frames=st.integers(1, 12),
    seed=st.integers(0, 2**32 - 1),
    noise=hnp.arrays(np.float64, (12, NUM_JOINTS, 3), elements=st.floats(-5, 5)),
)
def test_keyframe_error_ignores_unconstrained_entries(frames, seed, noise):
    rng = np.random.default_rng(seed)
    joints = rng.normal(size=(frames, NUM_JOINTS, 3))
    keyframed = np.flatnonzero(rng.random(frames) < 0.5)
    mask = rng.random((len(keyframed), NUM_JOINTS)) < 0.3
    kf = Keyframes(keyframed, rng.normal(size=(len(keyframed), NUM_JOINTS, 3)), mask)
    dense_mask = kf.dense(frames)[1]
    changed = np.where(dense_mask[..., None], joints, joints + noise[:frames])
    for metric in (keyframe_error, max_keyframe_error, kpe, kre):
        assert metric(changed, kf) == metric(joints, kf)


# --------------------------------------------------------------------------- diversity, multimodality
def test_diversity_of_identical_embeddings_is_zero():
    assert diversity(np.ones((400, 8))) == 0.0
    assert multimodality(np.ones((5, 20, 8))) == 0.0


def test_diversity_of_two_clusters():
    # Two points 3 apart; many copies of each. All distinct pairs: n*n cross pairs of n(2n - 1).
    n = 200
    clusters = np.concatenate([np.zeros((n, 4)), np.tile([[3.0, 0, 0, 0]], (n, 1))])
    assert diversity(clusters[[0, -1]], pairs=None) == pytest.approx(3.0)
    assert diversity(clusters, pairs=None) == pytest.approx(3.0 * n / (2 * n - 1))
    # Random pairs cross the clusters half the time: about 1.5 (sd about 0.09 for 300 pairs).
    assert diversity(clusters, rng=1) == pytest.approx(1.5, abs=0.3)
    assert diversity(clusters, rng=1) == diversity(clusters, rng=np.random.default_rng(1))
    assert diversity(2 * clusters, rng=5) == pytest.approx(2 * diversity(clusters, rng=5))


def test_multimodality_is_the_spread_within_each_text():
    # Texts far apart whose samples are equal: no spread. Then MDM's procedure by hand.
    assert multimodality(np.arange(4.0)[:, None, None] * np.ones((4, 12, 3)) * 100) == 0.0
    samples = np.random.default_rng(7).normal(size=(3, 12, 5))
    generator = np.random.default_rng(2)
    first, second = generator.choice(12, 10, replace=False), generator.choice(12, 10, replace=False)
    expected = np.linalg.norm(samples[:, first] - samples[:, second], axis=-1).mean()
    assert multimodality(samples, rng=2) == pytest.approx(expected)


# -------------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: skating_ratio(np.zeros((10, 21, 3)), 20), r"shape \(frames, 22, 3\)"),
        (lambda: jitter(np.zeros((10, 22)), 20), "shape"),
        (lambda: skating_ratio(np.full((10, 22, 3), np.nan), 20), "NaN"),
        (lambda: jitter(np.stack([standing(5), np.full((5, 22, 3), np.inf)]), 20), "NaN or infinite"),
        (lambda: skating_ratio(standing(10), 0), "fps must be a positive number"),
        (lambda: jitter(standing(10), -20), "fps must be a positive number"),
        (lambda: jitter(standing(10), float("nan")), "fps"),
        (lambda: skating_ratio(standing(1), 20), "at least 2"),
        (lambda: jitter(standing(3), 20), "jitter needs at least 4"),
        (lambda: jitter([standing(10), standing(3)], 20), r"joints\[1\] has 3 frame"),
        (lambda: jitter([], 20), "empty"),
        (lambda: skating_ratio(standing(10), 20, window_s=-1), "window_s"),
        (lambda: skating_ratio(standing(10), 20, edges="reflect"), "edges must be one of"),
        (lambda: skating_ratio(standing(10), 20, speed_threshold=float("nan")), "speed_threshold"),
        (lambda: foot_contact_trace(np.stack([standing(5)] * 2), 20), "one clip"),
        (lambda: keyframe_error(standing(10), Keyframes.from_joints(standing(20), [15])), "outside"),
        (lambda: keyframe_error(np.stack([standing(5)] * 3), [Keyframes.empty()] * 2), "2 Keyframes for 3"),
        (lambda: kpe(standing(5), np.zeros((1, 22, 3))), "keyframes must be a Keyframes"),
        (lambda: keyframe_distances(np.stack([standing(5)] * 2), Keyframes.empty()), "one clip"),
        (lambda: diversity(np.zeros((100, 4))), "300 pairs need at least 300 embeddings"),
        (lambda: diversity(np.zeros(10)), r"shape \(samples, dims\)"),
        (lambda: diversity(np.full((400, 2), np.nan)), "NaN"),
        (lambda: diversity(np.zeros((10, 2)), pairs=0), "pairs must be a positive whole number"),
        (lambda: diversity(np.zeros((1, 2)), pairs=None), "at least 2"),
        (lambda: multimodality(np.zeros((3, 5, 2))), "10 pairs need at least 10 samples per text"),
    ],
)
def test_bad_input_names_the_problem(call, message):
    with pytest.raises(InputError, match=message):
        call()


@pytest.mark.slow
@given(
    heights=st.lists(st.floats(-0.05, 0.2, allow_nan=False), min_size=1, max_size=40),
    other=st.floats(0.0, 0.3, allow_nan=False),
)
def test_feet_off_floor_counts_the_frames_with_neither_toe_near_the_floor(heights, other):
    # The left toe at `heights`, the right toe `other` higher: a frame is off the floor when the lower of
    # the two is more than 2 cm above it.
    from keytween.metrics import feet_off_floor

    joints = np.zeros((len(heights), 22, 3))
    joints[:, 10, 1] = heights
    joints[:, 11, 1] = np.asarray(heights) + other
    expected = np.mean(np.asarray(heights) > 0.02)
    assert feet_off_floor(joints) == pytest.approx(expected)
    assert feet_off_floor(joints, floor=1.0) == 0.0
    assert feet_off_floor(np.stack([joints, joints])).tolist() == pytest.approx([expected, expected])


def test_foot_slides_count_the_way_a_toe_slides_on_the_floor_not_a_swing_above_it():
    from keytween.metrics import foot_slides
    from keytween.skeleton import Skeleton

    # The left toe slides 20 cm in 10 frames on the floor, lifts 3 cm (a swing just above the floor) and
    # moves 50 cm, then stands; the right toe stands still on the floor throughout.
    rest = Skeleton.default().rest_pose()
    clip = np.repeat((rest - [0.0, rest[:, 1].min(), 0.0])[None], 40, axis=0)
    left = clip[:, 10].copy()
    left[:11, 2] += np.linspace(0.0, 0.2, 11)
    left[11:21, 1] += 0.03
    left[11:21, 2] += 0.2 + np.linspace(0.05, 0.5, 10)
    left[21:, 2] += 0.7
    clip[:, 10] = left
    slides = foot_slides(clip, 20.0)
    assert slides.longest == pytest.approx(0.2)
    on_floor_speeds = np.r_[np.full(10, 0.02 * 20.0), np.zeros(19 + 39)]
    assert slides.median == pytest.approx(np.median(on_floor_speeds))
    assert slides.p90 == pytest.approx(np.percentile(on_floor_speeds, 90))
    still = np.repeat(clip[:1], 10, axis=0)
    assert foot_slides(still, 20.0) == type(slides)(0.0, 0.0, 0.0)
