from functools import lru_cache

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import walking_clip
from keytween.conditioning import batch_feature_constraints, feature_constraints
from keytween.errors import InputError
from keytween.features import FEATURE_DIM, features_to_joints, joints_to_features, ric_slice
from keytween.keyframes import (
    END_EFFECTORS,
    PELVIS,
    KeyframeSelection,
    dense_range,
    keyframes_from_selection,
    sample_inbetween,
    sample_partial,
    sample_sparse,
    sample_training,
    selection_from_keyframes,
)
from keytween.motion import Keyframes
from keytween.skeleton import NUM_JOINTS

SAMPLERS = {
    "inbetween": sample_inbetween,
    "partial": sample_partial,
    "sparse": sample_sparse,
    "training": sample_training,
}
lengths = st.integers(2, 300)
seeds = st.integers(0, 2**32 - 1)
samplers = st.sampled_from(sorted(SAMPLERS))
fast = settings(max_examples=100, deadline=None)


@lru_cache(maxsize=1)
def ground_truth() -> tuple[np.ndarray, np.ndarray]:
    """A 301-frame clip and its 300 absolute-layout feature rows; any prefix is a valid clip too."""
    joints = walking_clip(301, seed=3, turn=4.0)
    return joints, joints_to_features(joints, "absolute")


def draw(name: str, length: int, seed: int) -> KeyframeSelection:
    return SAMPLERS[name](length, np.random.default_rng(seed))


def assert_well_formed(selection: KeyframeSelection, length: int) -> None:
    frames = selection.frames
    assert frames.dtype == np.int64
    assert np.all(np.diff(frames) > 0), "frames must be sorted and unique"
    assert np.all((frames >= 0) & (frames < length))
    assert selection.joint_mask.shape == (len(frames), NUM_JOINTS)
    assert selection.facing_mask.shape == (len(frames),)
    assert selection.joint_mask.any(axis=1).all() or not len(frames), "a keyframe pins at least one joint"
    full = selection.joint_mask.all(axis=1)
    assert selection.facing_mask[full].all(), "full-body keyframes pin the facing"


@pytest.mark.slow
@fast
@given(length=lengths, seed=seeds, name=samplers)
def test_samplers_give_sorted_unique_frames_inside_the_clip(length, seed, name):
    assert_well_formed(draw(name, length, seed), length)


@pytest.mark.slow
@fast
@given(length=lengths, seed=seeds, name=samplers)
def test_samplers_are_deterministic_per_seed(length, seed, name):
    first, second = draw(name, length, seed), draw(name, length, seed)
    np.testing.assert_array_equal(first.frames, second.frames)
    np.testing.assert_array_equal(first.joint_mask, second.joint_mask)
    np.testing.assert_array_equal(first.facing_mask, second.facing_mask)


@pytest.mark.slow
@fast
@given(length=lengths, seed=seeds, k=st.integers(0, 400))
def test_inbetween_holds_both_ends_and_k_middle_frames_full_body(length, seed, k):
    selection = sample_inbetween(length, np.random.default_rng(seed), k=k)
    assert_well_formed(selection, length)
    assert selection.frames[0] == 0 and selection.frames[-1] == length - 1
    assert len(selection) == 2 + min(k, length - 2)  # k is clamped to the middle frames there are
    assert selection.joint_mask.all() and selection.facing_mask.all()


@pytest.mark.slow
@fast
@given(length=lengths, seed=seeds, k=st.integers(0, 400))
def test_partial_always_pins_the_pelvis_and_some_end_effectors(length, seed, k):
    selection = sample_partial(length, np.random.default_rng(seed), k=k)
    assert_well_formed(selection, length)
    assert len(selection) == min(k, length)
    mask = selection.joint_mask
    assert mask[:, PELVIS].all()
    assert mask[:, list(END_EFFECTORS)].any(axis=1).all()
    others = [j for j in range(NUM_JOINTS) if j != PELVIS and j not in END_EFFECTORS]
    assert not mask[:, others].any()
    assert not selection.facing_mask.any()


@pytest.mark.slow
@fast
@given(length=lengths, seed=seeds, max_k=st.integers(0, 40))
def test_sparse_draws_at_most_max_k_frames(length, seed, max_k):
    selection = sample_sparse(length, np.random.default_rng(seed), max_k=max_k)
    assert_well_formed(selection, length)
    assert len(selection) <= min(max_k, length)


def test_sparse_covers_zero_to_twenty_keyframes_and_every_kind_of_subset():
    rng = np.random.default_rng(0)
    draws = [sample_sparse(60, rng) for _ in range(400)]
    assert {len(s) for s in draws} == set(range(21))
    masks = np.concatenate([s.joint_mask for s in draws])
    sizes = set(masks.sum(axis=1).tolist())
    assert NUM_JOINTS in sizes and 1 in sizes and len(sizes) > 15


@pytest.mark.slow
@fast
@given(length=lengths, seed=seeds, name=st.sampled_from(["partial", "sparse"]))
def test_k_zero_gives_empty_masks(length, seed, name):
    sampler = {"partial": sample_partial, "sparse": sample_sparse}[name]
    selection = sampler(length, np.random.default_rng(seed), k=0)
    assert len(selection) == 0
    features = np.random.default_rng(seed).standard_normal((length, FEATURE_DIM)).astype(np.float32)
    constraints, mask = feature_constraints(features, selection)
    assert not mask.any() and not constraints.any()


@pytest.mark.slow
@fast
@given(length=lengths, data=st.data())
def test_dense_range_pins_every_frame_of_the_range(length, data):
    start = data.draw(st.integers(0, length))
    end = data.draw(st.integers(start, length))
    selection = dense_range(length, start, end)
    np.testing.assert_array_equal(selection.frames, np.arange(start, end))
    assert selection.joint_mask.all() and selection.facing_mask.all()


@pytest.mark.slow
@fast
@given(length=lengths, seed=seeds, name=samplers)
def test_masks_pin_exactly_the_channels_of_the_selection(length, seed, name):
    selection = draw(name, length, seed)
    features = np.random.default_rng(seed).standard_normal((length, FEATURE_DIM)).astype(np.float32)
    constraints, mask = feature_constraints(features, selection)
    assert mask.shape == constraints.shape == (length, FEATURE_DIM)
    assert mask.dtype == constraints.dtype == np.float32
    assert set(np.unique(mask)) <= {0.0, 1.0}
    expected = np.zeros_like(mask)
    for row, frame in enumerate(selection.frames):
        pinned = selection.joint_mask[row]
        expected[frame, 0] = selection.facing_mask[row]
        expected[frame, 1:4] = pinned[PELVIS]
        for joint in range(1, NUM_JOINTS):
            expected[frame, ric_slice(joint)] = pinned[joint]
        ric_ones = mask[frame, 4:67].reshape(NUM_JOINTS - 1, 3).sum(axis=1)
        np.testing.assert_array_equal(ric_ones, 3 * pinned[1:])
    np.testing.assert_array_equal(mask, expected)
    assert not mask[:, 67:].any(), "rotations, velocities and contacts are never pinned"
    assert np.all(constraints[mask == 0] == 0)
    np.testing.assert_array_equal(constraints[mask == 1], features[mask == 1])


@pytest.mark.slow
@fast
@given(length=lengths, seed=seeds, name=samplers)
def test_constraints_and_world_keyframes_agree_at_every_pinned_joint(length, seed, name):
    joints, all_features = ground_truth()
    joints, features = joints[:length], all_features[:length]
    selection = draw(name, length, seed)
    keyframes = keyframes_from_selection(joints, selection)
    np.testing.assert_array_equal(keyframes.frames, selection.frames)
    np.testing.assert_array_equal(keyframes.joint_mask, selection.joint_mask)
    np.testing.assert_array_equal(keyframes.facing_mask, selection.facing_mask)
    constraints, mask = feature_constraints(features, selection)

    # The free entries hold anything (noise), except the yaw and root x, z where free: those come from
    # the current estimate (here the truth), as the sampler supplies the facing of x0-hat.
    noise = np.random.default_rng(seed).standard_normal(features.shape).astype(np.float32)
    filled = noise.copy()
    filled[:, 0:3] = features[:, 0:3]
    decoded = features_to_joints(mask * constraints + (1 - mask) * filled, "absolute")
    rows, pinned = np.nonzero(keyframes.joint_mask)
    np.testing.assert_allclose(decoded[keyframes.frames[rows], pinned], keyframes.positions[rows, pinned], atol=1e-4)

    # Where both the pelvis and the facing are pinned, the pinned joints need nothing else at all.
    decoded_from_noise = features_to_joints(mask * constraints + (1 - mask) * noise, "absolute")
    anchored = selection.facing_mask[rows] & selection.joint_mask[rows, PELVIS]
    rows, pinned = rows[anchored], pinned[anchored]
    np.testing.assert_allclose(
        decoded_from_noise[keyframes.frames[rows], pinned], keyframes.positions[rows, pinned], atol=1e-4
    )


def test_keyframes_facing_is_the_body_heading_and_selection_round_trips(walk):
    selection = sample_inbetween(len(walk), np.random.default_rng(1))
    keyframes = keyframes_from_selection(walk, selection)
    reference = Keyframes.from_joints(walk, selection.frames, with_facing=True)
    np.testing.assert_allclose(keyframes.facing, reference.facing)
    np.testing.assert_allclose(keyframes.positions, reference.positions)
    back = selection_from_keyframes(keyframes)
    for field in ("frames", "joint_mask", "facing_mask"):
        np.testing.assert_array_equal(getattr(back, field), getattr(selection, field))


def test_full_body_keyframes_without_a_facing_pin_it_in_the_selection(walk):
    keyframes = Keyframes.from_joints(walk, [3, 40])
    assert not keyframes.facing_mask.any()
    assert selection_from_keyframes(keyframes).facing_mask.all()
    root_only = Keyframes.from_joints(walk, [3, 40], joint_ids=[0])
    assert not selection_from_keyframes(root_only).facing_mask.any()


def test_batched_constraints_match_one_clip_at_a_time():
    rng = np.random.default_rng(5)
    features = rng.standard_normal((3, 50, FEATURE_DIM)).astype(np.float32)
    selections = [sample_inbetween(50, rng), sample_partial(50, rng), KeyframeSelection.empty()]
    constraints, mask = batch_feature_constraints(features, selections)
    for i, selection in enumerate(selections):
        single_k, single_m = feature_constraints(features[i], selection)
        np.testing.assert_array_equal(constraints[i], single_k)
        np.testing.assert_array_equal(mask[i], single_m)


def test_union_merges_frames_and_joints():
    first = KeyframeSelection(np.array([2, 5]), np.eye(NUM_JOINTS, dtype=bool)[[0, 15]], np.array([False, False]))
    second = KeyframeSelection(np.array([5, 9]), np.eye(NUM_JOINTS, dtype=bool)[[20, 0]], np.array([True, False]))
    union = first.union(second)
    np.testing.assert_array_equal(union.frames, [2, 5, 9])
    np.testing.assert_array_equal(np.flatnonzero(union.joint_mask[1]), [15, 20])
    np.testing.assert_array_equal(union.facing_mask, [False, True, False])


def test_bad_requests_raise_input_errors():
    rng = np.random.default_rng(0)
    with pytest.raises(InputError, match="outside"):
        feature_constraints(np.zeros((10, FEATURE_DIM), np.float32), KeyframeSelection.full_body([3, 10]))
    with pytest.raises(InputError, match="range"):
        dense_range(10, 4, 11)
    with pytest.raises(InputError, match="k must"):
        sample_partial(10, rng, k=-1)
    with pytest.raises(InputError, match="length"):
        sample_inbetween(0, rng)
    with pytest.raises(InputError, match="more than once"):
        KeyframeSelection(np.array([1, 1]), np.ones((2, NUM_JOINTS), bool), np.ones(2, bool))
    with pytest.raises(InputError, match="outside"):
        keyframes_from_selection(walking_clip(20), KeyframeSelection.full_body([25]))


@pytest.mark.parametrize("seed", range(5))
def test_the_sampler_and_training_build_one_mask(seed):
    # refinement.Constraints (world keyframes, sampling) and conditioning.constraint_mask (selections,
    # training) build m with the one feature_mask: the same keys give the same m, tensors or arrays.
    from keytween.conditioning import constraint_mask, feature_mask
    from keytween.refinement import Constraints, Placement

    joints = walking_clip()
    selection = sample_sparse(len(joints), np.random.default_rng(seed), k=8)
    constraints = Constraints(keyframes_from_selection(joints, selection), len(joints), Placement())
    training = constraint_mask(len(joints), selection)
    assert training.sum() > 0
    assert np.array_equal(constraints.mask(1, len(joints))[0].numpy(), training)
    rows = feature_mask(torch.as_tensor(selection.joint_mask), torch.as_tensor(selection.facing_mask))
    assert np.array_equal(rows.numpy(), feature_mask(selection.joint_mask, selection.facing_mask))
