import numpy as np
import pytest
import torch

from conftest import walking_clip
from keytween.errors import InputError
from keytween.features import (
    CONTACT,
    FEATURE_DIM,
    RIC,
    VEL,
    Normalizer,
    absolute_to_relative,
    canonicalize,
    convert_layout,
    features_to_joints,
    foot_contacts,
    joints_to_features,
    recenter_absolute,
    relative_to_absolute,
    ric_slice,
    root_headings,
)
from keytween.geometry import facing_headings
from keytween.skeleton import NUM_JOINTS


@pytest.mark.parametrize("seed,turn", [(0, 1.5), (1, -4.0), (2, 7.0)])
def test_joints_features_joints_round_trip(seed, turn):
    # turn=7 rad crosses +-180 degrees, where HumanML3D's own arcsin formula would flip a sign.
    clip = walking_clip(frames=90, seed=seed, turn=turn)
    features = joints_to_features(clip)
    assert features.shape == (89, FEATURE_DIM) and features.dtype == np.float32
    decoded = features_to_joints(features)
    expected = clip[:-1].copy()
    expected[..., 0] -= clip[0, 0, 0]
    expected[..., 2] -= clip[0, 0, 2]
    assert np.abs(decoded - expected).max() < 1e-5
    absolute = joints_to_features(clip, layout="absolute")
    assert np.abs(features_to_joints(absolute, "absolute") - clip[:-1]).max() < 1e-5


def test_canonicalized_clip_round_trips_in_place(walk):
    canonical = canonicalize(walk)
    assert abs(canonical[..., 1].min()) < 1e-12
    assert np.allclose(canonical[0, 0, [0, 2]], 0.0)
    assert abs(facing_headings(canonical[:1])[0]) < 1e-9
    decoded = features_to_joints(joints_to_features(canonical))
    assert np.abs(decoded - canonical[:-1]).max() < 1e-5


def test_relative_absolute_exact_both_ways():
    clip = walking_clip(frames=70, seed=5, turn=3.0)
    relative = joints_to_features(canonicalize(clip)).astype(np.float64)
    absolute = relative_to_absolute(relative)
    back = absolute_to_relative(absolute)
    # Exact on every entry but the last row's root yaw and x, z velocity: the absolute layout does not
    # store that yaw step (decoding never reads it), so it is extrapolated from the previous one.
    assert np.abs(back[:-1] - relative[:-1]).max() < 1e-9
    assert np.abs(back[-1, 3:] - relative[-1, 3:]).max() < 1e-12
    assert np.abs(back[-1, :3] - relative[-1, :3]).max() < 1e-3
    assert np.abs(features_to_joints(back) - features_to_joints(relative)).max() < 1e-9
    again = relative_to_absolute(back)
    assert np.abs(again - absolute).max() < 1e-9
    # And the absolute layout of a canonical clip is what the encoder writes directly.
    direct = joints_to_features(canonicalize(clip), layout="absolute")
    assert np.abs(direct - absolute).max() < 1e-5
    assert np.abs(features_to_joints(absolute, "absolute") - features_to_joints(relative)).max() < 1e-5
    assert convert_layout(relative, "humanml3d", "humanml3d") is relative


def test_decoding_is_batched_differentiable_and_matches_numpy(walk):
    features = torch.tensor(np.stack([joints_to_features(walk, "absolute")] * 3), requires_grad=True)
    joints = features_to_joints(features, "absolute")
    assert joints.shape == (3, len(walk) - 1, NUM_JOINTS, 3)
    joints.square().sum().backward()
    assert features.grad is not None and torch.isfinite(features.grad).all()
    single = features_to_joints(features.detach().numpy()[0], "absolute")
    assert np.abs(single - joints.detach().numpy()[1]).max() < 1e-6


def test_ric_and_velocity_entries_are_where_the_layout_says(walk):
    canonical = canonicalize(walk)
    features = joints_to_features(canonical, "absolute")
    headings = root_headings(canonical)
    frame, joint = 10, 20
    local = canonical[frame, joint] - canonical[frame, 0] * np.array([1, 0, 1])
    c, s = np.cos(-headings[frame]), np.sin(-headings[frame])
    expected = np.array([c * local[0] + s * local[2], local[1], -s * local[0] + c * local[2]])
    assert np.allclose(features[frame, ric_slice(joint)], expected, atol=1e-5)
    assert ric_slice(1).start == RIC.start and ric_slice(21).stop == RIC.stop
    assert VEL.stop == CONTACT.start and CONTACT.stop == FEATURE_DIM
    with pytest.raises(InputError):
        ric_slice(0)


def test_foot_contact_rule_on_hand_made_motion():
    frames = np.zeros((4, NUM_JOINTS, 3))
    # Left ankle still; left toe moves 5 cm a frame (0.0025 m^2 > 0.002); right foot moves 4 cm (0.0016).
    frames[:, 10, 0] = [0.0, 0.05, 0.10, 0.15]
    frames[:, 8, 2] = frames[:, 11, 2] = [0.0, 0.04, 0.08, 0.12]
    contacts = foot_contacts(frames)
    assert contacts.shape == (3, 4)
    assert (contacts[:, 0] == 1).all() and (contacts[:, 1] == 0).all()
    assert (contacts[:, 2] == 1).all() and (contacts[:, 3] == 1).all()
    assert contacts.dtype == np.float32


def test_normalizer_fitted_over_many_clips_is_the_fit_of_them_all(walk):
    clips = [joints_to_features(walking_clip(frames=40 + 10 * seed, seed=seed)) for seed in range(3)]
    streamed, whole = Normalizer.fit_rows(clips), Normalizer.fit(np.concatenate(clips))
    assert np.allclose(streamed.mean, whole.mean, atol=1e-9) and np.allclose(streamed.std, whole.std, atol=1e-6)
    grouped = Normalizer.fit_rows(clips, groups=(RIC, VEL))
    stds = np.concatenate(clips).astype(np.float64).std(0)
    for group in (RIC, VEL):  # a group shares the mean of its channels' stds; the other channels keep theirs
        assert np.allclose(grouped.std[group], max(stds[group].mean(), 1e-3), atol=1e-6)
    assert np.allclose(grouped.std[CONTACT], streamed.std[CONTACT])


def test_normalizer_round_trip_and_files(tmp_path, walk):
    features = joints_to_features(walk)
    normalizer = Normalizer.fit(features)
    normalized = normalizer.normalize(features)
    assert np.abs(normalized.mean(0)).max() < 1e-4
    assert np.abs(normalizer.denormalize(normalized) - features).max() < 1e-5
    tensor = torch.from_numpy(features)
    assert torch.allclose(normalizer.denormalize(normalizer.normalize(tensor)), tensor, atol=1e-5)
    normalizer.save(tmp_path / "norm.safetensors")
    loaded = Normalizer.load(tmp_path / "norm.safetensors")
    assert np.array_equal(loaded.mean, normalizer.mean) and np.array_equal(loaded.std, normalizer.std)
    np.save(tmp_path / "Mean.npy", normalizer.mean)
    np.save(tmp_path / "Std.npy", normalizer.std)
    assert np.array_equal(Normalizer.load(tmp_path).std, normalizer.std)
    (tmp_path / "bad.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(InputError, match="bad.safetensors"):
        Normalizer.load(tmp_path / "bad.safetensors")
    with pytest.raises(InputError, match="positive"):
        Normalizer(np.zeros(FEATURE_DIM), np.zeros(FEATURE_DIM))


@pytest.mark.parametrize(
    "array,message",
    [
        (np.zeros((10, 21, 3)), r"shape \(frames, 22, 3\)"),
        (np.zeros((1, 22, 3)), "at least 2"),
        (np.full((5, 22, 3), np.nan), "NaN"),
    ],
)
def test_bad_joint_input(array, message):
    with pytest.raises(InputError, match=message):
        joints_to_features(array)


@pytest.mark.parametrize(
    "array,message",
    [(np.zeros((10, 262)), "263"), (np.zeros((0, 263)), "no frames"), (np.full((3, 263), np.inf), "infinite")],
)
def test_bad_feature_input(array, message):
    with pytest.raises(InputError, match=message):
        features_to_joints(array)
    with pytest.raises(InputError):
        relative_to_absolute(array)


def test_unknown_layout():
    with pytest.raises(InputError, match="layout"):
        features_to_joints(np.zeros((3, 263)), layout="relative")


def test_recentering_an_absolute_crop_is_a_rigid_move(walk):
    absolute = joints_to_features(walk, "absolute")
    crop = absolute[30:70]
    moved = recenter_absolute(crop)
    assert np.allclose(moved[0, :3], 0.0, atol=1e-6)
    assert np.array_equal(moved[:, 3:], crop[:, 3:])
    before, after = features_to_joints(crop, "absolute"), features_to_joints(moved, "absolute")
    # Same shape of motion: all pairwise joint distances within each frame and across frames agree.
    a, b = before.reshape(-1, 3), after.reshape(-1, 3)
    assert (
        np.abs(np.linalg.norm(a[:, None] - a[None], axis=-1) - np.linalg.norm(b[:, None] - b[None], axis=-1)).max()
        < 1e-4
    )
    assert np.abs(after[..., 1] - before[..., 1]).max() < 1e-6
