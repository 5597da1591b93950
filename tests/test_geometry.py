"""keytween.geometry: the one heading rule (NumPy and torch, the body's and HumanML3D's root-frame
variant), headings as directions and turns, rotation about the vertical."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import walking_clip
from keytween.errors import InputError
from keytween.features import root_headings
from keytween.geometry import (
    across_vectors,
    body_headings,
    facing_directions,
    facing_headings,
    heading_angles,
    heading_change,
    heading_vectors,
    rotate_y,
    yaw_matrices,
)
from keytween.skeleton import NUM_JOINTS


def test_facing_rule_on_hand_made_poses():
    pose = np.zeros((1, NUM_JOINTS, 3))
    # Hips and shoulders across X with the left side at +X: the body faces +Z.
    pose[0, 1], pose[0, 2], pose[0, 16], pose[0, 17] = [0.1, 0, 0], [-0.1, 0, 0], [0.2, 0.5, 0], [-0.2, 0.5, 0]
    assert np.allclose(facing_directions(pose)[0], [0, 0, 1])
    assert abs(facing_headings(pose)[0]) < 1e-12
    # Turn the body 90 degrees to its left (about +Y): it faces +X, heading +pi/2.
    turned = pose[..., [2, 1, 0]] * np.array([1, 1, -1])
    assert np.allclose(facing_directions(turned)[0], [1, 0, 0])
    assert np.isclose(facing_headings(turned)[0], np.pi / 2)
    with pytest.raises(InputError, match="facing"):
        facing_directions(np.zeros((1, NUM_JOINTS, 3)))


def test_rotation_about_y_for_arrays_and_tensors():
    rng = np.random.default_rng(0)
    vectors, angles = rng.normal(size=(5, 7, 3)), rng.uniform(-7, 7, size=(5, 7))
    turned = rotate_y(vectors, angles)
    assert np.allclose(rotate_y(turned, -angles), vectors, atol=1e-12)
    assert np.allclose(turned, (yaw_matrices(angles) @ vectors[..., None])[..., 0], atol=1e-12)
    assert np.allclose(rotate_y(torch.as_tensor(vectors), torch.as_tensor(angles)).numpy(), turned, atol=1e-12)
    assert np.allclose(rotate_y(np.array([0.0, 1.0, 1.0]), np.pi / 2), [1.0, 1.0, 0.0])  # +Z turns to +X


@settings(max_examples=50, deadline=None)
@given(st.floats(-math.pi, math.pi), st.integers(0, 79))
def test_turning_a_pose_turns_its_heading_by_the_same_angle_by_both_rules(angle, frame):
    pose = walking_clip()[frame][None].astype(np.float64)
    turned = rotate_y(pose, np.full(pose.shape[:-1], angle))
    for rule in ("body", "humanml3d-root"):
        change = heading_change(body_headings(turned, rule), body_headings(pose, rule))
        assert abs(heading_change(change, np.array(angle))) < 1e-9


def test_one_rule_for_arrays_and_tensors_and_for_directions_and_angles():
    clip = walking_clip().astype(np.float64)
    numpy = body_headings(clip)
    assert np.allclose(body_headings(torch.as_tensor(clip)).numpy(), numpy, atol=1e-12)
    assert np.allclose(facing_headings(clip), numpy, atol=1e-12)
    assert np.allclose(heading_angles(facing_directions(clip)), numpy, atol=1e-12)
    assert np.allclose(heading_vectors(torch.as_tensor(numpy)).numpy(), facing_directions(clip), atol=1e-12)
    # Differentiable: the solve turns bodies by the gradient of this heading.
    joints = torch.as_tensor(clip[:1], dtype=torch.float64).requires_grad_(True)
    body_headings(joints).sum().backward()
    assert torch.isfinite(joints.grad).all() and joints.grad.abs().sum() > 0


def test_the_root_frame_rule_is_the_one_the_features_encode():
    # root_headings (the features' root frame, smoothed over time, frame 0 set to 0) of a body standing still
    # is, after frame 0, the humanml3d-root rule's heading of its pose; the body rule's differs on a real body.
    for frame in (0, 33, 79):
        pose = walking_clip()[frame].astype(np.float64)
        still = np.repeat(pose[None], 6, axis=0)
        expected = body_headings(pose, "humanml3d-root")
        assert np.allclose(heading_change(root_headings(still)[1:], expected), 0.0, atol=1e-9)
        assert abs(heading_change(body_headings(pose), expected)) > 1e-3


def test_the_across_vector_and_heading_change():
    pose = np.zeros((NUM_JOINTS, 3))
    pose[1], pose[2], pose[16], pose[17] = [0.1, 0, 0], [-0.1, 0, 0], [0.2, 0.5, 0], [-0.2, 0.5, 0]
    assert np.allclose(across_vectors(pose), [-0.6, 0, 0])  # (r_hip - l_hip) + (r_shoulder - l_shoulder)
    assert np.allclose(across_vectors(pose, "humanml3d-root"), [-0.2, 0, 0])  # the hip term's sign flipped
    assert np.allclose(across_vectors(pose, "hips"), [-0.2, 0, 0])  # r_hip - l_hip alone
    with pytest.raises(InputError, match="heading rule"):
        across_vectors(pose, "sideways")
    assert np.isclose(heading_change(np.array(-3.0), np.array(3.0)), 2 * math.pi - 6.0)
    assert heading_change(np.array(math.pi), np.array(0.0)) == -math.pi  # in [-pi, pi)
